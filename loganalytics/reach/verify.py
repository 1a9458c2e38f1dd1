"""Oracles for value tables, independent of the HJ scheme under test (docs/design.md §6, issue 13).

Every oracle takes a :class:`~loganalytics.tables.ValueTable` and returns a plain-JSON dict of
figures with a target and a verdict. Tables are read only through their public API
(``value``/``gradient``/``safe_controls`` on PHYSICAL states ``(dx, dy, theta_a, v_a, theta_b, v_b)``)
and their header (axis names, node counts, bounds, spec, params, metadata), so the oracles keep
working when the stored axes change (e.g. a relative-speed axis ``dv = v_b - v_a``).

1. :func:`zero_steering_oracle`: the concept rebuilt with the project's own synthesis on the
   table's node counts, both cars' steering bounds set to zero and the heading axes
   cut to 3 nodes, against the exact 1-D game at the heading-0 nodes (:func:`exact_1d_value`:
   bang-bang play in closed form, no PDE).
2. :func:`monotonicity_oracle`: more contender steering can never raise the worst-case value.
3. :func:`play_oracle`: the ego follows the table's own optimal control from sampled safe highway
   states against pursuing and constant-velocity contenders, integrated in numpy (RK4, vectorized).
4. :func:`pursuit_oracle`: steering on, the pursuit slice (B behind in A's lane, faster, headings 0):
   A's straight full-acceleration play bounds V from below by the 1-D value, and a pursuer that
   mirrors A's lateral motion holds A to about it.
5. :func:`refinement_oracle`: the change of V at the shared nodes of a coarser solve.
6. :func:`closed_form_oracle`: Brake/Constant tables against their closed forms at the nodes.

:func:`verify` runs them all (:data:`QUICK` / :data:`FULL` sizes); docs/verify.md has the figures.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from loganalytics.spec import ConceptSpec

# Steering bound (|tan delta|) of the zero-steering oracle: none (the spec allows steer_bounds (0, 0)).
ZERO_STEER = 0.0
# --quick solves the zero-steering game on at most this many dy nodes (a subset of the table's): at
# heading 0 without steering dy is constant along every trajectory and the scheme's dy terms vanish
# (zero drift and zero dissipation coefficient along dy), so each dy slice is solved on its own.
QUICK_DY_NODES = 5
SAFE_LEVEL = 0.25  # play starts from states the table calls safe with this margin (V >= 0.25)
GAME_CONCEPTS = ("wc-hj", "hocbf-hj")
PHYSICAL = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")
RELATIVE_SPEED_NAMES = ("dv", "dv_ba", "v_b-v_a", "v_b_minus_v_a")  # names a stored v_b - v_a axis may have
FIXED_CONCEPTS = ("brake", "constant")

TARGETS = {
    "zero_steering": "mean |error| <= 0.05 and optimistic <= 0.5 % of exactly-unsafe nodes",
    "monotonicity": "<= 0.1 % of nodes rise by > 0.05",
    "play": "collisions from <= 1 % of safe starts",
    "pursuit": "mean excess over the pursuit reference <= 0.05, optimistic <= 0.5 % of its unsafe states",
    "refinement": "information (no target)",
    "closed_form": "max |error| <= 1e-3",
}


@dataclasses.dataclass(frozen=True)
class Sizes:
    """Problem sizes of one verification run (``quick`` or full)."""

    mono_shape: tuple[int, ...]  # grid of the monotonicity solves (on the table's domain)
    mono_steer_small: float  # the small contender |tan delta| bound
    play_samples: int  # sampled highway states (before keeping the safe ones)
    play_dt: float  # s, integration and control step


QUICK = Sizes(mono_shape=(15, 7, 5, 5, 5, 5), mono_steer_small=1e-4, play_samples=4000, play_dt=0.02)
FULL = Sizes(mono_shape=(21, 9, 5, 7, 5, 7), mono_steer_small=1e-4, play_samples=20000, play_dt=0.01)


# -- the table's spec and nodes ----------------------------------------------------------------------
def table_spec(table) -> ConceptSpec:
    """The table's :class:`ConceptSpec` (fields this version does not know are ignored)."""
    known = {f.name for f in dataclasses.fields(ConceptSpec)}
    return ConceptSpec.from_dict({k: v for k, v in table.spec.items() if k in known})


def axis_names(table) -> list[str]:
    return [rec["name"] for rec in table.header()["axes"]]


def node_states(table, mask: Callable[[list[np.ndarray]], np.ndarray] | None = None) -> np.ndarray:
    """(N, 6) physical states at the table's nodes, from the header's axis names.

    The 6th stored axis may be ``v_b`` or a relative speed ``dv`` (``v_b - v_a``); any other name
    is refused rather than guessed.
    """
    names, rel = check_axes(table)
    mesh = np.meshgrid(*table.axes, indexing="ij")
    cols = {n: m.reshape(-1) for n, m in zip(names, mesh, strict=True)}
    if rel is not None:
        cols["v_b"] = cols["v_a"] + cols[rel]
    return np.stack([cols[n] for n in PHYSICAL], axis=1)


def check_axes(table) -> tuple[list[str], str | None]:
    """The header's axis names and the relative-speed axis standing in for ``v_b`` (None if ``v_b`` is stored).

    Raises ValueError for axes that do not map to physical states.
    """
    names = axis_names(table)
    rel = None
    if "v_b" not in names:
        rel = next((n for n in names if n in RELATIVE_SPEED_NAMES), None)
    missing = [n for n in PHYSICAL if n != "v_b" and n not in names]
    if missing or ("v_b" not in names and rel is None):
        raise ValueError(f"cannot map the table's axes {names} to physical states {list(PHYSICAL)}")
    return names, rel


def _interior_index_mask(table) -> np.ndarray:
    """(N,) bool over the nodes: not on the first or last node of the two speed-like axes (3 and 5)."""
    idx = np.meshgrid(*(np.arange(a.size) for a in table.axes), indexing="ij")
    ok = np.ones(table.values.size, bool)
    for d in (3, 5):
        i = idx[d].reshape(-1)
        ok &= (i > 0) & (i < table.axes[d].size - 1)
    return ok


