"""``score --resume``: reuse the rows of logs an existing scored file already holds.

A log is reused when its input file has the same content hash as one recorded in the file; its
row groups (one log each) are then copied instead of re-scored. The file must have been made by
the same tool version with the same concepts, tables (by checksum), scoring method per concept
and pair window: a file made otherwise is refused (:class:`InputError`, exit 2), not silently
replaced, since resuming against it means the command differs from the one that wrote it. A
file that cannot be read as a scored file is rescored whole, with a notice.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics.errors import InputError, printable
from loganalytics.score.reader import ScoredFile

if TYPE_CHECKING:  # pragma: no cover
    from pathlib import Path

    from loganalytics.tables import ValueTable


class PreviousScores:
    """An existing scored file that ``--resume`` may copy logs from (row groups hold one log each)."""

    def __init__(self, scored: ScoredFile):
        self.file = scored
        self._by_sha: dict[str, Mapping[str, Any]] = {}
        for record in scored.meta.get("logs", []):
            self._by_sha.setdefault(record.get("sha256"), record)
        if any(len(ids) != 1 for ids in scored.group_log_ids()):
            raise InputError(scored.path, "cannot resume: a row group spans several logs (not written by score)")

    @classmethod
    def open(cls, path: Path, tables: Mapping[str, ValueTable], window, notify=None) -> PreviousScores | None:
        """The file as a source of reusable logs; ``None`` (with a notice) when it cannot be read as a scored
        file. :class:`InputError` when it was made with other tables, concepts, methods, window or version."""
        try:
            scored = ScoredFile(path)
        except InputError as exc:
            return cls._unreadable(path, exc, notify)
        reasons = _differences(scored.meta, tables, window)
        if reasons:
            raise InputError(path, f"cannot resume: it was scored differently ({'; '.join(reasons)}); score "
                                   "without --resume to replace it, or write to another --out")
        try:
            return cls(scored)  # indexes the row groups by log: reads (and verifies) every log_id chunk
        except InputError as exc:
            return cls._unreadable(path, exc, notify)

    @staticmethod
    def _unreadable(path: Path, exc: InputError, notify) -> None:
        if notify:
            notify(f"note: --resume cannot reuse {printable(path.name)}: {exc.message}; scoring every log")
        return None

    def record(self, sha256: str) -> dict[str, Any] | None:
        """The stored record of a file with this content hash, if it was scored here."""
        record = self._by_sha.get(sha256)
        return None if record is None else dict(record)

    def chunks(self, log_ids: Sequence[str]) -> Iterator[pl.DataFrame]:
        """The stored rows of these logs, one row group at a time, verified as every read of a scored file is."""
        try:
            for lid in log_ids:
                yield from self.file.row_groups(log_id=lid)
        except InputError as exc:
            raise InputError(self.file.path, f"cannot resume: {exc.message}; delete it or score without "
                                             "--resume") from None


def _differences(meta: Mapping[str, Any], tables: Mapping[str, ValueTable], window) -> list[str]:
    """Why rows of a file with this metadata would differ from scoring with ``tables`` and ``window`` now."""
    from loganalytics import __version__

    (dx_lo, dx_hi), (dy_lo, dy_hi) = window
    reasons = []
    if meta.get("tool_version") != __version__:
        reasons.append(f"tool version {meta.get('tool_version')} != {__version__}")
    if meta.get("concepts") != list(tables):
        reasons.append(f"concepts {meta.get('concepts')} != {list(tables)}")
    elif any(meta["tables"].get(c, {}).get("checksum") != t.checksum for c, t in tables.items()):
        reasons.append("other value tables (checksums differ)")
    else:
        from loganalytics.score.kernel import concept_methods

        methods = concept_methods(tables)
        other = [c for c in tables if meta["tables"][c].get("method", "table") != methods[c]]
        if other:
            reasons.append(f"{', '.join(other)} scored another way ({meta['tables'][other[0]].get('method', 'table')}"
                           f" instead of {methods[other[0]]})")
    if meta.get("window") != {"dx": [dx_lo, dx_hi], "dy": [dy_lo, dy_hi]}:
        reasons.append("another pair window")
    return reasons
