"""``score --resume``: reuse the rows of logs an existing scored file already holds.

A log is reused when its input file has the same content hash as one recorded in the file and
the file was made by the same tool version with the same concepts, tables and pair window;
its row groups (one log each) are then copied instead of re-scored.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics.errors import InputError
from loganalytics.score.reader import read_scored_metadata

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import ValueTable


class PreviousScores:
    """An existing scored file that ``--resume`` may copy logs from (row groups hold one log each)."""

    def __init__(self, path: Path, meta: Mapping[str, Any]):
        import pyarrow.parquet as pq

        self.path, self.meta = path, meta
        self._file = pq.ParquetFile(path, page_checksum_verification=True)
        self._by_sha = {}
        for record in meta.get("logs", []):
            self._by_sha.setdefault(record.get("sha256"), record)
        self._groups: dict[str, list[int]] = {}
        for i in range(self._file.metadata.num_row_groups):
            ids = self._file.read_row_group(i, columns=["log_id"]).column("log_id").unique().to_pylist()
            if len(ids) != 1:
                raise InputError(path, "cannot resume: a row group spans several logs (not written by score)")
            self._groups.setdefault(str(ids[0]), []).append(i)

    @classmethod
    @contextlib.contextmanager
    def open(cls, path: Path, tables: Mapping[str, "ValueTable"], window, notify=None):
        """The file as a source of reusable logs, or ``None`` (with a notice) when it was made differently."""
        from loganalytics import __version__

        try:
            meta = read_scored_metadata(path)
        except InputError as exc:
            if notify:
                notify(f"note: --resume cannot reuse {path.name} ({exc.message}); scoring every log")
            yield None
            return
        (dx_lo, dx_hi), (dy_lo, dy_hi) = window
        reasons = []
        if meta.get("tool_version") != __version__:
            reasons.append(f"tool version {meta.get('tool_version')} != {__version__}")
        if meta.get("concepts") != list(tables):
            reasons.append(f"concepts {meta.get('concepts')} != {list(tables)}")
        elif any(meta["tables"].get(c, {}).get("checksum") != t.checksum for c, t in tables.items()):
            reasons.append("other value tables (checksums differ)")
        if meta.get("window") != {"dx": [dx_lo, dx_hi], "dy": [dy_lo, dy_hi]}:
            reasons.append("another pair window")
        if reasons:
            if notify:
                notify(f"note: --resume cannot reuse {path.name}: {'; '.join(reasons)}; scoring every log")
            yield None
            return
        previous = cls(path, meta)
        try:
            yield previous
        finally:
            previous._file.close()

    def record(self, sha256: str) -> dict[str, Any] | None:
        """The stored record of a file with this content hash, if it was scored here."""
        record = self._by_sha.get(sha256)
        return None if record is None else dict(record)

    def chunks(self, log_ids: Sequence[str]) -> Iterator[pl.DataFrame]:
        """The stored rows of these logs, one row group at a time."""
        import pyarrow as pa

        for lid in log_ids:
            for i in self._groups.get(lid, []):
                try:
                    group = self._file.read_row_group(i)
                except (pa.ArrowException, OSError) as exc:
                    raise InputError(self.path, f"cannot resume from a corrupt file ({' '.join(str(exc).split())[:120]})") from None
                yield pl.from_arrow(group.replace_schema_metadata(None))