# -- the exact 1-D game --------------------------------------------------------------------------
def _car(v0, a, t, v_lo, v_hi):
    """Position (from 0) and speed of a car at times ``t`` with constant acceleration ``a``, speed clipped.

    Broadcasts; ``v0`` inside ``[v_lo, v_hi]`` (a car at a limit with ``a`` pushing out keeps its speed).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(a > 0, (v_hi - v0) / a, np.where(a < 0, (v_lo - v0) / a, np.inf))
    ts = np.maximum(ts, 0.0)
    tc = np.minimum(t, ts)
    v_sat = v0 + a * np.minimum(ts, 1e300)
    x = v0 * tc + 0.5 * a * tc * tc + v_sat * np.maximum(t - ts, 0.0)
    v = np.where(t > ts, v_sat, v0 + a * tc)
    return x, v, ts


def play_accels(dx, spec: ConceptSpec, play: str):
    """The bang-bang accelerations (a_A, a_B) of the 1-D game (``play='game'``) or a fixed play.

    Game: contender behind (dx < 0) both accelerate fully, contender ahead both brake fully
    (at dx = 0 either, the value is then ``(dy/b)^2 - 1``). ``'brake'``: both at ``-brake_decel``;
    ``'constant'``: both 0.
    """
    dx = np.asarray(dx, np.float64)
    if play == "game":
        behind = dx < 0
        a_a = np.where(behind, spec.accel_bounds_a[1], spec.accel_bounds_a[0])
        a_b = np.where(behind, spec.accel_bounds_b[1], spec.accel_bounds_b[0])
    elif play == "brake":
        a_a = a_b = np.full(dx.shape, -spec.brake_decel)
    elif play == "constant":
        a_a = a_b = np.zeros(dx.shape)
    else:
        raise ValueError(f"unknown play {play!r}; choose game, brake or constant")
    return a_a, a_b


def exact_1d_value(dx, dy, v_a, v_b, spec: ConceptSpec, play: str = "game") -> np.ndarray:
    """Exact ``V = min_{t in [0, T]} l`` of the zero-steering, heading-0 problem (float64, broadcast).

    Both cars drive along x with constant accelerations (:func:`play_accels`) and speeds clipped
    to ``spec.speed_range``, so ``dx(t)`` is piecewise quadratic with breaks at the two saturation
    times and ``dy`` is constant. ``min |dx|`` is taken exactly: between the sorted candidate times
    (0, T, the saturation times, the zeros of the piecewise-linear closing speed) ``dx`` is
    monotone, so it is the smallest ``|dx|`` at a candidate, or 0 where ``dx`` changes sign.
    """
    dx, dy, v_a, v_b = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (dx, dy, v_a, v_b)))
    horizon = spec.horizon
    v_lo, v_hi = spec.speed_range
    a_a, a_b = play_accels(dx, spec, play)
    _, _, ts_a = _car(v_a, a_a, 0.0, v_lo, v_hi)
    _, _, ts_b = _car(v_b, a_b, 0.0, v_lo, v_hi)
    breaks = np.sort(np.stack([np.zeros_like(dx), np.minimum(ts_a, horizon), np.minimum(ts_b, horizon),
                               np.full_like(dx, horizon)], -1), -1)
    vrel = []
    for k in range(4):
        _, va, _ = _car(v_a, a_a, breaks[..., k], v_lo, v_hi)
        _, vb, _ = _car(v_b, a_b, breaks[..., k], v_lo, v_hi)
        vrel.append(vb - va)
    zeros = []
    for k in range(3):
        r0, r1 = vrel[k], vrel[k + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where((r0 * r1 < 0), r0 / (r0 - r1), 0.0)
        zeros.append(breaks[..., k] + frac * (breaks[..., k + 1] - breaks[..., k]))
    times = np.sort(np.concatenate([breaks, np.stack(zeros, -1)], -1), -1)
    xa, _, _ = _car(v_a[..., None], a_a[..., None], times, v_lo, v_hi)
    xb, _, _ = _car(v_b[..., None], a_b[..., None], times, v_lo, v_hi)
    gap = dx[..., None] + xb - xa
    crosses = np.any(gap[..., 1:] * gap[..., :-1] <= 0, axis=-1)
    min_abs = np.where(crosses, 0.0, np.abs(gap).min(-1))
    a, b = spec.ellipse
    return (min_abs / a) ** 2 + (dy / b) ** 2 - 1.0


# -- building comparison tables with the project's own synthesis -----------------------------------
def _build(table, spec: ConceptSpec, shape, progress: bool = False):
    """The table's concept solved again on ``shape`` nodes of the table's domain, with ``spec``.

    Uses :func:`loganalytics.reach.synthesize` with the table's accuracy, method, params, HOCBF-HJ fallback
    rule, stored chart and box (``synthesize(box=...)``); the result must come back on the table's domain and axes,
    otherwise this raises ValueError (the oracle then reports itself as not run).
    """
    import inspect

    from loganalytics.reach import synthesize

    meta = table.metadata
    method = "closed-form" if meta.get("method") == "closed-form" else "hj"
    extra = {}
    if getattr(table, "chart", None) is not None and "chart" in inspect.signature(synthesize).parameters:
        extra["chart"] = table.chart
    if table.concept == "hocbf-hj" and "fallback" in meta:  # the rule where U~_B is empty, as the table was built
        extra["fallback"] = meta["fallback"]
    built = synthesize(table.concept, spec=spec, grid=tuple(int(n) for n in shape), params=table.params,
                       accuracy=meta.get("accuracy", "high"), progress=progress, check_closed_form=False,
                       method=method, box=(table.lo, table.hi), **extra)
    if axis_names(built) != axis_names(table) or not (np.allclose(built.lo, table.lo, atol=1e-5)
                                                      and np.allclose(built.hi, table.hi, atol=1e-5)):
        raise ValueError(f"synthesis builds on {axis_names(built)} {built.lo.tolist()} .. {built.hi.tolist()}, not "
                         f"on the table's {axis_names(table)} {table.lo.tolist()} .. {table.hi.tolist()}; "
                         "comparison solves on the table's domain are unavailable")
    return built


def placeholder_table(concept: str, shape, spec: ConceptSpec | None = None, params=None, accuracy: str = "high"):
    """A zero-valued table on the synthesis default domain (and chart, where tables have charts): runs the
    solver oracles (1, 2) for a grid without building it first: ``zero_steering_oracle(placeholder_table(...))``."""
    from loganalytics.reach import grids
    from loganalytics.tables import ValueTable

    lo, hi, shape, _ = grids.parse_grid(",".join(str(int(n)) for n in shape))
    extra = {}
    if hasattr(grids, "CHART") and "chart" in {f.name for f in dataclasses.fields(ValueTable)}:
        extra["chart"] = grids.CHART
    return ValueTable(concept, grids.axes_of(lo, hi, shape), np.zeros(shape, np.float32),
                      (spec or ConceptSpec()).to_dict(), params=params, metadata={"method": "hj", "accuracy": accuracy},
                      **extra)


def _zero_steer(spec: ConceptSpec) -> ConceptSpec:
    return spec.replace(steer_bounds_a=(-ZERO_STEER, ZERO_STEER), steer_bounds_b=(-ZERO_STEER, ZERO_STEER))


def _heading_cut(shape, quick: bool = False) -> tuple[int, ...]:
    """The zero-steering grid: 3 heading nodes; ``quick`` also thins dy to a node subset of <= 5 nodes."""
    shape = list(shape)
    shape[2] = shape[4] = 3
    if quick:
        shape[1] = thinned_count(shape[1], QUICK_DY_NODES)
    return tuple(shape)


def thinned_count(n: int, most: int) -> int:
    """The largest node count <= ``most`` (and >= 3) whose nodes are a subset of ``n`` uniform nodes, else n."""
    for k in range(1, n):
        if (n - 1) % k == 0 and (n - 1) // k + 1 <= most and (n - 1) // k + 1 >= 3:
            return (n - 1) // k + 1
    return n


# -- oracle 1 --------------------------------------------------------------------------------------
def compare_zero_steering(built, spec: ConceptSpec, play: str) -> dict[str, Any]:
    """Figures of a zero-steering table against :func:`exact_1d_value` at its heading-0, interior-speed nodes."""
    states = node_states(built)
    keep = _interior_index_mask(built)
    keep &= (np.abs(states[:, 2]) < 1e-9) & (np.abs(states[:, 4]) < 1e-9)
    v_lo, v_hi = spec.speed_range
    keep &= (states[:, 3] > v_lo) & (states[:, 3] < v_hi) & (states[:, 5] > v_lo) & (states[:, 5] < v_hi)
    if not keep.any():
        raise ValueError("the zero-steering grid has no heading-0 nodes with interior speeds")
    s = states[keep]
    got = built.value(s).astype(np.float64)
    exact = exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5], spec, play)
    err = got - exact
    unsafe = exact < 0
    optimistic = unsafe & (got >= 0)
    worst = int(np.argmax(np.abs(err)))
    inner = (s[:, 0] > built.lo[0] + 1e-9) & (s[:, 0] < built.hi[0] - 1e-9)  # off the dx edge nodes
    return {
        "nodes": int(keep.sum()),
        "mean_abs_error": float(np.abs(err).mean()),
        "max_abs_error": float(np.abs(err).max()),
        "mean_error": float(err.mean()),
        "mean_abs_exact": float(np.abs(exact).mean()),
        "exact_unsafe_nodes": int(unsafe.sum()),
        "optimistic_share": float(optimistic.sum() / max(1, unsafe.sum())),
        "pessimistic_share": float(((exact >= 0) & (got < 0)).sum() / max(1, (~unsafe).sum())),
        "mean_abs_error_off_dx_edge": float(np.abs(err[inner]).mean()) if inner.any() else 0.0,
        "optimistic_share_off_dx_edge": float((optimistic & inner).sum() / max(1, (unsafe & inner).sum())),
        "worst_state": [round(float(x), 4) for x in s[worst]],
        "worst_table": float(got[worst]),
        "worst_exact": float(exact[worst]),
    }


def zero_steering_oracle(table, progress: bool = False, quick: bool = False) -> dict[str, Any]:
    """Oracle 1: the concept rebuilt without steering on the table's node counts vs the exact 1-D game.

    For HOCBF-HJ the reference is the unrestricted WC game (the HOCBF restriction may legitimately
    differ from it), so its figures are information only.
    """
    spec = table_spec(table)
    play = table.concept if table.concept in FIXED_CONCEPTS else "game"
    start = time.perf_counter()
    built = _build(table, _zero_steer(spec), _heading_cut(table.shape, quick), progress=progress)
    out = compare_zero_steering(built, spec, play)
    out.update(grid=list(built.shape), reference=f"exact 1-D {play}", seconds=round(time.perf_counter() - start, 1))
    if table.concept == "hocbf-hj":
        out["passed"] = None
        out["note"] = "reference is the unrestricted WC game; information only"
    else:
        out["passed"] = bool(out["mean_abs_error"] <= 0.05 and out["optimistic_share"] <= 0.005)
    return out


# -- oracle 2 --------------------------------------------------------------------------------------
def monotonicity_oracle(table, sizes: Sizes = QUICK, progress: bool = False) -> dict[str, Any]:
    """Oracle 2: V with the spec's contender steering vs a tiny contender steering bound, same grid.

    The minimizing contender with a larger control set can never raise V (for WC-HJ; for HOCBF-HJ
    the WC fallback where its contender set is empty breaks the argument, so information only).
    """
    if table.concept not in GAME_CONCEPTS:
        return {"passed": None, "note": f"{table.concept} has no contender control"}
    spec = table_spec(table)
    small = min(sizes.mono_steer_small, *(abs(b) for b in spec.steer_bounds_b))
    start = time.perf_counter()
    v_big = _build(table, spec, sizes.mono_shape, progress).values.astype(np.float64)
    v_small = _build(table, spec.replace(steer_bounds_b=(-small, small)), sizes.mono_shape,
                     progress).values.astype(np.float64)
    rise = v_big - v_small
    share = float(np.mean(rise > 0.05))
    out = {
        "grid": list(sizes.mono_shape),
        "contender_steer": [small, float(max(abs(b) for b in spec.steer_bounds_b))],
        "share_rise_gt_0.05": share,
        "share_rise_gt_0.5": float(np.mean(rise > 0.5)),
        "max_rise": float(rise.max()),
        "seconds": round(time.perf_counter() - start, 1),
    }
    out["passed"] = bool(share <= 0.001) if table.concept == "wc-hj" else None
    return out


# -- oracle 3 --------------------------------------------------------------------------------------
def _rate(s, u_a, u_b, spec: ConceptSpec) -> np.ndarray:
    """(N, 6) joint state rate with speed saturation (numpy twin of dynamics.pairwise_dynamics)."""
    v_lo, v_hi = spec.speed_range
    th_a, v_a, th_b, v_b = s[:, 2], s[:, 3], s[:, 4], s[:, 5]

    def sat(v, a):
        return np.where(((v <= v_lo) & (a < 0)) | ((v >= v_hi) & (a > 0)), 0.0, a)

    return np.stack([v_b * np.cos(th_b) - v_a * np.cos(th_a), v_b * np.sin(th_b) - v_a * np.sin(th_a),
                     v_a / spec.wheelbase * u_a[:, 0], sat(v_a, u_a[:, 1]),
                     v_b / spec.wheelbase * u_b[:, 0], sat(v_b, u_b[:, 1])], axis=1)


def _rk4(s, u_a, u_b, dt, spec):
    """One RK4 step with the controls held; speeds clipped to the speed range afterwards."""
    k1 = _rate(s, u_a, u_b, spec)
    k2 = _rate(s + 0.5 * dt * k1, u_a, u_b, spec)
    k3 = _rate(s + 0.5 * dt * k2, u_a, u_b, spec)
    k4 = _rate(s + dt * k3, u_a, u_b, spec)
    out = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[:, [3, 5]] = np.clip(out[:, [3, 5]], *spec.speed_range)
    return out


# The contenders of the play oracle: name -> (tau s, k_lat 1/s) of pursuer_control; None = full lock.
PURSUERS = {"pursue": (0.5, 1.0), "pursue-firm": (0.2, 2.0), "pursue-lock": None}
CONTENDERS = (*PURSUERS, "keep")


def pursuer_control(s, spec: ConceptSpec, tau: float | None = 0.5, k_lat: float = 1.0) -> np.ndarray:
    """(N, 2) contender control: close the gap at full acceleration (behind) or braking (ahead),
    steering toward the ego's lateral position: the heading for ``dy' = -k_lat dy`` reached with
    time constant ``tau`` s, saturated at the spec's bounds; ``tau=None``: full lock toward ``dy = 0``."""
    dx, dy, th_a, v_a, th_b, v_b = s.T
    accel = np.where(dx < 0, spec.accel_bounds_b[1], spec.accel_bounds_b[0])
    if tau is None:
        steer = np.where(dy > 0, spec.steer_bounds_b[0], np.where(dy < 0, spec.steer_bounds_b[1], 0.0))
        return np.stack([steer, accel], axis=1)
    speed = np.maximum(v_b, 0.1)
    want = np.arcsin(np.clip((v_a * np.sin(th_a) - k_lat * dy) / speed, -0.5, 0.5))
    steer = np.clip((want - th_b) * spec.wheelbase / (speed * tau), *spec.steer_bounds_b)
    return np.stack([steer, accel], axis=1)


