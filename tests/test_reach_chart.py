"""The solver's relative-speed chart, its gradient-aware dissipation bound and the heading boundary:
the chart game against the physical game, the bound against the Hamiltonian's own derivatives, the
zero-steering game against its exact 1-D solution, and heading-edge values against V >= min l = -1."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _bounds import sampled_partials_max
from loganalytics import reach
from loganalytics.reach import grids
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
LO, HI, _ = grids.grid_preset("default")
PARAMS = {"family": "linear", "alpha1": [2.0], "alpha2": [2.0]}


def _chart_states(n, seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(LO, HI, size=(n, 6))
    s[: n // 8, 3] = HI[3]  # ego at the speed limit
    s[n // 8: n // 4, 5] = -s[n // 8: n // 4, 3]  # contender stopped (v_b = 0)
    return s.astype(np.float32)


@pytest.mark.parametrize("concept", ["wc-hj", "hocbf-hj", "brake"])
def test_chart_hamiltonian_equals_the_physical_one_under_the_chain_rule(concept):
    # V_chart(s_c) = V_phys(phi(s_c)) with phi(v_a, dv) = (v_a, v_a + dv): the chart gradient of a
    # physical gradient p is q = J^T p = (p0, p1, p2, p3 + p5, p4, p5), formed here by hand.
    s = _chart_states(3000, 0)
    phys = s.copy()
    phys[:, 5] += phys[:, 3]
    p = np.random.default_rng(1).normal(size=s.shape).astype(np.float32)
    q = p.copy()
    q[:, 3] += p[:, 5]
    params = PARAMS if concept == "hocbf-hj" else None
    rel = reach.make_game(concept, SPEC, params, chart="relative")
    ref = reach.make_game(concept, SPEC, params, chart="physical")
    def h(g, x, y):
        return np.asarray(jax.jit(jax.vmap(lambda a, b: g.hamiltonian(a, 0.0, 0.0, b)))(x, y))
    np.testing.assert_allclose(h(rel, s, q), h(ref, phys, p), rtol=1e-5, atol=1e-4)


def test_chart_rate_of_dv_is_the_acceleration_difference_with_saturation():
    game = reach.make_game("wc-hj", SPEC, chart="relative")
    s = jnp.asarray([[0.0, 0.0, 0.1, 20.0, -0.1, 5.0],     # v_b = 25
                     [0.0, 0.0, 0.0, 45.0, 0.0, -10.0],    # ego at v_max: its +4 has no effect
                     [0.0, 0.0, 0.0, 10.0, 0.0, -10.0]])   # contender stopped: its -6 has no effect
    u_a = jnp.asarray([0.01, 4.0])
    u_b = jnp.asarray([0.02, -6.0])
    rate = np.asarray(jax.vmap(lambda x: game(x, u_a, u_b, 0.0))(s))
    np.testing.assert_allclose(rate[:, 5], [-10.0, -6.0, -4.0], atol=1e-6)
    np.testing.assert_allclose(rate[:, 3], [4.0, 0.0, 4.0], atol=1e-6)
    np.testing.assert_allclose(rate[0, 4], 25.0 / SPEC.wheelbase * 0.02, rtol=1e-6)


@pytest.mark.parametrize("concept", ["wc-hj", "hocbf-hj"])
def test_dissipation_bound_covers_the_hamiltonian_slopes_in_the_gradient_box(concept):
    """|dH/dq_i| at gradients sampled in each state's box never exceeds the local-local bound."""
    import hj_reachability as hj

    game = reach.make_game(concept, SPEC, PARAMS if concept == "hocbf-hj" else None, chart="relative")
    rng = np.random.default_rng(3)
    s = _chart_states(400, 4)
    centre = rng.normal(size=s.shape)
    width = np.abs(rng.normal(size=s.shape)) * rng.choice([0.0, 0.1, 2.0], size=s.shape)
    lo, hi = (centre - width).astype(np.float32), (centre + width).astype(np.float32)
    bound = np.asarray(game.partial_max_magnitudes(jnp.asarray(s), 0.0, 0.0, hj.sets.Box(jnp.asarray(lo),
                                                                                          jnp.asarray(hi))))
    assert bound.shape == s.shape
    worst = sampled_partials_max(game, s, lo, hi, rng, draws=20)
    assert np.all(worst <= bound + 1e-4)
    if concept == "wc-hj":
        # where both pick the same extreme acceleration the dv axis gets no dissipation (the point of the bound)
        assert np.mean(bound[:, 5] < 1e-6) > 0.05


