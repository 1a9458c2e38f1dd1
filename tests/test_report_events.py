"""The report's episode, measure and count files on a real I-80 excerpt, checked against plain computations
over the scored file, and the responsibility columns on constructed logs whose answer is known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from loganalytics import events, report, score

ROOT = Path(__file__).resolve().parents[1]
I80 = ROOT / "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


@pytest.fixture(scope="module")
def i80_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("i80rep")
    score.write_scored([I80], root / "s.parquet")
    report.write_report(root / "s.parquet", root / "rep")
    rows, meta = score.read_scored(root / "s.parquet")
    return rows, meta, root / "rep"


def _onsets(rows: pl.DataFrame, concept: str) -> list[tuple]:
    """Unsafe onsets by a plain loop: a pair unsafe at a frame where it was not unsafe at the log's previous frame."""
    frames = {}
    for lid, f in rows.select("log_id", "frame").unique().sort("log_id", "frame").iter_rows():
        frames.setdefault(lid, []).append(f)
    prev = {lid: dict(zip(fs[1:], fs[:-1], strict=True)) for lid, fs in frames.items()}
    unsafe = {(r[0], r[1], r[2], r[3]) for r in rows.filter(pl.col(score.unsafe_column(concept)).fill_null(False))
              .select("log_id", "ego_id", "other_id", "frame").iter_rows()}
    return sorted(k for k in unsafe if (k[0], k[1], k[2], prev[k[0]].get(k[3])) not in unsafe)


def test_events_csv_has_one_row_per_unsafe_onset_and_well_formed_episodes(i80_report):
    rows, meta, out = i80_report
    ev = pl.read_csv(out / "events.csv")
    assert ev.columns == list(events.EVENT_COLUMNS)
    for c in meta["concepts"]:
        onsets = _onsets(rows, c)
        mine = ev.filter(pl.col("concept") == c)
        assert mine.height == len(onsets), c
        assert sorted(mine.select("log_id", "ego_id", "other_id", "frame_start").iter_rows()) == onsets
    assert ev.height > 10 and (ev["duration"] >= 0).all() and (ev["min_value"] < 0).all()
    assert (ev["frames"] >= 1).all() and (ev["t_end"] >= ev["t_start"]).all()


def test_measure_percentiles_ttc_share_and_counts_equal_plain_computations(i80_report):
    rows, meta, out = i80_report
    pct = pl.read_csv(out / "percentiles.csv")
    for m in ("ttc", "thw", "drac"):
        v = rows[m].drop_nulls().cast(pl.Float64).to_numpy()
        got = pct.filter(pl.col("concept") == m).row(0, named=True)
        assert got["n"] == v.size > 1000
        want = np.percentile(v, [0, 5, 50, 95, 100])
        np.testing.assert_allclose([got[k] for k in ("p0", "p5", "p50", "p95", "p100")], want, rtol=1e-5,
                                   atol=1e-6)  # the CSV keeps 6 decimals
    ev = pl.read_csv(out / "events.csv")
    share = pl.read_csv(out / "ttc_share.csv")
    counts = pl.read_csv(out / "counts.csv")
    assert share["concept"].to_list() == counts["concept"].to_list() == meta["concepts"]
    for c in meta["concepts"]:
        mine = ev.filter(pl.col("concept") == c)
        s = share.filter(pl.col("concept") == c).row(0, named=True)
        below = int((mine["min_ttc"] < 1.5).sum())
        assert s["episodes"] == mine.height and s["below"] == below
        if mine.height:
            assert s["share_below"] == pytest.approx(below / mine.height, abs=1e-6)
        else:
            assert s["share_below"] is None
        k = counts.filter(pl.col("concept") == c).row(0, named=True)
        unsafe = rows[score.unsafe_column(c)].fill_null(False)
        assert k["pair_states"] == rows[score.value_column(c)].is_not_null().sum()
        assert k["unsafe"] == unsafe.sum() and k["unsafe_oversize"] == (unsafe & rows["oversize"]).sum()
        assert k["oversize"] == (rows["oversize"] & rows[score.value_column(c)].is_not_null()).sum() > 0
        assert k["episodes"] == mine.height and k["episodes_oversize"] == mine["oversize"].sum()
    assert share.filter(pl.col("concept") == "brake")["below"][0] > 0  # the comparison covered real TTCs


