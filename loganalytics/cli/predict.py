"""``loganalytics predict``: the CVAE's contender-control distribution for every agent and frame."""

from __future__ import annotations

from pathlib import Path

import typer


def predict_command(
    log: Path = typer.Argument(..., metavar="LOG", help="A traffic-weaving log (.jld, a folder of .jld, .npz, .csv) "
                                                        "or an imported frame."),
    out: Path = typer.Option(..., "--out", help="Output .parquet (one row per log_id, agent_id, frame)."),
    model: Path = typer.Option(None, "--model", help="CVAE model folder (cvae.json + cvae.msgpack) [default: the "
                                                     "shipped models/cvae/]."),
    samples: int = typer.Option(64, "--samples", min=2, help="Latent samples K per prediction."),
    seed: int = typer.Option(0, "--seed", help="Seed of the latent samples (recorded in the output)."),
) -> None:
    """Predict each agent's control as the contender (first predicted step = the control at that frame).

    Columns: log_id, agent_id, frame, mean_steer, std_steer, mean_accel, std_accel and D_pred
    = mean +- 3 std clipped to the contender bounds (lo_/hi_steer, lo_/hi_accel). Frames
    without a full history (the first 10 of each agent) are omitted; the count is printed and
    stored in the parquet metadata.
    """
    from loganalytics.atomic import check_outputs
    from loganalytics.errors import printable
    from loganalytics.learn import highway

    check_outputs([out], [log, model])
    meta = highway.predict_file(log, out, model=model, samples=samples, seed=seed,
                                notify=lambda line: typer.echo(printable(line), err=True))
    counts = meta["counts"]
    typer.echo(printable(f"{counts['predicted']} predictions for {meta['n_logs']} logs -> {out}; omitted "
                         f"{counts['no_history']} agent-frames without a {meta['history']}-frame history"
                         + (f" and {counts['null_feature']} with a null feature" if counts["null_feature"] else "")))


def register(app: typer.Typer) -> None:
    app.command("predict")(predict_command)
