"""Content digests of input files: one definition, so that records made anywhere compare equal.

:func:`content_sha256` names a file's bytes, or a directory's files (their relative names and
bytes, in sorted order), as ``"sha256:<hex>"``. The scorer records it per input log (what
``--resume`` and the timeline match on); importers and trainers record it for their inputs.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

BLOCK = 1 << 20  # bytes read at a time


def content_sha256(path: str | os.PathLike, pattern: str = "*") -> str:
    """``sha256:<hex>`` of a file's bytes, or of the files of a directory that match ``pattern``
    (recursively; each contributes its path relative to the directory, a NUL, then its bytes).
    """
    path = Path(path)
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob(pattern) if p.is_file())
    for file in files:
        if file is not path:
            digest.update(str(file.relative_to(path)).encode("utf-8") + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda: fh.read(BLOCK), b""):
                digest.update(block)
    return "sha256:" + digest.hexdigest()
