"""Unsafe episodes: hand-built sequences, a brute-force reference on random data, onsets, responsibility windows."""

from __future__ import annotations

import itertools

import numpy as np
import polars as pl
import pytest

from loganalytics.events import EVENT_COLUMNS, events
from loganalytics.viz.timeline import unsafe_onsets


def _seq(rows, concept="wc_hj", **extra):
    """rows: (frame, ego, other, value) with value None for a state outside the grid."""
    f, e, o, v = zip(*rows, strict=True)
    value = pl.Series(list(v), dtype=pl.Float32)
    return pl.DataFrame({"log_id": "L", "frame": list(f), "t": [0.1 * x for x in f], "ego_id": list(e),
                         "other_id": list(o), f"value_{concept}": value, f"unsafe_{concept}": value < 0, **extra})


def test_gaps_two_pairs_reversed_pair_and_a_one_frame_episode():
    scored = _seq([
        (0, 1, 2, -0.5), (1, 1, 2, -0.9), (2, 1, 2, -0.2), (3, 1, 2, 0.4), (4, 1, 2, -0.1),  # two episodes of (1, 2)
        (1, 2, 1, -0.3), (2, 2, 1, 0.1),
        # the reversed pair: its own
        (0, 1, 3, -1.0), (2, 1, 3, -2.0), (3, 1, 3, None), (4, 1, 3, -0.7),                  # absent at 1, outside at 3
        (0, 3, 1, 0.5), (1, 3, 1, None), (2, 3, 1, 0.2),                                     # never unsafe
    ])
    ev = events(scored)
    assert ev.columns == list(EVENT_COLUMNS)
    got = {(r["ego_id"], r["other_id"], r["frame_start"], r["frame_end"], r["frames"])
           for r in ev.iter_rows(named=True)}
    assert got == {(1, 2, 0, 2, 3), (1, 2, 4, 4, 1), (2, 1, 1, 1, 1), (1, 3, 0, 0, 1), (1, 3, 2, 2, 1), (1, 3, 4, 4, 1)}
    first = ev.filter((pl.col("ego_id") == 1) & (pl.col("other_id") == 2)
                      & (pl.col("frame_start") == 0)).row(0, named=True)
    assert first["min_value"] == pytest.approx(-0.9)
    assert first["frame_min"] == 1 and first["t_min"] == pytest.approx(0.1)
    assert first["duration"] == pytest.approx(0.2) and first["episode_id"] == "L/wc-hj/1>2@0"
    one = ev.filter(pl.col("episode_id") == "L/wc-hj/1>2@4").row(0, named=True)
    assert one["duration"] == 0.0 and one["frames"] == 1
    assert ev["min_value"].to_list() == sorted(ev["min_value"].to_list())  # worst first
    assert ev["episode_id"].n_unique() == ev.height
    assert ev["lane_relation"].null_count() == ev.height  # the input had no lanes
    assert ev["contender_left_learned_set"].null_count() == ev.height  # nor responsibility flags


def test_a_log_sampled_every_fifth_frame_still_has_runs():
    ev = events(_seq([(10, 1, 2, -1.0), (15, 1, 2, -1.0), (20, 1, 2, 1.0), (25, 1, 2, -1.0)]))
    assert sorted(ev["frame_start"].to_list()) == [10, 25]
    assert ev.filter(pl.col("frame_start") == 10)["frame_end"].item() == 15


def test_lanes_at_the_minimum_and_ties_take_the_first_frame():
    scored = _seq([(0, 1, 2, -0.5), (1, 1, 2, -0.8), (2, 1, 2, -0.8)],
                  lane_relation=["same", "adjacent", "other"], ego_lane=[1, 1, 1], other_lane=[1, 2, 3])
    row = events(scored).row(0, named=True)
    assert (row["frame_min"], row["lane_relation"], row["other_lane"]) == (1, "adjacent", 2)
    ties = events(_seq([(f, 1, 2, -0.5) for f in range(2, 7)])).row(0, named=True)  # arg_min alone picked frame 3
    assert (ties["frame_min"], ties["t_min"]) == (2, pytest.approx(0.2))


