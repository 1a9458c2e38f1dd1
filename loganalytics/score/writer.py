"""The scored parquet writer: chunks encoded in parallel, appended as row groups, put in key order.

Each scored chunk becomes one row group. Chunks are encoded on their own (:func:`encode_chunk`,
on a thread or a dask worker) and concatenated as bytes (:mod:`loganalytics.parquet_concat`),
so encoding overlaps scoring and runs on every core.

The footer carries two key-value entries: the metadata JSON (:data:`METADATA_KEY`) and the row
digests (:data:`DIGEST_KEY`, :func:`digest_record`), which
:class:`loganalytics.score.reader.ScoredFile` verifies on every read.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics.atomic import atomic_path
from loganalytics.digest import CHUNK_DIGEST, chunk_digest, sha256_of
from loganalytics.score.columns import DIGEST_KEY, KEY_COLUMNS, METADATA_KEY

#: The pyarrow key-value entry holding the Arrow schema (how pyarrow restores column types).
ARROW_SCHEMA_KEY = b"ARROW:schema"


@dataclasses.dataclass(frozen=True)
class EncodedChunk:
    """A scored chunk already encoded as a one-row-group parquet file (:func:`encode_chunk`), as
    dask workers return it: ``key`` is :func:`chunk_key`, ``ego_safety`` the encoded
    :func:`ego_safety` of the chunk when it was asked for."""

    key: tuple[str, int]
    n_rows: int
    scored: bytes
    ego_safety: bytes | None = None

    def frame(self) -> pl.DataFrame:
        import pyarrow.parquet as pq

        return pl.from_arrow(pq.read_table(io.BytesIO(self.scored)).replace_schema_metadata(None))


def chunk_key(chunk: pl.DataFrame) -> tuple[str, int]:
    """``(log_id, first frame)`` of a non-empty scored chunk: the order of row groups in a scored file.

    The parts of a frame too dense for one chunk (cut between egos) share a key; they arrive in
    order and the reordering is stable, so they stay in order.
    """
    return str(chunk["log_id"][0]), int(chunk["frame"][0])


def part_digests(part: bytes) -> list[tuple[int, list[str]]]:
    """Per row group of a standalone parquet part: its rows and the :func:`~loganalytics.digest.chunk_digest`
    of each column chunk's bytes, as a digesting Concatenator would record them; computed from
    pyarrow's reading of the part's footer, so it can run on the encoder's thread (hashlib and
    pyarrow release the GIL), off the thread that scores."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = pq.read_metadata(pa.py_buffer(part))
    view = memoryview(part)
    out = []
    for i in range(meta.num_row_groups):
        group, digests = meta.row_group(i), []
        for j in range(group.num_columns):
            chunk = group.column(j)
            start = chunk.dictionary_page_offset if chunk.has_dictionary_page else chunk.data_page_offset
            digests.append(chunk_digest(view[start:start + chunk.total_compressed_size]))
        out.append((group.num_rows, digests))
    return out


def _encode_with_digests(chunk: pl.DataFrame) -> tuple[bytes, list[tuple[int, list[str]]]]:
    part = encode_chunk(chunk)
    return part, part_digests(part)


def digest_record(cat, metadata: bytes) -> dict[str, Any]:
    """The row digests of a scored file whose parts ``cat`` (a digesting
    :class:`~loganalytics.parquet_concat.Concatenator`) holds and whose metadata JSON is ``metadata``.

    ``{"algorithm": "sha256-128", "metadata": sha256 of the metadata JSON bytes, "arrow_schema":
    sha256 of pyarrow's ARROW:schema entry, "columns": [column names, schema order],
    "row_groups": [[rows, digest of each column chunk's bytes, ...], ...]}``. Column chunks are
    hashed as stored (compressed pages with their headers), so the record does not depend on the
    platform, and a reader verifies exactly the chunks it decodes.
    """
    schema = cat.key_value().get(ARROW_SCHEMA_KEY)
    return {
        "algorithm": CHUNK_DIGEST,
        "metadata": sha256_of(metadata),
        "arrow_schema": None if schema is None else sha256_of(schema),
        "columns": list(cat.columns),
        "row_groups": [[rows, *digests] for rows, digests in cat.chunk_digests],
    }


def encode_chunk(chunk: pl.DataFrame) -> bytes:
    """A scored (or ego-safety) chunk as a standalone parquet file of one row group, with the
    scored files' writer options; :class:`ChunkWriter` concatenates such parts."""
    from loganalytics.parquet_concat import encode

    table = chunk.to_arrow()
    return encode(table, **parquet_options(table.schema))


