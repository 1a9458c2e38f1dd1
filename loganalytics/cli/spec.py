"""``loganalytics spec``: print the default concept spec (or check one) as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def spec_command(
    path: Path = typer.Argument(None, metavar="SPEC", help="A concept-spec JSON to validate and print [default: the "
                                                           "built-in spec]."),
) -> None:
    """Print the concept spec (physical bounds, SI units) as JSON."""
    from loganalytics.spec import ConceptSpec, load_spec

    spec = ConceptSpec() if path is None else load_spec(path)
    typer.echo(json.dumps(spec.to_dict(), indent=2))


def register(app: typer.Typer) -> None:
    app.command("spec")(spec_command)