def _brute_force(frame: pl.DataFrame, concept: str) -> set:
    """Episodes by walking each pair's rows in Python (independent of the polars run logic)."""
    s = concept.replace("-", "_")
    out = set()
    for log in frame["log_id"].unique().to_list():
        rows = frame.filter(pl.col("log_id") == log)
        order = sorted(set(rows["frame"].to_list()))
        nxt = dict(itertools.pairwise(order))
        unsafe = {(r["ego_id"], r["other_id"], r["frame"]): r[f"value_{s}"] for r in rows.iter_rows(named=True)
                  if r[f"unsafe_{s}"]}
        for e, o, f in unsafe:
            prev = [p for p, q in nxt.items() if q == f]
            if prev and (e, o, prev[0]) in unsafe:
                continue  # not an onset
            g, values = f, []
            while (e, o, g) in unsafe:
                values.append(unsafe[(e, o, g)])
                last, g = g, nxt.get(g)
            out.add((log, e, o, f, last, len(values), round(float(min(values)), 5)))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_logs_match_the_brute_force_and_the_timeline_onsets(seed):
    rng = np.random.default_rng(seed)
    n = 1500
    frame = pl.DataFrame({
        "log_id": rng.choice(["a", "b"], n), "frame": rng.integers(0, 60, n) * rng.choice([1, 2], n),
        "ego_id": rng.integers(1, 5, n), "other_id": rng.integers(1, 5, n),
        "value_wc_hj": pl.Series(np.where(rng.random(n) < 0.1, np.nan, rng.normal(0.3, 1.0, n)), dtype=pl.Float32),
        "value_brake": pl.Series(rng.normal(0.0, 1.0, n), dtype=pl.Float32),
    }).filter(pl.col("ego_id") != pl.col("other_id")).unique(["log_id", "frame", "ego_id", "other_id"])
    frame = frame.with_columns(pl.col("value_wc_hj").fill_nan(None), (pl.col("frame") * 0.1).alias("t"))
    frame = frame.with_columns(*((pl.col(f"value_{s}") < 0).alias(f"unsafe_{s}") for s in ("wc_hj", "brake")))
    ev = events(frame.sample(fraction=1.0, shuffle=True, seed=seed))  # row order must not matter
    for concept in ("wc-hj", "brake"):
        mine = ev.filter(pl.col("concept") == concept)
        got = {(r["log_id"], r["ego_id"], r["other_id"], r["frame_start"], r["frame_end"], r["frames"],
                round(r["min_value"], 5)) for r in mine.iter_rows(named=True)}
        assert got == _brute_force(frame, concept)
        assert mine.height == unsafe_onsets(frame, concept).height
        assert (mine["duration"] >= 0).all() and (mine["min_value"] < 0).all()
        assert (mine["t_start"] <= mine["t_min"]).all() and (mine["t_min"] <= mine["t_end"]).all()


def test_responsibility_flags_look_at_the_second_before_the_onset():
    # pair (1, 2): safe from frame 0 to 14, unsafe from 15; the contender flag is set at frame 3 (outside the
    # 1 s window, t in [0.5, 1.5)) and at frame 12 (inside); the ego flag only at frame 15 (the onset: excluded)
    frames = list(range(20))
    values = [1.0] * 15 + [-0.5] * 5
    contender = [f in (3, 12) for f in frames]
    ego = [f == 15 for f in frames]
    scored = _seq([(f, 1, 2, v) for f, v in zip(frames, values, strict=True)],
                  contender_outside_learned_set=contender, ego_outside_safe_set=ego)
    row = events(scored).row(0, named=True)
    assert row["t_start"] == pytest.approx(1.5)
    assert row["contender_left_learned_set"] is True and row["ego_left_safe_set"] is False
    assert row["lookback_states"] == 10  # frames 5..14
    outside = pl.col("contender_outside_learned_set")
    no_12 = scored.with_columns(pl.when(pl.col("frame") == 12).then(False).otherwise(outside)
                                .alias("contender_outside_learned_set"))
    assert events(no_12).row(0, named=True)["contender_left_learned_set"] is False
    # a pair that appears already unsafe has nothing to look back at: unknown, not "no"
    fresh = events(_seq([(0, 1, 2, -1.0)], contender_outside_learned_set=[True], ego_outside_safe_set=[True]))
    assert fresh.row(0, named=True)["contender_left_learned_set"] is None and fresh["lookback_states"].item() == 0


def test_min_ttc_and_oversize_are_carried_per_episode():
    scored = _seq([(0, 1, 2, -0.5), (1, 1, 2, -0.6), (2, 1, 2, 0.5)],
                  ttc=pl.Series([None, 1.2, 0.3], dtype=pl.Float64), oversize=[False, True, False])
    row = events(scored).row(0, named=True)
    assert row["min_ttc"] == pytest.approx(1.2) and row["oversize"] is True  # frame 2 is not in the episode


def test_lazy_input_empty_input_and_a_missing_concept():
    scored = _seq([(0, 1, 2, -0.5)])
    assert events(scored.lazy()).equals(events(scored))
    assert events(scored.head(0)).height == 0
    assert events(scored, concepts=[]).columns == list(EVENT_COLUMNS)
    with pytest.raises(ValueError, match="no column 'value_brake'"):
        events(scored, concepts=["brake"])


def test_counts_beside_the_shares():
    from loganalytics.events import COUNT_COLUMNS, counts

    scored = _seq([(0, 1, 2, -0.5), (1, 1, 2, -0.6), (2, 1, 2, 0.5), (3, 1, 2, -0.2), (0, 2, 1, None)],
                  oversize=[True, True, False, False, False],
                  contender_outside_learned_set=[False, False, True, False, False],
                  ego_outside_safe_set=[False, False, False, False, False])
    got = counts(scored, events(scored), ["wc-hj"]).row(0, named=True)
    assert list(got) == list(COUNT_COLUMNS)
    assert (got["pair_states"], got["unsafe"], got["unsafe_oversize"]) == (4, 3, 2)
    # episodes at frames 0-1 (oversize; nothing before it: unknown) and 3 (frame 2's contender flag is in its window)
    assert (got["episodes"], got["episodes_oversize"], got["contender_left_learned_set"], got["ego_left_safe_set"],
            got["responsibility_unknown"]) == (2, 1, 1, 0, 1)
    bare = counts(_seq([(0, 1, 2, -0.5)]), events(_seq([(0, 1, 2, -0.5)])), ["wc-hj"]).row(0, named=True)
    assert bare["unsafe_oversize"] is None and bare["episodes_oversize"] is None