def sample_highway_states(n: int, table, seed: int) -> np.ndarray:
    """(n, 6) seeded highway states: dx, dy uniform over the table's box, |headings| <= 0.05, speeds 5-25 m/s."""
    rng = np.random.default_rng(seed)
    lo, hi = table.lo, table.hi
    s = np.empty((n, 6))
    s[:, 0] = rng.uniform(lo[0], hi[0], n)
    s[:, 1] = rng.uniform(lo[1], hi[1], n)
    s[:, 2] = rng.uniform(-0.05, 0.05, n)
    s[:, 3] = rng.uniform(5.0, 25.0, n)
    s[:, 4] = rng.uniform(-0.05, 0.05, n)
    s[:, 5] = rng.uniform(5.0, 25.0, n)
    return s


def _contender(s, spec, name):
    params = PURSUERS[name]
    return pursuer_control(s, spec, None) if params is None else pursuer_control(s, spec, *params)


def simulate_play(table, starts: np.ndarray, contender: str, dt: float, horizon: float | None = None,
                  clamp_headings: bool = True):
    """Play the ego on the table's optimal control (``safe_controls(...).best``) from ``starts``.

    ``contender``: one of :data:`PURSUERS` (:func:`pursuer_control`) or ``'keep'`` (zero controls). Returns
    ``(collided (N,) bool, left_grid (N,) bool)``; collision is ``l < 0`` at any step. ``clamp_headings``:
    beyond the table's heading box the policy is read at the headings clipped to the box, which is the
    table's own extension there (the solver's heading ghosts are constant: V does not change beyond the
    edge); outside the grid otherwise (dx, dy, speeds; or, without ``clamp_headings``, headings too) the
    ego keeps its last control and the start counts as having left the grid.
    """
    spec = table_spec(table)
    horizon = spec.horizon if horizon is None else horizon
    a_ax, b_ax = spec.ellipse
    s = np.array(starts, np.float64)
    n = s.shape[0]
    u_a = np.zeros((n, 2))
    collided = np.zeros(n, bool)
    left = np.zeros(n, bool)
    heading_lo, heading_hi = np.asarray(table.lo)[[2, 4]], np.asarray(table.hi)[[2, 4]]
    for _ in range(round(horizon / dt)):
        looked = s
        if clamp_headings:
            looked = s.copy()
            looked[:, [2, 4]] = np.clip(s[:, [2, 4]], heading_lo, heading_hi)
        best = table.safe_controls(looked).best
        out = np.isnan(best).any(axis=1)
        left |= out
        u_a = np.where(out[:, None], u_a, best)
        u_b = _contender(s, spec, contender) if contender != "keep" else np.zeros((n, 2))
        s = _rk4(s, u_a, u_b, dt, spec)
        collided |= (s[:, 0] / a_ax) ** 2 + (s[:, 1] / b_ax) ** 2 - 1.0 < 0
    return collided, left


