"""Parquet parts concatenated by copying column chunks (loganalytics.parquet_concat) and the chunk writer on top."""

from __future__ import annotations

import io
import struct

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from loganalytics import parquet_concat
from loganalytics.score import writer as score_writer


def _table(seed: int, n: int = 5_000) -> pa.Table:
    rng = np.random.default_rng(seed)
    values = rng.normal(size=n).astype(np.float32)
    return pa.table({
        "log_id": pa.array([f"log{seed}"] * n),
        "frame": pa.array(np.arange(n) + 10_000 * seed),
        "value": pa.array(values, mask=rng.random(n) < 0.1),
        "unsafe": pa.array(values < 0, mask=rng.random(n) < 0.1),
        "relation": pa.array(rng.choice(["same", "adjacent", "other"], n)),
        "x": pa.array(rng.uniform(0, 500, n)),
    })


def _options(table: pa.Table) -> dict:
    return score_writer.parquet_options(table.schema)


def _footer(data: bytes) -> bytes:
    (length,) = struct.unpack("<I", data[-8:-4])
    return data[-8 - length:-8]


@pytest.mark.parametrize("rows", [0, 1, 5_000])
def test_footer_codec_round_trips_pyarrow_footers_byte_for_byte(rows):
    part = parquet_concat.encode(_table(1).slice(0, rows), **_options(_table(1)))
    footer = _footer(part)
    assert parquet_concat.encode_footer(parquet_concat.decode_footer(footer)) == footer


def test_concatenated_parts_read_back_as_the_concatenated_rows(tmp_path):
    tables = [_table(k, n) for k, n in enumerate([5_000, 1, 12_345, 700])]
    out = tmp_path / "cat.parquet"
    parquet_concat.concatenate([parquet_concat.encode(t, **_options(t)) for t in tables], out,
                               {b"loganalytics": b'{"a": 1}'})
    meta = pq.read_metadata(out)
    assert meta.num_row_groups == 4 and meta.num_rows == sum(t.num_rows for t in tables)
    assert meta.metadata[b"loganalytics"] == b'{"a": 1}' and b"ARROW:schema" in meta.metadata
    got = pq.read_table(out, page_checksum_verification=True).replace_schema_metadata(None)
    assert got.equals(pa.concat_tables(tables))
    assert pl.read_parquet(out).equals(pl.from_arrow(pa.concat_tables(tables)))
    # row-group statistics and filters still work on the moved row groups
    filtered = pq.read_table(out, filters=[("log_id", "=", "log2")])
    assert filtered.num_rows == 12_345


def test_a_flipped_byte_in_a_moved_page_is_still_detected(tmp_path):
    tables = [_table(k) for k in range(3)]
    out = tmp_path / "cat.parquet"
    parts = [parquet_concat.encode(t, **_options(t)) for t in tables]
    parquet_concat.concatenate(parts, out)
    data = bytearray(out.read_bytes())
    data[len(parts[0]) + len(parts[1]) // 2] ^= 0x40  # inside the second part's pages
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(bytes(data))
    with pytest.raises((OSError, pa.ArrowException)):
        pq.read_table(bad, page_checksum_verification=True)


def test_parts_with_other_schemas_or_no_magic_are_refused():
    a, b = _table(0), _table(1).drop_columns(["x"])
    cat = parquet_concat.Concatenator(io.BytesIO())
    cat.append(parquet_concat.encode(a, **_options(a)))
    with pytest.raises(parquet_concat.ParquetPartError, match="schemas"):
        cat.append(parquet_concat.encode(b, **_options(b)))
    with pytest.raises(parquet_concat.ParquetPartError, match="PAR1"):
        cat.append(b"not parquet at all")
    with pytest.raises(parquet_concat.ParquetPartError):
        parquet_concat.decode_footer(_footer(parquet_concat.encode(a, **_options(a)))[:-3])
    with pytest.raises(ValueError, match="page index"):
        parquet_concat.encode(a, write_page_index=True)


def _scored_chunks() -> list[pl.DataFrame]:
    rng = np.random.default_rng(3)
    chunks = []
    for log, start in [("b", 0), ("a", 50), ("a", 0), ("b", 50)]:
        n = 400
        chunks.append(pl.DataFrame({"log_id": [log] * n, "frame": np.repeat(np.arange(start, start + 40), 10),
                                    "value": rng.normal(size=n).astype(np.float32)}))
    return chunks


def test_chunk_writer_puts_out_of_order_parts_in_key_order_with_the_same_bytes(tmp_path):
    chunks = _scored_chunks()
    ordered = sorted(chunks, key=score_writer.chunk_key)
    files = {}
    for name, sequence in (("shuffled", chunks), ("ordered", ordered)):
        with score_writer.encoder_pool() as pool:
            writer = score_writer.ChunkWriter(tmp_path / f"{name}.parquet", pool)
            for chunk in sequence:
                writer.write(chunk)
            writer.finish({"kind": "test"}, chunks[0].head(0))
        files[name] = (tmp_path / f"{name}.parquet").read_bytes()
    assert files["shuffled"] == files["ordered"]
    assert pl.read_parquet(tmp_path / "ordered.parquet").equals(pl.concat(ordered))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ordered.parquet", "shuffled.parquet"]


def test_chunk_writer_with_no_chunks_writes_the_empty_schema(tmp_path):
    empty = _scored_chunks()[0].head(0)
    writer = score_writer.ChunkWriter(tmp_path / "empty.parquet")
    writer.finish({"kind": "test"}, empty)
    got = pl.read_parquet(tmp_path / "empty.parquet")
    assert got.height == 0 and got.schema == empty.schema
