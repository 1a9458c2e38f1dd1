"""The imported-frame parquet ("frame" format): format version, content digest, page CRCs."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from io_fixtures import tidy_subset
from loganalytics import io
from loganalytics.errors import InputError
from loganalytics.io import frame as fr


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("frame")
    log = io.import_log(tidy_subset(d, frames=20))
    return log, io.write_frame(log.frame, log.meta, d / "log.parquet")


def _rewrite(src, dst, *, table=None, meta=None, digest=True):
    """``src`` written again by pyarrow with another table / metadata dict, keeping or dropping the digest."""
    stored = pq.read_schema(src).metadata
    table = table if table is not None else pq.read_table(src)
    keys = dict(stored)
    if meta is not None:
        keys[fr.PARQUET_META_KEY.encode()] = json.dumps(meta).encode()
    if not digest:
        keys.pop(fr.PARQUET_DIGEST_KEY.encode())
    pq.write_table(table.replace_schema_metadata(keys), dst)
    return dst


def test_roundtrip_is_exact_and_carries_version_and_digest(written):
    log, path = written
    back = io.import_log(path)
    assert back.frame.equals(log.frame) and back.warnings == []
    meta = fr.parquet_meta(path)
    assert meta["format_version"] == fr.FRAME_FORMAT_VERSION == 2
    assert pq.read_schema(path).metadata[fr.PARQUET_DIGEST_KEY.encode()].startswith(b"sha256:")


def test_changed_values_or_metadata_fail_the_digest(written, tmp_path):
    """Valid parquet (pages rewritten, CRCs fine) with one speed changed, or the metadata edited."""
    import pyarrow as pa
    import pyarrow.compute as pc

    _, path = written
    table = pq.read_table(path)
    speed = table["speed"].to_numpy().copy()
    speed[3] += 1.0
    edited = table.set_column(table.schema.get_field_index("speed"), "speed", pa.array(speed))
    assert pc.sum(pc.not_equal(edited["speed"], table["speed"])).as_py() == 1
    for case in (_rewrite(path, tmp_path / "v.parquet", table=edited),
                 _rewrite(path, tmp_path / "m.parquet", meta={**fr.parquet_meta(path), "source": "elsewhere"})):
        with pytest.raises(InputError, match="content digest mismatch"):
            io.import_log(case)


def test_a_version_2_file_must_carry_its_digest_and_version_1_warns(written, tmp_path):
    _, path = written
    with pytest.raises(InputError, match="requires a content digest"):
        io.import_log(_rewrite(path, tmp_path / "nodigest.parquet", digest=False))
    old = _rewrite(path, tmp_path / "v1.parquet", meta={**fr.parquet_meta(path), "format_version": 1}, digest=False)
    log = io.import_log(old)
    assert any("without a content digest" in line for line in log.warnings)


@pytest.mark.parametrize("version,match",
                         [("2", "unknown frame format version '2'"), (0, "unknown frame format version 0"),
                                           (True, "unknown frame format version True"),
                                           (99, "frame format version 99 is newer than this loganalytics reads")])
def test_format_version_is_checked_by_the_shared_check(written, tmp_path, version, match):
    """frame.py compared the version itself (``"2" > 1`` raised TypeError: exit 1); it now uses
    loganalytics.errors.check_format_version like every other versioned file."""
    _, path = written
    case = _rewrite(path, tmp_path / "ver.parquet", meta={**fr.parquet_meta(path), "format_version": version},
                    digest=False)
    with pytest.raises(InputError, match=match):
        io.import_log(case)


@pytest.mark.parametrize("meta", ["[1, 2]", "{not json", "[" * 100_000 + "]" * 100_000])
def test_metadata_that_is_not_a_json_object_is_input_error(written, tmp_path, meta):
    _, path = written
    stored = dict(pq.read_schema(path).metadata)
    stored[fr.PARQUET_META_KEY.encode()] = meta.encode()
    case = tmp_path / "meta.parquet"
    pq.write_table(pq.read_table(path).replace_schema_metadata(stored), case)
    with pytest.raises(InputError, match="metadata"):
        io.import_log(case)


def test_page_crcs_are_written_and_verified(written, tmp_path):
    _, path = written
    data = path.read_bytes()
    chunk = pq.ParquetFile(path).metadata.row_group(0).column(fr.FRAME_COLUMNS.index("x"))
    at = chunk.data_page_offset + chunk.total_compressed_size // 2  # inside the x column's data page
    case = tmp_path / "flip.parquet"
    case.write_bytes(data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1:])
    with pytest.raises(InputError):
        io.import_log(case)


def test_invalid_utf8_in_schema_metadata_prints_no_rust_panic(written, tmp_path, capfd):
    """Found by fuzzing the digest reader: pl.from_arrow panicked on invalid UTF-8 in the schema
    metadata (a Rust backtrace on stderr, then PanicException). polars now gets no metadata; the
    loganalytics keys are read and verified by pyarrow."""
    from loganalytics.cli import main

    log, path = written
    table = pq.read_table(path)
    case = tmp_path / "junk.parquet"
    pq.write_table(table.replace_schema_metadata({**table.schema.metadata, b"other.tool": b"\xff\xfe"}), case)
    code = main(["import", str(case), "--out", str(tmp_path / "out.parquet")])
    err = capfd.readouterr().err
    assert code == 0 and "panicked" not in err, err
    assert io.import_log(case).frame.equals(log.frame)
