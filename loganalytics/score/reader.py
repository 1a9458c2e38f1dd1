"""Reading scored files: :class:`ScoredFile`, with everything it reads verified.

Opening a :class:`ScoredFile` validates its metadata (format, version, concepts) and that the
columns of every concept are present. Every read verifies the data pages' CRCs and the Arrow
data, and refuses a footer whose column-chunk records do not match the schema; any failure is
one :class:`~loganalytics.errors.InputError`, never a crash. :func:`read_scored` and
:func:`read_scored_metadata` are the one-call forms.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics.errors import InputError, check_format_version
from loganalytics.score.columns import (
    KEY_COLUMNS,
    METADATA_KEY,
    SCORED_FORMAT,
    SCORED_FORMAT_VERSION,
    STATE_COLUMNS,
    inside_column,
    unsafe_column,
    value_column,
)

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa

    from loganalytics.tables import ValueTable


class ScoredFile:
    """A scored parquet file (from ``loganalytics score``), opened for verified reading.

    ``meta`` is its validated metadata (docs/score.md), ``columns`` its column names.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.meta, self.columns = _read_metadata(self.path)
        self._group_logs: list[list[str]] | None = None

    @property
    def concepts(self) -> list[str]:
        """The concepts it was scored under, in column order."""
        return list(self.meta["concepts"])

    def log_ids(self) -> list[str]:
        """The log ids it holds, sorted: as recorded per input file, else read from the rows."""
        recorded = [lid for r in self.meta.get("logs", []) for lid in r.get("log_ids", [])]
        return sorted(recorded) if recorded else sorted({lid for ids in self.group_log_ids() for lid in ids})

    def scored_from(self, log: str | os.PathLike) -> bool:
        """Whether ``log`` (a file or directory) is byte-identical to an input this file was scored from."""
        from loganalytics.digest import content_sha256

        return content_sha256(log) in {r.get("sha256") for r in self.meta.get("logs", [])}

    def read(self, columns: Sequence[str] | None = None, filters=None) -> pl.DataFrame:
        """The rows (all, or ``columns`` of them); ``filters`` in pyarrow DNF, e.g. ``[("log_id", "=", "0750")]``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(self.path, columns=None if columns is None else list(columns), filters=filters,
                                  page_checksum_verification=True)
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise self._corrupt(exc) from None
        frame = self._to_polars(table)
        self._check_column_map(table.column_names)
        return frame

    def row_groups(self, columns: Sequence[str] | None = None, log_id: str | None = None) -> Iterator[pl.DataFrame]:
        """The rows one row group (one scoring chunk) at a time, optionally only those of ``log_id``.

        Memory stays at one row group whatever the file's size. The footer's column map is
        checked once every group has been read: a mismatch raises at the end of the iteration.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        wanted = None if columns is None else list(columns)
        groups = self.group_log_ids() if log_id is not None else None
        read: list[str] = []
        try:
            with pq.ParquetFile(self.path, page_checksum_verification=True) as source:
                for i in range(source.metadata.num_row_groups):
                    if groups is not None and log_id not in groups[i]:
                        continue
                    table = source.read_row_group(i, columns=wanted)
                    read = table.column_names
                    group = self._to_polars(table)
                    if groups is not None and len(groups[i]) > 1:
                        group = group.filter(pl.col("log_id") == log_id)
                    yield group
        except (pa.ArrowException, OSError) as exc:
            raise self._corrupt(exc) from None
        if read:
            self._check_column_map(read)

    def group_log_ids(self) -> list[list[str]]:
        """The log ids of each row group, in file order (read once)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self._group_logs is None:
            try:
                with pq.ParquetFile(self.path, page_checksum_verification=True) as source:
                    self._group_logs = [
                        sorted(str(x) for x in source.read_row_group(i, columns=["log_id"]).column("log_id").unique()
                               .to_pylist())
                        for i in range(source.metadata.num_row_groups)]
            except (pa.ArrowException, OSError) as exc:
                raise self._corrupt(exc) from None
        return self._group_logs

    def check_tables(self, tables: Mapping[str, "ValueTable"], tables_dir: str | os.PathLike) -> None:
        """Refuse ``tables`` (loaded from ``tables_dir``) unless they are the ones it was scored with (by checksum)."""
        for concept in self.concepts:
            if concept not in tables:
                raise InputError(tables_dir, f"has no table for concept {concept!r}, which {self.path.name} "
                                             "was scored with")
            want = self.meta.get("tables", {}).get(concept, {}).get("checksum")
            if want != tables[concept].checksum:
                raise InputError(tables_dir, f"the {concept!r} table (checksum {tables[concept].checksum[:19]}...) is "
                                             f"not the one {self.path.name} was scored with ({str(want)[:19]}...); "
                                             "pass --tables with the original tables or re-score")

    def _to_polars(self, table: "pa.Table") -> pl.DataFrame:
        import pyarrow as pa

        # no schema metadata for polars (it is ``meta``): from_arrow panics on invalid UTF-8 there
        table = table.replace_schema_metadata(None)
        try:
            table.validate(full=True)
        except (pa.ArrowException, ValueError) as exc:
            raise self._corrupt(exc) from None
        return pl.from_arrow(table)

    def _check_column_map(self, names: Sequence[str]) -> None:
        """Refuse a footer whose column-chunk records do not match the schema (the footer has no checksum:
        two swapped records would swap two columns' values with every page CRC valid).

        Call only after pyarrow has read ``names``: touching a corrupt chunk record from Python first can
        abort the process (an untranslated C++ exception).
        """
        import pyarrow.parquet as pq

        try:
            file_meta = pq.read_metadata(self.path)
            leaves = [file_meta.schema.column(j).path for j in range(len(file_meta.schema))]
            wanted = [j for j, leaf in enumerate(leaves) if leaf in set(names)]
            for i in range(file_meta.num_row_groups):
                group = file_meta.row_group(i)
                if group.num_columns != len(leaves) or any(group.column(j).path_in_schema != leaves[j] for j in wanted):
                    raise InputError(self.path, f"scored file is corrupt: row group {i}'s column chunks do not match "
                                                "the schema")
        except (OSError, ValueError) as exc:  # ValueError includes a mis-decoded (UTF-8) name
            raise InputError(self.path, f"scored file is corrupt ({' '.join(str(exc).split())[:160]})") from None

    def _corrupt(self, exc: Exception) -> InputError:
        return InputError(self.path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})")


def _read_metadata(path: Path) -> tuple[dict[str, Any], list[str]]:
    """The validated metadata and the column names of a scored file; :class:`InputError` if it is not one."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a directory, expected a scored .parquet file")
    try:
        file_meta = pq.read_metadata(path)
        schema = file_meta.schema.to_arrow_schema()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(path, f"not a readable parquet file ({' '.join(str(exc).split())[:160]})") from None
    raw = (file_meta.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise InputError(path, "not a scored file: no 'loganalytics' metadata (make one with `loganalytics score`)")
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise InputError(path, "scored file metadata is not valid JSON (corrupt file?)") from None
    if not isinstance(meta, dict) or meta.get("format") != SCORED_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise InputError(path, f"not a scored file: format is {got!r}, expected {SCORED_FORMAT!r}")
    check_format_version(path, meta.get("format_version"), SCORED_FORMAT_VERSION, "scored-file",
                         "upgrade loganalytics or re-score")
    concepts = meta.get("concepts")
    if not isinstance(concepts, list) or not concepts or not all(isinstance(c, str) for c in concepts):
        raise InputError(path, "scored file metadata lists no concepts")
    names = list(schema.names)
    need = set(KEY_COLUMNS) | {"t", *STATE_COLUMNS}
    for c in concepts:
        need |= {value_column(c), unsafe_column(c), inside_column(c)}
    missing = sorted(need - set(names))
    if missing:
        raise InputError(path, f"scored file lacks column(s) {', '.join(missing)}")
    return meta, names


def read_scored_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a scored parquet file (``ScoredFile(path).meta``)."""
    return ScoredFile(path).meta


def read_scored(path: str | os.PathLike, columns: Sequence[str] | None = None,
                filters=None) -> tuple[pl.DataFrame, dict[str, Any]]:
    """``(rows, metadata)`` of a scored file, verified (``ScoredFile(path).read(columns, filters)``)."""
    scored = ScoredFile(path)
    return scored.read(columns, filters), scored.meta
