"""The HJ solver on tiny grids: fixed-control concepts vs closed form, HOCBF-HJ with a slack
constraint vs WC-HJ, the fallback count, and refinement / accuracy not shrinking the unsafe set."""

import functools

import jax
import numpy as np
import pytest

from loganalytics import dynamics, hocbf, reach
from loganalytics.reach import grids
from loganalytics.reach.closed_form import brake_value, constant_value
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
LO, HI, SHAPE = grids.grid_preset("test")  # 11 x 7 x 5^4 on the shipped domain, relative chart (last axis dv)
PHYS_LO, PHYS_HI = (np.array(b) for b in grids.PHYSICAL_DOMAIN)
SLACK = {"family": "linear", "alpha1": [1e4], "alpha2": [1e4]}


@functools.cache
def solved(concept, shape=SHAPE, accuracy="high", params=None, horizon=SPEC.horizon):
    game = reach.make_game(concept, SPEC, None if params is None else dict(params))
    return reach.solve_tube(game, LO, HI, shape, horizon, accuracy)[0]


def mesh(shape=SHAPE):
    """Physical states of the relative-chart grid's nodes (v_b = v_a + dv), C order."""
    chart = np.stack(np.meshgrid(*grids.axes_of(LO, HI, shape), indexing="ij"), -1).reshape(-1, 6)
    chart[:, 5] += chart[:, 3]
    return chart


# --------------------------------------------------------------------------- closed form


def _rollout_min_l(states, u, n=2000):
    """Independent check: Euler-integrate the saturated pairwise dynamics, min of l over [0, T]."""
    dt = SPEC.horizon / n
    step = jax.jit(jax.vmap(lambda s: s + dt * dynamics.pairwise_dynamics(s, u, u, SPEC)))
    s = jax.numpy.asarray(states, jax.numpy.float32)
    a, b = SPEC.ellipse
    best = np.asarray((s[:, 0] / a) ** 2 + (s[:, 1] / b) ** 2 - 1)
    for _ in range(n):
        s = step(s)
        best = np.minimum(best, np.asarray((s[:, 0] / a) ** 2 + (s[:, 1] / b) ** 2 - 1))
    return best


def test_closed_forms_match_rollouts():
    rng = np.random.default_rng(0)
    s = rng.uniform(PHYS_LO, PHYS_HI, size=(300, 6))
    np.testing.assert_allclose(constant_value(s, SPEC), _rollout_min_l(s, np.zeros(2, np.float32)), atol=2e-3)
    brake = np.array([0.0, -SPEC.brake_decel], np.float32)
    np.testing.assert_allclose(brake_value(s, SPEC), _rollout_min_l(s, brake), atol=2e-2)


@pytest.mark.parametrize("concept", ["brake", "constant"])
def test_fixed_control_solver_matches_closed_form(concept):
    values = solved(concept).reshape(-1)
    exact = reach.closed_form_value(concept, mesh(), SPEC)
    err = np.abs(values - exact)
    far = np.abs(exact) > 0.25
    agree = np.mean(np.sign(values[far]) == np.sign(exact[far]))
    print(f"{concept}: mean abs err {err.mean():.3f}, max {err.max():.3f}, sign agreement {agree:.4f}")
    # An 11 x 7 x 5^4 grid (4 m x 2.7 m cells against a 5.4 m x 2.4 m ellipse): coarse, so loose bounds.
    assert err.mean() < 0.35
    assert agree > 0.97
    assert abs(np.mean(values < 0) - np.mean(exact < 0)) < 0.03


# --------------------------------------------------------------------------- HOCBF-HJ


def test_slack_constraint_reproduces_wc():
    # The same game, so the same values, once WC-HJ uses HOCBF-HJ's dissipation (LF on the headings; where the
    # constraint never binds HOCBF-HJ's gradient-aware bound is WC-HJ's); the shipped WC-HJ's Godunov steering
    # differs by design (test_reach_chart).
    import dataclasses

    from loganalytics.reach.games import WorstCaseGame

    @dataclasses.dataclass(frozen=True)
    class PlainWorstCase(WorstCaseGame):
        GODUNOV_STEERING = False

    wc = reach.solve_tube(PlainWorstCase(spec=SPEC, chart=grids.CHART), LO, HI, SHAPE, SPEC.horizon, "high")[0]
    slack = solved("hocbf-hj",
                   params=tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in SLACK.items())))
    # The two Hamiltonians agree up to float32 rounding (1e-5); under the tighter dissipation a few nodes
    # (2 of 48k) amplify that to ~1e-3 at kinks.
    diff, scale = np.abs(slack - wc), np.abs(wc).max()
    assert np.mean(diff > 1e-5 * scale) < 1e-3
    assert diff.max() < 1e-4 * scale


