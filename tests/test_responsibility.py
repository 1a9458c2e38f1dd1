"""Compliance and responsibility: closed forms against autodiff and brute force, properties, constructed logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loganalytics import hocbf
from loganalytics import responsibility as R
from loganalytics.spec import ConceptSpec
from loganalytics.tables.controls import SafeControls

ROOT = Path(__file__).resolve().parents[1]
PARAMS = hocbf.load_params(ROOT / "value_tables/hocbf_params.json")
FAMILIES = {
    "linear": PARAMS,
    "power": {"family": "power", "alpha1": [1.5, 0.7], "alpha2": [2.0, 1.3]},
    "cubic": {"family": "cubic", "alpha1": [0.5], "alpha2": [0.2]},
    "lc": {"family": "lc", "alpha1": [1.0, 0.5, 2.0, 0.1], "alpha2": [2.0, 0.3, 1.0, 0.05]},
}


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-8, 8, n), rng.uniform(-0.4, 0.4, n),
                            rng.uniform(0, 30, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0, 30, n)])


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_closed_form_constraint_equals_the_autodiff_one(family):
    states = _random_states(500, 1)
    G, H, c = hocbf.pairwise_constraint(states, FAMILIES[family])  # float32, by jax.grad
    g, h, cc = R.constraint_terms(states, FAMILIES[family])
    for got, want in ((g, G), (h, H), (cc, c)):
        np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-5 * np.abs(want).max())


def test_the_learned_set_on_the_road_axis_is_an_acceleration_cap():
    # dy = 0, headings 0, contender behind (dx < 0): H = (0, 2 dx / a^2), G = (0, -2 dx / a^2), so
    # U~_B = {a_B <= a_hi(ego) + c / (2 |dx| / a^2)} (steering free): the contender may accelerate by as
    # much as the ego's best reply makes up for, plus the constraint's slack c.
    rng = np.random.default_rng(2)
    n = 4000
    dx = rng.uniform(-20, -5.5, n)
    states = np.column_stack([dx, np.zeros(n), np.zeros(n), rng.uniform(5, 25, n), np.zeros(n), rng.uniform(5, 25, n)])
    _, _, c = R.constraint_terms(states, PARAMS)
    cap = 4.0 + c / (2 * np.abs(dx) / 5.4 ** 2)
    accel = rng.uniform(-6, 4, n)
    learned = R.learned_contender_set(states, PARAMS)
    got = R.outside_learned_set(learned, np.column_stack([np.zeros(n), accel]), R.ControlTolerance(0.0, 0.0))
    empty = cap < -6.0
    assert np.array_equal(learned.empty, empty)
    assert np.isnan(got[empty]).all()
    ok = ~empty & (np.abs(accel - cap) > 1e-6)
    assert np.array_equal(got[ok] == 1.0, accel[ok] > cap[ok])
    assert 20 < np.count_nonzero(got == 1.0) < n  # the cap binds somewhere in this sample (41 states)
    # with a tolerance, the estimate gets the benefit of the doubt up to 0.5 m/s^2
    lenient = R.outside_learned_set(learned, np.column_stack([np.zeros(n), accel]), R.ControlTolerance(0.0, 0.5))
    assert np.array_equal(lenient[ok] == 1.0, accel[ok] > cap[ok] + 0.5)


def _brute_force_outside(normal, offset, lo, hi, u, tol, k=41):
    """Whether any of a k x k sample of the tolerance box (cut to [lo, hi]) keeps normal . u + offset >= 0."""
    a, b = np.maximum(u - tol, lo), np.minimum(u + tol, hi)
    if np.any(a > b):
        return True
    w, acc = np.meshgrid(np.linspace(a[0], b[0], k), np.linspace(a[1], b[1], k))
    return not np.any(normal[0] * w + normal[1] * acc + offset >= -1e-12)


@settings(max_examples=200, deadline=None)
@given(normal=st.tuples(st.floats(-50, 50), st.floats(-5, 5)), offset=st.floats(-10, 10),
       u=st.tuples(st.floats(-0.1, 0.1), st.floats(-8, 6)), tol=st.tuples(st.floats(0, 0.02), st.floats(0, 1)))
def test_outside_safe_set_agrees_with_a_sampled_tolerance_box(normal, offset, u, tol):
    lo, hi = np.array([-0.05, -6.0]), np.array([0.05, 4.0])
    safe = SafeControls(normal=np.array([normal]), offset=np.array([offset]), lo=lo, hi=hi)
    got = R.outside_safe_set(safe, np.array([u]), R.ControlTolerance(*tol))[0]
    want = _brute_force_outside(np.array(normal), offset, lo, hi, np.array(u), np.array(tol))
    margin = abs(offset) + np.abs(normal) @ (hi - lo)  # skip the measure-zero ties the grid cannot resolve
    if want == bool(got) or margin == 0:
        return
    best = np.where(np.array(normal) > 0, np.minimum(np.array(u) + tol, hi), np.maximum(np.array(u) - tol, lo))
    assert abs(np.array(normal) @ best + offset) <= 1e-12 + 1e-6 * margin  # a tie at the boundary, nothing else


@settings(max_examples=200, deadline=None)
@given(normal=st.tuples(st.floats(-50, 50), st.floats(-5, 5)), offset=st.floats(-10, 10),
       w=st.floats(-0.05, 0.05), a=st.floats(-6, 4))
def test_a_control_in_the_box_and_the_half_plane_is_always_compliant(normal, offset, w, a):
    if normal[0] * w + normal[1] * a + offset < 0:
        offset = -(normal[0] * w + normal[1] * a)  # move the cut so that the control satisfies it
    safe = SafeControls(normal=np.array([normal]), offset=np.array([offset]), lo=np.array([-0.05, -6.0]),
                        hi=np.array([0.05, 4.0]))
    for tol in (R.ControlTolerance(0.0, 0.0), R.ControlTolerance()):
        assert R.outside_safe_set(safe, [w, a], tol)[0] == 0.0
        assert R.compliance(safe, [w, a], [0.0], tol=tol).to_list() == [True]


def test_compliance_is_null_far_from_the_boundary_and_outside_the_box():
    safe = SafeControls(normal=np.array([[0.0, 1.0]] * 4), offset=np.zeros(4),
                        lo=np.array([-0.05, -6.0]), hi=np.array([0.05, 4.0]))  # needs a >= 0
    got = R.compliance(safe, [[0.0, -3.0], [0.0, -3.0], [0.0, 4.3], [0.0, 4.6]], value=[0.1, 2.0, -0.1, 0.0])
    assert got.to_list() == [False, None, True, False]  # braking at V = 0.1; far above; within 0.5 of the box; beyond
    tight = R.ControlTolerance(0.01, 0.2)
    assert R.compliance(safe, [[0.0, 4.3]] * 4, value=[0.0] * 4, tol=tight).to_list() == [False] * 4


def test_hocbf_safe_set_uses_the_learned_contender_minimum():
    from loganalytics.tables import load_dir

    table = load_dir(ROOT / "value_tables")["hocbf-hj"]
    states = _random_states(300, 5)
    states[:, :2] *= 0.5  # close pairs, where the learned set binds
    safe = R.hocbf_safe_controls(table, states, PARAMS)
    whole = table.safe_controls(states)
    ok = ~np.isnan(whole.offset)
    assert np.all(safe.offset[ok] >= whole.offset[ok] - 1e-9)  # a smaller contender set never hurts the ego
    # brute force: the minimum of p.h u_B over a fine sample of U~_B (where it is not empty)
    learned = R.learned_contender_set(states, PARAMS)
    p = table.gradient(states)
    cost = np.column_stack([p[:, 4] * states[:, 5] / 2.7, p[:, 5]])
    w, a = (m.ravel() for m in np.meshgrid(np.linspace(-0.05, 0.05, 101), np.linspace(-6, 4, 201)))
    vertex_min = learned.minimum(cost)
    for i in np.flatnonzero(ok & ~learned.empty)[:60]:
        inside = learned.H[i, 0] * w + learned.H[i, 1] * a >= learned.rhs[i]
        if inside.any():
            sampled = np.min(cost[i, 0] * w[inside] + cost[i, 1] * a[inside])
            assert vertex_min[i] <= sampled + 1e-9 and sampled - vertex_min[i] <= 0.02 * (1 + abs(sampled))


# -- constructed logs, scored through the public functions ------------------------------------------
def _car_following_log(ego_accel, contender_accel, *, v_ego, v_contender, gap, seconds=4.0):
    """Ego (id 1) ahead, contender (id 2) behind by ``gap`` m centre to centre, same lane, 10 Hz, exact kinematics."""
    t = np.arange(int(seconds * 10)) * 0.1
    rows = []
    for agent, x0, v0, acc in ((1, gap, v_ego, ego_accel), (2, 0.0, v_contender, contender_accel)):
        v = np.maximum(v0 + acc * t, 0.0)
        stop = (v0 / -acc) if acc < 0 else np.inf
        tt = np.minimum(t, stop)
        x = x0 + v0 * tt + 0.5 * acc * tt ** 2
        a = np.where(t < stop, acc, 0.0)
        rows.append(pl.DataFrame({"log_id": "case", "agent_id": agent, "frame": np.arange(t.size), "t": t, "x": x,
                                  "y": 0.0, "heading": 0.0, "speed": v, "accel": a, "steer": 0.0, "lane": 1,
                                  "length": 4.5, "width": 1.8}))
    return pl.concat(rows)


def _episode_flags(agents):
    """Pairs -> HOCBF-HJ scores -> per-state flags from both agents' controls -> the ego 1 episodes."""
    from loganalytics import events, pairs, score, tables

    tabs = tables.load_dir(ROOT / "value_tables")
    p = score.score_pairs(pairs.extract_pairs(agents), {"hocbf-hj": tabs["hocbf-hj"]})
    controls = agents.select("frame", "agent_id", "steer", "accel")
    for side, key in (("a", "ego_id"), ("b", "other_id")):
        p = p.join(controls.rename({"agent_id": key, "steer": f"steer_{side}", "accel": f"accel_{side}"}),
                   on=["frame", key], how="left")
    states = p.select("dx", "dy", "theta_a", "v_a", "theta_b", "v_b").to_numpy().astype(np.float64)
    flags = R.state_flags(tabs["hocbf-hj"], states, p.select("steer_a", "accel_a").to_numpy(),
                          p.select("steer_b", "accel_b").to_numpy(), PARAMS,
                          value=p["value_hocbf_hj"].cast(pl.Float64).to_numpy())
    ev = events.events(p.hstack(flags))
    return ev.filter(pl.col("ego_id") == 1)


