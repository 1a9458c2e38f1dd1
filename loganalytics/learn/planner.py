"""The HOCBF-CLF QP planner of Xiao & Belta: a simple car reaching a goal around a circular obstacle.

Car state ``x = (px, py, theta, v)`` [m, m, rad, m/s], control ``u = (w, a)`` with ``w = tan delta``
(docs/design.md §3). At every step (zero-order hold over ``dt``) the planner solves

    min_{u, delta}  u^T Q u + p_slack delta^2
    s.t.  L_f V + L_g V u + lambda V <= delta                 (CLF, relaxed by the slack delta)
          G u + c >= 0                                         (HOCBF of b, relative degree 2)
          u in [w_lo, w_hi] x [a_lo, a_hi]

with the obstacle barrier ``b(x) = |p - p_ob|^2 - r_ob^2`` and the CLF
``V(x) = |p' - v_des(p)|^2``, ``p' = v (cos theta, sin theta)``,
``v_des(p) = v_cruise (p_goal - p) / sqrt(|p_goal - p|^2 + d_s^2)``: ``V = 0`` means the car moves
toward the goal at cruise speed, slowing within ``d_s`` of it, so the distance to the goal
decays. (A CLF on the distance itself has relative degree 2 and no control in its first
derivative; this velocity-tracking form is the usual relative-degree-1 stand-in.) All Lie
derivatives come from :mod:`loganalytics.hocbf` (autodiff); the relative degree of ``b`` is
checked with :func:`loganalytics.hocbf.relative_degree`.

The QP (2 controls + 1 slack) is solved exactly by :func:`loganalytics.learn.qp.solve_qp`. The
slack keeps the CLF always satisfiable, so a QP is infeasible only when the HOCBF constraint
cannot be met inside the control box; that step is flagged and the planner applies the box
vertex that maximizes ``G u`` (the least-violating control). Rollouts are ``lax.scan`` over time,
vmapped over initial conditions; a rollout freezes once within ``goal_tol`` of the goal.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from loganalytics import dynamics
from loganalytics import hocbf as core
from loganalytics.learn.qp import solve_qp
from loganalytics.spec import ConceptSpec

# Ground truth of the paper's circular-obstacle study: alpha_i(x) = p_i1 x^p_i2 with
# p_1 = [0.54, 1.16] for alpha_1 and p_2 = [0.68, 1.11] for alpha_2 (p_i1 coefficient, p_i2 exponent).
GROUND_TRUTH = {"family": "power", "alpha1": [0.54, 1.16], "alpha2": [0.68, 1.11]}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """The reach-avoid problem. SI units; ``steer_bounds`` are bounds on ``w = tan delta``."""

    obstacle: tuple[float, float] = (0.0, 0.0)
    radius: float = 2.0
    goal: tuple[float, float] = (12.0, 0.0)
    wheelbase: float = 2.0
    steer_bounds: tuple[float, float] = (-1.0, 1.0)
    accel_bounds: tuple[float, float] = (-4.0, 2.0)
    v_max: float = 8.0
    cruise_speed: float = 4.0
    slow_radius: float = 3.0  # d_s
    clf_rate: float = 1.0  # lambda
    control_weights: tuple[float, float] = (1.0, 1.0)  # Q diagonal for (w, a)
    slack_weight: float = 10.0
    dt: float = 0.05
    horizon: float = 12.0
    goal_tol: float = 0.5

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))

    def spec(self) -> ConceptSpec:
        """The ego-car bounds as a concept spec (wheelbase, steer/accel bounds, speed range)."""
        return ConceptSpec(wheelbase=self.wheelbase, steer_bounds_a=self.steer_bounds,
                           accel_bounds_a=self.accel_bounds, speed_range=(0.0, self.v_max))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def car_system(wheelbase: float) -> core.ControlAffineSystem:
    """The simple car as a control-affine system ``x' = f(x) + g(x) u`` (no contender)."""

    def f(x):
        return jnp.stack([x[3] * jnp.cos(x[2]), x[3] * jnp.sin(x[2]), 0.0 * x[3], 0.0 * x[3]])

    def g(x):
        return jnp.zeros((4, 2), x.dtype).at[2, 0].set(x[3] / wheelbase).at[3, 1].set(1.0)

    return core.ControlAffineSystem(f=f, g=g)


def circle_barrier(center: Sequence[float], radius: float) -> Callable:
    """``b(x) = |p - center|^2 - radius^2`` on the position ``p = x[:2]`` [m^2]; negative inside."""
    cx, cy = (float(c) for c in center)

    def barrier(x):
        return (x[0] - cx) ** 2 + (x[1] - cy) ** 2 - radius**2

    return barrier


def goal_clf(sc: Scenario) -> Callable:
    """``V(x) = |p' - v_des(p)|^2`` [m^2/s^2] (module docstring)."""
    gx, gy = sc.goal

    def clf(x):
        e = jnp.array([gx, gy]) - x[:2]
        v_des = sc.cruise_speed * e / jnp.sqrt(e @ e + sc.slow_radius**2)
        vel = x[3] * jnp.array([jnp.cos(x[2]), jnp.sin(x[2])])
        d = vel - v_des
        return d @ d

    return clf