def test_slack_hamiltonian_equals_wc_on_random_states():
    rng = np.random.default_rng(2)
    s = rng.uniform(LO, HI, size=(2000, 6)).astype(np.float32)
    s = s[(s[:, 0] / 5.4) ** 2 + (s[:, 1] / 2.4) ** 2 > 1.05]  # outside the ellipse the slack constraint is inactive
    p = rng.normal(size=s.shape).astype(np.float32)
    wc = reach.make_game("wc-hj", SPEC)
    hj_game = reach.make_game("hocbf-hj", SPEC, SLACK)
    def h(g):
        return np.asarray(jax.jit(jax.vmap(lambda x, q: g.hamiltonian(x, 0.0, 0.0, q)))(s, p))
    np.testing.assert_allclose(h(hj_game), h(wc), rtol=1e-6, atol=1e-5)


def _independent_fallback_count(params, shape):
    """Count grid states with empty U~_B from hocbf.pairwise_constraint and numpy boxes."""
    s = mesh(shape).astype(np.float32)
    G, H, c = hocbf.pairwise_constraint(s, params, SPEC)
    def box(steer, accel, v):
        lo = np.stack([np.full(len(v), steer[0]), np.where(v <= SPEC.speed_range[0], 0.0, accel[0])], -1)
        hi = np.stack([np.full(len(v), steer[1]), np.where(v >= SPEC.speed_range[1], 0.0, accel[1])], -1)
        return lo, hi
    lo_a, hi_a = box(SPEC.steer_bounds_a, SPEC.accel_bounds_a, s[:, 3])
    lo_b, hi_b = box(SPEC.steer_bounds_b, SPEC.accel_bounds_b, s[:, 5])
    best = (np.maximum(G * lo_a, G * hi_a) + np.maximum(H * lo_b, H * hi_b)).sum(1) + c
    return int(np.sum(best < 0))


def test_fallback_count_is_recorded():
    params = {"family": "linear", "alpha1": [0.5], "alpha2": [0.5]}
    shape = (9, 7, 3, 5, 3, 5)
    table = reach.synthesize("hocbf-hj", SPEC, grid=shape, params=params, progress=False, horizon=0.2)
    expected = _independent_fallback_count(params, shape)
    assert expected > 0
    assert table.metadata["fallback_states"] == expected
    assert table.metadata["fallback_fraction"] == pytest.approx(expected / np.prod(shape))
    assert table.params["alpha1"] == [0.5] and table.concept == "hocbf-hj"


# --------------------------------------------------------------------------- refinement


def test_higher_accuracy_does_not_shrink_unsafe_set():
    low, high = solved("wc-hj", accuracy="low"), solved("wc-hj")
    print(f"unsafe: low {np.mean(low < 0):.4f}, high {np.mean(high < 0):.4f}")
    assert np.mean(high < 0) >= np.mean(low < 0)
    assert np.mean((low < 0) & (high >= 0)) < 0.005  # what low calls unsafe, high does too


def test_grid_refinement_does_not_shrink_unsafe_set():
    # Refining the heading and speed axes (3 -> 5 nodes each; the fine grid contains every coarse
    # node). Refining dx-dy from a 5 m x 2.7 m grid instead SHRINKS the unsafe set a little (the
    # coarse grid's dissipation smears the ellipse outward): see docs/reach.md.
    coarse = solved("wc-hj", shape=(9, 7, 3, 3, 3, 3), horizon=1.0)
    fine = solved("wc-hj", shape=(9, 7, 5, 5, 5, 5), horizon=1.0)[:, :, ::2, ::2, ::2, ::2]
    print(f"unsafe at the coarse nodes: coarse {np.mean(coarse < 0):.4f}, fine {np.mean(fine < 0):.4f}")
    assert np.mean(fine < 0) >= np.mean(coarse < 0)
    assert np.mean((coarse < 0) & (fine >= 0)) < 0.005


# --------------------------------------------------------------------------- explicit grid box

BOX = ((-12.0, -4.0, -0.3, 5.0, -0.3, -10.0), (12.0, 4.0, 0.3, 30.0, 0.3, 10.0))  # not the default domain


