"""Surrogate safety measures on real I-80 pairs against a plain per-row computation, and their summaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from _ssm_reference import ssm_reference, with_sizes
from loganalytics import geometry, ssm
from loganalytics.events import events

ROOT = Path(__file__).resolve().parents[1]
I80 = ROOT / "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


@pytest.fixture(scope="module")
def i80_pairs():
    """The excerpt's pairs with both vehicles' sizes joined from the agent frame (what pairs.py must add)."""
    from loganalytics import io, pairs

    agents = io.import_log(I80).frame
    p = pairs.extract_pairs(agents, adjacency="i-80")
    return with_sizes(p, agents)


def test_measures_equal_a_per_row_computation_on_i80_pairs(i80_pairs):
    got = ssm.with_ssm(i80_pairs)
    assert got.height > 50_000 and got["length_a"].null_count() == 0
    n_defined = {m: 0 for m in ssm.MEASURES}
    for row in got.iter_rows(named=True):
        for m, want in zip(ssm.MEASURES, ssm_reference(row), strict=True):
            have = row[m]
            if want is None:
                assert have is None, (m, row)
            else:
                n_defined[m] += 1
                assert have is not None and abs(have - want) <= 1e-3 * max(abs(want), 1e-12), (m, row)
    # the comparison covered every branch: defined values of each measure, and closing states with drac > 0
    assert min(n_defined.values()) > 5_000
    assert (got["drac"] > 0).sum() > 1_000 and (got["drac"] == 0).sum() > 1_000


def test_measures_are_null_off_the_same_lane_and_behind():
    ttc, thw, drac = ssm.surrogate_measures(dx=[10, 10, -10, 10, 3], theta_a=0, v_a=[10, 10, 10, 10, 10], theta_b=0,
                                            v_b=[5, 5, 5, 12, 5], length_a=4.5, length_b=4.5,
                                            same_lane=[True, False, True, True, True])
    assert ttc[0] == pytest.approx(5.5 / 5) and thw[0] == pytest.approx(0.55) and drac[0] == pytest.approx(25 / 11)
    assert np.isnan([ttc[1], thw[1], drac[1], ttc[2], thw[2], drac[2]]).all()  # other lane; contender behind
    assert np.isnan(ttc[3]) and drac[3] == 0.0 and thw[3] == pytest.approx(0.55)  # opening gap
    assert np.isnan([ttc[4], thw[4]]).all() and drac[4] == 0.0  # overlapping boxes (gap < 0)


def test_percentiles_have_the_concepts_columns_and_numpy_values(i80_pairs):
    got = ssm.with_ssm(i80_pairs)
    table = ssm.ssm_percentiles(got)
    assert table.columns == list(ssm.PERCENTILE_COLUMNS) and table["concept"].to_list() == list(ssm.MEASURES)
    from loganalytics.report import PERCENTILE_COLUMNS

    assert tuple(table.columns) == PERCENTILE_COLUMNS
    for m in ssm.MEASURES:
        v = got[m].drop_nulls().to_numpy()
        row = table.filter(pl.col("concept") == m).row(0, named=True)
        assert row["n"] == v.size and row["mean"] == pytest.approx(v.mean())
        for q in ssm.PERCENTILES:
            assert row[f"p{q}"] == pytest.approx(np.percentile(v, q))


def test_ttc_share_counts_episodes_below_the_threshold():
    scored = pl.DataFrame({"log_id": "L", "frame": [0, 1, 5, 6, 9], "t": [0.0, 0.1, 0.5, 0.6, 0.9],
                           "ego_id": 1, "other_id": 2, "value_brake": pl.Series([-1.0, -1.0, -1.0, -1.0, -1.0]),
                           "ttc": pl.Series([2.0, 1.0, None, None, 3.0])})
    scored = scored.with_columns((pl.col("value_brake") < 0).alias("unsafe_brake"))
    # frames 0, 1, 5, 6, 9 are the log's whole frame sequence: one episode with min TTC 1.0
    share = ssm.ttc_share(events(scored)).row(0, named=True)
    assert (share["episodes"], share["with_ttc"], share["below"], share["share_below"]) == (1, 1, 1, 1.0)
    two = pl.concat([scored, pl.DataFrame({"log_id": "L", "frame": [3], "t": [0.3], "ego_id": 3, "other_id": 4,
                                           "value_brake": [1.0], "ttc": [None], "unsafe_brake": [False]},
                                          schema=scored.schema)])
    ev = events(two)  # frame 3 now sits between 1 and 5: two episodes, the second without TTC below 1.5
    share = ssm.ttc_share(ev).row(0, named=True)
    assert (share["episodes"], share["with_ttc"], share["below"], share["share_below"]) == (2, 2, 1, 0.5)


def test_oversize_flags_the_excerpts_trucks_only(i80_pairs):
    lengths = i80_pairs.select(pl.concat_list("length_a", "length_b").explode().unique().sort()).to_series()
    flagged = lengths.filter(geometry.oversize_vehicle(lengths.to_numpy(), np.zeros(lengths.len())))
    assert geometry.oversize_limits() == pytest.approx((6.3, 3.0))
    assert flagged.to_list() == [7.22, 10.85, 12.74, 13.47, 19.69]
    pair = i80_pairs.with_columns(geometry.oversize_expr())
    exact = geometry.oversize_pair(*(i80_pairs[c].to_numpy() for c in ("length_a", "width_a", "length_b", "width_b")))
    assert pair["oversize"].to_list() == exact.tolist() and 0 < exact.sum() < exact.size
