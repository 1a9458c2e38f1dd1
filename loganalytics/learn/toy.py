"""The circular-obstacle study of the paper (§VI-A, Fig. 3), as pure functions.

1. Demonstrations: the HOCBF-CLF planner (:mod:`loganalytics.learn.planner`) with the ground-truth
   power alphas, from seeded random starts inside the GT safe set.
2. Learning: :func:`loganalytics.learn.hocbf.fit` with each alpha family (power, linear, cubic, lc).
3. Recovery, per family:
   - ``iou``: intersection over union of the learned and GT effective-CBF zero sublevel sets
     ``{psi_1 < 0}`` over a 4-D state grid (x, y, theta, v) restricted to free space (``b >= 0``;
     inside the obstacle both sets agree trivially and would inflate the score);
   - ``iou_slice``: the same on the figure's position slice (theta = 0, v = cruise speed);
   - ``path_distance_m``: mean over time and held-out starts of the distance between the positions
     re-planned with the learned alphas and with the GT alphas (same starts, same planner);
   - fit statistics on the demonstrations (:func:`loganalytics.learn.hocbf.evaluate`).

:func:`run_study` returns plain data (JSON-ready summary plus arrays for the figure);
:func:`figure` draws Fig. 3; :func:`demo_frame` writes demonstrations in the agent-state frame layout.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from loganalytics import hocbf as core
from loganalytics.learn import hocbf as learn
from loganalytics.learn import planner as plan

FAMILY_ORDER = ("power", "linear", "cubic", "lc")


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Sizes and settings of one run. ``quick()`` and ``full()`` are the example's two modes."""

    n_demo_rollouts: int = 100
    n_replan: int = 12
    seed: int = 0
    families: tuple[str, ...] = FAMILY_ORDER
    betas: tuple[float, ...] = learn.PAPER_BETAS
    lr: float = 1e-3
    steps: int = 150_000
    tol: float = 1e-6
    chunk: int = 1000
    grid_shape: tuple[int, int, int, int] = (41, 41, 16, 12)  # x, y, theta, v
    slice_shape: tuple[int, int] = (161, 161)
    scenario: plan.Scenario = plan.Scenario()

    @classmethod
    def full(cls, **changes) -> StudyConfig:
        return dataclasses.replace(cls(), **changes)

    @classmethod
    def quick(cls, **changes) -> StudyConfig:
        base = cls(n_demo_rollouts=16, n_replan=6, lr=1e-2, steps=6000, tol=1e-5, chunk=500,
                   grid_shape=(33, 33, 12, 8), slice_shape=(121, 121),
                   scenario=dataclasses.replace(plan.Scenario(), horizon=10.0))
        return dataclasses.replace(base, **changes)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "scenario"}
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
        return out | {"scenario": self.scenario.to_dict()}


# --------------------------------------------------------------------------- effective CBF on grids


def grid_axes(sc: plan.Scenario, shape: Sequence[int]) -> tuple[np.ndarray, ...]:
    """(x, y, theta, v) axes of the evaluation grid: +-4 obstacle radii around the obstacle,
    headings over [-pi, pi), speeds over [0.5, v_max]."""
    span = 4.0 * sc.radius
    ox, oy = sc.obstacle
    nx, ny, nth, nv = shape
    return (
        np.linspace(ox - span, ox + span, nx, dtype=np.float32),
        np.linspace(oy - span, oy + span, ny, dtype=np.float32),
        np.linspace(-np.pi, np.pi, nth, endpoint=False, dtype=np.float32),
        np.linspace(0.5, sc.v_max, nv, dtype=np.float32),
    )


def effective_cbf_fn(sc: plan.Scenario, params: Mapping[str, Any]) -> Callable:
    """``states (N, 4) -> (psi_1 (N,), b (N,))`` for the scenario's barrier and ``params``
    (compiled once per scenario and family)."""
    valid = core.validate_params(params, degree=2)
    p = jnp.asarray([valid["alpha1"], valid["alpha2"]], jnp.float32)
    fn = _effective_cbf_jit(sc, valid["family"])
    return lambda states: fn(p, jnp.asarray(states, jnp.float32))