def play_oracle(table, sizes: Sizes = QUICK, seed: int = 0) -> dict[str, Any]:
    """Oracle 3: collision share from sampled states the table calls safe (V >= 0.25)."""
    start = time.perf_counter()
    s = sample_highway_states(sizes.play_samples, table, seed)
    v = table.value(s)
    s, v = s[v >= SAFE_LEVEL], v[v >= SAFE_LEVEL]
    if s.shape[0] == 0:
        return {"passed": None, "note": "no sampled state is safe under the table", "safe_starts": 0}
    hit = {}
    left = np.zeros(s.shape[0], bool)
    for contender in CONTENDERS:
        hit[contender], out = simulate_play(table, s, contender, sizes.play_dt)
        left |= out
    anyhit = np.logical_or.reduce([hit[c] for c in CONTENDERS])
    behind = s[:, 0] < 0
    share = float(anyhit.mean())
    out = {
        "samples": sizes.play_samples,
        "safe_starts": int(s.shape[0]),
        "seed": seed,
        "dt": sizes.play_dt,
        "collision_share": share,
        **{f"collision_share_{c}": float(hit[c].mean()) for c in CONTENDERS},
        "collision_share_b_behind": float(anyhit[behind].mean()) if behind.any() else 0.0,
        "left_grid_share": float(left.mean()),
        # Where the colliding starts are (diagnostics for the numerics): their table value, |dy|, dx.
        "colliding_value_median": float(np.median(v[anyhit])) if anyhit.any() else None,
        "colliding_abs_dy_median": float(np.median(np.abs(s[anyhit, 1]))) if anyhit.any() else None,
        "colliding_dx_median": float(np.median(s[anyhit, 0])) if anyhit.any() else None,
        "seconds": round(time.perf_counter() - start, 1),
    }
    out["passed"] = bool(share <= 0.01) if table.concept in GAME_CONCEPTS else None
    if table.concept not in GAME_CONCEPTS:
        out["note"] = "not a game value: information only"
    return out


