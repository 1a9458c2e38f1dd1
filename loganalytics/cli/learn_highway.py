"""``loganalytics learn cvae`` and ``loganalytics learn sweep`` (traffic-weaving highway pipeline)."""

from __future__ import annotations

from pathlib import Path

import typer


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise typer.BadParameter(f"{name} is empty")
    return values


def register(app: typer.Typer) -> None:
    from loganalytics.cli.learn import learn_app

    @learn_app.command("cvae")
    def cvae_command(
        demos: list[Path] = typer.Argument(..., help="Traffic-weaving logs (.jld files or folders, .npz, .csv) or imported frames."),
        out: Path = typer.Option(..., "--out", help="Model folder to write (cvae.json + cvae.msgpack)."),
        steps: int = typer.Option(3000, "--steps", min=1, help="Adam steps."),
        lr: float = typer.Option(3e-3, "--lr", help="Adam learning rate."),
        batch_size: int = typer.Option(512, "--batch-size", min=1, help="Windows per minibatch."),
        kl_warmup: int = typer.Option(500, "--kl-warmup", min=0, help="Steps over which the KL weight rises linearly to 1."),
        test_fraction: float = typer.Option(0.2, "--test-fraction", min=0.0, max=0.9, help="Share of trials held out (split by trial)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the split, the initialization and the minibatches."),
        samples: int = typer.Option(64, "--samples", min=2, help="Latent samples K for the held-out interval metrics."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    ) -> None:
        """Train the contender-control CVAE (ELBO; LSTM encoder/decoder, hidden 8, latent 8, history 10, horizon 5).

        Each trial is used twice (each car as the contender). Prints and records the held-out
        coverage of the true control by D_pred = mean +- 3 std and the interval width.
        """
        from loganalytics.learn import highway

        summary = highway.train_cvae_model(demos, out, steps=steps, lr=lr, batch_size=batch_size, kl_warmup=kl_warmup,
                                           test_fraction=test_fraction, seed=seed, samples=samples, progress=not quiet)
        t, h = summary["training"], summary["held_out"]
        typer.echo(f"trained on {t['windows']} windows of {len(summary['split']['train'])} trials (each car as contender); "
                   f"-ELBO {t['loss_first_last'][0]:.3f} -> {t['loss_first_last'][1]:.3f}; wrote {out}")
        if h:
            typer.echo(f"held-out ({len(summary['split']['test'])} trials, {h['n']} windows): coverage steer "
                       f"{h['coverage_steer']:.3f}, accel {h['coverage_accel']:.3f}, both {h['coverage_both']:.3f}; "
                       f"width/range steer {h['width_fraction_steer']:.3f}, accel {h['width_fraction_accel']:.3f}")

    @learn_app.command("sweep")
    def sweep_command(
        demos: list[Path] = typer.Argument(..., help="Traffic-weaving logs (ego = the human car, agent 2; contender = agent 1)."),
        out: Path = typer.Option(..., "--out", help="Output folder: results.csv, comparison.csv, selected_params.json, sweep.json."),
        model: Path = typer.Option(None, "--model", help="CVAE model folder for D_pred; default the shipped models/cvae/."),
        steps: int = typer.Option(10_000, "--steps", min=1, help="Adam steps per configuration (Table I: 10,000)."),
        b2: str = typer.Option("0,0.001,0.01,0.1", "--b2", help="b2 values (b4 = b2)."),
        b3: str = typer.Option("0,0.1,1", "--b3", help="b3 values."),
        b5: str = typer.Option("0.1,0.001", "--b5", help="b5 values."),
        families: str = typer.Option("linear,lc", "--families", help="alpha families."),
        lr: float = typer.Option(1e-3, "--lr", help="Adam learning rate."),
        mode: str = typer.Option("interval", "--mode", help="Contender during learning: interval (D_pred), gt or box."),
        min_sat: float = typer.Option(0.9, "--min-sat", min=0.0, max=1.0, help="Held-out satisfaction a candidate needs to be eligible."),
        region_samples: int = typer.Option(20_000, "--region-samples", min=100, help="Reference-region states for the admitted fraction."),
        seed: int = typer.Option(0, "--seed", help="Seed of init jitter, region samples, CVAE samples (and the split if the model has none)."),
        compare: bool = typer.Option(True, "--compare/--no-compare", help="Re-learn the winner with gt and box contenders too."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
    ) -> None:
        """Paper Table I sweep: learn every configuration, score on held-out trials, select by the documented rule.

        Rule: eligible if held-out sat (constraint with the contender's worst case in D_pred and
        psi_1 >= 0) >= --min-sat; the winner maximizes J = sat - admitted, where admitted is the
        fraction of a reference region of joint states the concept admits (so a steep alpha,
        which admits nearly everything, loses). See docs/highway.md.
        """
        import json

        import numpy as np
        from rich.console import Console
        from rich.table import Table

        from loganalytics import __version__
        from loganalytics.atomic import atomic_dir
        from loganalytics.hocbf import save_params
        from loganalytics.learn import cvae, highway, sweep

        if mode not in highway.MODES:
            raise typer.BadParameter(f"--mode must be one of {highway.MODES}")
        model_dir = model if model is not None else highway.default_model_dir()
        net = cvae.load(model_dir)
        grid = sweep.table1_grid(_floats(b2, "--b2"), _floats(b3, "--b3"), _floats(b5, "--b5"),
                                 tuple(f.strip() for f in families.split(",") if f.strip()), lr)
        frame, metas = highway.read_demos(demos, min_steps=net.config.history + 1)
        pred, _ = highway.predict_frame(net, frame, seed=seed)
        data = highway.pair_dataset(frame, pred)
        has_pred = np.isfinite(data.lo).all(1)
        dropped = int((~has_pred).sum())
        data = data.select(has_pred)
        split = net.meta.get("split") or {}
        logs = sorted(set(data.log_id))
        known = set(split.get("train", [])) | set(split.get("test", []))
        if set(logs) <= known and set(split.get("test", [])) & set(logs) and set(split.get("train", [])) & set(logs):
            test_ids, split_source = sorted(set(split["test"]) & set(logs)), f"the CVAE's split ({model_dir})"
        else:  # demos the CVAE did not see, or no held-out/training trial among them under its split
            test_ids, split_source = cvae.split_logs(logs, 0.2, seed)[1], f"seeded 80/20 split by trial (seed {seed})"
        is_test = np.isin(data.log_id, test_ids)
        train, test = data.select(~is_test), data.select(is_test)
        if len(train) == 0 or len(test) == 0:
            raise typer.BadParameter("the sweep needs at least one training and one held-out trial")
        console = Console(stderr=False)
        console.print(f"{len(grid)} configurations x {steps} steps; {len(train)} train / {len(test)} held-out human states "
                      f"({len(set(train.log_id))} / {len(test_ids)} trials, {split_source}); {dropped} states without a "
                      "10-frame history left out")
        desc = f"traffic-weaving human (agent 2) vs robot (agent 1), contender {mode}"
        result = sweep.run_sweep(train, test, grid, mode=mode, steps=steps, seed=seed, region_n=region_samples,
                                 min_sat=min_sat, progress=not quiet, description=desc)
        table = result.table
        win = table.row(result.selected, named=True)
        comparison = None
        if compare and win["candidate"] != "steep-reference":
            cfg = {"family": win["family"], "betas": tuple(win[k] for k in ("b1", "b2", "b3", "b4", "b5")), "lr": win["lr"]}
            comparison = sweep.compare_modes(train, test, cfg, steps=steps, seed=seed, progress=not quiet)

        show = Table(title=f"HOCBF sweep (held-out, contender {mode}); rule: eligible sat >= {min_sat}, max J = sat - admitted")
        for c in ("candidate", "b2", "b3", "b5", "alpha1", "alpha2", "test_sat", "test_median_slack", "admitted", "J"):
            show.add_column(c)
        for r in table.sort("J", descending=True).iter_rows(named=True):
            style = "bold green" if r["selected"] else (None if r["eligible"] else "dim")
            show.add_row(r["candidate"], *(f"{r[k]:g}" for k in ("b2", "b3", "b5")), r["alpha1"][:28], r["alpha2"][:28],
                         f"{r['test_sat']:.3f}", f"{r['test_median_slack']:.3g}", f"{r['admitted']:.3f}", f"{r['J']:.3f}",
                         style=style)
        console.print(show)
        if comparison is not None:
            console.print(comparison)

        params = dict(result.params[result.selected])
        training = params.pop("training", None)
        summary = {
            "tool_version": __version__, "rule": result.rule, "min_sat": min_sat, "eligible_found": result.eligible_found,
            "selected": win, "mode": mode, "steps": steps, "seed": seed, "region": sweep.REGION,
            "region_samples": region_samples, "split": {"source": split_source, "test": test_ids},
            "n_train": len(train), "n_test": len(test), "dropped_without_history": dropped,
            "cvae": {"model": str(model_dir), "params_sha256": net.meta["params_sha256"]},
            "data": [{"source": m.get("source"), "format": m.get("format"), "content_sha256": m.get("content_sha256")} for m in metas],
            "command": "loganalytics learn sweep " + " ".join(map(str, demos)) + f" --out {out} --steps {steps} --b2 {b2} "
                       f"--b3 {b3} --b5 {b5} --families {families} --lr {lr} --mode {mode} --min-sat {min_sat} --seed {seed}",
        }
        with atomic_dir(out) as tmp:
            table.write_csv(tmp / "results.csv")
            if comparison is not None:
                comparison.write_csv(tmp / "comparison.csv")
            save_params(tmp / "selected_params.json", params, training=training,
                        provenance={k: summary[k] for k in ("rule", "selected", "split", "cvae", "data", "command", "tool_version")})
            (tmp / "sweep.json").write_text(json.dumps(summary, indent=2, sort_keys=True, default=str) + "\n")
        flag = "" if result.eligible_found else f" (no candidate reached sat >= {min_sat}: largest J overall)"
        typer.echo(f"selected {win['candidate']} ({win['family']}, b2={win['b2']:g}, b3={win['b3']:g}, b5={win['b5']:g}): held-out "
                   f"sat {win['test_sat']:.3f}, median slack {win['test_median_slack']:.3g}, admitted {win['admitted']:.3f}, "
                   f"J {win['J']:.3f}{flag}; wrote {out}")
