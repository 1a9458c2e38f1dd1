"""Pair extraction against a brute-force Python reference."""

from __future__ import annotations

import itertools

import numpy as np
import polars as pl
import pytest

from loganalytics.pairs import PAIR_COLUMNS, extract_pairs, iter_pairs


def random_frame(seed: int, n_frames: int = 6, n_agents: int = 25) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for log in ("a", "b"):
        for fr in range(n_frames):
            present = rng.choice(n_agents, size=rng.integers(0, n_agents), replace=False)
            for ag in present:
                lane = None if rng.random() < 0.1 else int(rng.integers(1, 5))
                rows.append({"log_id": log, "agent_id": int(ag), "frame": fr, "t": fr * 0.1,
                             "x": float(rng.uniform(0, 60)), "y": float(rng.uniform(-12, 0)),
                             "heading": float(rng.normal(0, 0.05)), "speed": float(rng.uniform(0, 30)),
                             "accel": 0.0, "steer": 0.0, "lane": lane, "length": 4.5, "width": 1.8})
    return pl.DataFrame(rows, schema_overrides={"lane": pl.Int64}).sort("log_id", "agent_id", "frame")


def brute_force(frame: pl.DataFrame, window) -> set:
    (a, b), (c, d) = window
    out = set()
    rows = frame.rows(named=True)
    by = {}
    for r in rows:
        by.setdefault((r["log_id"], r["frame"]), []).append(r)
    for (log, fr), group in by.items():
        for A, B in itertools.permutations(group, 2):
            dx, dy = B["x"] - A["x"], B["y"] - A["y"]
            if a <= dx <= b and c <= dy <= d:
                if A["lane"] is None or B["lane"] is None:
                    rel = None
                elif A["lane"] == B["lane"]:
                    rel = "same"
                else:
                    rel = "adjacent" if abs(A["lane"] - B["lane"]) == 1 else "other"
                out.add((log, fr, A["agent_id"], B["agent_id"], round(dx, 9), round(dy, 9), A["heading"], A["speed"],
                         B["heading"], B["speed"], rel, A["x"], A["y"]))
    return out


def as_set(pairs: pl.DataFrame) -> set:
    return {(r["log_id"], r["frame"], r["ego_id"], r["other_id"], round(r["dx"], 9), round(r["dy"], 9), r["theta_a"],
             r["v_a"], r["theta_b"], r["v_b"], r["lane_relation"], r["x_a"], r["y_a"])
             for r in pairs.iter_rows(named=True)}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("chunk", [7, 10_000_000])
def test_matches_brute_force(seed, chunk):
    frame = random_frame(seed)
    window = ((-20.0, 15.0), (-4.0, 8.0))
    got = extract_pairs(frame, window, chunk_pairs=chunk)
    assert got.columns == list(PAIR_COLUMNS)
    assert as_set(got) == brute_force(frame, window)
    assert got.height == len(as_set(got))
    assert got.equals(got.sort("log_id", "frame", "ego_id", "other_id"))
    assert (got["ego_id"] != got["other_id"]).all()


def test_chunks_bound_the_candidates():
    frame = random_frame(3, n_frames=3, n_agents=40)
    chunks = list(iter_pairs(frame, ((-100, 100), (-100, 100)), chunk_pairs=50))
    assert len(chunks) > 3
    assert pl.concat(chunks).height == len(brute_force(frame, ((-100, 100), (-100, 100))))


def test_site_adjacency():
    frame = random_frame(4).with_columns(pl.lit("l").alias("log_id"))
    frame = frame.unique(["log_id", "agent_id", "frame"]).sort("log_id", "agent_id", "frame")
    frame = frame.with_columns(pl.when(pl.col("agent_id") % 3 == 0).then(8).otherwise(6).alias("lane"))
    p = extract_pairs(frame, ((-50, 50), (-50, 50)), adjacency="us-101")
    six_eight = p.filter((pl.col("ego_lane") == 6) & (pl.col("other_lane") == 8))
    assert six_eight.height and (six_eight["lane_relation"] == "adjacent").all()  # off-ramp joins the auxiliary lane
    generic = extract_pairs(frame, ((-50, 50), (-50, 50)))
    assert (generic.filter((pl.col("ego_lane") == 6) & (pl.col("other_lane") == 8))["lane_relation"] == "other").all()


def test_empty_and_default_window():
    frame = random_frame(5).head(0)
    assert extract_pairs(frame).height == 0 and extract_pairs(frame).columns == list(PAIR_COLUMNS)
    with pytest.raises(ValueError):
        extract_pairs(random_frame(5), ((1, 0), (0, 1)))


def test_dense_frame_is_chunked():
    """800 vehicles in one frame, all within the window: 639,200 pairs in bounded chunks."""
    n = 800
    rng = np.random.default_rng(7)
    frame = pl.DataFrame({"log_id": ["jam"] * n, "agent_id": np.arange(n), "frame": np.zeros(n, int), "t": np.zeros(n),
                          "x": rng.uniform(0, 10, n), "y": rng.uniform(-4, 0, n), "heading": np.zeros(n),
                          "speed": np.zeros(n), "accel": np.zeros(n), "steer": np.zeros(n),
                          "lane": rng.integers(1, 3, n), "length": np.full(n, 4.5), "width": np.full(n, 1.8)})
    sizes = [c.height for c in iter_pairs(frame, ((-20, 20), (-8, 8)), chunk_pairs=50_000)]
    assert len(sizes) >= 12 and sum(sizes) == n * (n - 1)
    assert max(sizes) <= 50_000 + n  # a chunk ends at the first ego row past the budget


@pytest.mark.parametrize("seed", [0, 1])
def test_nan_positions_make_no_pairs_and_do_not_stop_the_band(seed):
    """A NaN x or y (a gap the importer could not fill) pairs with nobody; the rows around it still pair."""
    frame = random_frame(seed)
    rng = np.random.default_rng(seed)
    nan_x, nan_y = rng.random(frame.height) < 0.15, rng.random(frame.height) < 0.1
    frame = frame.with_columns(pl.when(pl.Series(nan_x)).then(float("nan")).otherwise(pl.col("x")).alias("x"),
                               pl.when(pl.Series(nan_y)).then(float("nan")).otherwise(pl.col("y")).alias("y"))
    window = ((-20.0, 15.0), (-4.0, 8.0))
    got = extract_pairs(frame, window, chunk_pairs=13)
    assert got.height > 0 and as_set(got) == brute_force(frame, window)