def test_an_ego_that_brakes_hard_in_front_of_a_follower_left_the_safe_set():
    ev = _episode_flags(_car_following_log(-6.0, 0.0, v_ego=15.0, v_contender=15.0, gap=15.0))
    assert ev.height == 1
    row = ev.row(0, named=True)
    # the second before the onset (10 states at 10 Hz), or every state before it if the log starts later
    assert row["lookback_states"] == min(10, row["frame_start"]) > 0
    assert row["ego_left_safe_set"] is True and row["contender_left_learned_set"] is False


def test_a_follower_that_accelerates_into_a_cruising_ego_left_the_learned_set():
    # 5.5 m/s^2 is beyond the contender box's 4 m/s^2 by more than the 0.5 m/s^2 tolerance: outside U_B,
    # so outside U~_B, wherever U~_B is not empty
    ev = _episode_flags(_car_following_log(0.0, 5.5, v_ego=12.0, v_contender=16.0, gap=18.0))
    assert ev.height == 1
    assert ev.row(0, named=True)["contender_left_learned_set"] is True
    # the same follower at 3 m/s^2 stays inside the learned set: the ego's best reply (+4 m/s^2) could make
    # up for it, which is how docs/design.md §6 defines U~_B (see docs/events.md, "limits")
    ev = _episode_flags(_car_following_log(0.0, 3.0, v_ego=12.0, v_contender=16.0, gap=18.0))
    assert ev.row(0, named=True)["contender_left_learned_set"] is False


