"""``loganalytics report``: percentile, confusion, episode and count tables plus an offline dashboard of a scored
file (the work is :func:`loganalytics.report`)."""

from __future__ import annotations

from pathlib import Path

import typer


def report_command(
    scored: Path = typer.Argument(..., metavar="SCORED", help="A scored .parquet from `loganalytics score`."),
    out: Path = typer.Option(..., "--out", "-o", help="Report directory (replaced atomically; must be new, empty, or "
                                                      "a previous report)."),
    tables: Path = typer.Option(None, "--tables", help="The value tables the file was scored with [default: the "
                                                       "directory recorded in it, else the shipped ones]."),
    dashboard: Path = typer.Option(None, "--dashboard", help="Dashboard definition JSON [default: the shipped "
                                                             "dashboards/default.json]."),
    reference: str = typer.Option("wc-hj", "--reference", help="Reference concept of the confusion tables."),
    png: bool = typer.Option(False, "--png", help="Also export each dashboard figure as PNG (needs kaleido and a "
                                                  "Chromium; skipped with a message otherwise)."),
) -> None:
    """Write percentiles.csv/.md (paper Table III form, then TTC/THW/DRAC), confusion.csv, log_confusion.csv,
    events.csv (unsafe episodes with responsibility), ttc_share.csv, counts.csv and dashboard.html."""
    import contextlib

    from rich.console import Console

    import loganalytics
    from loganalytics.atomic import check_outputs
    from loganalytics.errors import printable

    check_outputs([out], [scored, tables, dashboard])
    console = Console(stderr=True)
    spinner = console.status("building the report") if console.is_terminal else contextlib.nullcontext()
    with spinner:
        files = loganalytics.report(scored, out, tables, dashboard=dashboard, png=png, reference=reference,
                                    notify=lambda msg: typer.echo(printable(msg), err=True))
    typer.echo(printable(f"report -> {out}/: " + ", ".join(str(p.relative_to(out)) for p in files)))
    for line in (out / "percentiles.md").read_text(encoding="utf-8").rstrip().splitlines():
        typer.echo(printable(line))


def register(app: typer.Typer) -> None:
    app.command("report")(report_command)
