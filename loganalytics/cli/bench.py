"""``loganalytics bench``: run the benchmarks (:mod:`loganalytics.bench`), print ratios against same-run baselines."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from loganalytics.bench import BENCHMARKS  # the standard library only: --help stays fast


def bench_command(
    quick: bool = typer.Option(False, "--quick", help="Small sizes: a smoke run, not a measurement."),
    only: list[str] = typer.Option(None, "--only", help="Run only these (repeatable, or comma-separated): "
                                                        f"{', '.join(BENCHMARKS)}."),
    out: Path = typer.Option(None, "--out", help="Write every result (and the machine) to this JSON file."),
    bench_dir: Path = typer.Option(None, "--dir", help="The benchmarks folder [default: the source checkout's "
                                                        "benchmarks/]."),
    timeout: float = typer.Option(None, "--timeout", help="Seconds allowed per benchmark [default: 300 with "
                                                          "--quick, else 3600]."),
) -> None:
    """Run the benchmarks (each in a subprocess) and print ratios against same-run baselines."""
    from rich.console import Console

    from loganalytics import bench
    from loganalytics.atomic import atomic_write_text, check_outputs
    from loganalytics.errors import printable

    check_outputs([out], [bench_dir])
    names = bench.select(only)
    console = Console(stderr=True)
    status = {"spinner": None}

    def progress(event: str, info) -> None:
        if event == "start":
            status["spinner"] = console.status(f"[{info['index']}/{info['n']}] {info['name']} ({info['script']}"
                                               f"{' --quick' if quick else ''})")
            status["spinner"].start()
        else:
            status["spinner"].stop()
            rec = info["record"]
            wall = f" ({rec['wall_s']:.1f} s)" if "wall_s" in rec else ""
            console.print(f"[{info['index']}/{info['n']}] {rec['name']}: {rec['status']}{wall}", markup=False)

    report = bench.run_all(names, bench_dir, quick=quick, timeout_s=timeout or (300.0 if quick else 3600.0),
                           progress=progress)
    stdout = Console()
    if not stdout.is_terminal:
        stdout = Console(width=160)
    stdout.print(render(report["benchmarks"]))
    if out is not None:
        atomic_write_text(out, json.dumps(report, indent=2, sort_keys=True) + "\n")
        console.print(f"wrote {printable(out)}", markup=False, highlight=False)
    bad = [r["name"] for r in report["benchmarks"] if r["status"] != "ok"]
    if bad:
        console.print(f"[red]not measured:[/red] {', '.join(bad)}")
        raise typer.Exit(1)


def render(records: list[dict]):
    """A rich table: one row per comparison, or one per benchmark that produced none."""
    from rich.markup import escape
    from rich.table import Table

    from loganalytics.bench import comparisons, meets

    table = Table(title="loganalytics bench (ratios against baselines measured in the same run)")
    for col in ("benchmark", "comparison", "ours s", "baseline s", "ratio / figure", "target", "met", "wall s"):
        table.add_column(col, justify="right" if col.endswith((" s", "figure", "target")) else "left")
    for rec in records:
        rows = comparisons(rec) if rec["status"] == "ok" else []
        if not rows:
            msg = rec.get("message") or ((rec.get("stderr_tail") or "").strip().splitlines() or [""])[-1]
            table.add_row(rec["name"], f"[red]{rec['status']}[/red] {escape(msg[:90])}", "", "", "", "", "",
                          _fmt(rec.get("wall_s")))
            continue
        for i, row in enumerate(rows):
            ok = meets(row)
            target = "" if row.get("target") is None else f"{row.get('target_op', '>=')} {_fmt(row['target'])}"
            figure = _fmt(row.get("ratio")) + (f" {row['unit']}" if row.get("unit") else "")
            table.add_row(rec["name"] if i == 0 else "", escape(str(row.get("name", ""))), _fmt(row.get("ours_s")),
                          _fmt(row.get("baseline_s")), figure, target,
                          {True: "[green]yes[/green]", False: "[red]no[/red]", None: ""}[ok],
                          _fmt(rec.get("wall_s")) if i == 0 else "")
    return table


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return "" if x is None else str(x)
    if isinstance(x, (int, float)):
        return f"{x:.3g}" if abs(x) < 1000 else f"{x:,.0f}"
    return str(x)


def register(app: typer.Typer) -> None:
    app.command("bench")(bench_command)
