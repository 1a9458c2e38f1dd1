"""``loganalytics report``: percentile and confusion tables plus an offline dashboard of a scored file."""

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
    """Write percentiles.csv/.md (paper Table III form), confusion.csv, log_confusion.csv and dashboard.html."""
    from rich.console import Console

    import loganalytics

    console = Console(stderr=True)
    with console.status("building the report"):
        files = loganalytics.report(scored, out, tables, dashboard=dashboard, png=png, reference=reference,
                                    notify=lambda msg: typer.echo(msg, err=True))
    typer.echo(f"report -> {out}/: " + ", ".join(str(p.relative_to(out)) for p in files))
    typer.echo((out / "percentiles.md").read_text(encoding="utf-8").rstrip())


def register(app: typer.Typer) -> None:
    app.command("report")(report_command)