def _alphas(family: str, p):
    fam = core.alpha_family(family)
    return [functools.partial(fam.fn, p[0]), functools.partial(fam.fn, p[1])]


def qp_control(sc: Scenario, family: str, p, x):
    """``(u (2,), feasible bool, slack)`` of the HOCBF-CLF QP at one state ``x`` (4,), for the alpha
    family ``family`` with constrained parameters ``p`` (2, n_params) (a traced array)."""
    system = car_system(sc.wheelbase)
    barrier = circle_barrier(sc.obstacle, sc.radius)
    G, _, c, _ = core.constraint_terms(x, barrier, system, _alphas(family, p))
    V, dV = jax.value_and_grad(goal_clf(sc))(x)
    lf_v, lg_v = dV @ system.f(x), dV @ system.g(x)
    (w_lo, w_hi), (a_lo, a_hi) = sc.steer_bounds, sc.accel_bounds
    qw, qa = sc.control_weights
    P = 2.0 * jnp.diag(jnp.array([qw, qa, sc.slack_weight]))
    A = jnp.stack([
        jnp.array([lg_v[0], lg_v[1], -1.0]),        # CLF: Lg V u - delta <= -Lf V - lambda V
        jnp.array([-G[0], -G[1], 0.0]),             # HOCBF: -G u <= c
        jnp.array([1.0, 0.0, 0.0]), jnp.array([-1.0, 0.0, 0.0]),
        jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, -1.0, 0.0]),
    ])
    b = jnp.array([-lf_v - sc.clf_rate * V, c, w_hi, -w_lo, a_hi, -a_lo])
    z, feasible = solve_qp(P, jnp.zeros(3), A, b)
    fallback = jnp.where(G >= 0, jnp.array([w_hi, a_hi]), jnp.array([w_lo, a_lo]))  # argmax of G u on the box
    u = jnp.where(feasible, z[:2], fallback)
    return jnp.clip(u, jnp.array([w_lo, a_lo]), jnp.array([w_hi, a_hi])), feasible, z[2]


def rk4_step(sc: Scenario, x, u):
    """One RK4 step of the car over ``dt`` with ``u`` held (speed saturated at [0, v_max])."""
    spec = sc.spec()
    fn = lambda s: dynamics.car_dynamics(s, u, spec)  # noqa: E731
    k1 = fn(x)
    k2 = fn(x + 0.5 * sc.dt * k1)
    k3 = fn(x + 0.5 * sc.dt * k2)
    k4 = fn(x + sc.dt * k3)
    out = x + sc.dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out.at[3].set(jnp.clip(out[3], 0.0, sc.v_max))


@functools.lru_cache(maxsize=16)
def _rollout_fn(sc: Scenario, family: str):
    """Jitted ``(p, x0 (B, 4)) -> dict`` for one scenario and alpha family (parameters traced, so
    re-planning with another learned ``p`` of the same family reuses the compilation)."""
    system, barrier = car_system(sc.wheelbase), circle_barrier(sc.obstacle, sc.radius)
    goal = jnp.asarray(sc.goal, jnp.float32)

    def one(p, x0):
        psi1 = core.psi_chain(barrier, system, _alphas(family, p))[-1]

        def body(x, _):
            active = jnp.linalg.norm(x[:2] - goal) > sc.goal_tol
            u, feasible, _ = qp_control(sc, family, p, x)
            u = jnp.where(active, u, 0.0)
            x_next = jnp.where(active, rk4_step(sc, x, u), x)
            return x_next, (x_next, u, feasible | ~active, active)

        _, (xs, us, feas, act) = jax.lax.scan(body, x0, None, length=sc.n_steps)
        xs = jnp.concatenate([x0[None], xs])
        return {"states": xs, "controls": us, "feasible": feas, "active": act,
                "barrier": jax.vmap(barrier)(xs), "psi1": jax.vmap(psi1)(xs)}

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


class Planner:
    """The planner of a scenario with the HOCBF's alphas given as a learned-parameter mapping."""

    def __init__(self, scenario: Scenario, params: Mapping[str, Any]):
        self.scenario = scenario
        self.params = core.validate_params(params, degree=2)
        self.family = self.params["family"]
        self._p = jnp.asarray([self.params["alpha1"], self.params["alpha2"]], jnp.float32)

    def control(self, x):
        """``(u (2,), feasible bool, slack)`` of the QP at one state ``x`` (4,)."""
        return qp_control(self.scenario, self.family, self._p, jnp.asarray(x, jnp.float32))

    def step(self, x, u):
        return rk4_step(self.scenario, x, u)

    def rollout(self, x0):
        """Roll out from ``x0`` (B, 4). Returns numpy arrays:

        ``states`` (B, T+1, 4), ``controls`` (B, T, 2), ``feasible`` (B, T) bool,
        ``active`` (B, T) bool (False once the goal was reached; controls there are zero),
        ``barrier`` (B, T+1) and ``psi1`` (B, T+1) under the planner's own alphas.
        """
        out = _rollout_fn(self.scenario, self.family)(self._p, jnp.asarray(x0, jnp.float32))
        return {k: np.asarray(v) for k, v in out.items()}


