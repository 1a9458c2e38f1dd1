"""The scored file of a real I-80 excerpt: exact Brake/Constant at every pair state, the per-state measures
(ttc, thw, drac, oversize) against plain per-row computations, and what the metadata says about them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from _ssm_reference import ssm_reference, with_sizes
from loganalytics import score
from loganalytics.reach.closed_form import closed_form_value

ROOT = Path(__file__).resolve().parents[1]
I80 = ROOT / "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


@pytest.fixture(scope="module")
def i80(tmp_path_factory):
    """``(scored rows read back from the file, its metadata, the tables, the agent frame)`` of the excerpt."""
    from loganalytics import io

    out = tmp_path_factory.mktemp("i80") / "scored.parquet"
    meta = score.write_scored([I80], out)
    scored = score.ScoredFile(out)
    assert scored.meta == meta
    _, tables = score.select_tables()
    return scored.read(), meta, tables, io.import_log(I80).frame


def test_brake_and_constant_equal_their_closed_forms_at_every_pair_state(i80):
    from loganalytics.score.kernel import table_spec

    rows, meta, tables, _ = i80
    states = rows.select(score.STATE_COLUMNS).to_numpy()
    assert rows.height > 50_000 and np.isfinite(states).all()
    for c in ("brake", "constant"):
        assert meta["tables"][c]["method"] == "closed-form"
        got = rows[score.value_column(c)]
        assert got.null_count() == 0 and rows[score.inside_column(c)].all()
        want = closed_form_value(c, states, table_spec(tables[c]))
        assert np.max(np.abs(got.to_numpy().astype(np.float64) - want)) <= 1e-3
        assert (rows[score.unsafe_column(c)].to_numpy() == (got.to_numpy() < 0)).all()
        # the table is not what was scored: interpolated, it misses the closed form by much more somewhere
        assert np.nanmax(np.abs(tables[c].value(states) - want)) > 0.1
    for c in ("wc-hj", "hocbf-hj"):
        assert meta["tables"][c]["method"] == "table"


def test_states_outside_the_brake_grid_still_get_the_closed_form():
    """A pair whose speeds lie beyond every table's speed axis: Brake/Constant values, the HJ concepts null."""
    from _score_fixtures import all_tables

    tables = all_tables()  # speed axes 0-30 m/s
    frame = pl.DataFrame({"log_id": "x", "agent_id": [1, 2], "frame": 0, "t": 0.0, "x": [0.0, 8.0], "y": 0.0,
                          "heading": 0.0, "speed": [40.0, 35.0], "accel": 0.0, "steer": 0.0, "lane": 1,
                          "length": 4.5, "width": 1.8})
    rows = score.score_frame(frame, tables).sort("ego_id")
    assert rows["value_wc_hj"].null_count() == 2 and not rows["inside_wc_hj"].any()
    states = rows.select(score.STATE_COLUMNS).to_numpy()
    for c in ("brake", "constant"):
        np.testing.assert_allclose(rows[score.value_column(c)].to_numpy(), closed_form_value(c, states), atol=1e-5)
        assert rows[score.inside_column(c)].all()


def test_ttc_thw_drac_equal_a_per_row_computation_on_i80_pairs(i80):
    rows, meta, _, agents = i80
    assert {k: meta["units"][k] for k in ("ttc", "thw", "drac", "oversize")} == \
        {"ttc": "s", "thw": "s", "drac": "m/s^2", "oversize": None}
    got = with_sizes(rows, agents, "len", "wid")
    assert got["len_a"].null_count() == 0
    n_defined = {m: 0 for m in ("ttc", "thw", "drac")}
    for row in got.iter_rows(named=True):
        for m, want in zip(("ttc", "thw", "drac"), ssm_reference(row, "len_a", "len_b"), strict=True):
            have = row[m]
            if want is None:
                assert have is None, (m, row)
            else:
                n_defined[m] += 1
                assert have is not None and abs(have - want) <= 1e-3 * max(abs(want), 1e-12), (m, row)
    assert min(n_defined.values()) > 5_000  # every measure was compared, where defined and where closing
    assert (got["drac"] > 0).sum() > 1_000 and (got["drac"] == 0).sum() > 1_000
    off = got.filter(pl.col("lane_relation") != "same")
    assert off.select(pl.col("ttc", "thw", "drac").null_count()).sum_horizontal()[0] == 3 * off.height