def test_the_hocbf_table_supplies_its_own_parameters():
    from loganalytics.tables import load_dir

    table = load_dir(ROOT / "value_tables")["hocbf-hj"]
    states = _random_states(50, 9)
    assert hocbf.validate_params(table.params)["alpha1"] == PARAMS["alpha1"]
    a = R.state_flags(table, states, np.zeros((50, 2)), np.zeros((50, 2)))
    b = R.state_flags(table, states, np.zeros((50, 2)), np.zeros((50, 2)), PARAMS)
    assert a.equals(b)


def test_state_columns_equal_the_building_blocks_and_the_box_cut_equals_the_tables():
    from loganalytics.tables import load_dir

    tabs = load_dir(ROOT / "value_tables")
    states = _random_states(400, 11)
    states[:, :2] *= 0.4
    rng = np.random.default_rng(12)
    u_a, u_b = rng.uniform([-0.06, -7], [0.06, 5], (400, 2)), rng.uniform([-0.06, -7], [0.06, 5], (400, 2))
    got = R.state_columns(tabs, states, u_a, u_b)
    flags = R.state_flags(tabs["hocbf-hj"], states, u_a, u_b)
    comp = R.compliance_columns(tabs, states, u_a)
    assert got.columns == ["contender_outside_learned_set", "ego_outside_safe_set", "compliant_wc_hj",
                           "compliant_hocbf_hj"]
    assert got.select(flags.columns).equals(flags) and got.select(comp.columns).equals(comp)
    assert got["compliant_wc_hj"].is_not_null().sum() > 20  # some states lie within the margin
    # where U~_B is the whole box, HOCBF-HJ's cut is computed as tables.controls computes WC's
    table = tabs["hocbf-hj"]
    learned = R.learned_contender_set(states, PARAMS)
    whole = ~learned.empty & (learned.rhs <= np.minimum(learned.H * learned.lo, learned.H * learned.hi).sum(axis=1))
    ours, theirs = R.hocbf_safe_controls(table, states), table.safe_controls(states)
    assert whole.sum() > 50
    np.testing.assert_allclose(ours.offset[whole], theirs.offset[whole], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(ours.normal, theirs.normal)


def test_tolerances_are_validated_and_shapes_checked():
    with pytest.raises(ValueError):
        R.ControlTolerance(steer=-1.0)
    with pytest.raises(ValueError, match="shape"):
        R.constraint_terms(np.zeros((3, 5)), PARAMS)
    assert ConceptSpec().accel_bounds_b == (-6.0, 4.0)  # the box the constructed cases rely on


def test_compliance_summary_counts_only_near_boundary_states_and_knows_out_of_box_controls():
    from loganalytics import tables

    wc = tables.load_dir(ROOT / "value_tables")["wc-hj"]
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.uniform(-20, 20, 4000), rng.uniform(-8, 8, 4000), np.zeros(4000),
                              rng.uniform(5, 25, 4000), np.zeros(4000), rng.uniform(5, 25, 4000)])
    value = wc.value(states)
    near = np.abs(value) <= R.COMPLIANCE_MARGIN
    assert 20 < near.sum() < 4000 - 20  # both kinds present
    steer = np.zeros(4000)
    accel = np.where(np.arange(4000) % 2 == 0, 20.0, np.nan)  # beyond the 4 m/s^2 box, or not observed
    scored = pl.DataFrame({**dict(zip(("dx", "dy", "theta_a", "v_a", "theta_b", "v_b"), states.T, strict=True)),
                           "value_wc_hj": value, "steer_a": steer, "accel_a": accel})
    row = R.compliance_summary(scored, {"wc-hj": wc}).row(0, named=True)
    assert row["concept"] == "wc-hj" and row["near_boundary"] == near.sum()
    assert row["compliant"] == 0 and row["not_compliant"] == (near & ~np.isnan(accel)).sum()
    assert row["unknown"] == (near & np.isnan(accel)).sum() and row["share_compliant"] == 0.0
