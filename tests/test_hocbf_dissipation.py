"""HOCBF-HJ's gradient-aware dissipation bound (HocbfGame.partial_max_magnitudes).

The bound must cover the Hamiltonian's own slopes in every node's gradient box (checked against
autodiff of the solver Hamiltonian, independent of the candidate analysis), reduce to WC-HJ's bound
where the constraint never binds, and be tight enough that HOCBF-HJ's table stays close to WC-HJ's:
with the old full-box bound HOCBF-HJ fell below WC-HJ by > 0.05 at ~11% of a small grid's nodes
(pure dissipation: the ``dv`` row got ``|brake| + |accel|`` where both cars brake).
"""

import dataclasses

import hj_reachability as hj
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _bounds import sampled_partials_max
from loganalytics import reach
from loganalytics.reach import grids
from loganalytics.reach.games import WorstCaseGame
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
PARAMS = reach.synthesize_module.resolve_params(None)  # the shipped parameters: their constraint binds
LO, HI, _ = grids.grid_preset("default")


def _states_with_terms(game, n, seed):
    """Chart states (n, 18) on the default domain (some on the speed limits) with the state terms."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(LO, HI, size=(n, 6))
    edge = rng.random(n) < 0.2
    s[edge, 3] = rng.choice([LO[3], HI[3]], size=edge.sum())
    s = jnp.asarray(s, jnp.float32)
    terms = jax.jit(jax.vmap(lambda x: game.state_terms(game.to_physical(x))))(s)
    return jnp.concatenate([s, terms], -1), np.asarray(terms)


def _boxes(rng, shape, widths=(0.0, 0.05, 0.5)):
    centre = rng.normal(size=shape) * rng.choice([0.0, 0.1, 1.0], size=shape)
    width = np.abs(rng.normal(size=shape)) * rng.choice(widths, size=shape)
    return (centre - width).astype(np.float32), (centre + width).astype(np.float32)


def test_bound_covers_sampled_hamiltonian_slopes_where_the_constraint_binds():
    game = reach.make_game("hocbf-hj", SPEC, PARAMS)
    s, terms = _states_with_terms(game, 3000, 0)
    G, r = terms[:, :2], terms[:, 2:8]
    # keep states where the game is constrained: a contender corner excluded, a chord present, or an ego
    # control of the (unsaturated) box violating the cut at some candidate
    corners = np.array([[w, a] for w in SPEC.steer_bounds_a for a in SPEC.accel_bounds_a])
    ego_cut = (np.fmin.reduce(r, axis=1) + (G @ corners.T).min(1)) < 0  # NaN (no candidate): False
    binding = (np.isnan(r[:, :4]).any(1) & ~np.isnan(r).all(1)) | ~np.isnan(r[:, 4]) | ego_cut
    s = s[binding]
    assert len(s) > 300
    rng = np.random.default_rng(1)
    # every axis of a box has some width: a zero-width axis gets no dissipation (its coefficient multiplies
    # p_R - p_L = 0), and at its exact ties jnp.minimum's autodiff splits between two pieces
    lo, hi = _boxes(rng, (len(s), 6), widths=(1e-3, 0.05, 0.5))
    bound = np.asarray(game.partial_max_magnitudes(s, 0.0, 0.0, hj.sets.Box(jnp.asarray(lo), jnp.asarray(hi))))
    # the same bound when the terms are not appended (computed inside)
    bound_plain = np.asarray(game.partial_max_magnitudes(s[:, :6], 0.0, 0.0, hj.sets.Box(jnp.asarray(lo),
                                                                                          jnp.asarray(hi))))
    np.testing.assert_allclose(bound_plain, bound, rtol=1e-5, atol=1e-4)
    worst = sampled_partials_max(game, s, lo, hi, rng, draws=40)
    assert np.all(worst <= bound + 1e-4)


def test_bound_is_wc_hj_bound_where_the_constraint_never_binds():
    slack = {"family": "linear", "alpha1": [1e4], "alpha2": [1e4]}
    game = reach.make_game("hocbf-hj", SPEC, slack)

    @dataclasses.dataclass(frozen=True)
    class LaxFriedrichsWorstCase(WorstCaseGame):
        GODUNOV_STEERING = False

    wc = LaxFriedrichsWorstCase(spec=SPEC, chart=grids.CHART)
    s, terms = _states_with_terms(game, 2000, 2)
    lo, hi = _boxes(np.random.default_rng(3), (len(s), 6))
    box = hj.sets.Box(jnp.asarray(lo), jnp.asarray(hi))
    np.testing.assert_array_equal(np.asarray(game.partial_max_magnitudes(s, 0.0, 0.0, box)),
                                  np.asarray(wc.partial_max_magnitudes(s[:, :6], 0.0, 0.0, box)))


@pytest.fixture(scope="module")
def small_tables():
    """WC-HJ and HOCBF-HJ (shipped parameters) on an 11 x 7 x 5^4 grid of the default domain (~20 s)."""
    lo, hi, shape, _ = grids.parse_grid("11,7,5,5,5,5")
    wc = reach.solve_tube(reach.make_game("wc-hj", SPEC), lo, hi, shape, SPEC.horizon, "high")[0]
    hocbf = reach.solve_tube(reach.make_game("hocbf-hj", SPEC, PARAMS), lo, hi, shape, SPEC.horizon, "high")[0]
    return wc, hocbf


def test_hocbf_table_rarely_falls_below_wc(small_tables):
    """HOCBF-HJ's restricted contender raises V; its restricted ego can lower it, but only rarely (its
    Hamiltonian is below WC-HJ's at ~2% of the nodes at WC-HJ's gradient). Measured: 1.6% of the nodes
    below WC-HJ - 0.05 (0.3% below - 0.2) with this bound, 10.7% (6.6%) with the old full-box bound
    (headings +-0.6 rad; on the +-0.3 rad default domain 1.2% (0.2%) against 14.3% (10.3%))."""
    wc, hocbf = small_tables
    assert np.mean(hocbf < wc - 0.05) < 0.04
    assert np.mean(hocbf < wc - 0.2) < 0.02
