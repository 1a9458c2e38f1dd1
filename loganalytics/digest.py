"""Content digests: one definition each, so that records made anywhere compare equal.

- :func:`content_sha256` names an input file's bytes, or a directory's files (their relative
  names and bytes, in sorted order), as ``"sha256:<hex>"``. The scorer records it per input log
  (what ``--resume`` and the timeline match on); importers and trainers record it for their inputs.
- :func:`chunk_digest` names the bytes of one parquet column chunk (its pages, page headers
  included) as 32 hex digits: what a scored file records per row group and column, so that a
  reader can verify exactly the columns it decodes (:mod:`loganalytics.score.reader`).
- :func:`sha256_of` names a small byte string (the scored file's metadata JSON) as ``"sha256:<hex>"``.

All three hash bytes as stored, never decoded values, so they do not depend on the platform's
byte order or on the library versions that decode them.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

BLOCK = 1 << 20  # bytes read at a time

#: The name of :func:`chunk_digest`'s scheme, recorded beside the digests.
CHUNK_DIGEST = "sha256-128"


def content_sha256(path: str | os.PathLike, pattern: str = "*") -> str:
    """``sha256:<hex>`` of a file's bytes, or of the files of a directory that match ``pattern``
    (recursively; each contributes its path relative to the directory, a NUL, then its bytes).
    """
    path = Path(path)
    if not path.exists():  # not the digest of nothing: a record would claim content it never read
        from loganalytics.errors import InputError

        raise InputError(path, "no such file")
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob(pattern) if p.is_file())
    for file in files:
        if file is not path:
            digest.update(str(file.relative_to(path)).encode("utf-8") + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda: fh.read(BLOCK), b""):
                digest.update(block)
    return "sha256:" + digest.hexdigest()


def chunk_digest(data) -> str:
    """The first 128 bits of SHA-256 of ``data`` (any bytes-like object), as 32 hex digits.

    128 bits are ample for integrity (a random change goes unnoticed with probability 2^-128;
    a second preimage costs about 2^128 work) at half the size of the full digest, which a
    scored file stores once per row group and column.
    """
    return hashlib.sha256(data).hexdigest()[:32]


def sha256_of(data: bytes) -> str:
    """``sha256:<hex>`` of a byte string."""
    return "sha256:" + hashlib.sha256(data).hexdigest()