def test_synthesize_solves_on_an_explicit_box():
    shape = (13, 9, 3, 5, 3, 5)
    table = reach.synthesize("brake", SPEC, grid=shape, box=BOX, progress=False)
    np.testing.assert_allclose(table.lo, BOX[0], atol=1e-6)
    np.testing.assert_allclose(table.hi, BOX[1], atol=1e-6)
    assert table.shape == shape and table.metadata["grid"]["lo"] == list(BOX[0])
    assert table.metadata["grid_preset"] == "13,9,3,5,3,5"
    # The solve is of this box: its nodes against the closed form (independent of the PDE) at the same nodes.
    exact = reach.closed_form_value("brake", table.node_states(), SPEC)
    err = np.abs(table.values.reshape(-1) - exact)
    assert err.mean() < 0.1 and np.mean((table.values.reshape(-1) < 0) == (exact < 0)) > 0.97
    exact_table = reach.synthesize("brake", SPEC, grid=shape, box=BOX, method="closed-form")
    np.testing.assert_array_equal(exact_table.values.reshape(-1), exact.astype(np.float32))


@pytest.mark.parametrize("box", [((0,) * 6, (1,) * 5), ((0,) * 6, (0,) * 6), ((0,) * 6, (1, 1, 1, 1, 1, np.inf)), 3])
def test_synthesize_refuses_a_bad_box(box):
    with pytest.raises(ValueError, match="grid box"):
        reach.synthesize("brake", SPEC, grid=(3,) * 6, box=box, method="closed-form")


def test_oracles_rebuild_on_the_tables_own_box():
    """The zero-steering oracle of a table on a non-default box solves on that box (before the box hook it
    could only solve on the default domain and reported itself as not run)."""
    from loganalytics.reach import verify
    from loganalytics.tables import ValueTable

    shape = (13, 9, 3, 5, 3, 5)
    table = ValueTable("wc-hj", grids.axes_of(np.array(BOX[0]), np.array(BOX[1]), shape),
                       np.zeros(shape, np.float32), SPEC.to_dict(), metadata={"method": "hj", "accuracy": "high"},
                       chart=grids.CHART)
    out = verify.verify(table, only=("zero_steering",))["zero_steering"]
    assert "error" not in out and out["grid"] == list(shape)
    # The solver's values are compared, not the table's zeros (whose error is the mean |exact value|).
    assert out["mean_abs_error"] < 0.5 * out["mean_abs_exact"]


# --------------------------------------------------------------------------- zero steering


@pytest.mark.parametrize("concept", ["wc-hj", "brake"])
def test_zero_steering_bounds_solve_like_a_vanishing_bound(concept):
    """Steering bounds (0, 0) are legal and solve like the limit of small bounds (the 1e-9 stand-in used before);
    at heading 0 without steering the game is 1-D, so the heading-0 nodes match the exact 1-D game's sign."""
    from loganalytics.reach.verify import exact_1d_value

    shape = (21, 5, 3, 7, 3, 7)
    zero = SPEC.replace(steer_bounds_a=(0, 0), steer_bounds_b=(0, 0))
    tiny = SPEC.replace(steer_bounds_a=(-1e-9, 1e-9), steer_bounds_b=(-1e-9, 1e-9))
    v0, v1 = (reach.synthesize(concept, s, grid=shape, progress=False, check_closed_form=False) for s in (zero, tiny))
    assert np.isfinite(v0.values).all()
    # Where V >= -1 (the exact value's range) the two agree to 1e-4; below -1 is the scheme's undershoot at
    # grid corners (docs/results.md), which amplifies any difference (2.5e-3 there on the +-0.3 rad box).
    physical = (v0.values >= -1) & (v1.values >= -1)
    assert physical.mean() > 0.9
    assert np.abs(v0.values.astype(np.float64) - v1.values)[physical].max() < 1e-4
    s = v0.node_states()
    keep = (s[:, 2] == 0) & (s[:, 4] == 0) & (s[:, 5] > 0) & (s[:, 5] < 45) & (s[:, 3] > 0) & (s[:, 3] < 45)
    play = "game" if concept == "wc-hj" else concept
    exact = exact_1d_value(s[keep, 0], s[keep, 1], s[keep, 3], s[keep, 5], SPEC, play)
    far = np.abs(exact) > 0.5
    assert np.mean((v0.values.reshape(-1)[keep][far] < 0) == (exact[far] < 0)) > 0.97
