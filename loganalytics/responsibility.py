"""Compliance and responsibility: did the observed controls stay in the sets the concepts assume (issue 16)?

Controls are ``u = (w = tan delta, a m/s^2)`` (docs/design.md §3). Three per-state tests, all of the
form "does a control set contain the observed control, up to the estimate's error":

- **ego compliance** with a concept's safe control set ``U_A_safe(s) = {u_A in U_A :
  p.f + p.g u_A + min_{u_B} p.h u_B >= 0}`` (``p = grad V``; a half-plane cut of the ego's box,
  :class:`loganalytics.tables.controls.SafeControls`). For WC-HJ the minimum runs over the
  contender's whole box (:func:`loganalytics.tables.controls.safe_controls`); for HOCBF-HJ over the
  learned contender set below, the set that concept lets the contender use
  (:func:`hocbf_safe_controls`). Reported only where ``|V| <= margin``: far above the boundary
  every control keeps the state safe for the horizon, deep below it no control restores safety,
  and in both the test says nothing about the driver;
- **the contender left the learned set**: the HOCBF-feasible contender set of docs/design.md §6,
  ``U~_B(s) = {u_B in U_B : H u_B >= -c - max_{u_A in U_A} G u_A}`` with ``G, H, c`` the pairwise
  HOCBF constraint (:func:`constraint_terms`) of the learned parameters; null where ``U~_B(s)`` is
  empty (the state lies outside the learned invariant set: no contender control is "reasonable");
- **the ego left the safe set**: the ego's control lay outside HOCBF-HJ's ``U_A_safe(s)`` while
  ``V <= margin`` (above the margin every control is safe: False).

**Observed controls are estimates.** NGSIM carries an acceleration from differentiated smoothed
positions and no steering; steer is ``L yaw_rate / v`` from smoothed positions
(:mod:`loganalytics.io.kinematics`). So a test is passed when *some* control within
:class:`ControlTolerance` of the estimate (per component, intersected with the agent's box) lies in
the set: non-compliance and responsibility are claimed only when every control consistent with
the estimate is outside. An estimate beyond its box by more than the tolerance is outside.

All functions are vectorized numpy over N states: (N, 6) in DESIGN order, controls (N, 2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from loganalytics.spec import ConceptSpec, as_spec
from loganalytics.tables.controls import SafeControls

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables.table import ValueTable

COMPLIANCE_MARGIN = 0.5  # |V| (dimensionless level of the ellipse) within which compliance is reported
SAFE_SET_CONCEPTS = ("wc-hj", "hocbf-hj")  # the concepts whose value comes from a game with an ego control set


@dataclasses.dataclass(frozen=True)
class ControlTolerance:
    """Half-widths of the box around an observed control that the estimate cannot tell apart from it.

    ``steer`` (tan delta): 0.01, a fifth of the spec's 0.05 bound and the 99th percentile of the
    steer error of the displacement-based estimate on synthetic NGSIM-like logs (docs/events.md);
    ``accel`` (m/s^2): 0.5, the order of the error of accelerations differentiated from smoothed
    NGSIM positions (Punzo, Borzacchiello and Ciuffo 2011 report errors of this size and larger).
    """

    steer: float = 0.01
    accel: float = 0.5

    def __post_init__(self) -> None:
        if not (self.steer >= 0 and self.accel >= 0):
            raise ValueError(f"control tolerances must be >= 0, got steer={self.steer}, accel={self.accel}")

    @property
    def array(self) -> np.ndarray:
        return np.array([self.steer, self.accel], dtype=np.float64)


def _box(spec: ConceptSpec, agent: str) -> tuple[np.ndarray, np.ndarray]:
    steer, accel = getattr(spec, f"steer_bounds_{agent}"), getattr(spec, f"accel_bounds_{agent}")
    return np.array([steer[0], accel[0]], dtype=np.float64), np.array([steer[1], accel[1]], dtype=np.float64)


def _controls(u, n: int) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.shape == (2,):
        u = np.broadcast_to(u, (n, 2))
    if u.shape != (n, 2):
        raise ValueError(f"controls must have shape (2,) or ({n}, 2) = (steer, accel), got {u.shape}")
    return u


def _states(states) -> np.ndarray:
    s = np.asarray(states, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError(f"states must have shape (N, 6), got {s.shape}")
    return s


def half_plane_meets_box(normal: np.ndarray, offset: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: some ``u`` in the box ``[lo, hi]`` (each (N, 2) or (2,)) has ``normal . u + offset >= 0``.

    The maximum of a linear function over a box is at the vertex the signs of ``normal`` pick. NaN: False.
    """
    best = np.where(normal > 0, hi, lo)
    with np.errstate(invalid="ignore"):
        return np.einsum("nj,nj->n", normal, np.broadcast_to(best, normal.shape)) + offset >= 0