@functools.lru_cache(maxsize=16)
def _effective_cbf_jit(sc: plan.Scenario, family: str):
    system, barrier = plan.car_system(sc.wheelbase), plan.circle_barrier(sc.obstacle, sc.radius)
    fam = core.alpha_family(family)

    def one(p, x):
        psi1 = core.psi_chain(barrier, system, [functools.partial(fam.fn, p[0]), functools.partial(fam.fn, p[1])])[-1]
        return psi1(x), barrier(x)

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _mesh(axes) -> np.ndarray:
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


def sublevel_iou(psi_a: np.ndarray, psi_b: np.ndarray, where: np.ndarray | None = None) -> float:
    """IoU of ``{psi_a < 0}`` and ``{psi_b < 0}`` (over ``where`` if given); 1.0 when both are empty."""
    a, b = psi_a < 0, psi_b < 0
    if where is not None:
        a, b = a & where, b & where
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b) / union)


def position_slice(sc: plan.Scenario, shape: Sequence[int], theta: float = 0.0, speed: float | None = None):
    """States (nx*ny, 4) of the figure's position slice and its (x, y) axes."""
    x, y, _, _ = grid_axes(sc, (shape[0], shape[1], 1, 1))
    speed = sc.cruise_speed if speed is None else speed
    xx, yy = np.meshgrid(x, y, indexing="ij")
    states = np.stack([xx, yy, np.full_like(xx, theta), np.full_like(xx, speed)], -1).reshape(-1, 4)
    return states.astype(np.float32), (x, y)


# --------------------------------------------------------------------------- the study


