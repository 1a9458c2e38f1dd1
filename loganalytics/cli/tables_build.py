"""``loganalytics tables build``: synthesize one concept's value table (added to the ``tables`` group)."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    from loganalytics.cli.tables import tables_app

    @tables_app.command("build")
    def build_command(
        concept: str = typer.Option(..., "--concept", help="wc-hj | hocbf-hj | brake | constant"),
        out: Path = typer.Option(..., "--out", help="Directory to write <concept>.npz into (atomically)."),
        grid: str = typer.Option("default", "--grid",
                                 help="A preset (test, default) or 6 node counts, e.g. 11,7,5,5,5,5."),
        params: Path = typer.Option(None, "--params", help="Learned HOCBF parameters JSON (hocbf-hj); "
                                    "default: value_tables/hocbf_params.json."),
        accuracy: str = typer.Option("high", "--accuracy",
                                     help="low | medium | high (WENO3+RK3) | very_high (WENO5+RK3)."),
        horizon: float = typer.Option(None, "--horizon", help="Horizon T in s (default: the spec's, 2 s)."),
        spec_path: Path = typer.Option(None, "--spec", help="A concept-spec JSON (default: the built-in spec)."),
        method: str = typer.Option("hj", "--method", help="hj (solve the PDE) | closed-form (brake and constant only: "
                                   "the exact open-loop value at the nodes)."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar per time step."),
        fallback: str = typer.Option("wc", "--fallback", help="hocbf-hj where no contender control leaves the ego "
                                     "a reply: wc (WC-HJ, the paper's) | least-violation (relax the constraint by "
                                     "its least violation)."),
    ) -> None:
        """Solve the backward reachable tube of one safety concept and write its value table."""
        from loganalytics import reach, tables
        from loganalytics.atomic import check_outputs
        from loganalytics.cli import fail
        from loganalytics.errors import InputError, printable
        from loganalytics.reach.manifest import refresh_manifest
        from loganalytics.spec import load_spec

        if concept not in reach.CONCEPTS:
            raise fail(f"--concept {concept!r}: choose one of {', '.join(reach.CONCEPTS)}")
        if accuracy not in reach.ACCURACIES:
            raise fail(f"--accuracy {accuracy!r}: choose one of {', '.join(reach.ACCURACIES)}")
        if method not in ("hj", "closed-form"):
            raise fail(f"--method {method!r}: choose hj or closed-form")
        if method == "closed-form" and concept not in ("brake", "constant"):
            raise fail(f"--method closed-form applies to brake and constant, not {concept}")
        if fallback not in ("wc", "least-violation"):
            raise fail(f"--fallback {fallback!r}: choose wc or least-violation")
        if fallback != "wc" and concept != "hocbf-hj":
            raise fail(f"--fallback applies to hocbf-hj, not {concept}")
        if horizon is not None and not horizon > 0:
            raise fail(f"--horizon must be positive, got {horizon}")
        try:
            reach.parse_grid(grid)
        except ValueError as exc:
            raise fail(f"--grid: {exc}") from None
        check_outputs([out if out.suffix == ".npz" else out / f"{concept}.npz"], [params, spec_path])
        spec = None if spec_path is None else load_spec(spec_path)
        if concept == "hocbf-hj" and params is None:
            params = reach.synthesize_module.default_params_path()
            if not params.exists():
                raise InputError(params, "no such file (give --params)")
        table = reach.synthesize(concept, spec=spec, grid=grid, params=params if concept == "hocbf-hj" else None,
                                 accuracy=accuracy, progress=progress, horizon=horizon, method=method,
                                 build_command=_command_line(concept, out, grid, params if concept == "hocbf-hj"
                                                             else None, accuracy, horizon, spec_path, method,
                                                             fallback),
                                 fallback=fallback)
        path = tables.save(table, out)
        refresh_manifest(path.parent)  # keep a tables directory's manifest current
        meta = table.metadata
        extra = f", fallback states {meta['fallback_states']}" if "fallback_states" in meta else ""
        extra += ", closed form" if meta.get("method") == "closed-form" else ""
        typer.echo(f"wrote {printable(path)}: {table.concept} on {'x'.join(map(str, table.shape))}, unsafe "
                   f"{100 * float((table.values < 0).mean()):.2f}% of points, {meta['wall_time_s']:.1f} s{extra}")


def _command_line(concept, out, grid, params, accuracy, horizon, spec_path, method, fallback="wc") -> str:
    """The build as one reproducible command line, from the parsed options (paths repo-relative where inside it)."""
    from loganalytics import resources

    words = ["loganalytics", "tables", "build", "--concept", concept, "--grid", grid, "--accuracy", accuracy]
    for flag, value in (("--params", params), ("--spec", spec_path)):
        if value is not None:
            words += [flag, resources.portable(value)]
    if horizon is not None:
        words += ["--horizon", f"{horizon:g}"]
    if method != "hj":
        words += ["--method", method]
    if fallback != "wc":
        words += ["--fallback", fallback]
    words += ["--out", resources.portable(out)]
    return " ".join(shlex.quote(w) for w in words)