def test_report_of_a_file_and_of_its_frame_agree_on_the_responsibility_columns(i80_report, tmp_path):
    """The file path reads the lookback states row group by row group; the frame path computes them at once."""
    from loganalytics import load_tables

    rows, meta, out = i80_report
    ev = pl.read_csv(out / "events.csv", schema_overrides=events.EVENT_SCHEMA)
    again = events.events(rows, meta["concepts"], tables=load_tables())
    assert ev.select(events.EVENT_COLUMNS[:5], "contender_left_learned_set", "ego_left_safe_set", "lookback_states") \
        .equals(again.select(events.EVENT_COLUMNS[:5], "contender_left_learned_set", "ego_left_safe_set",
                             "lookback_states"))
    assert again["lookback_states"].sum() > 50 and again["ego_left_safe_set"].is_not_null().sum() > 5


# -- constructed logs: scored, then the report, through the public functions -----------------------------
def _car_following_log(ego_accel, contender_accel, *, v_ego, v_contender, gap, seconds=4.0):
    """Ego (id 1) ahead, contender (id 2) behind by ``gap`` m centre to centre, same lane, 10 Hz, exact kinematics."""
    t = np.arange(int(seconds * 10)) * 0.1
    rows = []
    for agent, x0, v0, acc in ((1, gap, v_ego, ego_accel), (2, 0.0, v_contender, contender_accel)):
        stop = (v0 / -acc) if acc < 0 else np.inf
        tt = np.minimum(t, stop)
        rows.append(pl.DataFrame({"log_id": "case", "agent_id": agent, "frame": np.arange(t.size), "t": t,
                                  "x": x0 + v0 * tt + 0.5 * acc * tt ** 2, "y": 0.0, "heading": 0.0,
                                  "speed": np.maximum(v0 + acc * t, 0.0), "accel": np.where(t < stop, acc, 0.0),
                                  "steer": 0.0, "lane": 1, "length": 4.5, "width": 1.8}))
    return pl.concat(rows)


def _report_episodes(tmp_path, agents) -> pl.DataFrame:
    """Score the log into a file with the shipped tables, write the report, read events.csv: ego 1's HOCBF-HJ
    episodes."""
    from _score_fixtures import frame_file

    log = frame_file(tmp_path / "log.parquet", agents)
    score.write_scored([log], tmp_path / "s.parquet")
    report.write_report(tmp_path / "s.parquet", tmp_path / "rep")
    ev = pl.read_csv(tmp_path / "rep" / "events.csv", schema_overrides=events.EVENT_SCHEMA)
    return ev.filter((pl.col("concept") == "hocbf-hj") & (pl.col("ego_id") == 1))


def test_an_ego_that_brakes_hard_in_front_of_a_follower_left_the_safe_set(tmp_path):
    ev = _report_episodes(tmp_path, _car_following_log(-6.0, 0.0, v_ego=15.0, v_contender=15.0, gap=15.0))
    assert ev.height == 1
    row = ev.row(0, named=True)
    # the second before the onset (10 states at 10 Hz), or every state before it if the log starts later
    assert row["lookback_states"] == min(10, row["frame_start"]) > 0
    assert row["ego_left_safe_set"] is True and row["contender_left_learned_set"] is False


def test_a_follower_that_accelerates_into_a_cruising_ego_left_the_learned_set(tmp_path):
    # 5.5 m/s^2 is beyond the contender box's 4 m/s^2 by more than the 0.5 m/s^2 tolerance
    ev = _report_episodes(tmp_path, _car_following_log(0.0, 5.5, v_ego=12.0, v_contender=16.0, gap=18.0))
    assert ev.height == 1 and ev.row(0, named=True)["contender_left_learned_set"] is True
    # (the cruising ego is flagged too: near the boundary only full acceleration away keeps V from falling,
    # so the two flags are not exclusive; docs/events.md, "limits")
    # the same follower at 3 m/s^2 stays inside the learned set (the ego's best reply could make up for it)
    (tmp_path / "b").mkdir()
    ev = _report_episodes(tmp_path / "b", _car_following_log(0.0, 3.0, v_ego=12.0, v_contender=16.0, gap=18.0))
    assert ev.row(0, named=True)["contender_left_learned_set"] is False
