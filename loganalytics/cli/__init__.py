"""The ``loganalytics`` command line.

Each command group lives in its own module under ``loganalytics.cli`` and exposes
``register(app)``; heavy imports (JAX, polars) happen inside the commands so that
``loganalytics --help`` stays fast. :func:`main` enforces the error contract: bad input
prints one ``error:`` line and exits 2, Ctrl-C prints one line and exits 130.

Help is plain text (click's layout), not rich markup, for every command: rich would read
``[default: ...]`` in a help string as a markup tag and drop it, and would show flags as
``<bool>``.
"""

from __future__ import annotations

import importlib
import os
import signal

import click
import typer

from loganalytics.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, InputError, printable

# typer >= 0.2x raises its own vendored copies of click's exceptions; accept both.
_USAGE_ERRORS = (click.exceptions.ClickException, typer.exceptions.TyperException)
_ABORTS = (KeyboardInterrupt, click.exceptions.Abort, typer.Abort)
_EXITS = (click.exceptions.Exit, typer.Exit)

# Modules under loganalytics.cli that add commands; each defines register(app).
COMMAND_MODULES = ("spec", "bench", "tables", "tables_build", "io", "score", "report", "timeline", "predict", "learn",
                   "learn_highway")

app = typer.Typer(
    name="loganalytics",
    help="Learn AV safety concepts from demonstrations, synthesize HJ value tables, and score driving logs.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # plain help for every command and sub-app (see the module docstring)
)


def _print_version(value: bool) -> None:
    if value:
        from loganalytics import __version__

        typer.echo(__version__)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True,
                                 callback=_print_version),
) -> None:
    """Learn AV safety concepts from demonstrations, synthesize HJ value tables, and score driving logs."""


for _name in COMMAND_MODULES:
    importlib.import_module(f"{__name__}.{_name}").register(app)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``error: message`` (one line) to stderr and return the Exit to raise."""
    typer.echo(f"error: {printable(' '.join(message.split()))}", err=True)
    return typer.Exit(code)


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was raised because of a KeyboardInterrupt (anywhere in its cause/context chain)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _environment_error(exc: OSError) -> str:
    """One line for an OS error (read-only file system, disk full, a directory where a file goes...)."""
    where = printable(exc.filename) if exc.filename else None
    cause = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    return f"error: {where}: {cause}" if where else f"error: {type(exc).__name__}: {cause}"


def main(argv: list[str] | None = None) -> int:
    """Console entry point; returns the process exit status.

    Status 0 on success; 2 with one ``error:`` line for bad input and for environment errors (an
    OS error on an input or output, memory exhausted, input nested too deeply); 130 after Ctrl-C and
    143 after SIGTERM, with one line; 1 with one ``internal error`` line for a bug.
    """
    from loganalytics.interrupt import Received, interruptible, message

    # numba's OpenMP threads otherwise spin for a while after each parallel kernel, taking the
    # cores the parquet encoder threads need (about 2 s of 19 s CPU when scoring 10M pair states).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    received = Received()

    def signalled() -> int:  # the signal's one line and status (SIGINT's when it came before the handler)
        typer.echo(message(received.signum or signal.SIGINT), err=True)
        return received.exit_code

    try:
        with interruptible() as received:
            result = app(args=argv, standalone_mode=False)
        if result == EXIT_INTERRUPTED:  # typer turns a KeyboardInterrupt inside a command into Exit(130)
            return signalled()
        return int(result) if isinstance(result, int) else 0
    except InputError as exc:
        typer.echo(f"error: {exc.one_line()}", err=True)
        return EXIT_BAD_INPUT
    except _ABORTS:
        return signalled()
    except _EXITS as exc:
        if exc.exit_code == EXIT_INTERRUPTED and (received.signum is not None or _caused_by_interrupt(exc)):
            return signalled()
        return exc.exit_code
    except _USAGE_ERRORS as exc:
        exc.show()
        return exc.exit_code
    except OSError as exc:
        typer.echo(_environment_error(exc), err=True)
        return EXIT_BAD_INPUT
    except MemoryError:
        typer.echo("error: out of memory; the input is too large for this machine", err=True)
        return EXIT_BAD_INPUT
    except RecursionError:
        typer.echo("error: the input is nested too deeply to read", err=True)
        return EXIT_BAD_INPUT
    except Exception as exc:  # a bug, not bad input: one line unless debugging
        if _caused_by_interrupt(exc):  # Ctrl-C inside a numba kernel surfaces as SystemError from KeyboardInterrupt
            return signalled()
        if os.environ.get("LOGANALYTICS_DEBUG"):
            raise
        typer.echo(f"error: internal error: {exc.__class__.__name__}: {printable(' '.join(str(exc).split()))} "
                   "(set LOGANALYTICS_DEBUG=1 for a traceback)", err=True)
        return 1


def _entry() -> None:  # pragma: no cover - the console script
    from loganalytics.interrupt import exit_process

    exit_process(main())