def _tolerance_box(u: np.ndarray, tol: ControlTolerance, lo: np.ndarray, hi: np.ndarray):
    """(lo, hi, nonempty): the controls within ``tol`` of ``u`` that lie in the box ``[lo, hi]``."""
    t = tol.array
    a, b = np.maximum(u - t, lo), np.minimum(u + t, hi)
    return a, b, np.all(a <= b, axis=1)


# -- the HOCBF constraint in closed form ----------------------------------------------------------
def _alpha_and_slope(params: Mapping[str, Any], key: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``alpha(x)`` and ``alpha'(x)`` of one learned alpha (families of :mod:`loganalytics.hocbf`)."""
    family, p = params["family"], [float(v) for v in params[key]]
    if family == "linear":
        return p[0] * x, np.full_like(x, p[0])
    if family == "cubic":
        return p[0] * x ** 3, 3.0 * p[0] * x ** 2
    if family == "power":
        ax = np.abs(x)
        nonzero = ax > 0
        safe = np.where(nonzero, ax, 1.0)
        return (np.where(nonzero, p[0] * np.sign(x) * safe ** p[1], 0.0),
                np.where(nonzero, p[0] * p[1] * safe ** (p[1] - 1.0), 0.0))
    if family == "lc":
        th = np.tanh(p[2] * x)
        return p[0] * x + p[1] * th + p[3] * x ** 3, p[0] + p[1] * p[2] * (1.0 - th * th) + 3.0 * p[3] * x ** 2
    raise ValueError(f"unknown alpha family {family!r}")


def constraint_terms(states, params: Mapping[str, Any], spec=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``G (N, 2), H (N, 2), c (N,)`` of the pairwise HOCBF constraint ``G u_A + H u_B + c >= 0`` in float64.

    The closed form of :func:`loganalytics.hocbf.pairwise_constraint` for the ellipse barrier
    ``b = (dx/a)^2 + (dy/b)^2 - 1`` (relative degree 2; no JAX compile in the scoring path):
    with ``e = (dx', dy')``, ``Lf b = 2 dx e_x / a^2 + 2 dy e_y / b^2``, ``psi_1 = Lf b + alpha_1(b)``,
    ``c = 2 e_x^2 / a^2 + 2 e_y^2 / b^2 + alpha_1'(b) Lf b + alpha_2(psi_1)``, and ``G``, ``H`` the
    derivatives of ``Lf b`` along the controls' input columns. Tested against the autodiff one.
    """
    from loganalytics.hocbf import validate_params

    params = validate_params(params)
    spec = as_spec(spec)
    s = _states(states)
    dx, dy, th_a, v_a, th_b, v_b = s.T
    ea, eb = spec.ellipse
    ia, ib = 2.0 / ea ** 2, 2.0 / eb ** 2
    ex = v_b * np.cos(th_b) - v_a * np.cos(th_a)
    ey = v_b * np.sin(th_b) - v_a * np.sin(th_a)
    barrier = (dx / ea) ** 2 + (dy / eb) ** 2 - 1.0
    lf_b = ia * dx * ex + ib * dy * ey
    alpha1, slope1 = _alpha_and_slope(params, "alpha1", barrier)
    alpha2, _ = _alpha_and_slope(params, "alpha2", lf_b + alpha1)
    c = ia * ex ** 2 + ib * ey ** 2 + slope1 * lf_b + alpha2
    L = spec.wheelbase
    G = np.column_stack([v_a / L * (ia * dx * v_a * np.sin(th_a) - ib * dy * v_a * np.cos(th_a)),
                         -ia * dx * np.cos(th_a) - ib * dy * np.sin(th_a)])
    H = np.column_stack([v_b / L * (-ia * dx * v_b * np.sin(th_b) + ib * dy * v_b * np.cos(th_b)),
                         ia * dx * np.cos(th_b) + ib * dy * np.sin(th_b)])
    return G, H, c


@dataclasses.dataclass(frozen=True, eq=False)
class LearnedContenderSet:
    """Per state, ``U~_B(s) = {u in [lo, hi] : H u >= rhs}`` (docs/design.md §6); ``empty`` where no box
    control is in it."""

    H: np.ndarray  # (N, 2)
    rhs: np.ndarray  # (N,) = -c - max_{u_A in U_A} G u_A
    lo: np.ndarray  # (2,) the contender's box
    hi: np.ndarray

    @property
    def empty(self) -> np.ndarray:
        return ~half_plane_meets_box(self.H, -self.rhs, self.lo, self.hi)

    def vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(points (N, 8, 2), feasible (N, 8))``: the box corners and the cut's crossings of the box edges
        that lie in the set; the polygon's vertices are among them (the LP optimum of any linear cost is)."""
        n = self.rhs.shape[0]
        lo, hi = self.lo, self.hi
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        pts = np.empty((n, 8, 2))
        pts[:, :4] = corners
        h0, h1 = self.H[:, 0], self.H[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            for k, w in enumerate((lo[0], hi[0])):  # vertical edges: solve for a
                pts[:, 4 + k] = np.column_stack([np.full(n, w), (self.rhs - h0 * w) / h1])
            for k, a in enumerate((lo[1], hi[1])):  # horizontal edges: solve for w
                pts[:, 6 + k] = np.column_stack([(self.rhs - h1 * a) / h0, np.full(n, a)])
        scale = 1e-9 * (1.0 + np.abs(self.rhs))[:, None]
        with np.errstate(invalid="ignore"):
            in_box = np.all((pts >= lo - 1e-12) & (pts <= hi + 1e-12), axis=2)
            in_cut = np.einsum("nkj,nj->nk", pts, self.H) >= self.rhs[:, None] - scale
        return pts, in_box & in_cut & np.isfinite(pts).all(axis=2)

    def minimum(self, cost: np.ndarray) -> np.ndarray:
        """(N,) ``min_{u in U~_B} cost . u`` (cost (N, 2)); NaN where the set is empty."""
        pts, ok = self.vertices()
        vals = np.where(ok, np.einsum("nkj,nj->nk", pts, cost), np.inf)
        best = vals.min(axis=1)
        return np.where(np.isfinite(best), best, np.nan)


def learned_contender_set(states, params: Mapping[str, Any], spec=None) -> LearnedContenderSet:
    """``U~_B(s)`` at each of the (N, 6) states for learned HOCBF ``params`` (e.g. value_tables/hocbf_params.json)."""
    spec = as_spec(spec)
    G, H, c = constraint_terms(states, params, spec)
    lo_a, hi_a = _box(spec, "a")
    best_reply = np.maximum(G * lo_a, G * hi_a).sum(axis=1)
    lo_b, hi_b = _box(spec, "b")
    return LearnedContenderSet(H=H, rhs=-c - best_reply, lo=lo_b, hi=hi_b)


def _params(table: ValueTable, params: Mapping[str, Any] | None) -> Mapping[str, Any]:
    """``params``, else the learned parameters the HOCBF-HJ table was built with (its header's ``params``)."""
    params = params if params is not None else table.params
    if not params:
        raise ValueError(f"the {table.concept!r} table records no learned HOCBF parameters; pass params")
    return params


def hocbf_safe_controls(table: ValueTable, states, params: Mapping[str, Any] | None = None, *,
                        learned: LearnedContenderSet | None = None) -> SafeControls:
    """HOCBF-HJ's ``U_A_safe(s)``: the ego box cut by ``p.f + p.g u_A + min_{u_B in U~_B(s)} p.h u_B >= 0``.

    ``params``: the learned HOCBF parameters (default: those recorded in ``table``); ``learned``: their
    :func:`learned_contender_set` at ``states`` when the caller has it already. Where ``U~_B(s)`` is
    empty the minimum runs over the contender's whole box, as the table's Hamiltonian falls back to
    WC-HJ there (docs/design.md §6). States outside the grid: NaN (no control). The terms
    are those of :func:`loganalytics.tables.controls.safe_controls` (one gradient lookup).
    """
    s = _states(states)
    params = _params(table, params)
    spec = _table_spec(table)
    p = table.gradient(s)
    _, _, th_a, v_a, th_b, v_b = s.T
    drift = p[:, 0] * (v_b * np.cos(th_b) - v_a * np.cos(th_a)) + p[:, 1] * (v_b * np.sin(th_b) - v_a * np.sin(th_a))
    normal = np.column_stack([p[:, 2] * v_a / spec.wheelbase, p[:, 3]])
    c_b = np.column_stack([p[:, 4] * v_b / spec.wheelbase, p[:, 5]])
    lo_b, hi_b = _box(spec, "b")
    whole_box = np.minimum(c_b * lo_b, c_b * hi_b).sum(axis=1)
    least = (learned if learned is not None else learned_contender_set(s, params, spec)).minimum(c_b)
    lo_a, hi_a = _box(spec, "a")
    return SafeControls(normal=normal, offset=drift + np.where(np.isnan(least), whole_box, least), lo=lo_a, hi=hi_a)


# -- the per-state tests ------------------------------------------------------------------------
def outside_safe_set(safe: SafeControls, u_a, tol: ControlTolerance = ControlTolerance()) -> np.ndarray:
    """(N,) float: 1.0 where no control within ``tol`` of ``u_a`` lies in ``safe`` (NaN: state outside the grid)."""
    u = _controls(u_a, len(safe))
    a, b, nonempty = _tolerance_box(u, tol, safe.lo, safe.hi)
    lo = np.where(nonempty[:, None], a, safe.lo)
    hi = np.where(nonempty[:, None], b, safe.hi)
    meets = half_plane_meets_box(safe.normal, safe.offset, lo, hi) & nonempty
    return np.where(np.isnan(safe.offset) | np.isnan(u).any(axis=1), np.nan, (~meets).astype(np.float64))


def outside_learned_set(learned: LearnedContenderSet, u_b, tol: ControlTolerance = ControlTolerance()) -> np.ndarray:
    """(N,) float: 1.0 where no contender control within ``tol`` of ``u_b`` lies in ``U~_B(s)``;
    NaN where ``U~_B(s)`` is empty or the control is unknown."""
    u = _controls(u_b, learned.rhs.shape[0])
    a, b, nonempty = _tolerance_box(u, tol, learned.lo, learned.hi)
    lo = np.where(nonempty[:, None], a, learned.lo)
    hi = np.where(nonempty[:, None], b, learned.hi)
    meets = half_plane_meets_box(learned.H, -learned.rhs, lo, hi) & nonempty
    return np.where(learned.empty | np.isnan(u).any(axis=1), np.nan, (~meets).astype(np.float64))


def _as_bool(x: np.ndarray, name: str) -> pl.Series:
    return pl.Series(name, x, dtype=pl.Float64, nan_to_null=True).cast(pl.Boolean)


def compliance(safe: SafeControls, u_a, value, margin: float = COMPLIANCE_MARGIN,
               tol: ControlTolerance = ControlTolerance(), name: str = "compliant") -> pl.Series:
    """Boolean series: the ego's control is in ``safe`` (up to ``tol``); null where ``|V| > margin`` or unknown."""
    value = np.asarray(value, dtype=np.float64)
    out = 1.0 - outside_safe_set(safe, u_a, tol)
    with np.errstate(invalid="ignore"):
        return _as_bool(np.where(np.abs(value) <= margin, out, np.nan), name)


def state_flags(table: ValueTable, states, u_a, u_b, params: Mapping[str, Any] | None = None, *,
                value=None, margin: float = COMPLIANCE_MARGIN,
                tol: ControlTolerance = ControlTolerance()) -> pl.DataFrame:
    """The per-state responsibility inputs of :func:`loganalytics.events.events` for HOCBF-HJ ``table``.

    ``contender_outside_learned_set``: :func:`outside_learned_set`; ``ego_outside_safe_set``:
    :func:`outside_safe_set` of :func:`hocbf_safe_controls` where ``V <= margin``, False above it
    (every control is safe there), null outside the grid. ``value``: the table's V at ``states``
    (the scored ``value_hocbf_hj``; looked up when None). ``params``: default, the table's own.
    """
    s = _states(states)
    params = _params(table, params)
    value = table.value(s).astype(np.float64) if value is None else np.asarray(value, dtype=np.float64)
    contender = outside_learned_set(learned_contender_set(s, params, _table_spec(table)), u_b, tol)
    ego = outside_safe_set(hocbf_safe_controls(table, s, params), u_a, tol)
    with np.errstate(invalid="ignore"):
        ego = np.where(np.isnan(value), np.nan, np.where(value > margin, 0.0, ego))
    return pl.DataFrame([_as_bool(contender, "contender_outside_learned_set"), _as_bool(ego, "ego_outside_safe_set")])


def compliance_columns(tables: Mapping[str, ValueTable], states, u_a, params: Mapping[str, Any] | None = None,
                       values: Mapping[str, Any] | None = None, *, margin: float = COMPLIANCE_MARGIN,
                       tol: ControlTolerance = ControlTolerance()) -> pl.DataFrame:
    """``compliant_<c>`` for each concept of :data:`SAFE_SET_CONCEPTS` in ``tables`` (HOCBF-HJ with ``params``,
    default the table's own; skipped when neither has any)."""
    s = _states(states)
    cols = []
    for concept in SAFE_SET_CONCEPTS:
        if concept not in tables or (concept == "hocbf-hj" and params is None and not tables[concept].params):
            continue
        table = tables[concept]
        safe = hocbf_safe_controls(table, s, params) if concept == "hocbf-hj" else table.safe_controls(s)
        value = table.value(s) if values is None or concept not in values else values[concept]
        cols.append(compliance(safe, u_a, value, margin, tol, name=f"compliant_{concept.replace('-', '_')}"))
    return pl.DataFrame(cols)


def state_columns(tables: Mapping[str, ValueTable], states, u_a, u_b, values: Mapping[str, Any] | None = None, *,
                  params: Mapping[str, Any] | None = None, margin: float = COMPLIANCE_MARGIN,
                  tol: ControlTolerance = ControlTolerance()) -> pl.DataFrame:
    """Everything the scorer adds per pair state, each safe set computed once: ``contender_outside_learned_set``,
    ``ego_outside_safe_set`` (when ``tables`` has HOCBF-HJ with learned parameters) and ``compliant_<c>`` for
    :data:`SAFE_SET_CONCEPTS`. ``values``: concept -> the scored V at ``states`` (looked up when absent)."""
    s = _states(states)
    values = dict(values or {})
    value = {c: np.asarray(values[c], dtype=np.float64) if c in values else tables[c].value(s).astype(np.float64)
             for c in SAFE_SET_CONCEPTS if c in tables}
    out: dict[str, pl.Series] = {}
    hocbf = tables.get("hocbf-hj")
    if hocbf is not None and (params is not None or hocbf.params):
        params = _params(hocbf, params)
        learned = learned_contender_set(s, params, _table_spec(hocbf))
        safe = hocbf_safe_controls(hocbf, s, params, learned=learned)
        contender = outside_learned_set(learned, u_b, tol)
        ego = outside_safe_set(safe, u_a, tol)
        with np.errstate(invalid="ignore"):
            ego = np.where(np.isnan(value["hocbf-hj"]), np.nan, np.where(value["hocbf-hj"] > margin, 0.0, ego))
        out["contender_outside_learned_set"] = _as_bool(contender, "contender_outside_learned_set")
        out["ego_outside_safe_set"] = _as_bool(ego, "ego_outside_safe_set")
        out["compliant_hocbf_hj"] = compliance(safe, u_a, value["hocbf-hj"], margin, tol, name="compliant_hocbf_hj")
    if "wc-hj" in tables:
        out["compliant_wc_hj"] = compliance(tables["wc-hj"].safe_controls(s), u_a, value["wc-hj"], margin, tol,
                                            name="compliant_wc_hj")
    order = ("contender_outside_learned_set", "ego_outside_safe_set", "compliant_wc_hj", "compliant_hocbf_hj")
    return pl.DataFrame([out[k] for k in order if k in out])


def compliance_summary(scored: pl.DataFrame, tables: Mapping[str, ValueTable], *,
                       margin: float = COMPLIANCE_MARGIN, tol: ControlTolerance = ControlTolerance()) -> pl.DataFrame:
    """Per concept with a safe control set (WC-HJ, HOCBF-HJ) in ``tables`` and scored in ``scored``: how
    often the ego's observed control (``steer_a, accel_a``) lay in ``U_A_safe(s)`` where ``|V| <= margin``.

    Columns ``concept, margin, near_boundary, compliant, not_compliant, unknown, share_compliant``
    (unknown: no observed control, or the set undefined). Only the near-boundary states are evaluated
    (4 us each), so a report pays for the few states where compliance means something.
    """
    from loganalytics.score.columns import STATE_COLUMNS, value_column

    rows = []
    for concept in SAFE_SET_CONCEPTS:
        column = value_column(concept)
        if concept not in tables or column not in scored.columns or "steer_a" not in scored.columns:
            continue
        near = scored.filter(pl.col(column).abs() <= margin)
        states = near.select(STATE_COLUMNS).cast(pl.Float64).to_numpy()
        u_a = near.select("steer_a", "accel_a").cast(pl.Float64).fill_null(float("nan")).to_numpy()
        if near.height:
            flags = compliance_columns({concept: tables[concept]}, states, u_a,
                                       values={concept: near[column].to_numpy()}, margin=margin, tol=tol)
            flag = flags.to_series(0) if flags.width else pl.Series([None] * near.height, dtype=pl.Boolean)
        else:
            flag = pl.Series([], dtype=pl.Boolean)
        yes, unknown = int(flag.sum() or 0), flag.null_count()
        known = near.height - unknown
        rows.append({"concept": concept, "margin": margin, "near_boundary": near.height, "compliant": yes,
                     "not_compliant": known - yes, "unknown": unknown,
                     "share_compliant": yes / known if known else None})
    schema = {"concept": pl.String, "margin": pl.Float64, "near_boundary": pl.Int64, "compliant": pl.Int64,
              "not_compliant": pl.Int64, "unknown": pl.Int64, "share_compliant": pl.Float64}
    return pl.DataFrame(rows, schema=schema)


def _table_spec(table: ValueTable) -> ConceptSpec:
    from loganalytics.tables.controls import _spec

    return _spec(table)


__all__ = [
    "compliance_summary",
    "COMPLIANCE_MARGIN",
    "SAFE_SET_CONCEPTS",
    "ControlTolerance",
    "LearnedContenderSet",
    "compliance",
    "compliance_columns",
    "constraint_terms",
    "half_plane_meets_box",
    "hocbf_safe_controls",
    "learned_contender_set",
    "outside_learned_set",
    "outside_safe_set",
    "state_columns",
    "state_flags",
]
