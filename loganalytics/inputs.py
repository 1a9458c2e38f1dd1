"""Refuse, before anything reads it, an input that cannot be a log: one check for every entry point.

Reading a FIFO blocks until a writer appears, a character device (``/dev/zero``) never ends, and a
sparse or binary file handed to a text reader becomes one gigantic "line" that the CSV parser
materializes (a 2 GiB ``truncate``-d file after a header line drove an import past 16 GB). So:

- :func:`check_input_file`: the path exists and is a regular file (symbolic links are followed),
  or a directory where the caller reads a directory layout. Only ``os.stat``: nothing is opened.
- :func:`check_text_lines`: a text log holds no NUL byte and no line of :data:`MAX_LINE_BYTES` or
  more. One streaming pass in blocks of that size (``bytes.find``/``count``, C speed), so a
  valid file costs one read from the page cache and a bad one is refused at its first bad block.

Both raise :class:`~loganalytics.errors.InputError`.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from loganalytics.errors import InputError

#: A text log line is about 150 bytes (NGSIM) to 300 bytes (traffic-weaving CSV). A run of this many
#: bytes without a line end is not a log: lines shorter than this always pass, and any line of twice
#: this or more is refused (the check looks at aligned blocks of this size).
MAX_LINE_BYTES = 1 << 20

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def check_input_file(path: str | os.PathLike, *, directory: bool = False) -> Path:
    """``path`` as a Path if it is a regular file (or, with ``directory=True``, a directory).

    Anything else is an InputError naming what it is: no such file, a FIFO, a device, a socket, or a
    directory where a file is expected.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError(path, "no such file or directory") from None
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    if stat.S_ISREG(mode):
        return path
    if stat.S_ISDIR(mode):
        if directory:
            return path
        raise InputError(path, "is a directory; expected a file")
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise InputError(path, f"is {kind}; expected a regular file")


def check_text_lines(path: str | os.PathLike, max_line_bytes: int = MAX_LINE_BYTES) -> None:
    """Refuse a text log with a NUL byte or a line of ``max_line_bytes`` or more (names the line).

    Reads ``path`` once in blocks of ``max_line_bytes``; a full block without a line end means a
    line at least that long. A line shorter than ``max_line_bytes`` is never refused, one of twice
    that or more always is. Lines are counted only to name the offending one.
    """
    path = Path(path)
    offset = 0
    try:
        with path.open("rb") as fh:
            while block := fh.read(max_line_bytes):
                nul = block.find(b"\0")
                if nul >= 0:
                    raise InputError(path, "NUL byte: binary data, not a text log", line=_line_at(fh, offset + nul))
                if len(block) == max_line_bytes and b"\n" not in block:
                    raise InputError(path, f"line longer than {max_line_bytes:,} bytes: not a text log",
                                     line=_line_at(fh, offset))
                offset += len(block)
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None


def _line_at(fh, offset: int) -> int:
    """1-based line number of byte ``offset`` of the open file ``fh``."""
    fh.seek(0)
    line, left = 1, offset
    while left > 0 and (block := fh.read(min(left, 1 << 20))):
        line += block.count(b"\n")
        left -= len(block)
    return line
