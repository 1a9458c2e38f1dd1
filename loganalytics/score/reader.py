"""Reading scored files: :class:`ScoredFile`, with everything it reads verified.

Opening a :class:`ScoredFile` validates its metadata (format, version, concepts), that the
columns of every concept are present, and the row digests' record (:data:`DIGEST_KEY`, written
by :func:`loganalytics.score.writer.digest_record`): it must cover this very metadata JSON and
Arrow schema, and name every row group and column. Every read of rows then verifies, per row
group, the data pages' CRCs and the Arrow data (pyarrow), the row count, the column types, and
the SHA-256 digest (first 128 bits) of the bytes of each column chunk it decodes, against the
record. A chunk whose bytes changed after writing (an edited ``unsafe_*`` column with its page
CRCs recomputed, two swapped footer records, a row group cut short) is refused with one
:class:`~loganalytics.errors.InputError` line, never returned. Filtered reads do not trust the
footer's statistics (which no digest covers): every row group is read, verified and filtered.

The digests detect change, not authorship: whoever rewrites a file and recomputes the record
(the scheme is public) is not detected. :func:`read_scored` and :func:`read_scored_metadata`
are the one-call forms.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics.digest import CHUNK_DIGEST, chunk_digest, sha256_of
from loganalytics.errors import InputError, check_format_version
from loganalytics.score.columns import (
    DIGEST_KEY,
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

#: The first format version whose files carry row digests; older ones are refused (re-score them).
FIRST_DIGESTED_VERSION = 2
ARROW_SCHEMA_KEY = b"ARROW:schema"


@dataclasses.dataclass(frozen=True)
class RowDigests:
    """A scored file's validated digest record: per row group, its row count and one digest per column."""

    columns: tuple[str, ...]
    rows: tuple[int, ...]
    chunks: tuple[tuple[str, ...], ...]  # [row group][column index]
    schema: pa.Schema  # the Arrow schema the record covers (the types every read must give)

    def index(self, name: str) -> int:
        return self.columns.index(name)


