"""``loganalytics import``: any supported log -> normalized agent-state frame (.parquet or .mcap)."""

from __future__ import annotations

from pathlib import Path

import typer


def _status(text: str | None):
    """A transient spinner on stderr while ``text`` is done (nothing when ``text`` is None or stderr is no terminal)."""
    import contextlib
    import sys

    if text is None or not sys.stderr.isatty():
        return contextlib.nullcontext()
    from rich.console import Console

    return Console(stderr=True).status(text)


def register(app: typer.Typer) -> None:
    @app.command("import")
    def import_command(
        path: Path = typer.Argument(..., help="Log file: NGSIM (raw .txt, data.transportation.gov CSV, tidy CSV), "
                                    "MCAP, or a frame parquet."),
        out: Path = typer.Option(..., "--out", "-o", help="Output file; .parquet or .mcap (by suffix)."),
        format: str = typer.Option("auto", "--format", "-f",
                                   help="Input layout, or 'auto' to detect it from the content."),
        site: str = typer.Option(None, "--site",
                                 help="NGSIM site for lane meanings (us-101, i-80, lankershim, peachtree)."),
        window: int = typer.Option(None, "--smooth-window",
                                   help="Savitzky-Golay window in samples (odd; default 15 = 1.5 s)."),
        progress: bool = typer.Option(True, "--progress/--no-progress",
                                      help="Show what is being done (stderr) and what was read and written (stdout); "
                                           "--no-progress prints only warnings and errors."),
        quiet: bool = typer.Option(False, "--quiet", "-q", hidden=True, help="Same as --no-progress (older scripts)."),
    ) -> None:
        """Import a driving log into the normalized agent-state frame (SI units, road frame)."""
        from loganalytics import compiled, io
        from loganalytics.atomic import check_outputs
        from loganalytics.errors import InputError, printable
        from loganalytics.io.kinematics import Smoothing

        if out.suffix.lower() not in (".parquet", ".mcap"):
            raise InputError(out, "output must end in .parquet or .mcap")
        check_outputs([out], [path])
        if format != "auto" and format not in io.FORMATS:
            raise InputError(path, f"unknown --format {format!r} (known: auto, {', '.join(io.FORMATS)})")
        options = {}
        if site is not None:
            try:
                from loganalytics.io.sites import canonical_site

                options["site"] = canonical_site(site)
            except ValueError as exc:
                raise InputError(None, str(exc)) from None
        if window is not None:
            try:
                options["smoothing"] = Smoothing(window=window)
            except ValueError as exc:
                raise InputError(None, f"--smooth-window: {exc}") from None
        progress = progress and not quiet
        detected = io.detect_format(path) if format == "auto" else format
        compiled.notice_if_cold(compiled.IMPORT_KERNELS, progress)
        with _status(f"importing {printable(path.name)} ({detected})" if progress else None):
            log = io.import_log(path, detected, **options)
            io.write_frame(log.frame, log.meta, out)
        # stdout: what was read and written; stderr: one line per kind of recoverable problem
        # (and, on failure, only the one error line)
        for line in log.warnings:
            typer.echo(f"warning: {printable(line)}", err=True)
        if progress:
            m = log.meta
            how = "detected" if format == "auto" else "given"
            typer.echo(printable(f"{path}: format {detected} ({how}; {io.FORMATS[detected].description})"))
            typer.echo(printable(f"{out}: {m['rows']} rows, {m['agents']} agents, {m['n_logs']} log(s), "
                                 f"{m['frames']} frames, {sum(m.get('warnings', {}).values())} warning(s)"))
