"""Rerun timelines: unsafe onsets on a hand-made sequence, and a recording read back with RrdReader."""

from __future__ import annotations

import collections

import numpy as np
import polars as pl
import pytest

from _score_fixtures import agent_frame, frame_file, tables_dir
from loganalytics import score
from loganalytics.viz import timeline


def _seq(rows):
    """rows: (frame, ego, other, unsafe) with unsafe True/False/None (None: outside the grid)."""
    f, e, o, u = zip(*rows, strict=True)
    return pl.DataFrame({"log_id": "L", "frame": list(f), "t": [0.1 * x for x in f], "ego_id": list(e),
                         "other_id": list(o), "unsafe_wc_hj": pl.Series(list(u), dtype=pl.Boolean),
                         "value_wc_hj": pl.Series([-1.0 if x else (None if x is None else 1.0) for x in u],
                                                  dtype=pl.Float32)})


def test_onsets_on_a_hand_made_sequence():
    scored = _seq([
        (0, 1, 2, True), (1, 1, 2, True), (2, 1, 2, True), (3, 1, 2, False), (4, 1, 2, True),  # onsets 0, 4
        (1, 2, 1, True), (2, 2, 1, False),                                                    # onset 1 (order matters)
        (0, 1, 3, True), (2, 1, 3, True), (3, 1, 3, None), (4, 1, 3, True),
        # absent at 1, outside at 3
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
    onsets = timeline.unsafe_onsets(frame, "wc-hj")  # the episodes' onsets, by independent code
    assert onsets.height > 0 and result["onsets"] == onsets.height
    assert rows["/events/unsafe"] == onsets.height
    assert rows["/world/vehicles"] == 30 and lists["/world/vehicles"] == 12 * 30  # every vehicle, every frame
    unsafe_pairs = int(frame["unsafe_wc_hj"].sum())
    assert lists["/world/unsafe_pairs"] == unsafe_pairs
    assert rows["/world/unsafe_region"] == 30 and result["region_frames"] == frame.filter(
        pl.col("unsafe_wc_hj"))["frame"].n_unique()
    for c in meta["concepts"]:
        # every frame (min V is NaN where no pair is in the grid: a break in the line), plus the static style
        assert rows[f"/scores/n_unsafe/{c}"] == 30 + 1
        assert rows[f"/scores/min_value/{c}"] == 30 + 1
    assert {"/world/road/lane_lines", "/world/road/edges", "/legend", "/about"} <= set(rows)
    top = {e.split("/")[1] for e in rows if e.count("/") > 1}
    assert {"world", "scores", "events"} <= top


def test_episode_entries_carry_the_event_ids(scored_log, tmp_path):
    from rerun.chunk import RrdReader

    from loganalytics.events import events

    path, log = scored_log
    out = tmp_path / "t.rrd"
    timeline.write_timeline(path, log=log, out=out)
    texts = []
    for chunk in RrdReader(out).stream().to_chunks():
        if str(chunk.entity_path) == "/events/unsafe":
            texts += [t[0] for t in chunk.to_record_batch().column("TextLog:text").to_pylist()]
    frame, _ = score.read_scored(path)
    ids = events(frame, ["wc-hj"])["episode_id"].to_list()
    assert sorted(t.rsplit("; episode ", 1)[1] for t in texts) == sorted(ids)


def _content(path):
    """Every chunk of the recording store, decoded: entity, chunk id, and the record batch (row ids included)."""
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        fields = [(f.name, sorted((f.metadata or {}).items())) for f in batch.schema]
        out.append((str(chunk.entity_path), chunk.id, fields, batch.to_pydict()))
    return out


def _blueprint(path):
    """The blueprint store's contents without its row ids and log times (the SDK writes the blueprint stream
    itself, with its own ids and wall-clock ``log_time``)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.blueprints()
    out = []
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        # dropped before converting: without pandas, pyarrow cannot turn a nanosecond log_time into Python
        keep = [name for name in batch.schema.names if name not in ("rerun.controls.RowId", "log_time")]
        out.append((str(chunk.entity_path), batch.select(keep).to_pydict()))
    return sorted(out, key=repr)


def test_the_same_inputs_give_the_same_recording(scored_log, tmp_path):
    path, log = scored_log
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    timeline.write_timeline(path, log=log, out=a)
    timeline.write_timeline(path, log=log, out=b)
    assert _content(a) == _content(b)  # chunk ids, row ids, data, metadata: all reproducible
    assert _blueprint(a) == _blueprint(b)  # view ids and layout reproducible


def test_recording_without_the_log_uses_ego_positions_and_decimates(scored_log, tmp_path):
    path, _ = scored_log
    out = tmp_path / "t.rrd"
    result = timeline.write_timeline(path, out=out, concept="brake", max_world_rows=100)
    assert result["stride"] > 1
    rows, _ = _read_back(out)
    assert rows["/world/vehicles"] == len(range(0, 30, result["stride"]))
    frame, _ = score.read_scored(path)
    assert rows["/events/unsafe"] == timeline.unsafe_onsets(frame, "brake").height
    assert rows["/scores/n_unsafe/brake"] == 31  # scores are never decimated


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
    assert merged.vehicles.sort("frame", "agent_id").equals(whole.vehicles.sort("frame", "agent_id"))
    assert merged.onsets("L").equals(timeline.unsafe_onsets(scored, "wc-hj"))
    assert merged.episodes("L", "wc-hj").height == merged.onsets("L").height


def test_value_colour_scale():
    rgba = timeline.value_rgba([-5.0, 0.0, 1.0, 100.0, float("nan")])
    assert rgba[0].tolist() == [128, 0, 38, 255] and rgba[1].tolist() == [227, 26, 28, 255]
    assert rgba[3].tolist() == [66, 146, 198, 255] and rgba[4].tolist() == list(timeline.NO_VALUE_RGBA)
    assert rgba.dtype == "uint8"


def test_zero_contour_of_a_circle():
    from loganalytics.viz.contour import zero_segments

    xs, ys = np.linspace(-3, 3, 61), np.linspace(-2.5, 2.5, 51)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    radius = np.sqrt(3.9)  # passes through no grid node (a node at exactly 0 is a degenerate cell)
    seg = zero_segments(X ** 2 + Y ** 2 - radius ** 2, xs, ys)
    r = np.hypot(seg[..., 0], seg[..., 1])
    assert np.abs(r - radius).max() < 0.01  # linear interpolation of a quadratic on a 0.1 grid
    assert abs(np.hypot(*(seg[:, 1] - seg[:, 0]).T).sum() - 2 * np.pi * radius) < 0.01  # its length
    ends = np.round(seg.reshape(-1, 2), 9)
    _, counts = np.unique(ends, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every endpoint is shared by two segments
    nan = X ** 2 + Y ** 2 - radius ** 2
    nan[:30] = np.nan  # a table's outside: no segments there
    assert (zero_segments(nan, xs, ys)[..., 0] >= xs[29]).all()


def test_saddle_cells_follow_the_centre():
    from loganalytics.viz.contour import zero_segments

    # corners v00 < 0, v11 < 0 and v10, v01 > 0: the centre decides whether the negative corners connect
    joined = zero_segments(np.array([[-1.0, 0.5], [0.5, -1.0]]), np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    apart = zero_segments(np.array([[-0.2, 1.0], [1.0, -0.2]]), np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    assert len(joined) == len(apart) == 2

    def corner_cut(seg, x, y):
        return np.all(np.abs(seg.mean(axis=0) - [x, y]) < 0.5)

    assert any(corner_cut(s, 1, 0) for s in joined) and any(corner_cut(s, 0, 1) for s in joined)
    assert any(corner_cut(s, 0, 0) for s in apart) and any(corner_cut(s, 1, 1) for s in apart)


def test_road_layout_from_lane_centres():
    from loganalytics.io.sites import adjacent_pairs
    from loganalytics.viz.road import road_layout

    rng = np.random.default_rng(0)
    lanes = rng.integers(1, 4, 600)
    agents = pl.DataFrame({"x": rng.uniform(0, 300, 600), "y": -3.66 * (lanes - 0.5) + rng.normal(0, 0.2, 600),
                           "lane": lanes})
    road = road_layout(agents, adjacent_pairs("i-80"))
    assert sorted(road.centres) == [1, 2, 3]
    np.testing.assert_allclose(road.lane_lines, [-3.66, -7.32], atol=0.1)
    np.testing.assert_allclose(road.edges, [0.0, -10.98], atol=0.15)
    assert road.strips("edges").shape == (2, 2, 2)
    assert road_layout(agents.with_columns(pl.lit(None, dtype=pl.Int64).alias("lane"))) is None


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} spell them) listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.append(address)
    return found


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc/net/tcp")
def test_serve_listens_on_loopback_only_and_cleans_up(scored_log, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    path, log = scored_log
    grpc, web = _free_port(), _free_port()
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "loganalytics", "timeline", str(path), "--log", str(log), "--serve",
                             "--grpc-port", str(grpc), "--web-port", str(web)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (_listening(grpc) and _listening(web)):
            time.sleep(0.2)
        assert _listening(grpc) == ["0100007F"] and _listening(web) == ["0100007F"]  # 127.0.0.1, nothing else
        assert list(tmp_path.glob("loganalytics-timeline-*/timeline.rrd"))
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "127.0.0.1" in err and "Traceback" not in err
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (_listening(grpc) or _listening(web)):
        time.sleep(0.2)
    assert not _listening(grpc) and not _listening(web)  # the server did not outlive the command
    assert not list(tmp_path.glob("loganalytics-timeline-*"))  # nor did its temporary recording


def test_bind_must_be_an_address(scored_log, capsys):
    from loganalytics.cli import main

    path, log = scored_log
    assert main(["timeline", str(path), "--serve", "--bind", "everywhere"]) == 2
    assert "--bind needs an IP address" in capsys.readouterr().err
