"""Reading JSON from untrusted files: every failure is one :class:`InputError` line naming the file.

``json.loads`` raises ``JSONDecodeError`` (with line and column), ``UnicodeDecodeError``, and
``RecursionError`` for deep nesting (100,000 ``[`` parse as a stack overflow, not as bad input);
:func:`loads` turns each into the bad-input contract.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from loganalytics.errors import InputError


def loads(path: str | Path | None, data: str | bytes, what: str = "not valid JSON") -> Any:
    """Parse ``data`` (read from ``path``); ``what`` starts the error message."""
    try:
        return json.loads(data)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"{what}: {exc.msg}", line=exc.lineno, column=exc.colno) from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"{what}: not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise InputError(path, f"{what}: nested too deeply to read") from None


def load(path: str | Path, what: str = "not valid JSON") -> Any:
    """Read and parse the JSON file at ``path``."""
    from loganalytics.inputs import check_input_file

    path = check_input_file(path)  # a FIFO or a device would block or never end
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    return loads(path, data, what)
