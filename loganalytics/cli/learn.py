"""``loganalytics learn``: learning from demonstrations.

The command group is the typer sub-app :data:`learn_app`; this module adds ``hocbf`` (HOCBF
alpha parameters from pair logs, :func:`loganalytics.learn.from_logs.hocbf_from_logs`) and
``loganalytics/cli/learn_highway.py`` adds ``cvae`` and ``sweep``.
"""

from __future__ import annotations

from pathlib import Path

import typer

learn_app = typer.Typer(
    name="learn",
    help="Learn from demonstrations: HOCBF alpha parameters (hocbf), and the highway pipeline's models.",
    no_args_is_help=True,
)


def floats(text: str, name: str, n: int | None = None) -> tuple[float, ...]:
    """Comma-separated numbers of option ``name`` (exactly ``n`` of them when given)."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values or (n is not None and len(values) != n):
        raise typer.BadParameter(f"{name} needs {n or 'some'} numbers, got {len(values)}")
    return values


def hocbf_command(
    demos: list[Path] = typer.Argument(..., metavar="DEMO", help="Demonstration logs (any format `loganalytics "
                                                                 "import` reads, e.g. traffic-weaving trials or "
                                                                 "imported .parquet frames)."),
    family: str = typer.Option(..., "--family", help="alpha family: linear | power | cubic | lc."),
    out: Path = typer.Option(..., "--out", help="Learned-parameter JSON to write (atomically)."),
    ego: int = typer.Option(1, "--ego", help="agent_id of the ego (agent A) in every log."),
    other: int = typer.Option(None, "--other", help="agent_id of the contender [default: the log's only other "
                                                    "agent]."),
    contender: str = typer.Option("given", "--contender", help="given (its logged control) | box (worst case over "
                                  "the spec's bounds) | interval (worst case over --predictions mean +- k std)."),
    predictions: Path = typer.Option(None, "--predictions", help="Contender-control predictions parquet for "
                                     "--contender interval (columns log_id, agent_id, frame, mean_/std_steer, "
                                     "mean_/std_accel)."),
    sigmas: float = typer.Option(3.0, "--sigmas", help="k of the predicted interval mean +- k std."),
    window: str = typer.Option("20,8", "--window", help="Keep samples with |dx| <= WX and |dy| <= WY (m); 'all' "
                                                        "keeps every frame."),
    steps: int = typer.Option(150_000, "--steps", min=1, help="Adam step budget (stops earlier on convergence)."),
    lr: float = typer.Option(1e-3, "--lr", help="Adam learning rate."),
    betas: str = typer.Option("1,0.001,1,0.001,0.001", "--betas", help="b1..b5 of the loss (paper defaults)."),
    tol: float = typer.Option(1e-5, "--tol", help="Stop when the chunk-mean loss changes by less than this "
                                                  "(relative)."),
    batch_size: int = typer.Option(None, "--batch-size", min=1, help="Minibatch size [default: full batch]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the init jitter and minibatches (recorded)."),
    spec_path: Path = typer.Option(None, "--spec", help="Concept-spec JSON (wheelbase, bounds, ellipse) [default: "
                                                        "the built-in spec]."),
    fmt: str = typer.Option("auto", "--format", help="Input format (see `loganalytics import --help`)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Learn HOCBF alpha parameters from pairwise demonstrations (paper eq. "hocbf learning").

    Each joined frame of the ego and the contender is a sample: state (dx, dy, theta_A, v_A,
    theta_B, v_B), ego control (steer, accel) from the frame columns, contender control by
    --contender. The barrier is the spec's collision ellipse. See docs/learn.md.
    """
    from loganalytics import hocbf
    from loganalytics.atomic import check_outputs
    from loganalytics.cli import fail
    from loganalytics.errors import printable
    from loganalytics.learn import demos as demo_mod
    from loganalytics.learn.from_logs import hocbf_from_logs
    from loganalytics.spec import load_spec

    check_outputs([out], [*demos, predictions, spec_path])
    if family not in hocbf.FAMILIES:
        raise fail(f"--family {family!r}: choose one of {', '.join(sorted(hocbf.FAMILIES))}")
    if contender not in demo_mod.CONTENDER_MODES:
        raise fail(f"--contender {contender!r}: choose one of {', '.join(demo_mod.CONTENDER_MODES)}")
    if contender == "interval" and predictions is None:
        raise fail("--contender interval needs --predictions FILE (e.g. the output of `loganalytics predict`)")
    if not (lr > 0 and tol >= 0 and sigmas > 0):
        raise fail("--lr and --sigmas must be positive and --tol non-negative")
    beta_values = floats(betas, "--betas", 5)
    if any(b < 0 for b in beta_values):
        raise fail("--betas must be non-negative")
    learned = hocbf_from_logs(demos, out, family=family, ego=ego, other=other, contender=contender,
                              predictions=predictions, sigmas=sigmas,
                              window=None if window.strip().lower() == "all" else floats(window, "--window", 2),
                              steps=steps, lr=lr, betas=beta_values, tol=tol, batch_size=batch_size, seed=seed,
                              spec=None if spec_path is None else load_spec(spec_path), format=fmt,
                              progress=progress)
    p, m = learned.result.params, learned.metrics
    typer.echo(printable(f"{family}: alpha1 {p['alpha1']} alpha2 {p['alpha2']} after {learned.result.steps} steps "
                         f"({learned.result.provenance['status']}), loss {learned.result.final_loss:.5g}; {m['n']} "
                         f"samples, constraint satisfied {m['frac_constraint_satisfied']:.3f}, psi1 >= 0 "
                         f"{m['frac_psi_nonneg']:.3f}; wrote {out}"))


def register(app: typer.Typer) -> None:
    learn_app.command("hocbf")(hocbf_command)
    app.add_typer(learn_app, name="learn")