# -- oracle 4 ---------------------------------------------------------------------------------------
# B behind in A's lane, both heading 0, B faster by at least this much (m/s): the pursuit slice.
PURSUIT_MARGIN = 5.0
PURSUIT_TRACK_S = 0.1  # s, the mirror pursuer's heading time constant
PURSUIT_LATERAL_GAIN = 2.0  # 1/s, how fast it closes a lateral offset


def mirror_pursuit_control(s, spec: ConceptSpec) -> np.ndarray:
    """(N, 2) contender control that mirrors the ego laterally: full acceleration, heading steered
    (time constant :data:`PURSUIT_TRACK_S`) to the one whose lateral speed equals the ego's, corrected
    toward the ego's lane position at :data:`PURSUIT_LATERAL_GAIN`; saturated at the spec's bounds."""
    _, dy, th_a, v_a, th_b, v_b = s.T
    speed = np.maximum(v_b, 0.1)
    want = np.arcsin(np.clip((v_a * np.sin(th_a) - PURSUIT_LATERAL_GAIN * dy) / speed, -0.99, 0.99))
    steer = np.clip((want - th_b) * spec.wheelbase / (speed * PURSUIT_TRACK_S), *spec.steer_bounds_b)
    return np.stack([steer, np.full_like(steer, spec.accel_bounds_b[1])], axis=1)


def ego_plays(spec: ConceptSpec) -> np.ndarray:
    """(9, 2) the ego's controls of the search ``(tan delta, a)``: steer in {lo, 0, hi} x accel in {lo, 0, hi}."""
    (w_lo, w_hi), (a_lo, a_hi) = spec.steer_bounds_a, spec.accel_bounds_a
    return np.array([[w, a] for w in (w_lo, 0.0, w_hi) for a in (a_lo, 0.0, a_hi)])