class ScoredFile:
    """A scored parquet file (from ``loganalytics score``), opened for verified reading.

    ``meta`` is its validated metadata (docs/score.md), ``columns`` its column names. Every read
    verifies the rows it returns against the file's row digests (see the module docstring).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.meta, self.columns, self._digests = _read_metadata(self.path)
        self._group_logs: list[list[str]] | None = None

    @property
    def concepts(self) -> list[str]:
        """The concepts it was scored under, in column order."""
        return list(self.meta["concepts"])

    @property
    def num_row_groups(self) -> int:
        return len(self._digests.rows)

    def log_ids(self) -> list[str]:
        """The log ids it holds, sorted: as recorded per input file, else read from the rows."""
        recorded = [lid for r in self.meta.get("logs", []) for lid in r.get("log_ids", [])]
        return sorted(recorded) if recorded else sorted({lid for ids in self.group_log_ids() for lid in ids})

    def scored_from(self, log: str | os.PathLike) -> bool:
        """Whether ``log`` (a file or directory) is byte-identical to an input this file was scored from."""
        from loganalytics.digest import content_sha256

        return content_sha256(log) in {r.get("sha256") for r in self.meta.get("logs", [])}

    def read(self, columns: Sequence[str] | None = None, filters=None) -> pl.DataFrame:
        """The rows (all, or ``columns`` of them); ``filters`` in pyarrow DNF, e.g. ``[("log_id", "=", "0750")]``.

        With ``filters``, every row group is read and verified, then filtered: the footer's
        statistics, which no digest covers, never decide which rows are returned.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        wanted = self._wanted(columns)
        needed = wanted if filters is None else list(dict.fromkeys([*wanted, *_filter_columns(filters)]))
        tables = list(self._verified_groups(needed, range(self.num_row_groups)))
        table = pa.concat_tables(tables) if tables else self._digests.schema.empty_table().select(needed)
        if filters is not None:
            try:
                table = table.filter(pq.filters_to_expression(filters)).select(wanted)
            except (pa.ArrowException, TypeError, ValueError) as exc:
                raise InputError(self.path, f"cannot apply filters {filters!r}: {' '.join(str(exc).split())[:160]}") \
                    from None
        return pl.from_arrow(table)

    def row_groups(self, columns: Sequence[str] | None = None, log_id: str | None = None) -> Iterator[pl.DataFrame]:
        """The rows one row group (one scoring chunk) at a time, optionally only those of ``log_id``.

        Memory stays at one row group whatever the file's size; each group is verified before
        it is yielded.
        """
        wanted = self._wanted(columns)
        groups = self.group_log_ids() if log_id is not None else None
        which = [i for i in range(self.num_row_groups) if groups is None or log_id in groups[i]]
        for i, table in zip(which, self._verified_groups(wanted, which), strict=True):
            group = pl.from_arrow(table)
            if groups is not None and len(groups[i]) > 1:
                group = group.filter(pl.col("log_id") == log_id)
            yield group

    def group_log_ids(self) -> list[list[str]]:
        """The log ids of each row group, in file order (read once, verified)."""
        if self._group_logs is None:
            self._group_logs = [sorted(str(x) for x in table.column("log_id").unique().to_pylist())
                                for table in self._verified_groups(["log_id"], range(self.num_row_groups))]
        return self._group_logs

    def check_tables(self, tables: Mapping[str, ValueTable], tables_dir: str | os.PathLike) -> None:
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

    # -- verified reading ----------------------------------------------------------------------
    def _wanted(self, columns: Sequence[str] | None) -> list[str]:
        if columns is None:
            return list(self.columns)
        unknown = [c for c in columns if c not in self.columns]
        if unknown:
            raise InputError(self.path, f"scored file has no column(s) {', '.join(map(str, unknown))}")
        return list(dict.fromkeys(columns))

    def _verified_groups(self, columns: list[str], which) -> Iterator[pa.Table]:
        """Read row groups ``which`` (``columns`` of them) and verify each before yielding it as an Arrow
        table without schema metadata: page CRCs and Arrow data (pyarrow), then row count, types and the
        digests of the column chunks read.

        The footer's column-chunk records are touched only after pyarrow has decoded the group: a
        corrupt record can abort the process with an untranslated C++ exception if read first.
        """
        from concurrent.futures import ThreadPoolExecutor

        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            with (pa.OSFile(str(self.path)) as source,
                  pq.ParquetFile(source, page_checksum_verification=True) as pf,
                  ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                                     thread_name_prefix="loganalytics-verify") as hashers):
                if pf.metadata.num_row_groups != self.num_row_groups:
                    raise self._tampered(f"it has {pf.metadata.num_row_groups} row groups, its digests name "
                                         f"{self.num_row_groups}")
                for i in which:
                    table = pf.read_row_group(i, columns=columns).replace_schema_metadata(None)
                    try:
                        table.validate(full=True)
                    except (pa.ArrowException, ValueError) as exc:
                        raise self._corrupt(exc) from None
                    self._verify_group(source, pf.metadata, i, table, hashers)
                    yield table
        except (pa.ArrowException, OSError) as exc:
            raise self._corrupt(exc) from None
        except ValueError as exc:  # e.g. a mis-decoded (UTF-8) name in a chunk record
            raise InputError(self.path, f"scored file is corrupt ({' '.join(str(exc).split())[:160]})") from None

    def _verify_group(self, source, file_meta, i: int, table: pa.Table, hashers) -> None:
        """Refuse row group ``i`` unless its rows, types and column chunks' bytes are the ones recorded
        (the chunks are hashed on ``hashers``, a thread pool: hashlib releases the GIL)."""
        digests = self._digests
        if table.num_rows != digests.rows[i] or file_meta.row_group(i).num_rows != digests.rows[i]:
            raise self._tampered(f"row group {i} holds {table.num_rows} rows, {digests.rows[i]} were written")
        group = file_meta.row_group(i)
        chunks: list[tuple[str, int, Any]] = []
        for name in table.column_names:
            j = digests.index(name)
            want = digests.schema.field(name).type
            if table.schema.field(name).type != want:
                raise self._tampered(f"column {name} reads as {table.schema.field(name).type}, it was written as "
                                     f"{want}")
            chunk = group.column(j)
            if chunk.path_in_schema != name:
                raise InputError(self.path, f"scored file is corrupt: row group {i}'s column chunks do not match "
                                            "the schema")
            start = chunk.dictionary_page_offset if chunk.has_dictionary_page else chunk.data_page_offset
            chunks.append((name, j, source.read_at(chunk.total_compressed_size, start)))
        got = hashers.map(chunk_digest, [data for _, _, data in chunks])
        for (name, j, _), digest in zip(chunks, got, strict=True):
            if digest != digests.chunks[i][j]:
                raise self._tampered(f"row group {i}, column {name}: the content digest does not match")

    def _tampered(self, what: str) -> InputError:
        return InputError(self.path, f"scored file was modified after it was written ({what}); re-score the logs")

    def _corrupt(self, exc: Exception) -> InputError:
        return InputError(self.path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})")


def _filter_columns(filters) -> list[str]:
    """The column names a pyarrow DNF filter (a list of tuples, or a list of lists of tuples) refers to."""
    terms = [t for group in filters for t in (group if isinstance(group, list) else [group])]
    return [str(t[0]) for t in terms if isinstance(t, tuple) and t]


