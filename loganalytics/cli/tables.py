"""``loganalytics tables info`` and ``loganalytics confusion``: inspect and compare value tables.

The ``tables`` command group is the typer sub-app :data:`tables_app`, created at import time so
that other modules can add commands to it (``loganalytics/cli/tables_build.py`` adds ``build``).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

tables_app = typer.Typer(
    name="tables",
    help="Value tables: inspect (info), build (build) and verify (verify) HJ value tables.",
    no_args_is_help=True,
)


_HEADERS = {"ref_safe_safe": "ref safe\nsafe", "ref_safe_unsafe": "ref safe\nunsafe",
            "ref_unsafe_safe": "ref unsafe\nsafe", "ref_unsafe_unsafe": "ref unsafe\nunsafe",
            "not_covered": "not\ncovered", "n_points": "points", "same_grid": "same\ngrid"}


def _human_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError  # pragma: no cover


def _print_info(console, path: Path, table) -> None:
    from rich.markup import escape
    from rich.table import Table

    from loganalytics.errors import printable
    from loganalytics.tables import AXIS_UNITS, FORMAT_NAME, FORMAT_VERSION

    grid = "x".join(str(n) for n in table.shape)
    console.print(f"[bold]{escape(printable(path))}[/bold]  ({_human_size(path.stat().st_size)} on disk)")
    console.print(f"concept:  {table.concept}")
    console.print(f"format:   {FORMAT_NAME} v{FORMAT_VERSION}")
    console.print(f"checksum: {table.checksum}")
    console.print(f"chart:    {table.chart} (stored axes {', '.join(table.axis_names)}; lookups take physical states)")
    console.print(f"grid:     {grid} = {table.values.size:,} points; V in [{table.values.min():.4g}, "
                  f"{table.values.max():.4g}], unsafe (V < 0) at {100 * (table.values < 0).mean():.2f}% of points")
    axes = Table("axis", "unit", "lo", "hi", "n", "spacing", box=None, pad_edge=False)
    for name, unit, axis, h in zip(table.axis_names, AXIS_UNITS, table.axes, table.spacing, strict=True):
        axes.add_row(name, unit, f"{axis[0]:.6g}", f"{axis[-1]:.6g}", str(axis.size), f"{h:.6g}")
    console.print(axes)
    from loganalytics.cli.tables_verify import META_KEY, print_figures, values_digest

    metadata = {k: v for k, v in table.metadata.items() if k != META_KEY}
    for label, part in (("spec", table.spec), ("params", table.params), ("metadata", metadata)):
        if part is None:
            console.print(f"{label}: none")
            continue
        console.print(f"{label}:")
        for key in sorted(part):
            console.print(f"  {key}: {json.dumps(part[key], sort_keys=True)}", markup=False, highlight=False)
    figures = table.metadata.get(META_KEY)
    if isinstance(figures, dict):
        stale = "" if figures.get("values_sha256") == values_digest(table) else " (STALE: computed on other values)"
        console.print(f"verify ({'quick, ' if figures.get('quick') else ''}seed {figures.get('seed')}, "
                      f"loganalytics {figures.get('tool_version')}){stale}:")
        print_figures(lambda line: console.print("  " + line, markup=False, highlight=False), figures)


@tables_app.command("info")
def info_command(
    path: Path = typer.Argument(..., help="A value-table .npz file, or a directory of tables."),
) -> None:
    """Print a table's concept, grid (with units), spec, params, metadata, checksum and size."""
    from rich.console import Console

    from loganalytics.errors import InputError
    from loganalytics.tables import format as fmt

    console = Console(highlight=False, soft_wrap=True)
    if path.is_dir():
        files = fmt.table_files(path)
        if not files:
            raise InputError(path, "no value table (*.npz) in this directory")
        if len(files) > 1:
            console.print(f"{len(files)} value tables in {path}: {', '.join(p.name for p in files)}")
    else:
        files = [path]
    for i, file in enumerate(files):
        if i:
            console.print()
        _print_info(console, file, fmt.load(file))


def register(app: typer.Typer) -> None:
    from loganalytics.cli import tables_verify

    tables_verify.register(tables_app)
    app.add_typer(tables_app, name="tables")

    @app.command("confusion")
    def confusion_command(
        out: Path = typer.Option(..., "--out", help="Where to write the confusion CSV (atomically)."),
        tables_dir: Path = typer.Option(None, "--tables", help="Directory of value tables [default: "
                                        "$LOGANALYTICS_TABLES, else the repository's value_tables/]."),
        reference: str = typer.Option("wc-hj", "--reference", help="The concept the others are compared against."),
    ) -> None:
        """Volumetric confusion matrix (paper Table II) of every concept against the reference.

        Percent of grid points with speeds in [15, 30] m/s and headings in [-0.4 pi, 0.4 pi]
        that are safe (V >= 0) or unsafe (V < 0) under the reference and under each concept.
        """
        import polars as pl
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        from loganalytics.atomic import atomic_path, check_outputs
        from loganalytics.errors import InputError, printable
        from loganalytics.tables import confusion, default_dir, load_dir
        from loganalytics.tables.format import table_files

        directory = default_dir() if tables_dir is None else tables_dir
        check_outputs([out], [directory, *table_files(Path(directory))])
        tabs = load_dir(directory)
        try:
            frame = confusion(tabs, reference=reference)
        except ValueError as exc:
            raise InputError(directory, str(exc)) from None
        frame = frame.with_columns(pl.col(pl.Float64).round(4))
        with atomic_path(out) as tmp:
            frame.write_csv(tmp)
        view = Table(title=f"percent of region points, {reference} class / concept class "
                           f"({escape(printable(directory))})")
        for col in frame.columns:
            view.add_column(_HEADERS.get(col, col), justify="left" if col == "concept" else "right")
        for row in frame.iter_rows():
            view.add_row(*(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row))
        Console().print(view)
        typer.echo(f"wrote {printable(out)}")