def best_response_to_mirror(starts, spec: ConceptSpec, segments: int = 3, dt: float = 0.02) -> np.ndarray:
    """(N,) the largest ``min_t l`` the ego reaches against :func:`mirror_pursuit_control` from ``starts``
    (N, 6), searched over every piecewise-constant play of ``segments`` equal pieces on the 9 controls of
    :func:`ego_plays` (``9 ** segments`` plays per start; RK4, vectorized over starts and plays)."""
    import itertools

    ctrl = ego_plays(spec)
    plays = np.array(list(itertools.product(range(len(ctrl)), repeat=segments)))  # (P, segments)
    starts = np.asarray(starts, np.float64)
    n, p = starts.shape[0], plays.shape[0]
    s = np.repeat(starts, p, axis=0)
    which = np.tile(plays, (n, 1))
    steps = round(spec.horizon / dt)
    a_ax, b_ax = spec.ellipse
    l_min = (s[:, 0] / a_ax) ** 2 + (s[:, 1] / b_ax) ** 2 - 1.0
    for k in range(steps):
        u_a = ctrl[which[:, k * segments // steps]]
        s = _rk4(s, u_a, mirror_pursuit_control(s, spec), dt, spec)
        l_min = np.minimum(l_min, (s[:, 0] / a_ax) ** 2 + (s[:, 1] / b_ax) ** 2 - 1.0)
    return l_min.reshape(n, p).max(axis=1)


def pursuit_states(table, spec: ConceptSpec) -> np.ndarray:
    """(N, 6) the pursuit slice on the table's own axes: the dx nodes behind A (not the edge node), dy = 0,
    headings 0, v_A at the interior v_A nodes, v_B = v_A + 5 and + 10 m/s below the speed limit."""
    dx = table.axes[0][(table.axes[0] < 0) & (table.axes[0] > table.lo[0] + 1e-9)]
    v_lo, v_hi = spec.speed_range
    v_a = table.axes[3][(table.axes[3] > v_lo) & (table.axes[3] < v_hi)]
    rows = [(x, 0.0, 0.0, va, 0.0, va + gap) for x in dx for va in v_a
            for gap in (PURSUIT_MARGIN, 2 * PURSUIT_MARGIN) if va + gap < v_hi]
    return np.array(rows, np.float64).reshape(-1, 6)


def pursuit_oracle(table, quick: bool = False) -> dict[str, Any]:
    """Oracle 4: steering ON, where the answer is known. B behind in A's lane, both heading 0, B faster
    (equal control bounds). A holds at least the 1-D value (:func:`exact_1d_value`, a proven lower bound)
    by driving straight at full acceleration: B's forward speed can only fall by steering and a lateral
    offset only raises l. B, faster and so laterally more agile (lateral acceleration v^2 |tan delta| / L),
    holds A to about it by mirroring A's lateral motion (:func:`best_response_to_mirror`: the best of A's
    searched plays against that pursuer). The reference is the larger of the two, generous to the table;
    a table above it is optimistic in car-following with a faster car behind.
    """
    if table.concept not in GAME_CONCEPTS:
        return {"passed": None, "note": f"{table.concept} has no contender control"}
    spec = table_spec(table)
    if (tuple(spec.steer_bounds_a) != tuple(spec.steer_bounds_b)
            or tuple(spec.accel_bounds_a) != tuple(spec.accel_bounds_b)):
        return {"passed": None, "note": "the pursuit argument needs equal control bounds for A and B"}
    start = time.perf_counter()
    s = pursuit_states(table, spec)
    if s.shape[0] == 0:
        return {"passed": None, "note": "the table's axes have no pursuit-slice states"}
    lower = exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5], spec)
    segments = 2 if quick else 3
    found = best_response_to_mirror(s, spec, segments=segments)
    reference = np.maximum(lower, found)
    got = np.asarray(table.value(s), np.float64)
    excess = got - reference
    unsafe = reference < 0
    optimistic = unsafe & (got >= 0)
    worst = int(np.argmax(excess))
    out = {
        "states": int(s.shape[0]),
        "segments": segments,
        "mean_excess": float(excess.mean()),
        "max_excess": float(excess.max()),
        "share_excess_gt_0.05": float(np.mean(excess > 0.05)),
        "mean_found_minus_lower": float((found - lower).mean()),  # how close the search comes to the bound
        "reference_unsafe_states": int(unsafe.sum()),
        "optimistic_share": float(optimistic.sum() / max(1, unsafe.sum())),
        "worst_state": [round(float(x), 4) for x in s[worst]],
        "worst_table": float(got[worst]),
        "worst_reference": float(reference[worst]),
        "seconds": round(time.perf_counter() - start, 1),
    }
    if table.concept == "wc-hj":
        out["passed"] = bool(out["mean_excess"] <= 0.05 and out["optimistic_share"] <= 0.005)
    else:
        out["passed"] = None
        out["note"] = "HOCBF-HJ restricts the contender, so it may lie above; information only"
    return out