@functools.lru_cache(maxsize=16)
def _safe_set_fn(sc: Scenario, family: str):
    """Jitted ``(p, states (N, 4), margin) -> (N,) bool``: ``b >= 0`` and ``psi_1 >= margin``."""
    system, barrier = car_system(sc.wheelbase), circle_barrier(sc.obstacle, sc.radius)

    def one(p, x, margin):
        psi1 = core.psi_chain(barrier, system, _alphas(family, p))[-1]
        return (barrier(x) >= 0) & (psi1(x) >= margin)

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None)))


def initial_conditions(sc: Scenario, n: int, seed: int, params: Mapping[str, Any] | None = GROUND_TRUTH,
                       margin: float = 0.0) -> np.ndarray:
    """Seeded random starts (n, 4): 8-14 m before the obstacle, +-4 m laterally, heading toward the
    goal +-0.3 rad, speed 2-6 m/s.

    With ``params`` (default: the ground truth), only starts inside that HOCBF's safe set
    (``b >= 0`` and ``psi_1 >= margin``) are kept (rejection sampling, still seeded): the HOCBF
    guarantees forward invariance only from inside it.
    """
    rng = np.random.default_rng(seed)
    keep_fn = None
    if params is not None:
        valid = core.validate_params(params, degree=2)
        p = jnp.asarray([valid["alpha1"], valid["alpha2"]], jnp.float32)
        fn = _safe_set_fn(sc, valid["family"])
        keep_fn = lambda x: fn(p, x, margin)  # noqa: E731
    out, have = [], 0
    for _ in range(100):
        m = max(2 * (n - have), 16)
        ox, oy = sc.obstacle
        px = ox - rng.uniform(8.0, 14.0, m)
        py = oy + rng.uniform(-4.0, 4.0, m)
        heading = np.arctan2(sc.goal[1] - py, sc.goal[0] - px) + rng.uniform(-0.3, 0.3, m)
        speed = rng.uniform(2.0, 6.0, m)
        x = np.stack([px, py, heading, speed], axis=1).astype(np.float32)
        if keep_fn is not None:
            x = x[np.asarray(keep_fn(jnp.asarray(x)))]
        out.append(x)
        have += len(x)
        if have >= n:
            return np.concatenate(out)[:n]
    raise ValueError("could not sample initial conditions inside the safe set; check the scenario")


def demonstrations(rollout: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Flatten rollouts into ``(states (N, 4), controls (N, 2), counts)``.

    Keeps the steps that are active (goal not yet reached) and whose QP was feasible; the
    infeasible steps (the applied fallback control does not satisfy the HOCBF) are dropped
    and counted in ``counts["infeasible"]``.
    """
    states = rollout["states"][:, :-1]
    act, feas = rollout["active"], rollout["feasible"]
    keep = act & feas
    counts = {"steps": int(act.size), "active": int(act.sum()), "infeasible": int((act & ~feas).sum()),
              "kept": int(keep.sum())}
    return states[keep].astype(np.float32), rollout["controls"][keep].astype(np.float32), counts


def check_relative_degree(sc: Scenario, seed: int = 0) -> int:
    """The relative degree of the obstacle barrier for the car (2), found numerically."""
    samples = initial_conditions(sc, 64, seed)
    return core.relative_degree(circle_barrier(sc.obstacle, sc.radius), car_system(sc.wheelbase), samples)


def summary(rollout: Mapping[str, np.ndarray], sc: Scenario) -> dict[str, Any]:
    """Counts for a batch of rollouts: reached goal, infeasible QP steps, collisions, min barrier."""
    act = rollout["active"]
    reached = ~act[:, -1]
    dist = np.sqrt(np.maximum(rollout["barrier"] + sc.radius**2, 0.0))
    return {
        "rollouts": int(act.shape[0]),
        "reached_goal": int(reached.sum()),
        "infeasible_steps": int((act & ~rollout["feasible"]).sum()),
        "rollouts_with_infeasible_steps": int(np.any(act & ~rollout["feasible"], axis=1).sum()),
        "collisions": int(np.any(rollout["barrier"] < 0, axis=1).sum()),
        "min_clearance_m": float(np.min(dist) - sc.radius),
    }


def mean_path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean over rollouts and time of the position distance between two rollouts' states (B, T, 4) [m]."""
    return float(np.mean(np.linalg.norm(a[..., :2] - b[..., :2], axis=-1)))


__all__ = [
    "GROUND_TRUTH", "Scenario", "Planner", "car_system", "circle_barrier", "goal_clf", "initial_conditions",
    "demonstrations", "check_relative_degree", "summary", "mean_path_distance",
]