def _exact_1d(dx, dy, v_a, v_b, spec, n=4001):
    """min over [0, T] of l under the 1-D bang-bang play, dense in time (independent of the solver)."""
    t = np.linspace(0.0, spec.horizon, n)[None, :]
    behind = (dx < 0)[:, None]
    a_a = np.where(behind, spec.accel_bounds_a[1], spec.accel_bounds_a[0])
    a_b = np.where(behind, spec.accel_bounds_b[1], spec.accel_bounds_b[0])
    v_lo, v_hi = spec.speed_range

    def pos(v0, a):
        ts = np.maximum(np.where(a > 0, (v_hi - v0[:, None]) / a, (v_lo - v0[:, None]) / a), 0.0)
        tc = np.minimum(t, ts)
        return v0[:, None] * tc + 0.5 * a * tc ** 2 + (v0[:, None] + a * tc) * (t - tc)

    gap = dx[:, None] + pos(v_b, a_b) - pos(v_a, a_a)
    m = np.where(np.any(gap[:, 1:] * gap[:, :-1] <= 0, axis=1), 0.0, np.abs(gap).min(1))
    return (m / spec.ellipse[0]) ** 2 + (dy / spec.ellipse[1]) ** 2 - 1.0


def _zero_steering_errors(chart, dissipation, shape=(21, 7, 3, 7, 3, 7)):
    spec = SPEC.replace(steer_bounds_a=(-1e-9, 1e-9), steer_bounds_b=(-1e-9, 1e-9))
    table = reach.synthesize("wc-hj", spec, grid=shape, progress=False, chart=chart, dissipation=dissipation)
    s = table.node_states()
    idx = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    keep = (np.abs(s[:, 2]) < 1e-9) & (np.abs(s[:, 4]) < 1e-9)
    for d in (3, 5):
        keep &= (idx[d].reshape(-1) > 0) & (idx[d].reshape(-1) < shape[d] - 1)
    keep &= (s[:, 5] > 0) & (s[:, 5] < 45) & (s[:, 3] > 0) & (s[:, 3] < 45)
    got = table.values.reshape(-1)[keep].astype(np.float64)
    exact = _exact_1d(s[keep, 0], s[keep, 1], s[keep, 3], s[keep, 5], SPEC)
    unsafe = exact < 0
    return np.abs(got - exact).mean(), np.sum(unsafe & (got >= 0)) / max(1, unsafe.sum())


def test_zero_steering_game_is_close_to_its_exact_solution():
    mean, optimistic = _zero_steering_errors("relative", "local-local")
    old_mean, old_optimistic = _zero_steering_errors("physical", "global")
    print(f"relative chart + local-local: {mean:.3f} / {optimistic:.4f}; physical + global: {old_mean:.3f} / "
          f"{old_optimistic:.4f}")
    # measured on this 21 x 7 x 3 x 7 x 3 x 7 grid (v_a spacing 7.5 m/s, dx 2 m): 0.080 / 0 against
    # 0.401 / 10.9 % for the previous scheme; the shipped resolution's figures are in docs/reach.md
    assert mean < 0.1 and optimistic < 0.01
    assert old_mean > 3 * mean and old_optimistic > 0.05  # the scheme this replaced, on the same grid


def _heading_edge_min(heading_bc, shape=(15, 7, 5, 5, 5, 5)):
    table = reach.synthesize("wc-hj", SPEC, grid=shape, progress=False, heading_bc=heading_bc, horizon=1.0)
    s = table.node_states()
    idx = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    edge = np.zeros(s.shape[0], bool)
    for d in (2, 4):
        edge |= (idx[d].reshape(-1) == 0) | (idx[d].reshape(-1) == shape[d] - 1)
    physical = (s[:, 5] >= 0) & (s[:, 5] <= 45)
    return float(table.values.reshape(-1)[edge & physical].min())


def test_heading_edge_values_stay_near_the_exact_lower_bound():
    # The exact V is a minimum of l over a trajectory, so V >= min l = -1 everywhere.
    flat = _heading_edge_min("constant")
    linear = _heading_edge_min("linear")
    print(f"heading-edge min V: constant ghosts {flat:.3f}, linear ghosts {linear:.3f}")
    # measured: -1.446 with flat ghosts (coarse dy cells: 2.7 m against the 2.4 m semi-axis) and
    # -8.50 with linear ones on this 15 x 7 x 5^4 grid, T = 1 s
    assert flat > -1.5
    assert linear < -3.0  # the boundary this replaced runs away below the bound
