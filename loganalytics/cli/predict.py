"""``loganalytics predict``: the CVAE's contender-control distribution for every agent and frame."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("predict")
    def predict_command(
        log: Path = typer.Argument(..., help="A traffic-weaving log (.jld, a folder of .jld, .npz, .csv) or an imported frame."),
        out: Path = typer.Option(..., "--out", help="Output .parquet (one row per log_id, agent_id, frame)."),
        model: Path = typer.Option(None, "--model", help="CVAE model folder (cvae.json + cvae.msgpack); default: the shipped models/cvae/."),
        samples: int = typer.Option(64, "--samples", min=2, help="Latent samples K per prediction."),
        seed: int = typer.Option(0, "--seed", help="Seed of the latent samples (recorded in the output)."),
    ) -> None:
        """Predict each agent's control as the contender (first predicted step = the control at that frame).

        Columns: log_id, agent_id, frame, mean_steer, std_steer, mean_accel, std_accel and D_pred
        = mean +- 3 std clipped to the contender bounds (lo_/hi_steer, lo_/hi_accel). Frames
        without a full history (the first 10 of each agent) are omitted; the count is printed and
        stored in the parquet metadata.
        """
        from loganalytics import __version__
        from loganalytics.learn import cvae
        from loganalytics.learn import highway

        model_dir = model if model is not None else highway.default_model_dir()
        net = cvae.load(model_dir)
        frame, metas = highway.read_demos([log])
        table, counts = highway.predict_frame(net, frame, samples=samples, seed=seed, source=log)
        meta = {
            "tool_version": __version__,
            "model": str(model_dir),
            "model_params_sha256": net.meta["params_sha256"],
            "samples": samples,
            "seed": seed,
            "n_std": 3.0,
            "source": str(log),
            "source_format": metas[0].get("format"),
            "source_sha256": metas[0].get("content_sha256"),
            "counts": counts,
            "omitted": "frames without a full history (the first `history` frames of each agent) are omitted",
        }
        highway.write_predictions(table, meta, out)
        typer.echo(f"{counts['predicted']} predictions for {table['log_id'].n_unique()} logs -> {out}; omitted "
                   f"{counts['no_history']} agent-frames without a {net.config.history}-frame history"
                   + (f" and {counts['null_feature']} with a null feature" if counts["null_feature"] else ""))
