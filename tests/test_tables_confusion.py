"""confusion(): paper Table II percentages on hand-made tables with known answers."""

import math

import numpy as np
import pytest

from loganalytics import tables
from loganalytics.tables.confusion import region_index

DX = np.linspace(-20, 20, 5)
AXES = (DX, np.linspace(-8, 8, 4), np.linspace(-0.5 * math.pi, 0.5 * math.pi, 5), np.linspace(0, 30, 7),
        np.linspace(-0.5 * math.pi, 0.5 * math.pi, 5), np.linspace(0, 30, 7))
SHAPE = tuple(a.size for a in AXES)


def table(concept, values, axes=AXES):
    return tables.ValueTable(concept, axes, np.asarray(values, np.float32), {})


def idx(d):
    shape = [1] * 6
    shape[d] = SHAPE[d]
    return np.arange(SHAPE[d]).reshape(shape)


def reference():
    # unsafe where dx < -5 (2 of 5 dx points); and unsafe everywhere outside the speed/heading region,
    # which must not count
    v = np.where(idx(0) < 2, -1.0, 1.0) * np.ones(SHAPE)
    v = np.where(idx(3) < 3, -1.0, v)  # v_a in {0, 5, 10}: outside [15, 30]
    v = np.where(idx(2) == 0, -1.0, v)  # theta_a = -pi/2: outside [-0.4 pi, 0.4 pi]
    return table("wc-hj", v)


def rows(frame):
    return {r["concept"]: r for r in frame.iter_rows(named=True)}


def test_known_percentages_on_one_grid():
    other = table("hocbf-hj", np.where(idx(1) < 1, -1.0, 1.0) * np.ones(SHAPE))  # unsafe at 1 of 4 dy points
    zero = table("constant", np.zeros(SHAPE))  # V = 0 counts as safe
    out = rows(tables.confusion({"constant": zero, "hocbf-hj": other, "wc-hj": reference()}))
    assert list(out) == ["wc-hj", "hocbf-hj", "constant"]
    def pct(r):
        return [r["ref_safe_safe"], r["ref_safe_unsafe"], r["ref_unsafe_safe"], r["ref_unsafe_unsafe"]]
    assert pct(out["wc-hj"]) == pytest.approx([60, 0, 0, 40])
    assert pct(out["hocbf-hj"]) == pytest.approx([45, 15, 30, 10])
    assert pct(out["constant"]) == pytest.approx([60, 0, 40, 0])
    assert out["hocbf-hj"]["n_points"] == 5 * 4 * 3 * 4 * 3 * 4 and out["hocbf-hj"]["same_grid"]
    assert all(r["not_covered"] == 0 for r in out.values())


def test_other_grids_are_evaluated_by_lookup_at_reference_points():
    fine = (np.linspace(-20, 20, 9),) + AXES[1:]
    mesh_dx = fine[0].reshape(-1, 1, 1, 1, 1, 1) * np.ones(tuple(a.size for a in fine))
    brake = table("brake", mesh_dx - 5.0, fine)  # unsafe at dx in {-20, -10, 0}
    narrow = (np.linspace(-20, 10, 4),) + AXES[1:]
    covered = table("constant", np.ones(tuple(a.size for a in narrow)), narrow)  # misses dx = 20
    out = rows(tables.confusion({"wc-hj": reference(), "brake": brake, "constant": covered}))
    r = out["brake"]
    assert not r["same_grid"]
    assert [r["ref_safe_safe"], r["ref_safe_unsafe"], r["ref_unsafe_safe"], r["ref_unsafe_unsafe"]] == \
        pytest.approx([40, 20, 0, 40])
    r = out["constant"]
    assert [r["ref_safe_safe"], r["ref_safe_unsafe"], r["ref_unsafe_safe"], r["ref_unsafe_unsafe"]] == \
        pytest.approx([40, 0, 40, 0])
    assert r["not_covered"] == pytest.approx(20)


def test_region_includes_float32_rounded_bounds_and_errors():
    ax = np.linspace(-0.4 * math.pi, 0.4 * math.pi, 5).astype(np.float32)
    speeds = np.linspace(15, 30, 4)
    t = table("wc-hj", np.ones((2, 2, 5, 4, 5, 4)), (np.linspace(0, 1, 2),) * 2 + (ax, speeds, ax, speeds))
    assert [i.size for i in region_index(t)] == [2, 2, 5, 4, 5, 4]
    with pytest.raises(ValueError, match="no 'wc-hj' table"):
        tables.confusion({"brake": t})
    with pytest.raises(ValueError, match="no points"):
        tables.confusion({"wc-hj": t}, speed=(40, 50))
