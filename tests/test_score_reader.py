"""``score.ScoredFile``: every way of reading a scored file is verified the same way.

The footer of a parquet file has no checksum: two swapped column-chunk records swap two
columns' values with every page CRC valid. ``read`` refused that before the reader became one
class; the row-group reads (report, timeline, ``--resume``) did not. Now all of them do.
"""

from __future__ import annotations

import polars as pl
import pyarrow.parquet as pq
import pytest

from fuzz import corpus
from loganalytics import score
from loganalytics.errors import InputError


def _swap_theta_a_and_v_a(path, out):
    """The scored file at ``path`` with the footer records of theta_a and v_a swapped (page CRCs intact)."""
    data = path.read_bytes()
    a, b = data.find(b"\x07theta_a\x15"), data.find(b"\x03v_a\x15")
    start_a, start_b = data.rfind(b"\x19\x18", 0, a), data.rfind(b"\x19\x18", 0, b)
    end_b = data.find(b"\x19\x18", b + 4)
    out.write_bytes(data[:start_a] + data[start_b:end_b] + data[start_a:start_b] + data[end_b:])
    return out


def test_row_groups_refuse_a_footer_whose_column_records_were_swapped(tmp_path):
    path = corpus.scored_parquet(tmp_path)
    case = _swap_theta_a_and_v_a(path, tmp_path / "case.parquet")
    original = score.read_scored(path)[0]
    # the case is real: read without the check, the two columns come back swapped
    plain = pl.from_arrow(pq.read_table(case, page_checksum_verification=True).replace_schema_metadata(None))
    assert plain["v_a"].equals(original["theta_a"].alias("v_a"))
    with pytest.raises(InputError, match="column chunks do not match"):
        list(score.ScoredFile(case).row_groups())
    with pytest.raises(InputError, match="column chunks do not match"):
        score.read_scored(case)


def test_row_groups_equal_read_and_select_one_log(tmp_path):
    frame = pl.concat([corpus.agent_frame().with_columns(pl.lit(lid).alias("log_id")) for lid in ("a", "b")])
    tabs = {"wc-hj": corpus.value_table("wc-hj", 0.0, 0)}
    scored = score.score_frame(frame, tabs, chunk_frames=7)
    meta = score.scored_metadata(tabs, [{"source": "test", "log_ids": ["a", "b"], "pair_states": scored.height}],
                                 score.pair_window(tabs))
    f = score.ScoredFile(score.save_scored(scored, meta, tmp_path / "s.parquet", chunk_rows=10))
    assert f.concepts == ["wc-hj"] and f.log_ids() == ["a", "b"]
    assert len(f.group_log_ids()) > 2 and ["a", "b"] in f.group_log_ids()  # one group spans both logs
    assert pl.concat(f.row_groups()).equals(f.read()) and f.read().equals(scored)
    only_b = pl.concat(f.row_groups(columns=["log_id", "frame", "value_wc_hj"], log_id="b"))
    assert only_b.equals(scored.filter(pl.col("log_id") == "b").select("log_id", "frame", "value_wc_hj"))


def test_scored_from_compares_content_not_names(tmp_path):
    log = corpus.frame_parquet(tmp_path)
    out = tmp_path / "s.parquet"
    score.write_scored([log], out, tables_dir=corpus.tables_dir(tmp_path))
    copy = tmp_path / "copy.parquet"
    copy.write_bytes(log.read_bytes())
    f = score.ScoredFile(out)
    assert f.scored_from(copy)
    copy.write_bytes(log.read_bytes() + b"\0")
    assert not f.scored_from(copy)


def _flip_last_byte_of_column(path, out, column: str):
    """A copy of ``path`` with the last byte of ``column``'s chunk in row group 0 flipped (inside a data page)."""
    chunk = pq.read_metadata(path).row_group(0)
    col = next(chunk.column(j) for j in range(chunk.num_columns) if chunk.column(j).path_in_schema == column)
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    data = bytearray(path.read_bytes())
    data[start + col.total_compressed_size - 1] ^= 0xFF
    out.write_bytes(bytes(data))


@pytest.fixture()
def scored_log(tmp_path):
    log, tables = corpus.frame_parquet(tmp_path), corpus.tables_dir(tmp_path)
    fresh = tmp_path / "fresh.parquet"
    score.write_scored([log], fresh, tables_dir=tables)
    return log, tables, fresh


def test_resume_from_a_previous_file_with_corrupt_log_ids_rescores_everything(tmp_path, scored_log):
    log, tables, fresh = scored_log
    out = tmp_path / "s.parquet"
    _flip_last_byte_of_column(fresh, out, "log_id")  # found when resume indexes the row groups by log
    notes = []
    score.write_scored([log], out, tables_dir=tables, resume=True, notify=notes.append)
    assert len(notes) == 1 and "cannot reuse" in notes[0] and "scoring every log" in notes[0], notes
    assert score.read_scored(out)[0].equals(score.read_scored(fresh)[0])


def test_resume_that_meets_a_corrupt_page_fails_and_keeps_the_previous_file(tmp_path, scored_log):
    log, tables, fresh = scored_log
    out = tmp_path / "s.parquet"
    _flip_last_byte_of_column(fresh, out, "v_a")  # found only when that log's rows are copied
    before = out.read_bytes()
    with pytest.raises(InputError, match="cannot resume.*corrupt.*without --resume"):
        score.write_scored([log], out, tables_dir=tables, resume=True)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.glob("*.parquet*")) == [
        "frame.parquet", "fresh.parquet", "s.parquet"]


@pytest.mark.parametrize("column", ["ttc", "oversize", "accel_a", "value_brake"])
def test_the_new_columns_are_covered_by_the_row_digests(tmp_path, column):
    """A measure, the oversize flag, a control or an exact Brake value rewritten with valid page CRCs (the
    footer's metadata and digests kept) is refused on read; the other columns still read."""
    import json

    from _score_fixtures import agent_frame, frame_file, tables_dir
    from loganalytics.digest import chunk_digest
    from loganalytics.parquet_concat import Concatenator
    from loganalytics.score.columns import DIGEST_KEY, METADATA_KEY
    from loganalytics.score.writer import encode_chunk

    log = frame_file(tmp_path / "log.parquet", agent_frame(seed=3))
    path = score.write_scored([log], tmp_path / "s.parquet", tables_dir=tables_dir(tmp_path / "t")) and \
        tmp_path / "s.parquet"
    edit = {"ttc": pl.col("ttc").fill_null(99.0), "oversize": ~pl.col("oversize"),
            "accel_a": pl.col("accel_a") + 1.0, "value_brake": pl.col("value_brake").abs()}[column]
    groups = list(score.ScoredFile(path).row_groups())
    assert sum(g.select((edit != pl.col(column)).fill_null(True).sum()).item() for g in groups) > 0  # a change
    kv = dict(pq.read_metadata(path).metadata)
    forged = tmp_path / "forged.parquet"
    with open(forged, "wb") as fh:
        cat = Concatenator(fh, chunk_digest)
        for g in groups:
            cat.append(encode_chunk(g.with_columns(edit.cast(g.schema[column]).alias(column))))
        cat.finish({METADATA_KEY: kv[METADATA_KEY], DIGEST_KEY: kv[DIGEST_KEY]})
    assert json.loads(kv[DIGEST_KEY])["columns"].count(column) == 1
    file = score.ScoredFile(forged)  # the footer is intact: it opens
    with pytest.raises(InputError, match=rf"modified after it was written \(row group \d+, column {column}:"):
        file.read()
    assert file.read(["log_id", "frame", "dx"]).height == score.ScoredFile(path).read(["dx"]).height
