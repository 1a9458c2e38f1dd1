"""Driving logs in, normalized agent-state frames out (docs/design.md §8).

>>> from loganalytics import io
>>> log = io.import_log("examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv")
>>> log.meta["format"], log.frame.columns[:4]
('ngsim-tidy', ['log_id', 'agent_id', 'frame', 't'])

Formats are a registry of :class:`Reader` objects. ``format="auto"`` reads the first
:data:`HEAD_BYTES` of the file (``b""`` for a directory, for readers of directory layouts) and
asks each reader's ``sniff(path, head)`` in registration order; the first that says yes reads the
file. Detection looks at content only, never at the file name. A module adds its readers by
calling :func:`register_reader` at import time, and is imported at the bottom of this file (one
line per module).
"""

from __future__ import annotations

import dataclasses
import warnings as _warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from loganalytics.errors import InputError, InputWarning
from loganalytics.inputs import check_input_file
from loganalytics.io._ngsim import ImportedLog

HEAD_BYTES = 65536

__all__ = ["FORMATS", "HEAD_BYTES", "ImportedLog", "Reader", "detect_format", "import_log", "read_log",
           "register_reader", "write_frame"]


@dataclasses.dataclass(frozen=True)
class Reader:
    """One log layout: ``sniff(path, head) -> bool`` on the first bytes, ``read(path, **opts) -> ImportedLog``."""

    name: str
    sniff: Callable[[Path, bytes], bool]
    read: Callable[..., ImportedLog]
    description: str = ""


class _Registry(Mapping):
    """Name -> Reader, in registration order (the order ``auto`` tries them)."""

    def __init__(self) -> None:
        self._readers: dict[str, Reader] = {}

    def __getitem__(self, name: str) -> Reader:
        return self._readers[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._readers)

    def __len__(self) -> int:
        return len(self._readers)

    def __repr__(self) -> str:
        return f"FORMATS({', '.join(self._readers)})"

    def _add(self, reader: Reader, replace: bool) -> None:
        if reader.name == "auto":
            raise ValueError("'auto' is reserved")
        if reader.name in self._readers and not replace and self._readers[reader.name] is not reader:
            raise ValueError(f"a reader named {reader.name!r} is already registered")
        self._readers[reader.name] = reader


#: The known formats, name -> Reader (what ``--format`` accepts besides ``auto``).
FORMATS = _Registry()


def register_reader(reader: Reader, *, replace: bool = False) -> Reader:
    """Add ``reader`` to :data:`FORMATS` (re-registering the same object is a no-op)."""
    FORMATS._add(reader, replace)
    return reader


def _head(path: Path) -> bytes:
    """The first HEAD_BYTES of a regular file; ``b""`` for a directory (a reader may accept a directory
    layout). Anything else (a FIFO, a device, a socket) is refused before it is opened."""
    if check_input_file(path, directory=True).is_dir():
        return b""
    try:
        with path.open("rb") as fh:
            return fh.read(HEAD_BYTES)
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None


def detect_format(path: str | Path) -> str:
    """Name of the first registered reader whose sniffer accepts the file's content."""
    path = Path(path)
    head = _head(path)
    if not path.is_dir() and not head.strip():
        raise InputError(path, "empty file")
    for name, reader in FORMATS.items():
        try:
            if reader.sniff(path, head):
                return name
        except Exception:  # a sniffer that cannot decide says no
            continue
    if path.is_dir():
        raise InputError(path, f"is a directory that no reader recognizes (known: {', '.join(FORMATS)})")
    first = head.split(b"\n", 1)[0][:60].decode("utf-8", errors="replace")
    raise InputError(path, f"unknown log format (known: {', '.join(FORMATS)}); first line starts {first!r}", line=1)


def import_log(path: str | Path, format: str = "auto", **options: Any) -> ImportedLog:
    """Read any supported log into the normalized frame plus metadata.

    ``meta`` holds at least: source, format (the detected one), units, smoothing (filter and
    window), warnings (counts per kind), logs (per log_id: site, lane meanings, counts),
    plausibility (:mod:`.plausibility`: thresholds, counts, examples). ``warnings`` holds one
    human-readable line per kind of recoverable problem. ``path`` must be a regular file, or a
    directory that a reader owns (:func:`loganalytics.inputs.check_input_file`).
    """
    path = Path(path)
    if format == "auto":
        format = detect_format(path)
    else:
        _head(path)
    if format not in FORMATS:
        raise InputError(path, f"unknown format {format!r} (known: auto, {', '.join(FORMATS)})")
    import polars as pl

    try:
        log = FORMATS[format].read(path, **options)
    except InputError:
        raise
    except (UnicodeDecodeError, OSError) as exc:
        raise InputError(path, f"cannot read as {format}: {exc}") from None
    except (pl.exceptions.PolarsError, pl.exceptions.PanicException) as exc:
        # a parse problem polars found before our own checks (a panic is polars' reaction to some
        # malformed inputs; it derives from BaseException, so it is named here explicitly)
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(path, f"cannot read as {format}: {text}") from None
    log.meta.setdefault("source", str(path))
    log.meta["format"] = format
    from loganalytics.io import plausibility

    return plausibility.apply(log, path)  # every reader's frame, whoever registered it


def read_log(path: str | Path, format: str = "auto", **options: Any):
    """The normalized agent-state frame of ``path`` (polars DataFrame); recoverable problems are
    reported as :class:`~loganalytics.errors.InputWarning` (one per kind)."""
    log = import_log(path, format, **options)
    for line in log.warnings:
        _warnings.warn(line, InputWarning, stacklevel=2)
    return log.frame


def write_frame(frame, meta: Mapping[str, Any], out_path: str | Path) -> Path:
    """Write a frame by suffix: ``.parquet`` (meta as JSON under key ``loganalytics``) or ``.mcap``. Atomic."""
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix == ".parquet":
        from loganalytics.io.frame import write_parquet

        return write_parquet(frame, meta, out_path)
    if suffix == ".mcap":
        from loganalytics.io.mcap_io import write_frame_mcap

        return write_frame_mcap(frame, meta, out_path)
    raise InputError(out_path, f"output must end in .parquet or .mcap, not {suffix or '(no suffix)'!r}")


# ---- built-in readers, most specific first (registration order is the detection order) -------
# imported last: they register themselves through the functions above (hence E402)
from loganalytics.io import builtin as _builtin  # noqa: E402, F401  (frame, mcap, ngsim-dtg, ngsim-tidy, ngsim-raw)
from loganalytics.io import traffic_weaving as _traffic_weaving  # noqa: E402, F401  (traffic-weaving jld, npz, csv)
