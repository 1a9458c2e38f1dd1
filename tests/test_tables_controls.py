"""safe_controls: the half-plane cut of the ego box, checked against the foundation's dynamics."""

import itertools

import numpy as np
import pytest

from loganalytics import dynamics, tables
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()


def affine_table(coef, offset=0.0):
    axes = (np.linspace(-20, 20, 5), np.linspace(-8, 8, 3), np.linspace(-1.2, 1.2, 3), np.linspace(0, 30, 4),
            np.linspace(-1.2, 1.2, 3), np.linspace(0, 30, 4))
    mesh = np.meshgrid(*axes, indexing="ij")
    values = (sum(c * m for c, m in zip(coef, mesh, strict=True)) + offset).astype(np.float32)
    return tables.ValueTable("wc-hj", axes, values, SPEC.to_dict())


def brute_force_margin(coef, states, u_a):
    """(N,) min over the contender box vertices of grad V . (f + g u_a + h u_b), from loganalytics.dynamics."""
    f = np.asarray(dynamics.f(states), np.float64)
    g = np.asarray(dynamics.g(states, SPEC), np.float64)
    h = np.asarray(dynamics.h(states, SPEC), np.float64)
    verts = itertools.product(SPEC.steer_bounds_b, SPEC.accel_bounds_b)
    return np.min([(f + g @ u_a + h @ np.array(u_b)) @ coef for u_b in verts], axis=0)


def test_hand_made_braking_table():
    # V = dx - 10 (contender ahead by more than 10 m is safe); dV/dt = v_b cos th_b - v_a cos th_a:
    # no control enters directly (normal = 0), so the set is all or nothing.
    table = affine_table([1, 0, 0, 0, 0, 0], -10)
    states = np.array([[15, 0, 0, 20, 0, 25], [15, 0, 0, 25, 0, 20]], float)
    sc = table.safe_controls(states)
    np.testing.assert_allclose(sc.normal, 0, atol=1e-4)
    np.testing.assert_allclose(sc.offset, [5, -5], atol=1e-3)
    np.testing.assert_array_equal(sc.contains([0.0, 0.0]), [True, False])
    np.testing.assert_array_equal(sc.empty, [False, True])
    np.testing.assert_array_equal(sc.lo, [-0.05, -6.0])
    np.testing.assert_array_equal(sc.hi, [0.05, 4.0])


def test_speed_gradient_cuts_the_acceleration_axis():
    # V = -v_a + v_b + 0 (safe while the contender is not slower): dV/dt = -a_a + a_b, worst a_b = -6,
    # so only a_a <= -6 keeps V from decreasing: the cut is a = -6 exactly (the box edge).
    table = affine_table([0, 0, 0, -1, 0, 1])
    sc = table.safe_controls(np.array([[0, 0, 0, 15, 0, 15]], float))
    np.testing.assert_allclose(sc.normal, [[0, -1]], atol=1e-5)
    np.testing.assert_allclose(sc.offset, [-6], atol=1e-4)
    assert sc.contains([0.0, -6.0])[0] and not sc.contains([0.0, -5.9])[0]
    assert not sc.contains([0.0, -7.0])[0]  # outside the ego box
    np.testing.assert_allclose(sc.best, [[0.0, -6.0]])
    assert not sc.empty[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_membership_matches_brute_force_over_contender_vertices(seed):
    rng = np.random.default_rng(seed)
    coef = rng.normal(size=6) * np.array([1, 1, 50, 1, 50, 1])
    table = affine_table(coef)
    states = rng.uniform(table.lo, table.hi, size=(20, 6))
    sc = table.safe_controls(states)
    controls = np.array(list(itertools.product(np.linspace(-0.05, 0.05, 5), np.linspace(-6, 4, 6))))
    for u in controls:
        want = brute_force_margin(coef, states, u)
        np.testing.assert_allclose(sc.margin(u), want, rtol=1e-3, atol=1e-3)
        np.testing.assert_array_equal(sc.contains(u), sc.margin(u) >= 0)
    assert np.all(sc.margin(sc.best) >= np.max([sc.margin(u) for u in controls], axis=0) - 1e-9)
    assert np.all((sc.best >= sc.lo) & (sc.best <= sc.hi))


def test_outside_states_contain_nothing():
    table = affine_table([0, 0, 0, -1, 0, 1])
    sc = table.safe_controls(np.array([[100, 0, 0, 15, 0, 15], [np.nan] * 6]))
    assert np.isnan(sc.normal).all() and np.isnan(sc.offset).all() and np.isnan(sc.best).all()
    assert not sc.contains([0.0, -6.0]).any() and sc.empty.all()
    with pytest.raises(ValueError, match="u_a must have shape"):
        sc.contains(np.zeros((3, 2)))
