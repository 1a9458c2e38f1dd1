"""``loganalytics timeline``: a rerun recording of a scored log (road view, score series, unsafe onsets)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("timeline")
    def timeline_command(
        scored: Path = typer.Argument(..., help="A scored .parquet from `loganalytics score`."),
        log: Path = typer.Option(None, "--log", help="The log itself, for vehicle positions and sizes [default: ego "
                                                    "positions from the pair frame]."),
        log_id: str = typer.Option(None, "--log-id", help="Which log of the scored file [default: the log of --log, "
                                                          "else the first]."),
        concept: str = typer.Option("wc-hj", "--concept", help="Concept for unsafe colouring and onset events."),
        format: str = typer.Option("auto", "--format", help="Format of --log."),
        save: Path = typer.Option(None, "--save", help="Write the recording to this .rrd (atomically) [default on a "
                                                      "headless machine: SCORED with suffix .rrd]."),
        spawn: bool = typer.Option(False, "--spawn", help="Open a rerun viewer and stream to it."),
        serve: bool = typer.Option(False, "--serve", help="Serve the recording to a web viewer until Ctrl-C."),
        max_world_rows: int = typer.Option(3_000_000, "--max-world-rows", min=1,
                                           help="Decimate the road view (every k-th frame) above this many boxes."),
        bind: str = typer.Option("127.0.0.1", "--bind", help="With --serve: the address to listen on [default: "
                                                            "loopback only; 0.0.0.0 exposes it to the network]."),
        grpc_port: int = typer.Option(9876, "--grpc-port", min=1, max=65535, help="With --serve: the gRPC port."),
        web_port: int = typer.Option(9090, "--web-port", min=1, max=65535, help="With --serve: the web viewer's port."),
    ) -> None:
        """Write or show a rerun timeline: world/ vehicles, scores/<concept>/ series, events/unsafe onsets."""
        import ipaddress

        import loganalytics
        from loganalytics.errors import InputError, printable

        chosen = [m for m, on in (("save", save is not None), ("spawn", spawn), ("serve", serve)) if on]
        if len(chosen) > 1:  # the API's checks, phrased with the options' names
            given = ", ".join("--" + m for m in chosen)
            raise InputError(None, f"choose one of --save, --spawn, --serve (got {given})")
        try:
            ipaddress.ip_address(bind)
        except ValueError:
            raise InputError(None, f"--bind needs an IP address (e.g. 127.0.0.1 or 0.0.0.0), got {bind!r}") from None
        result = loganalytics.timeline(scored, log, save=save, serve=serve, spawn=spawn, log_id=log_id, concept=concept,
                                       format=format, max_world_rows=max_world_rows, bind=bind, grpc_port=grpc_port,
                                       web_port=web_port, notify=lambda msg: typer.echo(printable(msg), err=True))
        mode, save = result["mode"], result["out"]
        where = {"save": f"-> {save}", "spawn": "-> viewer", "serve": "served"}[mode]
        decim = "" if result["stride"] == 1 else f", road view every {result['stride']}th frame"
        typer.echo(printable(f"timeline of log {result['log_id']}: {result['frames']:,} frames, {result['boxes']:,} "
                             f"boxes, {result['episodes']:,} unsafe episodes under {concept}{decim} {where}"))