def _read_metadata(path: Path) -> tuple[dict[str, Any], list[str], RowDigests]:
    """The validated metadata, column names and row digests of a scored file; :class:`InputError` if it is not one."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from loganalytics import jsonfile

    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a directory, expected a scored .parquet file")
    try:
        file_meta = pq.read_metadata(path)
        schema = file_meta.schema.to_arrow_schema()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(path, f"not a readable parquet file ({' '.join(str(exc).split())[:160]})") from None
    key_values = file_meta.metadata or {}
    raw = key_values.get(METADATA_KEY)
    if raw is None:
        raise InputError(path, "not a scored file: no 'loganalytics' metadata (make one with `loganalytics score`)")
    meta = jsonfile.loads(path, raw, "scored file metadata is not valid JSON (corrupt file?)")
    if not isinstance(meta, dict) or meta.get("format") != SCORED_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise InputError(path, f"not a scored file: format is {got!r}, expected {SCORED_FORMAT!r}")
    version = meta.get("format_version")
    check_format_version(path, version, SCORED_FORMAT_VERSION, "scored-file", "upgrade loganalytics or re-score")
    if version < FIRST_DIGESTED_VERSION:
        raise InputError(path, f"scored-file format version {version} carries no row digests, so its rows cannot be "
                               "verified; re-score the logs with this loganalytics")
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
    digests = _row_digests(path, key_values, raw, schema, file_meta.num_row_groups)
    return meta, names, digests


def _row_digests(path: Path, key_values: Mapping[bytes, bytes], metadata: bytes, schema: pa.Schema,
                 n_groups: int) -> RowDigests:
    """The file's digest record, validated against this metadata JSON, Arrow schema and footer."""
    from loganalytics import jsonfile

    def tampered(what: str) -> InputError:
        return InputError(path, f"scored file was modified after it was written ({what}); re-score the logs")

    raw = key_values.get(DIGEST_KEY)
    if raw is None:
        raise tampered("its row digests are missing")
    record = jsonfile.loads(path, raw, "scored file row digests are not valid JSON (corrupt file?)")
    if not isinstance(record, dict) or record.get("algorithm") != CHUNK_DIGEST:
        got = record.get("algorithm") if isinstance(record, dict) else None
        raise InputError(path, f"scored file row digests use {got!r}, this loganalytics verifies {CHUNK_DIGEST!r}")
    if record.get("metadata") != sha256_of(metadata):
        raise tampered("its metadata does not match its digest")
    arrow_schema = key_values.get(ARROW_SCHEMA_KEY)
    if arrow_schema is None or record.get("arrow_schema") != sha256_of(arrow_schema):
        raise tampered("its schema does not match its digest")
    written = _arrow_schema(arrow_schema)
    if written is None or list(written.names) != list(schema.names):
        raise tampered("its schema does not match its columns")
    columns, groups = record.get("columns"), record.get("row_groups")
    if columns != list(schema.names):
        raise tampered("its columns are not the ones its digests name")
    if not isinstance(groups, list) or len(groups) != n_groups:
        raise tampered(f"it has {n_groups} row groups, its digests name "
                       f"{len(groups) if isinstance(groups, list) else 'none'}")
    width = len(columns) + 1
    for g in groups:
        if not (isinstance(g, list) and len(g) == width and isinstance(g[0], int) and not isinstance(g[0], bool)
                and g[0] >= 0 and all(isinstance(d, str) for d in g[1:])):
            raise tampered("its row digests are malformed")
    return RowDigests(tuple(columns), tuple(g[0] for g in groups), tuple(tuple(g[1:]) for g in groups), written)


def _arrow_schema(entry: bytes) -> pa.Schema | None:
    """The Arrow schema pyarrow stored under ``ARROW:schema`` (base64 of its IPC form), or None if unreadable."""
    import base64
    import binascii

    import pyarrow as pa

    try:
        return pa.ipc.read_schema(pa.py_buffer(base64.b64decode(entry, validate=True))).remove_metadata()
    except (binascii.Error, pa.ArrowException, ValueError):
        return None


def read_scored_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a scored parquet file (``ScoredFile(path).meta``)."""
    return ScoredFile(path).meta


def read_scored(path: str | os.PathLike, columns: Sequence[str] | None = None,
                filters=None) -> tuple[pl.DataFrame, dict[str, Any]]:
    """``(rows, metadata)`` of a scored file, verified (``ScoredFile(path).read(columns, filters)``)."""
    scored = ScoredFile(path)
    return scored.read(columns, filters), scored.meta
