"""Degenerate but valid inputs, each with its documented outcome (docs/reliability.md).

- thousands of vehicles in one frame: every in-window pair is scored (checked against a brute
  force count); the chunk planner gives such a frame a chunk of its own, and a frame whose
  x-band pair bound (checked against a brute force) exceeds the part size has its egos scored in
  parts of bounded size, every pair once (peak memory: tests/test_reliability_memory.py);
- stopped traffic (speed 0 everywhere): imports and scores; values finite, inside the grid;
- single-frame vehicles: kept, counted in the import metadata and warned about, scored;
- states outside every table's grid: value and unsafe null, inside false, rows kept;
- NaN/inf fields: the importers refuse them with one error line; at the scorer API a NaN state is
  "not inside" (value null), never a number.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from fuzz import corpus
from loganalytics import score
from loganalytics.errors import InputError


@pytest.fixture(scope="module")
def tables():
    return {"wc-hj": corpus.value_table("wc-hj", 0.0, 0), "brake": corpus.value_table("brake", 0.4, 1)}


def agents(x, y, speed, frame=0, log_id="deg", heading=0.0) -> pl.DataFrame:
    n = len(x)
    return pl.DataFrame({
        "log_id": log_id, "agent_id": np.arange(1, n + 1, dtype=np.int64), "frame": np.full(n, frame, np.int64),
        "t": 0.0, "x": np.asarray(x, float), "y": np.asarray(y, float), "heading": np.full(n, heading, float),
        "speed": np.broadcast_to(np.asarray(speed, float), n).copy(), "accel": 0.0, "steer": 0.0,
        "lane": (np.round(-np.asarray(y) / 3.7).astype(np.int64) + 1), "length": 4.5, "width": 1.8,
    })


def brute_force_pairs(frame: pl.DataFrame, window) -> int:
    (dx_lo, dx_hi), (dy_lo, dy_hi) = window
    x, y = frame["x"].to_numpy(), frame["y"].to_numpy()
    dx, dy = x[None, :] - x[:, None], y[None, :] - y[:, None]
    ok = (dx >= dx_lo) & (dx <= dx_hi) & (dy >= dy_lo) & (dy <= dy_hi)
    np.fill_diagonal(ok, False)
    return int(ok.sum())


def test_thousands_of_vehicles_in_one_frame(tables):
    """3,000 vehicles on six lanes of a 2.4 km jam, one frame: every in-window pair, no blow-up."""
    rng = np.random.default_rng(0)
    n = 3000
    lane = rng.integers(0, 6, n)
    frame = agents(rng.uniform(0, 2400, n), -3.7 * lane + rng.normal(0, 0.3, n), rng.uniform(0, 5, n))
    scored = score.score_frame(frame, tables)
    window = score.pair_window(tables)
    assert scored.height == brute_force_pairs(frame, window) > 10 * n
    assert scored["inside_wc_hj"].all()
    # the frame's candidates (n (n-1) ~ 9e6) exceed a small budget: it gets a chunk of its own
    two = pl.concat([frame, frame.with_columns(pl.lit(1, pl.Int64).alias("frame"), pl.lit(0.1).alias("t"))])
    plan = score.plan_chunks(score.order_for_chunks(two), chunk_frames=600, max_candidates=1_000_000)
    assert [(c.first_frame, c.last_frame) for c in plan] == [(0, 0), (1, 1)]


def test_frame_pair_bounds_are_the_brute_force_dx_band_counts():
    """The planner's bound per frame: ordered pairs i != j with both x finite and dx_lo <= x_j - x_i <= dx_hi
    (ties, NaN positions, a window not containing 0), counted here the slow way."""
    from loganalytics.score.chunks import frame_pair_bounds

    rng = np.random.default_rng(7)
    frames = []
    for f, n in enumerate([0, 1, 2, 7, 40, 300]):
        x = np.round(rng.uniform(0, 120, n), 1)  # rounding makes ties
        x[rng.random(n) < 0.1] = np.nan
        frames.append(agents(x, rng.uniform(-8, 8, n), 10.0, frame=f) if n else None)
    frame = score.order_for_chunks(pl.concat([f for f in frames if f is not None]))
    for window in (((-20.0, 20.0), (-8.0, 8.0)), ((-5.0, 12.5), (-1.0, 1.0)), ((2.0, 30.0), (-8.0, 8.0))):
        (lo, hi), _ = window
        want = []
        for _, rows in frame.group_by("frame", maintain_order=True):
            x = rows["x"].to_numpy()
            d = x[None, :] - x[:, None]
            ok = (d >= lo) & (d <= hi) & np.isfinite(d)
            np.fill_diagonal(ok, False)
            want.append(int(ok.sum()))
        got = frame_pair_bounds(frame, window)
        assert got.tolist() == want
        in_window = [brute_force_pairs(rows.filter(pl.col("x").is_not_nan()), window)
                     for _, rows in frame.group_by("frame", maintain_order=True)]
        assert all(g >= w for g, w in zip(got, in_window, strict=True)) and sum(in_window) > 0  # an upper bound
    n = frame.group_by("frame", maintain_order=True).agg(pl.len())["len"].to_numpy()
    assert frame_pair_bounds(frame, None).tolist() == (n * (n - 1)).tolist()


def test_a_dense_frame_is_scored_in_bounded_parts_with_every_pair_once(tables):
    """100 vehicles at one spot (9,900 pairs), parts of at most 500: cut between egos, nothing lost or doubled,
    the same rows (and per-ego minima) as scoring the frame whole."""
    from loganalytics.score.chunks import dense_frames, frame_pair_bounds
    from loganalytics.score.run import score_parts

    frame = score.order_for_chunks(pl.concat([agents(np.full(100, 50.0), np.zeros(100), 10.0),
                                              agents([0.0, 8.0], [0.0, 0.0], 10.0, frame=1)]))
    window = score.pair_window(tables)
    bounds = frame_pair_bounds(frame, window)
    assert bounds.tolist() == [9900, 2]
    assert dense_frames(frame, bounds, 500) == {"count": 1, "max_pairs": 500,
                                                "examples": [{"log_id": "deg", "frame": 0, "pair_bound": 9900}]}
    plan = score.plan_chunks(frame, window=window, max_pairs=500)  # beyond its first frame a chunk stays < 500
    assert [(c.first_frame, c.last_frame, c.pair_bound) for c in plan] == [(0, 1, 9902)]
    parts = [p for c in plan for p in score_parts(score.chunk_rows(frame, c), tables, window, max_pairs=500)]
    assert len(parts) == 21 and max(p.height for p in parts) <= 500  # 20 parts of 5 egos, and frame 1
    whole = score.score_chunk(frame, tables, window)
    assert whole.height == 9900 + 2 and pl.concat(parts).equals(whole)
    assert all(p["ego_id"].n_unique() * 99 == p.height for p in parts[:-1])  # whole egos only
    assert pl.concat([score.ego_safety(p) for p in parts]).equals(score.ego_safety(whole))


def test_dense_frame_all_pairs_in_window(tables):
    """400 vehicles packed inside one window: all 400*399 ordered pairs are scored."""
    rng = np.random.default_rng(1)
    frame = agents(rng.uniform(-9, 9, 400), rng.uniform(-3.5, 3.5, 400), 10.0)
    assert score.score_frame(frame, tables).height == 400 * 399


def test_stopped_traffic(tmp_path, tables):
    """Speed 0 everywhere, through the raw NGSIM importer (heading from smoothed positions)."""
    from loganalytics import io
    from loganalytics.io.ngsim_raw import frame_to_raw, write_raw

    frames = [agents([0.0, 8.0, 16.0, 6.0], [0.0, 0.0, 0.0, -3.7], 0.0, frame=f)
              .with_columns(pl.lit(f * 0.1).alias("t"))
              for f in range(1, 31)]
    raw = write_raw(frame_to_raw(pl.concat(frames)), tmp_path / "trajectories-stopped.txt")
    with _no_error():
        log = io.import_log(raw)
    assert (log.frame["speed"] == 0).all() and log.frame["heading"].is_finite().all()
    scored = score.score_frame(log.frame, tables)
    assert scored.height == 30 * 4 * 3  # all four within 16 m x 3.7 m of each other: every ordered pair
    assert scored["inside_wc_hj"].all() and scored["value_wc_hj"].is_not_null().all()


class _no_error:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore")

    def __exit__(self, *exc):
        self._w.__exit__(*exc)
        return False


def test_single_frame_vehicles_are_kept_counted_and_scored(tmp_path, tables):
    from loganalytics import io
    from loganalytics.io.ngsim_raw import frame_to_raw, write_raw

    frames = [agents([0.0, 10.0], [0.0, 0.0], 10.0, frame=f).with_columns(pl.lit(f * 0.1).alias("t"),
                                                                           pl.col("x") + f) for f in range(1, 21)]
    lone = agents([5.0], [-3.7], 10.0, frame=10).with_columns(pl.lit(3, pl.Int64).alias("agent_id"),
                                                          pl.lit(1.0).alias("t"))
    raw = write_raw(frame_to_raw(pl.concat([*frames, lone])), tmp_path / "trajectories-single.txt")
    log = io.import_log(raw)
    assert log.meta["warnings"]["single_frame_vehicles"] == 1
    assert any("single frame" in w for w in log.warnings)
    assert 3 in log.frame["agent_id"].to_list()
    scored = score.score_frame(log.frame, tables)
    assert ((scored["ego_id"] == 3) | (scored["other_id"] == 3)).sum() == 4  # with vehicles 1 and 2, both ways


def test_states_outside_every_grid_are_flagged_not_dropped(tables):
    """Speeds above the grids' 30 m/s and headings beyond +-0.5 rad: null value, inside false (table concepts);
    Brake and Constant are scored by their closed forms, exact there too."""
    frame = agents([0.0, 6.0, 12.0], [0.0, 0.0, 0.0], [35.0, 10.0, 10.0])
    frame = frame.with_columns(pl.when(pl.col("agent_id") == 3).then(0.9).otherwise(0.0).alias("heading"))
    scored = score.score_frame(frame, tables)
    assert scored.height == 6
    touched = (scored["ego_id"] != 2) | (scored["other_id"] != 2)  # every pair involves vehicle 1 or 3
    assert touched.all()
    assert not scored["inside_wc_hj"].any()
    assert scored["value_wc_hj"].is_null().all() and scored["unsafe_wc_hj"].is_null().all()
    from loganalytics.reach.closed_form import closed_form_value

    assert scored["inside_brake"].all() and scored["value_brake"].null_count() == 0
    np.testing.assert_allclose(scored["value_brake"].to_numpy(),
                               closed_form_value("brake", scored.select(score.STATE_COLUMNS).to_numpy()), atol=1e-5)


def test_nan_and_inf_fields(tmp_path, tables, capfd):
    from loganalytics import io
    from loganalytics.cli import main

    frame = agents([0.0, 6.0], [0.0, 0.0], 10.0)
    for bad in (float("nan"), float("inf")):
        path = tmp_path / "bad.parquet"
        speed = pl.when(pl.col("agent_id") == 2).then(bad).otherwise(pl.col("speed")).alias("speed")
        io.write_frame(frame.with_columns(speed), {"source": "test"}, path)
        with pytest.raises(InputError, match="not finite"):
            io.import_log(path)
        out = tmp_path / "s.parquet"
        assert main(["score", str(path), "--tables", str(corpus.tables_dir(tmp_path)), "--out", str(out)]) == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and not out.exists()
    # below the importers, the scorer never turns a NaN state into a number
    pairs = score.score_pairs(pl.DataFrame({"log_id": ["x"], "frame": [0], "ego_id": [1], "other_id": [2],
                                            "dx": [float("nan")], "dy": [0.0], "theta_a": [0.0], "v_a": [10.0],
                                            "theta_b": [0.0], "v_b": [10.0]}), tables)
    assert pairs["value_wc_hj"].is_null().all() and not pairs["inside_wc_hj"].any()
