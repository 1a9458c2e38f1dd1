"""Rerun timelines: unsafe onsets on a hand-made sequence, and a recording read back with RrdReader."""

from __future__ import annotations

import collections

import polars as pl
import pytest
from _score_fixtures import agent_frame, frame_file, tables_dir

from loganalytics import score
from loganalytics.viz import timeline


def _seq(rows):
    """rows: (frame, ego, other, unsafe) with unsafe True/False/None (None: outside the grid)."""
    f, e, o, u = zip(*rows)
    return pl.DataFrame({"log_id": "L", "frame": list(f), "t": [0.1 * x for x in f], "ego_id": list(e),
                         "other_id": list(o), "unsafe_wc_hj": pl.Series(list(u), dtype=pl.Boolean),
                         "value_wc_hj": pl.Series([-1.0 if x else (None if x is None else 1.0) for x in u],
                                                  dtype=pl.Float32)})


def test_onsets_on_a_hand_made_sequence():
    scored = _seq([
        (0, 1, 2, True), (1, 1, 2, True), (2, 1, 2, True), (3, 1, 2, False), (4, 1, 2, True),  # onsets 0, 4
        (1, 2, 1, True), (2, 2, 1, False),                                                    # onset 1 (order matters)
        (0, 1, 3, True), (2, 1, 3, True), (3, 1, 3, None), (4, 1, 3, True),                   # absent at 1, outside at 3
        (0, 3, 1, False), (1, 3, 1, None), (2, 3, 1, False),                                  # never unsafe
    ])
    onsets = timeline.unsafe_onsets(scored, "wc-hj")
    got = [(f, e, o) for f, e, o in onsets.select("frame", "ego_id", "other_id").iter_rows()]
    assert got == [(0, 1, 2), (0, 1, 3), (1, 2, 1), (2, 1, 3), (4, 1, 2), (4, 1, 3)]
    assert (onsets["value"] < 0).all()
    text = timeline.onset_texts(onsets.head(1), "WC-HJ")[0]
    assert "WC-HJ" in text and "frame 0" in text and "ego 1" in text and "contender 2" in text


def test_onsets_use_the_previous_frame_present_in_the_log():
    # a log sampled every 5 frames: unsafe at 10 and 15 is one episode, not two
    scored = _seq([(10, 1, 2, True), (15, 1, 2, True), (20, 1, 2, False), (25, 1, 2, True)])
    assert timeline.unsafe_onsets(scored, "wc-hj")["frame"].to_list() == [10, 25]


def test_frame_series_counts_and_minimum():
    scored = _seq([(0, 1, 2, True), (0, 2, 1, False), (1, 1, 2, None)])
    series = timeline.frame_series(scored, ["wc-hj"], pl.DataFrame({"frame": [0, 1, 2], "t": [0.0, 0.1, 0.2]}))
    assert series["n_unsafe_wc_hj"].to_list() == [1, 0, 0]
    assert series["min_value_wc_hj"].to_list() == [-1.0, None, None]
    assert series["n_pairs"].to_list() == [2, 1, 0]


def test_decimation():
    assert timeline.decimation(100, 1000) == 1
    assert timeline.decimation(10_000, 1000) == 10
    assert timeline.decimation(10_001, 1000) == 11


@pytest.fixture(scope="module")
def scored_log(tmp_path_factory):
    root = tmp_path_factory.mktemp("timeline")
    tdir = tables_dir(root / "tables")
    log = frame_file(root / "log.parquet", agent_frame(seed=13, n_agents=12, n_frames=30))
    out = root / "s.parquet"
    score.write_scored([log], out, tables_dir=tdir)
    return out, log


def _read_back(path):
    from rerun.chunk import RrdReader

    rows, lists = collections.Counter(), collections.Counter()
    for chunk in RrdReader(path).stream():
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        rows[entity] += batch.num_rows
        for name in ("Boxes2D:centers", "LineStrips2D:strips"):
            if name in batch.schema.names:
                lists[entity] += sum(len(x) for x in batch.column(name).to_pylist() if x is not None)
    return rows, lists


def test_recording_read_back_has_the_entities_and_counts(scored_log, tmp_path):
    path, log = scored_log
    out = tmp_path / "t.rrd"
    result = timeline.write_timeline(path, log=log, out=out)
    assert out.exists() and not list(tmp_path.glob(".*tmp"))
    rows, lists = _read_back(out)
    frame, meta = score.read_scored(path)
    onsets = timeline.unsafe_onsets(frame, "wc-hj")
    assert onsets.height > 0 and result["onsets"] == onsets.height
    assert rows["/events/unsafe"] == onsets.height
    assert rows["/world/vehicles"] == 30 and lists["/world/vehicles"] == 12 * 30  # every vehicle, every frame
    unsafe_pairs = int(frame["unsafe_wc_hj"].sum())
    assert lists["/world/unsafe_pairs"] == unsafe_pairs
    for c in meta["concepts"]:
        assert rows[f"/scores/{c}/n_unsafe"] == 30 + 1  # every frame, plus the static series style
        in_grid_frames = frame.filter(pl.col(score.value_column(c)).is_not_null())["frame"].n_unique()
        assert rows[f"/scores/{c}/min_value"] == in_grid_frames + 1
    top = {e.split("/")[1] for e in rows if e.count("/") > 1}
    assert {"world", "scores", "events"} <= top


def test_recording_without_the_log_uses_ego_positions_and_decimates(scored_log, tmp_path):
    path, _ = scored_log
    out = tmp_path / "t.rrd"
    result = timeline.write_timeline(path, out=out, concept="brake", max_world_rows=100)
    assert result["stride"] > 1
    rows, lists = _read_back(out)
    assert rows["/world/vehicles"] == len(range(0, 30, result["stride"]))
    frame, _ = score.read_scored(path)
    assert rows["/events/unsafe"] == timeline.unsafe_onsets(frame, "brake").height
    assert rows["/scores/brake/n_unsafe"] == 31  # scores are never decimated


def test_unknown_concept_or_log_id_is_an_input_error(scored_log, tmp_path):
    from loganalytics.errors import InputError

    path, _ = scored_log
    with pytest.raises(InputError, match="was not scored under"):
        timeline.write_timeline(path, out=tmp_path / "t.rrd", concept="nope")
    with pytest.raises(InputError, match="has no log"):
        timeline.write_timeline(path, out=tmp_path / "t.rrd", log_id="nope")
    assert not (tmp_path / "t.rrd").exists()


def test_combining_row_group_reductions_equals_one_reduction():
    scored = _seq([(0, 1, 2, True), (0, 2, 1, False), (1, 1, 2, None), (1, 2, 1, True), (2, 1, 2, True)]).with_columns(
        pl.lit(0.0).alias("x_a"), pl.lit(0.0).alias("y_a"), pl.lit(1.0).alias("dx"), pl.lit(0.0).alias("dy"))
    whole = timeline.TimelineData.reduce(scored, ["wc-hj"], "wc-hj")
    parts = [timeline.TimelineData.reduce(scored.slice(a, b), ["wc-hj"], "wc-hj") for a, b in ((0, 3), (3, 2))]
    merged = timeline.TimelineData.combine(parts, ["wc-hj"])  # frame 1 is split between the parts
    assert merged.series.equals(whole.series)
    assert merged.unsafe.equals(whole.unsafe)
    assert merged.onsets("L").equals(timeline.unsafe_onsets(scored, "wc-hj"))