# -- oracle 5 --------------------------------------------------------------------------------------
def coarse_shape(shape) -> tuple[int, ...]:
    """Every other node on each odd axis ((n + 1) / 2, at least 3); even axes keep their count."""
    return tuple(max(3, (n + 1) // 2) if n % 2 else n for n in shape)


def refinement_oracle(table, progress: bool = False) -> dict[str, Any]:
    """Oracle 5 (cheap): |V_table - V_coarse| at the nodes a coarse solve shares with the table."""
    if table.metadata.get("method") == "closed-form":
        return {"passed": None, "note": "closed-form table: exact at any resolution"}
    shape = coarse_shape(table.shape)
    start = time.perf_counter()
    coarse = _build(table, table_spec(table), shape, progress)
    s = node_states(coarse)
    diff = table.value(s).astype(np.float64) - coarse.values.reshape(-1)
    fine_unsafe, coarse_unsafe = table.value(s) < 0, coarse.values.reshape(-1) < 0
    return {
        "coarse_grid": list(shape),
        "mean_abs_change": float(np.abs(diff).mean()),
        "max_abs_change": float(np.abs(diff).max()),
        "sign_flip_share": float(np.mean(fine_unsafe != coarse_unsafe)),
        "seconds": round(time.perf_counter() - start, 1),
        "passed": None,
    }


# -- oracle 6 --------------------------------------------------------------------------------------
def closed_form_oracle(table, seed: int = 0, samples: int = 20000) -> dict[str, Any]:
    """Oracle 6: a Brake/Constant table against its closed form at every node (the target), and at
    ``samples`` seeded highway states between the nodes (what scoring by lookup would cost; information)."""
    from loganalytics.reach.closed_form import closed_form_value

    if table.concept not in FIXED_CONCEPTS:
        return {"passed": None, "note": f"{table.concept} has no closed form"}
    spec = table_spec(table)
    s = node_states(table)
    err = np.abs(table.value(s).astype(np.float64) - closed_form_value(table.concept, s, spec))
    between = sample_highway_states(samples, table, seed)
    looked, inside = table.lookup(between)
    off = np.abs(looked[inside].astype(np.float64) - closed_form_value(table.concept, between[inside], spec))
    return {"nodes": int(s.shape[0]), "mean_abs_error": float(err.mean()), "max_abs_error": float(err.max()),
            "between_nodes_states": int(inside.sum()),
            "between_nodes_mean_abs_error": float(off.mean()) if off.size else 0.0,
            "between_nodes_max_abs_error": float(off.max()) if off.size else 0.0,
            "passed": bool(err.max() <= 1e-3)}


# -- all of them ----------------------------------------------------------------------------------
ORACLES = ("zero_steering", "monotonicity", "play", "pursuit", "refinement", "closed_form")


def verify(table, quick: bool = False, seed: int = 0, progress: bool = False,
           on_oracle: Callable[[str, Mapping[str, Any]], None] | None = None,
           only: tuple[str, ...] = ORACLES) -> dict[str, Any]:
    """Run the oracles on ``table``; returns ``{oracle: figures}`` plus run info (plain JSON).

    An oracle that cannot run on this table (e.g. its domain is not the synthesis domain) reports
    ``{"passed": None, "error": ...}`` instead of stopping the others. ``on_oracle(name, figures)``
    is called after each.
    """
    from loganalytics import __version__

    sizes = QUICK if quick else FULL
    runs = {
        "zero_steering": lambda: zero_steering_oracle(table, progress, quick),
        "monotonicity": lambda: monotonicity_oracle(table, sizes, progress),
        "play": lambda: play_oracle(table, sizes, seed),
        "pursuit": lambda: pursuit_oracle(table, quick),
        "refinement": lambda: refinement_oracle(table, progress),
        "closed_form": lambda: closed_form_oracle(table, seed, sizes.play_samples),
    }
    start = time.perf_counter()
    out: dict[str, Any] = {"quick": bool(quick), "seed": int(seed), "tool_version": __version__,
                           "table_checksum": table.checksum}
    for name in only:
        try:
            figures = runs[name]()
        except ValueError as exc:
            figures = {"passed": None, "error": str(exc)}
        figures["target"] = TARGETS[name]
        out[name] = figures
        if on_oracle is not None:
            on_oracle(name, figures)
    out["seconds"] = round(time.perf_counter() - start, 1)
    return out


def summary_line(name: str, fig: Mapping[str, Any]) -> str:
    """One readable line per oracle: the figures, the target and PASS / FAIL / INFO / N/A.

    Figures this version cannot lay out (stored by another version) are printed as JSON.
    """
    try:
        return _summary_line(name, fig)
    except (KeyError, TypeError, ValueError, IndexError):
        import json

        return f"{name:14s} {json.dumps(fig, sort_keys=True)}"


def _summary_line(name: str, fig: Mapping[str, Any]) -> str:
    verdict = {True: "PASS", False: "FAIL", None: "INFO"}[fig.get("passed")]
    if "error" in fig:
        return f"{name:14s} N/A   not run: {fig['error']}"
    if "note" in fig and len(fig) <= 3:
        return f"{name:14s} N/A   {fig['note']}"
    def pct(x):
        return f"{100 * x:.2f} %"
    if name == "zero_steering":
        text = (f"mean |err| {fig['mean_abs_error']:.3f}, max |err| {fig['max_abs_error']:.3f}, optimistic "
                f"{pct(fig['optimistic_share'])} of {fig['exact_unsafe_nodes']} exactly-unsafe nodes (off the dx "
                f"edges: {fig['mean_abs_error_off_dx_edge']:.3f}, {pct(fig['optimistic_share_off_dx_edge'])}; "
                f"{fig['nodes']} nodes, grid {'x'.join(map(str, fig['grid']))})")
    elif name == "monotonicity":
        text = (f"{pct(fig['share_rise_gt_0.05'])} of nodes rise by > 0.05 (> 0.5: {pct(fig['share_rise_gt_0.5'])},"
                f" max rise {fig['max_rise']:.2f}; contender |tan delta| {fig['contender_steer'][0]:g} -> "
                f"{fig['contender_steer'][1]:g}, grid {'x'.join(map(str, fig['grid']))})")
    elif name == "play":
        each = ", ".join(f"{c} {pct(fig[f'collision_share_{c}'])}" for c in CONTENDERS if f"collision_share_{c}" in fig)
        text = (f"collisions from {pct(fig['collision_share'])} of {fig['safe_starts']} safe starts (B behind "
                f"{pct(fig['collision_share_b_behind'])}; {each}; left grid {pct(fig['left_grid_share'])})")
        if fig.get("colliding_value_median") is not None:
            text += (f"; colliding starts: median V {fig['colliding_value_median']:.2f}, |dy| "
                     f"{fig['colliding_abs_dy_median']:.1f} m, dx {fig['colliding_dx_median']:.1f} m")
    elif name == "pursuit":
        text = (f"table above the reference by {fig['mean_excess']:+.3f} on average (max {fig['max_excess']:+.2f}); "
                f"optimistic {pct(fig['optimistic_share'])} of {fig['reference_unsafe_states']} reference-unsafe of "
                f"{fig['states']} pursuit-slice states (worst {fig['worst_state']}: table {fig['worst_table']:+.2f}, "
                f"reference {fig['worst_reference']:+.2f})")
    elif name == "refinement":
        text = (f"coarse {'x'.join(map(str, fig['coarse_grid']))}: mean |dV| {fig['mean_abs_change']:.3f}, max "
                f"{fig['max_abs_change']:.3f}, sign flips {pct(fig['sign_flip_share'])}")
    else:
        text = (f"at the {fig['nodes']} nodes mean |err| {fig['mean_abs_error']:.2e}, max {fig['max_abs_error']:.2e} "
                f"(between nodes, by lookup: mean {fig['between_nodes_mean_abs_error']:.3f}, max "
                f"{fig['between_nodes_max_abs_error']:.3f})")
    note = f" [{fig['note']}]" if "note" in fig else ""
    return f"{name:14s} {verdict:5s} {text}; target: {fig['target']}{note}"


# -- the spec question (issue 13 item 6): data spec vs a paper-like wide-steering spec ----------------
FIG4A_SLICE = {"theta_a": 0.0, "v_a": 18.0, "theta_b": 0.0, "v_b": 25.0}  # paper Fig. 4a: B behind, faster
STUDY_GRID = (15, 7, 5, 7, 5, 7)
WIDE_STEER = math.tan(0.5)  # |delta| <= 0.5 rad as |tan delta|


def unsafe_extent(table, slice_=FIG4A_SLICE, step=(0.1, 0.05), value=None) -> dict[str, float]:
    """Extent of ``V < 0`` on the dx-dy plane at fixed headings and speeds (paper Fig. 4a), on a fine mesh.

    Returns the unsafe area (m^2), the most negative / positive unsafe dx (m; behind / ahead) and
    the largest unsafe |dy| (m), over the table's dx-dy box. ``value``: a function of (N, 6) states
    used instead of the table's lookup (e.g. an exact reference).
    """
    dx = np.arange(table.lo[0], table.hi[0] + 1e-9, step[0])
    dy = np.arange(table.lo[1], table.hi[1] + 1e-9, step[1])
    gx, gy = np.meshgrid(dx, dy, indexing="ij")
    s = np.zeros((gx.size, 6))
    s[:, 0], s[:, 1] = gx.reshape(-1), gy.reshape(-1)
    s[:, 2], s[:, 3], s[:, 4], s[:, 5] = (slice_[k] for k in ("theta_a", "v_a", "theta_b", "v_b"))
    unsafe = (table.value(s) if value is None else value(s)) < 0
    if not unsafe.any():
        return {"area_m2": 0.0, "dx_min": 0.0, "dx_max": 0.0, "abs_dy_max": 0.0}
    u = s[unsafe]
    return {"area_m2": float(unsafe.sum() * step[0] * step[1]), "dx_min": float(u[:, 0].min()),
            "dx_max": float(u[:, 0].max()), "abs_dy_max": float(np.abs(u[:, 1]).max())}


def spec_study(shape=STUDY_GRID, wide_steer: float = WIDE_STEER, params=None, progress: bool = False,
               accuracy: str = "high") -> dict[str, Any]:
    """Fig. 4a extent and the Table II confusion of the four concepts under the data spec and a wide-steering spec.

    Both cars' ``|tan delta|`` bound is ``wide_steer`` in the wide spec; everything else is the data
    spec (:class:`ConceptSpec` defaults). HOCBF-HJ uses the shipped learned parameters (learned under
    the data spec) unless ``params`` is given. Brake and Constant do not depend on steering bounds
    and are evaluated in closed form. Returns plain JSON: per spec, per concept, the extent and the
    confusion row (percent of Table II region points).
    """
    from loganalytics.reach import synthesize
    from loganalytics.reach.closed_form import closed_form_value
    from loganalytics.tables import confusion

    specs = {"data": ConceptSpec(),
             "wide": ConceptSpec().replace(steer_bounds_a=(-wide_steer, wide_steer),
                                           steer_bounds_b=(-wide_steer, wide_steer))}
    out: dict[str, Any] = {"grid": list(shape), "slice": FIG4A_SLICE, "wide_steer_tan": wide_steer,
                           "accuracy": accuracy}
    for name, spec in specs.items():
        start = time.perf_counter()
        tabs = {}
        for concept in ("wc-hj", "hocbf-hj", "brake", "constant"):
            method = "closed-form" if concept in FIXED_CONCEPTS else "hj"
            tabs[concept] = synthesize(concept, spec=spec, grid=tuple(shape), params=params, progress=progress,
                                             accuracy=accuracy, method=method)
        frame = confusion(tabs, reference="wc-hj")
        rows = {r["concept"]: {k: round(float(v), 4) for k, v in r.items() if k.startswith("ref_")}
                for r in frame.iter_rows(named=True)}
        out[name] = {
            "spec": spec.to_dict(),
            # Brake and Constant in closed form at the slice's states (exact, as scoring evaluates them).
            "extent": {c: unsafe_extent(t, value=(lambda x, c=c, sp=spec: closed_form_value(c, x, sp))
                                        if c in FIXED_CONCEPTS else None) for c, t in tabs.items()},
            # Reference on the same slice: the exact zero-steering game (headings are 0 there).
            "extent_exact_zero_steering": unsafe_extent(
                tabs["wc-hj"], value=lambda x, sp=spec: exact_1d_value(x[:, 0], x[:, 1], x[:, 3], x[:, 5], sp)),
            "confusion": rows,
            "unsafe_share": {c: float((t.values < 0).mean()) for c, t in tabs.items()},
            "hocbf_fallback_fraction": tabs["hocbf-hj"].metadata.get("fallback_fraction"),
            "seconds": round(time.perf_counter() - start, 1),
        }
    return out


def _study_main(argv) -> int:
    """``python -m loganalytics.reach.verify spec-study [--grid n1,...,n6] [--out FILE.json]``."""
    import argparse
    import json

    from loganalytics.atomic import atomic_path

    parser = argparse.ArgumentParser(prog="python -m loganalytics.reach.verify")
    sub = parser.add_subparsers(dest="cmd", required=True)
    study = sub.add_parser("spec-study", help="Fig. 4a extent and Table II under the data and a wide-steering spec")
    study.add_argument("--grid", default=",".join(map(str, STUDY_GRID)))
    study.add_argument("--wide-steer", type=float, default=WIDE_STEER, help="|tan delta| bound of the wide spec")
    study.add_argument("--out", default=None, help="write the figures as JSON (atomically)")
    args = parser.parse_args(argv)
    shape = tuple(int(n) for n in args.grid.split(","))
    result = spec_study(shape, args.wide_steer)
    for name in ("data", "wide"):
        part = result[name]
        ref = part["extent_exact_zero_steering"]
        print(f"{name} spec (|tan delta| <= {part['spec']['steer_bounds_b'][1]:.3g}), grid "
              f"{'x'.join(map(str, shape))}, {part['seconds']:.0f} s; exact zero-steering game on the Fig4a slice: "
              f"area {ref['area_m2']:.1f} m2, dx [{ref['dx_min']:.1f}, {ref['dx_max']:.1f}] m, "
              f"|dy| <= {ref['abs_dy_max']:.1f} m")
        for concept, ext in part["extent"].items():
            row = part["confusion"][concept]
            print(f"  {concept:9s} Fig4a unsafe area {ext['area_m2']:6.1f} m2, dx [{ext['dx_min']:6.1f}, "
                  f"{ext['dx_max']:5.1f}] m, |dy| <= {ext['abs_dy_max']:4.1f} m | Table II (% WC safe/unsafe x "
                  f"concept safe/unsafe): {row['ref_safe_safe']:.2f} {row['ref_safe_unsafe']:.2f} "
                  f"{row['ref_unsafe_safe']:.2f} {row['ref_unsafe_unsafe']:.2f}")
    if args.out:
        with atomic_path(args.out) as tmp:
            tmp.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    import sys

    raise SystemExit(_study_main(sys.argv[1:]))
