"""``loganalytics learn cvae`` and ``loganalytics learn sweep`` (traffic-weaving highway pipeline)."""

from __future__ import annotations

from pathlib import Path

import typer

from loganalytics.cli.learn import floats, learn_app


def cvae_command(
    demos: list[Path] = typer.Argument(..., metavar="DEMO", help="Traffic-weaving logs (.jld files or folders, .npz, "
                                                                 ".csv) or imported frames."),
    out: Path = typer.Option(..., "--out", help="Model folder to write (cvae.json + cvae.msgpack)."),
    steps: int = typer.Option(3000, "--steps", min=1, help="Adam steps."),
    lr: float = typer.Option(3e-3, "--lr", help="Adam learning rate."),
    batch_size: int = typer.Option(512, "--batch-size", min=1, help="Windows per minibatch."),
    kl_warmup: int = typer.Option(500, "--kl-warmup", min=0, help="Steps over which the KL weight rises linearly "
                                                                  "to 1."),
    test_fraction: float = typer.Option(0.2, "--test-fraction", min=0.0, max=0.9, help="Share of trials held out "
                                                                                       "(split by trial)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the split, the initialization and the minibatches."),
    samples: int = typer.Option(64, "--samples", min=2, help="Latent samples K for the held-out interval metrics."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    quiet: bool = typer.Option(False, "--quiet", hidden=True, help="Same as --no-progress (older scripts)."),
) -> None:
    """Train the contender-control CVAE (ELBO; LSTM encoder/decoder, hidden 8, latent 8, history 10, horizon 5).

    Each trial is used twice (each car as the contender). Prints and records the held-out
    coverage of the true control by D_pred = mean +- 3 std and the interval width.
    """
    from loganalytics.atomic import check_outputs
    from loganalytics.errors import printable
    from loganalytics.learn import highway

    check_outputs([out], demos)
    summary = highway.train_cvae_model(demos, out, steps=steps, lr=lr, batch_size=batch_size, kl_warmup=kl_warmup,
                                       test_fraction=test_fraction, seed=seed, samples=samples,
                                       progress=progress and not quiet,
                                       notify=lambda line: typer.echo(printable(line), err=True))
    t, h = summary["training"], summary["held_out"]
    typer.echo(printable(f"trained on {t['windows']} windows of {len(summary['split']['train'])} trials (each car as "
                         f"contender); -ELBO {t['loss_first_last'][0]:.3f} -> {t['loss_first_last'][1]:.3f}; "
                         f"wrote {out}"))
    if h:
        typer.echo(f"held-out ({len(summary['split']['test'])} trials, {h['n']} windows): coverage steer "
                   f"{h['coverage_steer']:.3f}, accel {h['coverage_accel']:.3f}, both {h['coverage_both']:.3f}; "
                   f"width/range steer {h['width_fraction_steer']:.3f}, accel {h['width_fraction_accel']:.3f}")


def sweep_command(
    demos: list[Path] = typer.Argument(..., metavar="DEMO", help="Traffic-weaving logs (ego = the human car, agent 2; "
                                                                 "contender = agent 1)."),
    out: Path = typer.Option(..., "--out", help="Output folder: results.csv, comparison.csv, selected_params.json, "
                                                "sweep.json."),
    model: Path = typer.Option(None, "--model", help="CVAE model folder for D_pred [default: the shipped "
                                                     "models/cvae/]."),
    steps: int = typer.Option(10_000, "--steps", min=1, help="Adam steps per configuration (Table I: 10,000)."),
    b2: str = typer.Option("0,0.001,0.01,0.1", "--b2", help="b2 values (b4 = b2)."),
    b3: str = typer.Option("0,0.1,1", "--b3", help="b3 values."),
    b5: str = typer.Option("0.1,0.001", "--b5", help="b5 values."),
    families: str = typer.Option("linear,lc", "--families", help="alpha families."),
    lr: float = typer.Option(1e-3, "--lr", help="Adam learning rate."),
    mode: str = typer.Option("interval", "--mode", help="Contender during learning: interval (D_pred), gt or box."),
    min_sat: float = typer.Option(0.9, "--min-sat", min=0.0, max=1.0, help="Held-out satisfaction a candidate needs "
                                                                           "to be eligible."),
    region_samples: int = typer.Option(20_000, "--region-samples", min=100, help="Reference-region states for the "
                                                                                 "admitted fraction."),
    seed: int = typer.Option(0, "--seed", help="Seed of init jitter, region samples, CVAE samples (and the split if "
                                               "the model has none)."),
    compare: bool = typer.Option(True, "--compare/--no-compare", help="Re-learn the winner with gt and box "
                                                                      "contenders too."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
    quiet: bool = typer.Option(False, "--quiet", hidden=True, help="Same as --no-progress (older scripts)."),
) -> None:
    """Paper Table I sweep: learn every configuration, score on held-out trials, select by the documented rule.

    Rule: eligible if held-out sat (constraint with the contender's worst case in D_pred and
    psi_1 >= 0) >= --min-sat; the winner maximizes J = sat - admitted, where admitted is the
    fraction of a reference region of joint states the concept admits (so a steep alpha,
    which admits nearly everything, loses). See docs/highway.md.
    """
    from rich.console import Console

    from loganalytics.atomic import check_outputs
    from loganalytics.errors import printable
    from loganalytics.learn import highway, sweep

    check_outputs([out], [*demos, model])
    if mode not in highway.MODES:
        raise typer.BadParameter(f"--mode must be one of {', '.join(highway.MODES)}")
    grid = sweep.table1_grid(floats(b2, "--b2"), floats(b3, "--b3"), floats(b5, "--b5"),
                             tuple(f.strip() for f in families.split(",") if f.strip()), lr)
    command = (f"loganalytics learn sweep {' '.join(map(str, demos))} --out {out} --steps {steps} --b2 {b2} "
               f"--b3 {b3} --b5 {b5} --families {families} --lr {lr} --mode {mode} --min-sat {min_sat} --seed {seed}")
    console = Console(stderr=False)
    run = sweep.learn_sweep(demos, out, grid, model=model, mode=mode, steps=steps, min_sat=min_sat,
                            region_samples=region_samples, seed=seed, compare=compare, progress=progress and not quiet,
                            command=command, notify=lambda line: (
                                typer.echo(printable(line), err=True) if line.startswith("warning:")
                                else console.print(printable(line), markup=False, highlight=False)))
    console.print(_results_table(run.result.table, mode, min_sat))
    if run.comparison is not None:
        console.print(run.comparison)
    win = run.winner
    flag = "" if run.result.eligible_found else f" (no candidate reached sat >= {min_sat}: largest J overall)"
    typer.echo(printable(f"selected {win['candidate']} ({win['family']}, b2={win['b2']:g}, b3={win['b3']:g}, "
                         f"b5={win['b5']:g}): held-out sat {win['test_sat']:.3f}, median slack "
                         f"{win['test_median_slack']:.3g}, admitted {win['admitted']:.3f}, J {win['J']:.3f}{flag}; "
                         f"wrote {out}"))


def _results_table(table, mode: str, min_sat: float):
    """The sweep's candidates as a rich table, best J first (the winner bold, the ineligible dim)."""
    from rich.table import Table

    show = Table(title=f"HOCBF sweep (held-out, contender {mode}); rule: eligible sat >= {min_sat}, "
                       "max J = sat - admitted")
    for c in ("candidate", "b2", "b3", "b5", "alpha1", "alpha2", "test_sat", "test_median_slack", "admitted", "J"):
        show.add_column(c)
    for r in table.sort("J", descending=True).iter_rows(named=True):
        style = "bold green" if r["selected"] else (None if r["eligible"] else "dim")
        show.add_row(r["candidate"], *(f"{r[k]:g}" for k in ("b2", "b3", "b5")), r["alpha1"][:28], r["alpha2"][:28],
                     f"{r['test_sat']:.3f}", f"{r['test_median_slack']:.3g}", f"{r['admitted']:.3f}", f"{r['J']:.3f}",
                     style=style)
    return show


def register(app: typer.Typer) -> None:
    learn_app.command("cvae")(cvae_command)
    learn_app.command("sweep")(sweep_command)