@contextlib.contextmanager
def encoder_pool():
    """Threads that encode chunks (pyarrow releases the GIL): one per core, at most 4."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                            thread_name_prefix="loganalytics-encode") as pool:
        yield pool


def save_scored(scored: pl.DataFrame, meta: Mapping[str, Any], out: str | os.PathLike,
                chunk_rows: int = 1 << 20) -> Path:
    """Write an in-memory scored frame (sorted by key) and its metadata atomically, as :func:`write_scored` does."""
    out = Path(out)
    with encoder_pool() as pool, atomic_path(out) as tmp:
        writer = ChunkWriter(tmp, pool)
        try:
            for start in range(0, scored.height, chunk_rows):
                writer.write(scored.slice(start, chunk_rows))
            writer.finish(meta, scored.head(0))
        except BaseException:
            writer.abort()
            raise
    return out


def parquet_options(schema) -> dict[str, Any]:
    """Writer options of scored files: zstd, page CRCs, dictionaries only for the string columns,
    statistics only for the key and value columns.

    Dictionary-encoding float columns is wasted work (every value differs): leaving it out
    writes about 30% faster and slightly smaller. Statistics serve row-group skipping (by log,
    frame, agent, or ``value_<c> < 0`` for the unsafe moments); computing them for the state and
    lane columns too cost about 10% of the encoding time.
    """
    import pyarrow as pa

    strings = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)
               or pa.types.is_string_view(f.type) or pa.types.is_dictionary(f.type)]
    stats = [f.name for f in schema
             if f.name in KEY_COLUMNS or f.name == "t" or f.name.startswith(("value_", "min_value_"))]
    return {"compression": "zstd", "write_page_checksum": True, "use_dictionary": strings,
            "write_statistics": stats or False}


class ChunkWriter:
    """One parquet file of sorted chunks, one row group each, written as concatenated parts.

    Each chunk is encoded on its own (:func:`encode_chunk`, on a thread of ``pool``, or on a
    dask worker) and the parts are appended in arrival order, so encoding overlaps scoring and
    runs on every core. Parts that did not arrive in key order are moved into key order by
    :meth:`finish` (byte copies, no re-encoding), so the file does not depend on the order of
    the inputs or of the workers.
    """

    MAX_PENDING = 4  # chunks encoding at once (memory: their rows and parts)

    def __init__(self, path: Path, pool=None):
        from loganalytics.parquet_concat import Concatenator

        self.path, self._pool = Path(path), pool
        self._fh = open(self.path, "wb")
        self._cat = Concatenator(self._fh, chunk_digest)
        self._pending: list[tuple[tuple[str, int], Any]] = []  # (key, future or (part, digests)), arrival order
        self._keys: list[tuple[str, int]] = []

    def write(self, chunk: pl.DataFrame) -> None:
        if chunk.height == 0:
            return
        job = (self._pool.submit(_encode_with_digests, chunk) if self._pool is not None
               else _encode_with_digests(chunk))
        self._pending.append((chunk_key(chunk), job))
        self._drain(self.MAX_PENDING)

    def write_encoded(self, key: tuple[str, int], part: bytes) -> None:
        """Append a part encoded elsewhere (a dask worker); its chunks are hashed here."""
        self._pending.append((key, (part, None)))
        self._drain(self.MAX_PENDING)

    def _drain(self, keep: int) -> None:
        """Append finished parts in order; wait while more than ``keep`` are pending."""
        while self._pending:
            key, job = self._pending[0]
            if not isinstance(job, tuple):  # a future of (part, digests)
                if len(self._pending) <= keep and not job.done():
                    return
                job = job.result()
            self._cat.append(*job)
            self._keys.append(key)
            self._pending.pop(0)

    def finish(self, meta: Mapping[str, Any], empty: pl.DataFrame) -> None:
        self._drain(0)
        if not self._keys:
            self._cat.append(encode_chunk(empty))
        metadata = json.dumps(meta, sort_keys=True).encode("utf-8")
        if self._keys == sorted(self._keys):
            self._finish(self._cat, metadata)
            self._fh.close()
            return
        self._fh.close()
        self._rewrite_in_key_order(metadata)

    @staticmethod
    def _finish(cat, metadata: bytes) -> None:
        record = json.dumps(digest_record(cat, metadata), sort_keys=True, separators=(",", ":")).encode("utf-8")
        cat.finish({METADATA_KEY: metadata, DIGEST_KEY: record})

    def _rewrite_in_key_order(self, metadata: bytes) -> None:
        from loganalytics.parquet_concat import Concatenator

        layout = self._cat.layout
        order = sorted(range(len(self._keys)), key=self._keys.__getitem__)
        with atomic_path(self.path) as tmp, open(self.path, "rb") as source, open(tmp, "wb") as fh:
            cat = Concatenator(fh, chunk_digest)
            cat.copy_parts(source, [layout[i] for i in order])
            self._finish(cat, metadata)

    def abort(self) -> None:
        for _, job in self._pending:
            if not isinstance(job, tuple):
                job.cancel()
        self._pending.clear()
        with contextlib.suppress(Exception):
            self._fh.close()
