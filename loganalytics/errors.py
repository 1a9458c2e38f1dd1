"""The bad-input contract: one exception type that the CLI turns into one ``error:`` line.

Every reader raises :class:`InputError` for input it cannot use; the CLI prints
``error: <file>[:line[:column]]: <message>`` to stderr and exits with status 2, without a
traceback and without leaving an output file behind.
"""

from __future__ import annotations

from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def printable(text: object) -> str:
    """``str(text)`` with control characters escaped (``\\n``, ``\\x1b``...): a file name can hold any byte
    but a newline, so a name printed in a one-line message could otherwise forge a second line."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


class InputError(Exception):
    """Input that cannot be used: names the file and, where known, the line and column (1-based).

    Picklable (dask workers raise it and the client re-raises the same error).
    """

    def __init__(self, path: str | Path | None, message: str, line: int | None = None, column: int | None = None):
        self.path = None if path is None else Path(path)
        self.message = printable(" ".join(str(message).split()))  # always one line
        self.line = line
        self.column = column
        super().__init__(self.one_line())

    def __reduce__(self):
        return type(self), (self.path, self.message, self.line, self.column)

    def one_line(self) -> str:
        where = "" if self.path is None else printable(self.path)
        if where and self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        return f"{where}: {self.message}" if where else self.message


def check_format_version(path: str | Path, version: object, supported: int, what: str, remedy: str) -> None:
    """Refuse a file whose ``format_version`` is not a positive integer or is newer than ``supported``.

    ``what`` names the kind of file ("value-table"), ``remedy`` says what to do about a newer one.
    """
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputError(path, f"unknown {what} format version {version!r}")
    if version > supported:
        raise InputError(path, f"{what} format version {version} is newer than this loganalytics reads "
                               f"({supported}); {remedy}")


class InputWarning(UserWarning):
    """A recoverable row-level problem (counted, reported, never silently dropped)."""
