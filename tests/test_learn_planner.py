"""HOCBF-CLF planner: exact QP vs brute-force grid search, GT rollouts, infeasible steps recorded."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics.learn import hocbf as learn
from loganalytics.learn import planner as plan
from loganalytics.learn.qp import active_sets, solve_qp

W_BOX, A_BOX = (-1.0, 1.0), (-4.0, 2.0)
QW, QA, PS = 1.0, 2.0, 10.0


def planner_qp(lg_v, clf_rhs, G, c):
    """The planner's QP in z = (w, a, delta): CLF row lg_v.u - delta <= clf_rhs, HOCBF -G.u <= c, box."""
    P = 2.0 * np.diag([QW, QA, PS])
    A = np.array([[lg_v[0], lg_v[1], -1.0], [-G[0], -G[1], 0.0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    b = np.array([clf_rhs, c, W_BOX[1], -W_BOX[0], A_BOX[1], -A_BOX[0]])
    return P, np.zeros(3), A, b


def brute_force(lg_v, clf_rhs, G, c, n=801):
    w, a = np.meshgrid(np.linspace(*W_BOX, n), np.linspace(*A_BOX, n), indexing="ij")
    delta = np.maximum(0.0, lg_v[0] * w + lg_v[1] * a - clf_rhs)  # the optimal slack for each u
    cost = QW * w**2 + QA * a**2 + PS * delta**2
    ok = G[0] * w + G[1] * a + c >= 0
    return (np.min(cost[ok]) if ok.any() else np.inf), ok.any()


def test_active_sets_enumerates_all_small_subsets():
    masks = active_sets(3, 6)
    assert masks.shape == (1 + 6 + 15 + 20, 6)
    assert len({tuple(m) for m in masks}) == len(masks) and masks.sum(1).max() == 3


def test_qp_matches_brute_force_grid_search():
    rng = np.random.default_rng(0)
    solve = jax.jit(solve_qp)
    n_feasible = 0
    for _ in range(40):
        lg_v, G = rng.normal(0, 3, 2), rng.normal(0, 5, 2)
        clf_rhs, c = rng.normal(0, 4), rng.normal(-2, 4)
        z, feasible = solve(*(jnp.asarray(v, jnp.float32) for v in planner_qp(lg_v, clf_rhs, G, c)))
        best, any_ok = brute_force(lg_v, clf_rhs, G, c)
        assert bool(feasible) == bool(any_ok)
        if not any_ok:
            continue
        n_feasible += 1
        z = np.asarray(z, np.float64)
        got = QW * z[0] ** 2 + QA * z[1] ** 2 + PS * z[2] ** 2
        assert W_BOX[0] - 1e-4 <= z[0] <= W_BOX[1] + 1e-4 and A_BOX[0] - 1e-4 <= z[1] <= A_BOX[1] + 1e-4
        assert G @ z[:2] + c >= -1e-3 * (1 + np.abs(G).sum())
        assert lg_v @ z[:2] - z[2] <= clf_rhs + 1e-3 * (1 + np.abs(lg_v).sum())
        # exact optimum: never worse than the grid (up to float32), and the grid is within its resolution
        assert got <= best + 1e-3 * (1 + best)
        assert got >= best - 0.05 * (1 + best)
    assert n_feasible >= 20


def test_infeasible_qp_is_flagged_not_nan():
    # the HOCBF asks for G.u >= 100 but |G.u| <= 5 in the box
    z, feasible = jax.jit(solve_qp)(*(jnp.asarray(v, jnp.float32)
                                      for v in planner_qp([1.0, 0.0], 0.0, [1.0, 1.0], -100.0)))
    assert not bool(feasible) and np.all(np.isfinite(np.asarray(z)))


SC = dataclasses.replace(plan.Scenario(), horizon=6.0)


@pytest.fixture(scope="module")
def gt_rollout():
    starts = plan.initial_conditions(SC, 6, seed=0)
    return starts, plan.Planner(SC, plan.GROUND_TRUTH).rollout(starts)


def test_relative_degree_of_the_obstacle_is_two():
    assert plan.check_relative_degree(SC) == 2


def test_initial_conditions_are_seeded_and_inside_the_safe_set(gt_rollout):
    starts, ro = gt_rollout
    np.testing.assert_array_equal(starts, plan.initial_conditions(SC, 6, seed=0))
    assert not np.array_equal(starts, plan.initial_conditions(SC, 6, seed=1))
    assert np.all(ro["psi1"][:, 0] >= 0) and np.all(ro["barrier"][:, 0] >= 0)


def test_gt_rollouts_are_safe_feasible_and_forward_invariant(gt_rollout):
    _, ro = gt_rollout
    s = plan.summary(ro, SC)
    assert s["collisions"] == 0 and s["infeasible_steps"] == 0
    assert np.all(ro["barrier"] >= 0)
    assert np.all(ro["psi1"] >= -1e-2), "the HOCBF keeps psi_1 >= 0 along the rollouts"
    # the car makes progress toward the goal
    d0 = np.linalg.norm(ro["states"][:, 0, :2] - np.asarray(SC.goal), axis=1)
    d1 = np.linalg.norm(ro["states"][:, -1, :2] - np.asarray(SC.goal), axis=1)
    assert np.all(d1 < d0 - 5.0)


def test_demonstrations_satisfy_the_gt_constraint(gt_rollout):
    _, ro = gt_rollout
    states, controls, counts = plan.demonstrations(ro)
    assert counts["kept"] == len(states) == counts["active"] - counts["infeasible"]
    system, barrier = plan.car_system(SC.wheelbase), plan.circle_barrier(SC.obstacle, SC.radius)
    m = learn.evaluate(plan.GROUND_TRUTH, states, controls, barrier=barrier, system=system)
    assert m["frac_constraint_satisfied"] > 0.999 and m["frac_psi_nonneg"] == 1.0
    # the constraint is active on part of the data (what makes the alphas identifiable)
    G_on = learn.evaluate(plan.GROUND_TRUTH, states, controls, barrier=barrier, system=system)["p05_slack"]
    assert abs(G_on) < 1e-2


def test_infeasible_steps_are_recorded_and_rollout_continues():
    weak = dataclasses.replace(SC, steer_bounds=(-0.01, 0.01), accel_bounds=(-0.05, 0.05), horizon=4.0)
    starts = np.array([[-6.0, 0.3, 0.0, 6.0]], np.float32)  # fast, aimed at the obstacle, nearly no control
    ro = plan.Planner(weak, plan.GROUND_TRUTH).rollout(starts)
    s = plan.summary(ro, weak)
    assert s["infeasible_steps"] > 0 and s["rollouts_with_infeasible_steps"] == 1
    assert np.all(np.isfinite(ro["states"]))
    _, _, counts = plan.demonstrations(ro)
    assert counts["infeasible"] == s["infeasible_steps"]
