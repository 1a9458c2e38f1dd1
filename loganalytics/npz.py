"""Opening ``.npz`` archives from untrusted files: plain arrays only, sizes checked before reading.

``numpy.load`` trusts the zip's central directory: an encrypted member raises ``RuntimeError`` only
when it is read, and a member may declare any expanded size. :func:`open_npz` checks both from the
central directory first and turns every failure of the container into :class:`InputError`.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file

_ENCRYPTED = 0x1  # general-purpose flag bit 0 (APPNOTE 4.4.4)
# What opening an archive or reading one of its members raises on a corrupt or truncated file.
CONTAINER_ERRORS = (zipfile.BadZipFile, zlib.error, NotImplementedError, EOFError, ValueError, OSError)


def check_members(path: str | Path, max_member_bytes: int, what: str) -> None:
    """Refuse encrypted members and members declaring more than ``max_member_bytes`` expanded."""
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            if info.flag_bits & _ENCRYPTED:
                raise InputError(path, f"{what}: member {info.filename!r} is encrypted; expected plain arrays")
            if info.file_size > max_member_bytes:
                raise InputError(path, f"{what}: member {info.filename!r} declares {info.file_size:,} bytes "
                                       f"expanded (limit {max_member_bytes:,})")


def open_npz(path: str | Path, max_member_bytes: int, what: str) -> np.lib.npyio.NpzFile:
    """``numpy.load(path, allow_pickle=False)`` after :func:`check_members`; container errors -> InputError.

    ``what`` names the expected content in messages ("not a value table", ...). Errors raised while
    reading members later (a bad CRC, a truncated stream) are the caller's to translate. Anything but
    a regular file (a FIFO would block the open) is refused first.
    """
    check_input_file(path)
    try:
        check_members(path, max_member_bytes, what)
        return np.load(path, allow_pickle=False)
    except CONTAINER_ERRORS as exc:
        text = " ".join(str(exc).split())
        raise InputError(path, f"{what}: not a readable .npz file ({type(exc).__name__}"
                               f"{': ' + text if text else ''})") from None