def run_study(config: StudyConfig, progress: bool = True, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Demonstrate with the GT, learn each family, measure recovery. Returns
    ``{"summary": JSON-ready dict, "params": {family: mapping}, "arrays": {...}}``."""
    say = log or (lambda msg: None)
    sc = config.scenario
    t0 = time.perf_counter()
    degree = plan.check_relative_degree(sc, config.seed)
    system, barrier = plan.car_system(sc.wheelbase), plan.circle_barrier(sc.obstacle, sc.radius)

    gt_planner = plan.Planner(sc, plan.GROUND_TRUTH)
    starts = plan.initial_conditions(sc, config.n_demo_rollouts, config.seed)
    demo_rollout = gt_planner.rollout(starts)
    states, controls, counts = plan.demonstrations(demo_rollout)
    say(f"demonstrations: {counts['kept']} steps from {config.n_demo_rollouts} rollouts "
        f"({counts['infeasible']} infeasible QP steps dropped), relative degree {degree}")

    replan_starts = plan.initial_conditions(sc, config.n_replan, config.seed + 1_000_003)
    gt_replan = gt_planner.rollout(replan_starts)

    grid = _mesh(grid_axes(sc, config.grid_shape))
    slice_states, slice_axes = position_slice(sc, config.slice_shape)
    gt_psi, grid_b = (np.asarray(v) for v in effective_cbf_fn(sc, plan.GROUND_TRUTH)(grid))
    free = grid_b >= 0
    gt_slice, slice_b = (np.asarray(v) for v in effective_cbf_fn(sc, plan.GROUND_TRUTH)(slice_states))
    description = (f"toy circular obstacle: {counts['kept']} planner steps, {config.n_demo_rollouts} rollouts, "
                   f"seed {config.seed}, GT {plan.GROUND_TRUTH}")

    per_family: dict[str, Any] = {}
    params_out: dict[str, Any] = {}
    arrays: dict[str, Any] = {"slice_axes": slice_axes, "slice_psi": {"gt": gt_slice.reshape(config.slice_shape)},
                              "slice_b": slice_b.reshape(config.slice_shape), "replan": {"gt": gt_replan["states"]},
                              "demo_states": demo_rollout["states"], "demo_active": demo_rollout["active"],
                              "loss_history": {}}
    gt_eval = learn.evaluate(plan.GROUND_TRUTH, states, controls, barrier=barrier, system=system, betas=config.betas)
    for family in config.families:
        say(f"learning {family} ...")
        res = learn.fit(states, controls, barrier=barrier, system=system, family=family, betas=config.betas,
                        lr=config.lr, steps=config.steps, seed=config.seed, tol=config.tol, chunk=config.chunk,
                        degree=degree, description=description, progress=progress)
        params = res.params
        psi = np.asarray(effective_cbf_fn(sc, params)(grid)[0])
        psi_slice = np.asarray(effective_cbf_fn(sc, params)(slice_states)[0])
        replan = plan.Planner(sc, params).rollout(replan_starts)
        metrics = {
            "alpha1": params["alpha1"],
            "alpha2": params["alpha2"],
            "steps": res.steps,
            "converged": res.converged,
            "final_loss": res.final_loss,
            "iou": sublevel_iou(psi, gt_psi, free),
            "iou_slice": sublevel_iou(psi_slice, gt_slice, slice_b >= 0),
            "path_distance_m": plan.mean_path_distance(replan["states"], gt_replan["states"]),
            "replan": plan.summary(replan, sc),
            "fit": learn.evaluate(params, states, controls, barrier=barrier, system=system, betas=config.betas),
            "wall_s": res.provenance["wall_s"],
        }
        say(f"  {family}: iou {metrics['iou']:.3f}, path distance {metrics['path_distance_m']:.3f} m, "
            f"{res.steps} steps ({'converged' if res.converged else res.provenance['status']})")
        per_family[family] = metrics
        params_out[family] = params
        arrays["slice_psi"][family] = psi_slice.reshape(config.slice_shape)
        arrays["replan"][family] = replan["states"]
        arrays["loss_history"][family] = res.loss_history

    summary = {
        "study": "circular obstacle (paper VI-A)",
        "config": config.to_dict(),
        "ground_truth": plan.GROUND_TRUTH,
        "relative_degree": degree,
        "demonstrations": counts | {"rollouts": plan.summary(demo_rollout, sc)},
        "ground_truth_fit": gt_eval,
        "ground_truth_replan": plan.summary(gt_replan, sc),
        "grid": {"shape": list(config.grid_shape), "free_space_states": int(free.sum()),
                 "gt_unsafe_states": int(np.count_nonzero((gt_psi < 0) & free))},
        "families": per_family,
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    return {"summary": summary, "params": params_out, "arrays": arrays}


# --------------------------------------------------------------------------- outputs

COLORS = {"gt": "black", "power": "#1f77b4", "linear": "#2ca02c", "cubic": "#d62728", "lc": "#ff7f0e"}


def figure(result: Mapping[str, Any]):
    """Paper Fig. 3 as a plotly figure: left, zero level sets of the learned and GT effective CBF
    on the position slice; right, trajectories re-planned with each learned alpha vs GT."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    arr, summ = result["arrays"], result["summary"]
    sc = summ["config"]["scenario"]
    x, y = arr["slice_axes"]
    fig = make_subplots(rows=1, cols=2, column_widths=[0.4, 0.6], subplot_titles=(
        f"Effective CBF zero level set (theta = 0, v = {sc['cruise_speed']} m/s)", "Re-planned trajectories"))
    circle = np.linspace(0, 2 * np.pi, 200)
    ox, oy = sc["obstacle"]
    for col in (1, 2):
        fig.add_trace(go.Scatter(x=ox + sc["radius"] * np.cos(circle), y=oy + sc["radius"] * np.sin(circle),
                                 fill="toself", fillcolor="rgba(120,120,120,0.4)", line=dict(color="gray"),
                                 name="obstacle", showlegend=col == 1, legendgroup="obstacle"), row=1, col=col)
    for name, psi in arr["slice_psi"].items():
        label = "GT" if name == "gt" else name
        fig.add_trace(go.Contour(x=x, y=y, z=psi.T, contours=dict(start=0, end=0, size=1, coloring="lines"),
                                 line=dict(color=COLORS.get(name, "purple"), width=3 if name == "gt" else 2,
                                           dash="solid" if name == "gt" else "dash"),
                                 showscale=False, name=label, legendgroup=name, showlegend=False,
                                 hoverinfo="skip"), row=1, col=1)
    for name, states in arr["replan"].items():
        label = "GT" if name == "gt" else f"{name} (d = {summ['families'][name]['path_distance_m']:.2f} m)"
        for k, path in enumerate(states):
            fig.add_trace(go.Scatter(x=path[:, 0], y=path[:, 1], mode="lines", name=label, legendgroup=name,
                                     showlegend=k == 0, line=dict(color=COLORS.get(name, "purple"),
                                                                  width=3 if name == "gt" else 1.5,
                                                                  dash="solid" if name == "gt" else "dash")),
                          row=1, col=2)
    gx, gy = sc["goal"]
    fig.add_trace(go.Scatter(x=[gx], y=[gy], mode="markers", marker=dict(symbol="star", size=14, color="gold"),
                             name="goal"), row=1, col=2)
    fig.update_xaxes(title_text="x [m]")
    fig.update_yaxes(title_text="y [m]", scaleanchor="x", row=1, col=1)
    fig.update_yaxes(title_text="y [m]", scaleanchor="x2", row=1, col=2)
    fig.update_layout(title="Learned HOCBFs for a circular obstacle (paper Fig. 3)", height=520, width=1300,
                      template="plotly_white")
    return fig


def demo_frame(rollout: Mapping[str, np.ndarray], sc: plan.Scenario, seed: int):
    """Demonstrations in the agent-state frame layout (polars), and its metadata.

    One log per rollout (``log_id = "toy-s<seed>-<k>"``); agent 1 is the car (``steer`` = w,
    ``accel`` = a: the planner's QP control applied from that frame on; length = wheelbase,
    width 1 m), agent 0 the obstacle as a static agent (speed 0, length = width = its diameter).
    Only the planner's kept steps (goal not reached, QP feasible) are rows; the frame index is
    the planner step, ``t = frame * dt``.
    """
    import polars as pl

    states = rollout["states"][:, :-1]
    keep = rollout["active"] & rollout["feasible"]
    b_idx, f_idx = np.nonzero(keep)
    car_state = states[b_idx, f_idx].astype(np.float64)
    car_u = rollout["controls"][b_idx, f_idx].astype(np.float64)
    n = len(b_idx)
    log_ids = np.array([f"toy-s{seed}-{k:04d}" for k in range(states.shape[0])])[b_idx]
    common = {"log_id": np.concatenate([log_ids, log_ids]), "frame": np.concatenate([f_idx, f_idx]).astype(np.int64),
              "t": np.concatenate([f_idx, f_idx]) * sc.dt}
    ox, oy = sc.obstacle
    frame = pl.DataFrame(common | {
        "agent_id": np.concatenate([np.ones(n), np.zeros(n)]).astype(np.int64),
        "x": np.concatenate([car_state[:, 0], np.full(n, ox)]),
        "y": np.concatenate([car_state[:, 1], np.full(n, oy)]),
        "heading": np.concatenate([car_state[:, 2], np.zeros(n)]),
        "speed": np.concatenate([car_state[:, 3], np.zeros(n)]),
        "accel": np.concatenate([car_u[:, 1], np.zeros(n)]),
        "steer": np.concatenate([car_u[:, 0], np.zeros(n)]),
        "lane": pl.Series([None] * (2 * n), dtype=pl.Int64),
        "length": np.concatenate([np.full(n, sc.wheelbase), np.full(n, 2 * sc.radius)]),
        "width": np.concatenate([np.ones(n), np.full(n, 2 * sc.radius)]),
    }).sort("log_id", "agent_id", "frame")
    meta = {"source": "loganalytics.learn.toy (HOCBF-CLF planner, ground-truth alphas)", "detected_format": "toy",
            "units": "SI", "scenario": sc.to_dict(), "ground_truth": plan.GROUND_TRUTH, "seed": seed,
            "agents": {"1": "car (ego)", "0": "circular obstacle (static)"}}
    return frame, meta
