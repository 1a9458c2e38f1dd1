"""``loganalytics score``: score driving logs against value tables into one parquet file."""

from __future__ import annotations

import contextlib
from pathlib import Path

import typer

from loganalytics.errors import printable


def _concept_list(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [c.strip() for c in text.split(",") if c.strip()]
    return names or None


def _progress_reporter(console):
    """A rich progress bar over logs and their chunks, as a :data:`loganalytics.score.Progress` callback.

    Shown only on a terminal: on a pipe or file rich prints a blank line when the bar stops
    (``Progress.stop`` on a non-interactive console), which came before the one ``error:`` line.
    File names are shown escaped (:func:`~loganalytics.errors.printable`) and never read as markup.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[pairs]:,} pair states"), TimeElapsedColumn(),
                   console=console, transient=True, disable=not console.is_terminal)
    state = {"task": None}

    def name(info) -> str:
        return printable(Path(info["path"]).name)

    def report(event: str, info) -> None:
        if event == "log":
            state["task"] = bar.add_task(f"log {info['index'] + 1}/{info['n_logs']} {name(info)}: importing",
                                         total=None, pairs=0)
        elif event == "plan":
            bar.update(state["task"], total=max(1, info["n_chunks"]),
                       description=f"log {info['index'] + 1} {name(info)}: scoring")
        elif event == "reuse":
            bar.update(state["task"], total=1, completed=1, pairs=info["pairs"],
                       description=f"log {info['index'] + 1} {name(info)}: unchanged, reused")
        elif event == "chunk":
            task = state["task"]
            pairs = bar.tasks[task].fields["pairs"] + info["pairs"]
            bar.update(task, advance=1, pairs=pairs)

    return bar, report


def score_command(
    logs: list[Path] = typer.Argument(..., metavar="LOG", help="Driving logs (any importable format, or imported "
                                                                  ".parquet frames)."),
    out: Path = typer.Option(..., "--out", "-o", help="Scored pair states, a .parquet file (written atomically)."),
    format: str = typer.Option("auto", "--format", help="Log format, or 'auto' to detect it per file."),
    tables: Path = typer.Option(None, "--tables", help="Directory of value tables [default: $LOGANALYTICS_TABLES or "
                                                       "the shipped value_tables/]."),
    concepts: str = typer.Option(None, "--concepts", help="Comma-separated concepts to score, e.g. wc-hj,brake "
                                                          "[default: every table in --tables]."),
    chunk_frames: int = typer.Option(600, "--chunk-frames", min=1, help="Frames per scoring chunk (bounds memory)."),
    per_ego: Path = typer.Option(None, "--per-ego", help="Also write the per-ego-per-frame minimum over contenders "
                                                         "to this .parquet."),
    cluster: str = typer.Option(None, "--cluster", help="Score on a dask cluster: local:N (N worker processes here) "
                                                        "or a scheduler address tcp://host:port; same output."),
    resume: bool = typer.Option(False, "--resume", help="Copy logs already scored in --out (same content hash, "
                                                        "tables, tool version) instead of re-scoring them."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar on stderr."),
) -> None:
    """Score every ordered vehicle pair of every frame under each concept's value table."""
    from rich.console import Console

    from loganalytics import compiled, score

    console = Console(stderr=True)
    compiled.notice_if_cold(compiled.SCORE_KERNELS, progress)
    bar, report = _progress_reporter(console) if progress else (contextlib.nullcontext(), None)
    notify = lambda msg: console.print(printable(msg), markup=False, highlight=False, soft_wrap=True)  # noqa: E731
    with bar:
        meta = score.write_scored(logs, out, tables_dir=tables, concepts=_concept_list(concepts), format=format,
                                  chunk_frames=chunk_frames, per_ego=per_ego, progress=report, resume=resume,
                                  notify=notify, cluster=cluster)
    n_logs = sum(len(r["log_ids"]) for r in meta["logs"])
    typer.echo(printable(f"scored {meta['pair_states']:,} pair states from {n_logs} log(s) in {len(meta['logs'])} "
                         f"file(s) under {', '.join(meta['concepts'])} -> {out}"
                         + (f" (per ego: {per_ego})" if per_ego else "")))


def register(app: typer.Typer) -> None:
    app.command("score")(score_command)
