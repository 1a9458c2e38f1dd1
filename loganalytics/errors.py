"""The bad-input contract: one exception type that the CLI turns into one ``error:`` line.

Every reader raises :class:`InputError` for input it cannot use; the CLI prints
``error: <file>[:line[:column]]: <message>`` to stderr and exits with status 2, without a
traceback and without leaving an output file behind.
"""

from __future__ import annotations

from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Input that cannot be used: names the file and, where known, the line and column (1-based)."""

    def __init__(self, path: str | Path | None, message: str, line: int | None = None, column: int | None = None):
        self.path = None if path is None else Path(path)
        self.message = " ".join(str(message).split())  # always one line
        self.line = line
        self.column = column
        super().__init__(self.one_line())

    def one_line(self) -> str:
        where = "" if self.path is None else str(self.path)
        if where and self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        return f"{where}: {self.message}" if where else self.message


class InputWarning(UserWarning):
    """A recoverable row-level problem (counted, reported, never silently dropped)."""
