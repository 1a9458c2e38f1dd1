"""``loganalytics tables verify``: the scheme-independent oracles of loganalytics.reach.verify on one table."""

from __future__ import annotations

import dataclasses
import hashlib
import sys
from pathlib import Path

import typer

META_KEY = "verify"  # where --write stores the figures in the table's metadata


def values_digest(table) -> str:
    """``sha256:<hex>`` of the table's float32 values (what the stored figures were computed on)."""
    return "sha256:" + hashlib.sha256(table.values.astype("<f4", copy=False).tobytes()).hexdigest()


def print_figures(echo, figures) -> None:
    """The one-line-per-oracle report of a ``verify`` result (also used by ``tables info``)."""
    from loganalytics.reach import verify

    for name in verify.ORACLES:
        if name in figures:
            echo(verify.summary_line(name, figures[name]))


def register(tables_app: typer.Typer) -> None:
    @tables_app.command("verify")
    def verify_command(
        table_path: Path = typer.Argument(..., metavar="TABLE", help="A value-table .npz file."),
        quick: bool = typer.Option(False, "--quick", help="Smaller monotonicity grid and fewer play samples "
                                   "(under a minute on the shipped tables)."),
        write: bool = typer.Option(False, "--write", help="Store the figures in the table's metadata "
                                   "(atomic rewrite of TABLE; `tables info` prints them)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the sampled play states."),
        strict: bool = typer.Option(False, "--strict", help="Exit 1 when an oracle misses its target."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress lines on stderr."),
    ) -> None:
        """Check a value table against oracles independent of the HJ scheme (docs/verify.md).

        One line per oracle: the zero-steering exact game, monotonicity in the contender's
        steering, play from sampled safe states, grid refinement, and the closed form (Brake,
        Constant). Exit 0 when run (the figures are information), 1 with --strict when a
        target is missed, 2 on bad input.
        """
        from loganalytics import tables
        from loganalytics.cli import fail
        from loganalytics.errors import InputError, printable
        from loganalytics.reach import verify

        if seed < 0:
            raise fail(f"--seed must be >= 0, got {seed}")
        if table_path.is_dir():
            raise InputError(table_path, "is a directory; name one value-table .npz file")
        table = tables.load(table_path)
        try:
            verify.check_axes(table)
        except ValueError as exc:
            raise InputError(table_path, str(exc)) from None

        def on_oracle(name, fig):
            if progress:
                print(f"verify: {name} done ({fig.get('seconds', 0):.0f} s)", file=sys.stderr, flush=True)

        bars = progress and sys.stderr.isatty()  # the solver's per-step bars; off a terminal only one line per oracle
        result = verify.verify(table, quick=quick, seed=seed, progress=bars, on_oracle=on_oracle)
        typer.echo(f"{printable(table_path)}: {table.concept} on {'x'.join(map(str, table.shape))}"
                   f"{' (quick)' if quick else ''}, {result['seconds']:.0f} s")
        print_figures(typer.echo, result)
        if write:
            result["values_sha256"] = values_digest(table)
            meta = {k: v for k, v in table.metadata.items() if k != META_KEY}
            meta[META_KEY] = result
            new = dataclasses.replace(table, metadata=meta)  # every other field (values, axes, chart...) kept
            tables.save(new, table_path)
            typer.echo(f"wrote the figures into {printable(table_path)} (metadata.{META_KEY})")
        missed = [n for n in verify.ORACLES if isinstance(result.get(n), dict) and result[n].get("passed") is False]
        if strict and missed:
            typer.echo(f"missed targets: {', '.join(missed)}", err=True)
            raise typer.Exit(1)
