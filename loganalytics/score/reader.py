"""Reading scored files: validated metadata, page checksums verified, the footer's column map checked."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics.errors import InputError, check_format_version
from loganalytics.score.columns import (KEY_COLUMNS, METADATA_KEY, SCORED_FORMAT, SCORED_FORMAT_VERSION,
                                        STATE_COLUMNS, inside_column, unsafe_column, value_column)

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import ValueTable


def read_scored_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a scored parquet file; :class:`InputError` if it is not one we can read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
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
    names = set(schema.names)
    need = set(KEY_COLUMNS) | {"t", *STATE_COLUMNS}
    for c in concepts:
        need |= {value_column(c), unsafe_column(c), inside_column(c)}
    missing = sorted(need - names)
    if missing:
        raise InputError(path, f"scored file lacks column(s) {', '.join(missing)}")
    return meta


def read_scored(path: str | os.PathLike, columns: Sequence[str] | None = None,
                filters=None) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Read a scored file, verifying page checksums; ``(frame, metadata)``.

    ``columns`` selects columns, ``filters`` rows (pyarrow DNF, e.g. ``[("log_id", "=", "0750")]``).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    meta = read_scored_metadata(path)
    try:
        table = pq.read_table(path, columns=None if columns is None else list(columns), filters=filters,
                              page_checksum_verification=True)
        # no schema metadata for polars (it is returned as ``meta``): from_arrow panics on invalid UTF-8 there
        table = table.replace_schema_metadata(None)
        table.validate(full=True)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})") from None
    _check_column_map(path, table.column_names)
    return pl.from_arrow(table), meta


def _check_column_map(path: Path, names: Sequence[str]) -> None:
    """Refuse a footer whose column-chunk records do not match the schema (the footer has no checksum:
    two swapped records would swap two columns' values with every page CRC valid).

    Call only after pyarrow has read ``names``: touching a corrupt chunk record from Python first can
    abort the process (an untranslated C++ exception).
    """
    import pyarrow.parquet as pq

    try:
        file_meta = pq.read_metadata(path)
        leaves = [file_meta.schema.column(j).path for j in range(len(file_meta.schema))]
        wanted = [j for j, leaf in enumerate(leaves) if leaf in set(names)]
        for i in range(file_meta.num_row_groups):
            group = file_meta.row_group(i)
            if group.num_columns != len(leaves) or any(group.column(j).path_in_schema != leaves[j] for j in wanted):
                raise InputError(path, f"scored file is corrupt: row group {i}'s column chunks do not match the schema")
    except (OSError, ValueError) as exc:  # ValueError includes a mis-decoded (UTF-8) name
        raise InputError(path, f"scored file is corrupt ({' '.join(str(exc).split())[:160]})") from None


def iter_scored_groups(path: str | os.PathLike, columns: Sequence[str] | None = None,
                       log_id: str | None = None) -> Iterator[pl.DataFrame]:
    """The rows of a scored file one row group at a time (page checksums verified), optionally of one log.

    Memory stays at one row group (one scoring chunk) whatever the file's size.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    read_scored_metadata(path)
    try:
        with pq.ParquetFile(path, page_checksum_verification=True) as source:
            for i in range(source.metadata.num_row_groups):
                if log_id is not None:
                    ids = source.read_row_group(i, columns=["log_id"]).column("log_id").unique().to_pylist()
                    if log_id not in ids:
                        continue
                group = pl.from_arrow(source.read_row_group(i, columns=None if columns is None else list(columns)))
                if log_id is not None and len(ids) > 1:
                    group = group.filter(pl.col("log_id") == log_id)
                yield group
    except (pa.ArrowException, OSError) as exc:
        raise InputError(path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})") from None


def check_tables_match(path: str | os.PathLike, meta: Mapping[str, Any],
                       tables: Mapping[str, "ValueTable"], tables_dir: str | os.PathLike) -> None:
    """Refuse tables that differ from the ones a scored file was made with (by checksum)."""
    for concept in meta["concepts"]:
        if concept not in tables:
            raise InputError(tables_dir, f"has no table for concept {concept!r}, which {Path(path).name} was scored with")
        want = meta.get("tables", {}).get(concept, {}).get("checksum")
        if want != tables[concept].checksum:
            raise InputError(tables_dir, f"the {concept!r} table (checksum {tables[concept].checksum[:19]}...) is not "
                                         f"the one {Path(path).name} was scored with ({str(want)[:19]}...); "
                                         "pass --tables with the original tables or re-score")