def test_observed_controls_are_the_ego_s_own_and_the_contender_s_are_its_row_as_ego(i80):
    rows, meta, _, agents = i80
    assert meta["units"]["accel_a"] == "m/s^2" and meta["units"]["steer_a"] == "tan(delta)"
    assert "accel_b" not in rows.columns  # the contender's: its own row as ego (loganalytics.events)
    ctl = agents.select("log_id", "frame", pl.col("agent_id").alias("ego_id"), "accel", "steer")
    got = rows.join(ctl, on=["log_id", "frame", "ego_id"])
    assert got.height == rows.height
    np.testing.assert_allclose(got["accel_a"].to_numpy(), got["accel"].to_numpy(), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got["steer_a"].to_numpy(), got["steer"].to_numpy(), rtol=1e-6, atol=1e-7)
    # the pair window is symmetric: every pair (A, B) has its reverse (B, A) at the same frame
    reverse = rows.select("log_id", "frame", pl.col("other_id").alias("ego_id"), pl.col("ego_id").alias("other_id"))
    assert reverse.join(rows, on=["log_id", "frame", "ego_id", "other_id"], how="anti").height == 0


def test_oversize_is_either_vehicle_beyond_what_the_ellipse_covers(i80):
    rows, _, _, agents = i80
    got = with_sizes(rows, agents, "len", "wid")
    # a = 5.4, b = 2.4 m with a 4.5 x 1.8 m partner: longer than 6.3 m or wider than 3.0 m
    want = (got["len_a"] > 6.3) | (got["wid_a"] > 3.0) | (got["len_b"] > 6.3) | (got["wid_b"] > 3.0)
    assert got["oversize"].null_count() == 0 and (got["oversize"] == want).all()
    assert 0 < got["oversize"].sum() < got.height


def test_the_scorer_s_measures_equal_the_ssm_and_geometry_functions_on_edge_cases():
    """Random pairs with every branch: other lanes, behind, overlapping boxes, opening gaps, stopped egos, NaN."""
    from _score_fixtures import l_table
    from loganalytics import geometry, ssm
    from loganalytics.score.kernel import PairAgents, as_table_set, pair_columns

    rng = np.random.default_rng(5)
    n = 20_000
    pair = pl.DataFrame({
        "dx": rng.uniform(-20, 20, n), "dy": rng.uniform(-8, 8, n), "theta_a": rng.normal(0, 0.3, n),
        "v_a": np.where(rng.random(n) < 0.05, rng.uniform(0, 0.2, n), rng.uniform(0, 30, n)),
        "theta_b": rng.normal(0, 0.3, n), "v_b": rng.uniform(0, 30, n),
        "length_a": rng.choice([4.5, 12.0, np.nan], n, p=[0.8, 0.15, 0.05]), "width_a": rng.choice([1.8, 3.2], n),
        "length_b": rng.uniform(3, 20, n), "width_b": 1.8,
        "lane_relation": rng.choice(["same", "adjacent", "other", None], n, p=[0.6, 0.2, 0.1, 0.1]),
    })
    states = pair.select(score.STATE_COLUMNS).to_numpy().T.copy()
    both = lambda c: np.concatenate([pair[f"{c}_a"].to_numpy(), pair[f"{c}_b"].to_numpy()])  # noqa: E731
    heading = np.concatenate([pair["theta_a"].to_numpy(), pair["theta_b"].to_numpy()])
    speed = np.concatenate([pair["v_a"].to_numpy(), pair["v_b"].to_numpy()])
    agents = PairAgents(np.arange(n), np.arange(n, 2 * n), speed * np.cos(heading), both("length"), both("width"))
    got = pl.DataFrame(pair_columns(pair, states, as_table_set({"wc-hj": l_table()}), agents))
    want = ssm.surrogate_measures(pair["dx"], pair["theta_a"], pair["v_a"], pair["theta_b"], pair["v_b"],
                                  pair["length_a"], pair["length_b"],
                                  (pair["lane_relation"] == "same").fill_null(False))
    for name, w in zip(ssm.MEASURES, want, strict=True):
        g = got[name].cast(pl.Float64).fill_null(np.nan).to_numpy()
        np.testing.assert_array_equal(np.isnan(g), np.isnan(w))
        np.testing.assert_allclose(g[~np.isnan(w)], w[~np.isnan(w)], rtol=1e-6)
        assert (~np.isnan(w)).sum() > 500
    big = geometry.oversize_pair(pair["length_a"], pair["width_a"], pair["length_b"], pair["width_b"])
    assert (got["oversize"].to_numpy() == big).all() and 0 < big.sum() < n
    assert "accel_a" not in got.columns  # no controls given: none stored
