"""``loganalytics spec``: print the default concept spec (or check one) as JSON."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("spec")
    def spec_command(
        path: Path = typer.Argument(None, help="A concept-spec JSON to validate and print; omit for the defaults."),
    ) -> None:
        """Print the concept spec (physical bounds, SI units) as JSON."""
        from loganalytics.errors import InputError
        from loganalytics.spec import ConceptSpec

        if path is None:
            spec = ConceptSpec()
        else:
            try:
                spec = ConceptSpec.from_dict(json.loads(path.read_text(encoding="utf-8")))
            except FileNotFoundError:
                raise InputError(path, "no such file") from None
            except (ValueError, TypeError, AttributeError) as exc:
                raise InputError(path, f"not a valid concept spec: {exc}") from None
        typer.echo(json.dumps(spec.to_dict(), indent=2))
