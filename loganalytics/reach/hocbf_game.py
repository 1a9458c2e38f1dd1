"""HOCBF-HJ: the constrained game of paper eq. (hji with cbf constraint), docs/design.md §6.

The contender acts first, and only among controls that leave the ego a feasible reply::

    H(s, p) = p.f + min_{u_B in U~_B(s)} max_{u_A in U_A, G u_A >= -(c + H u_B)} (p.g u_A + p.h u_B)
    U~_B(s) = { u_B in U_B : H u_B >= -c - max_{u_A in U_A} G u_A }

with ``G u_A + H u_B + c >= 0`` the learned HOCBF constraint at ``s``
(:func:`loganalytics.hocbf.constraint_terms`). Solved exactly by vertex enumeration:

- inner (ego) LP over a box cut by one half-plane: if the box optimum violates the cut,
  the optimum is the end of the cut's chord through the box in the objective's direction;
- the inner optimum is concave in ``u_B``, so the outer minimum sits at a vertex of the
  polygon ``U~_B``: one of the 4 box corners (if feasible) or the 2 ends of the chord
  ``H u_B = -c - max G u_A`` (if it crosses the box) -- 6 candidates, masked.

The solver's Hamiltonian reads the state-only parts (constraint, candidates, offsets) from
terms precomputed per grid node and evaluates the inner LPs' values in closed form
(:func:`cut_box_values`); :meth:`HocbfGame.solve_game` is the reference that recomputes
everything and also returns the optimal controls.

The game is written on physical states and gradients (:meth:`HocbfGame.physical_hamiltonian`);
the base class maps the solver's chart onto them (:mod:`loganalytics.reach.games`).

Where ``U~_B(s)`` is empty (``s`` lies outside the learned invariant set) the game falls back
(:meth:`HocbfGame.fallback` marks those states), by ``HocbfGame.fallback_rule``:

- ``"wc"`` (the paper's, shipped): the WC-HJ Hamiltonian applies;
- ``"least-violation"``: the constraint is relaxed by its least violation
  ``eps(s) = max(0, -max_{u_A, u_B} (G u_A + H u_B + c))``, i.e. the game is solved with
  ``c + eps(s)`` (:func:`relaxed_offset`): ``U~_B`` is then the argmax face of ``H u_B`` over
  ``U_B`` and the ego's replies the argmax face of ``G u_A``, never empty, and ``c + eps`` is
  continuous in ``s`` where the set empties. Where ``eps = 0`` the game is the paper's.

Everything is written for one state; the solver vmaps over the grid, so there are no Python
loops over states.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from loganalytics import hocbf
from loganalytics.reach import boxes
from loganalytics.reach.games import (
    PairwiseGame,
    _accel_box,
    _candidates_max,
    _candidates_min,
    coefficient_rows,
    speed_gradient_ranges,
    speed_rates,
)


def _perp(w):
    return jnp.stack([-w[..., 1], w[..., 0]], axis=-1)


def _chord(w, rhs, lo, hi):
    """Ends of the chord ``{u in [lo, hi] : w.u = rhs}`` of a 2-D box.

    Returns ``(start (2,), end (2,), nonempty)``, ordered along ``perp(w) = (-w1, w0)``.
    """
    ww = w @ w
    u0 = rhs * w / jnp.where(ww > 0, ww, 1.0)
    d = _perp(w)
    moving = d != 0
    d_safe = jnp.where(moving, d, 1.0)
    t1, t2 = (lo - u0) / d_safe, (hi - u0) / d_safe
    t_lo = jnp.max(jnp.where(moving, jnp.minimum(t1, t2), -jnp.inf))
    t_hi = jnp.min(jnp.where(moving, jnp.maximum(t1, t2), jnp.inf))
    scale = jnp.max(hi - lo)
    fixed_ok = jnp.all(moving | ((u0 >= lo - 1e-6 * scale) & (u0 <= hi + 1e-6 * scale)))
    nonempty = (ww > 0) & fixed_ok & (t_lo <= t_hi)
    start = jnp.clip(u0 + t_lo * d, lo, hi)
    end = jnp.clip(u0 + t_hi * d, lo, hi)
    return start, end, nonempty


def cut_box_max(q, lo, hi, w, r):
    """``max q.u`` over ``{lo <= u <= hi, w.u + r >= 0}`` for a batch of offsets ``r`` (K,).

    ``q, lo, hi, w`` are (2,). The feasible set must be nonempty (``max_box w.u + r >= 0``).
    Returns ``(value (K,), argmax (K, 2))``.
    """
    best, u_box = boxes.box_max(q, lo, hi)
    box_ok = w @ u_box + r >= 0
    # Otherwise the cut is active: walk the line w.u = -r in the direction that raises q.u,
    # to where it leaves the box.
    ww = w @ w
    d = _perp(w)
    e = jnp.where(q @ d >= 0, d, -d)
    u0 = (-r / jnp.where(ww > 0, ww, 1.0))[:, None] * w  # (K, 2): foot of the line
    moving = e != 0
    bound = jnp.where(e > 0, hi, lo)
    t = jnp.min(jnp.where(moving, (bound - u0) / jnp.where(moving, e, 1.0), jnp.inf), axis=-1)
    t = jnp.where(jnp.isfinite(t), t, 0.0)
    u_cut = jnp.clip(u0 + t[:, None] * e, lo, hi)
    u = jnp.where(box_ok[:, None], u_box, u_cut)
    return u @ q, u


def cut_box_values(q, lo, hi, w, offsets):
    """The values of :func:`cut_box_max` for each offset in ``offsets`` (a sequence of scalars),
    without the maximizers, in closed form and as scalar arithmetic.

    On the cut line ``u = s w + t e`` (``s = -r / |w|^2``, ``e = +-perp(w)`` the direction
    that raises ``q.u``) the optimum is where the line leaves the box, at the smallest exit
    parameter ``t`` over the two axes. Written on scalars (no (K, 2) arrays), so that under ``vmap`` over a grid
    every operation is one elementwise pass that XLA fuses; the solver's Hamiltonian uses
    this, the reference game keeps :func:`cut_box_max`.
    """
    q0, q1, w0, w1 = q[0], q[1], w[0], w[1]
    u0 = jnp.where(q0 >= 0, hi[0], lo[0])
    u1 = jnp.where(q1 >= 0, hi[1], lo[1])
    best, wu = q0 * u0 + q1 * u1, w0 * u0 + w1 * u1
    ww = w0 * w0 + w1 * w1
    inv_ww = 1.0 / jnp.where(ww > 0, ww, 1.0)
    qd = q1 * w0 - q0 * w1  # q . perp(w), perp(w) = (-w1, w0)
    sign = jnp.where(qd >= 0, 1.0, -1.0)
    e0, e1 = -w1 * sign, w0 * sign
    b0 = jnp.where(e0 > 0, hi[0], lo[0])
    b1 = jnp.where(e1 > 0, hi[1], lo[1])
    inv_e0 = 1.0 / jnp.where(e0 != 0, e0, 1.0)
    inv_e1 = 1.0 / jnp.where(e1 != 0, e1, 1.0)
    values = []
    for r in offsets:
        s_ = -r * inv_ww
        t0 = jnp.where(e0 != 0, (b0 - s_ * w0) * inv_e0, jnp.inf)
        t1 = jnp.where(e1 != 0, (b1 - s_ * w1) * inv_e1, jnp.inf)
        t = jnp.minimum(t0, t1)
        t = jnp.where(jnp.isfinite(t), t, 0.0)
        # the end point, clipped into the box as cut_box_max does (it matters where the cut only
        # touches the box: a chord end's offset sits on that boundary up to rounding)
        c0 = jnp.clip(s_ * w0 + t * e0, lo[0], hi[0])
        c1 = jnp.clip(s_ * w1 + t * e1, lo[1], hi[1])
        values.append(jnp.where(wu + r >= 0, best, q0 * c0 + q1 * c1))
    return values


def reply_slack(box_a, box_b, G, H, c):
    """``(max G u_A, corners of U_B (4, 2), slack (4,))``; ``slack >= 0`` where the corner
    leaves the ego a feasible reply. ``U~_B`` is empty iff every slack is negative."""
    (lo_a, hi_a), (lo_b, hi_b) = box_a, box_b
    g_max = boxes.box_max(G, lo_a, hi_a)[0]
    corners = jnp.stack([lo_b, jnp.stack([lo_b[0], hi_b[1]]), jnp.stack([hi_b[0], lo_b[1]]), hi_b])
    return g_max, corners, corners @ H + c + g_max


FALLBACKS = ("wc", "least-violation")


def relaxed_offset(box_a, box_b, G, H, c):
    """``(c + eps, eps)``: the offset relaxed by the least violation ``eps = max(0, -max (G u_A + H u_B + c))``.

    Where ``eps > 0`` a margin of ``1e-6`` of the terms' scale (float32 rounding) is added, so
    that the relaxed ``U~_B`` -- the face of ``U_B`` maximizing ``H u_B`` (and, for the ego, of
    ``U_A`` maximizing ``G u_A``), widened by that margin -- is never empty; where ``eps = 0``
    ``c`` is returned unchanged (bit-identical to the unrelaxed game).
    """
    g_max, _, slack = reply_slack(box_a, box_b, G, H, c)
    eps = jnp.maximum(0.0, -jnp.max(slack))
    h_max = jnp.max(slack) - c - g_max
    margin = 1e-6 * (jnp.abs(c) + jnp.abs(g_max) + jnp.abs(h_max)) + 1e-6
    return jnp.where(eps > 0, c + eps + margin, c), eps


def constrained_game(q_a, q_b, box_a, box_b, G, H, c):
    """Exact ``min_{u_B in U~_B} max_{u_A in U_A(u_B)} q_a.u_A + q_b.u_B`` at one state.

    ``box_a, box_b`` are ``(lo (2,), hi (2,))``; ``G, H`` (2,), ``c`` scalar. Returns
    ``(value, u_a (2,), u_b (2,), empty)``; where ``U~_B`` is empty (``empty`` True) the
    value and controls are the unconstrained worst case.
    """
    (lo_a, hi_a), (lo_b, hi_b) = box_a, box_b
    g_max, corners, slack = reply_slack(box_a, box_b, G, H, c)
    empty = jnp.max(slack) < 0
    start, end, chord_ok = _chord(H, -(c + g_max), lo_b, hi_b)
    cand_b = jnp.concatenate([corners, start[None], end[None]])  # (6, 2)
    valid = jnp.concatenate([slack >= 0, jnp.stack([chord_ok, chord_ok])])
    inner, cand_a = cut_box_max(q_a, lo_a, hi_a, G, c + cand_b @ H)
    total = jnp.where(valid, inner + cand_b @ q_b, jnp.inf)
    k = jnp.argmin(total)
    wc_a_val, wc_a = boxes.box_max(q_a, lo_a, hi_a)
    wc_b_val, wc_b = boxes.box_min(q_b, lo_b, hi_b)
    value = jnp.where(empty, wc_a_val + wc_b_val, total[k])
    return value, jnp.where(empty, wc_a, cand_a[k]), jnp.where(empty, wc_b, cand_b[k]), empty


@dataclasses.dataclass(frozen=True)
class AlphaParams:
    """Hashable form of a learned-parameter mapping (family + alpha1, alpha2 values)."""

    family: str
    alpha1: tuple[float, ...]
    alpha2: tuple[float, ...]

    @classmethod
    def from_mapping(cls, params: Mapping[str, Any]) -> AlphaParams:
        p = hocbf.validate_params(params, degree=2)
        return cls(p["family"], tuple(p["alpha1"]), tuple(p["alpha2"]))

    def to_mapping(self) -> dict[str, Any]:
        return {"family": self.family, "alpha1": list(self.alpha1), "alpha2": list(self.alpha2)}


@dataclasses.dataclass(frozen=True)
class HocbfGame(PairwiseGame):
    """HOCBF-HJ: the contender-first game restricted by the learned HOCBF constraint."""

    params: AlphaParams = AlphaParams("linear", (1.0,), (1.0,))
    fallback_rule: str = "wc"  # where U~_B(s) is empty: "wc" (the paper's) or "least-violation" (FALLBACKS)

    def __post_init__(self):
        if self.fallback_rule not in FALLBACKS:
            raise ValueError(f"unknown fallback {self.fallback_rule!r}; choose one of {FALLBACKS}")

    def learned_constraint(self, state):
        """``(G (2,), H (2,), c)`` of the learned ``G u_A + H u_B + c >= 0`` at one state (JAX autodiff)."""
        system = hocbf.pairwise_system(self.spec)
        barrier = hocbf.pairwise_barrier(self.spec)
        alphas = hocbf.alphas_from_params(self.params.to_mapping(), degree=2)
        G, H, c, _ = hocbf.constraint_terms(state, barrier, system, alphas)
        return G, H, c

    def constraint(self, state):
        """``(G, H, c)`` the game is solved with: the learned constraint, its offset relaxed by the least
        violation under ``fallback_rule="least-violation"`` (:func:`relaxed_offset`)."""
        G, H, c = self.learned_constraint(state)
        if self.fallback_rule == "least-violation":
            c = relaxed_offset(*boxes.boxes(state, self.spec), G, H, c)[0]
        return G, H, c

    def solve_game(self, state, grad_value):
        """``(H, u_A, u_B, empty)`` at one state (6,) by :func:`constrained_game` (the reference)."""
        state = state[:6]
        box_a, box_b = boxes.boxes(state, self.spec)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        value, u_a, u_b, empty = constrained_game(q_a, q_b, box_a, box_b, *self.constraint(state))
        return drift + value, u_a, u_b, empty

    # The dissipation bound is gradient-aware too, over the game's own candidate controls
    # (:meth:`partial_max_magnitudes`), not the WC-HJ sign rule of the base class.
    GRADIENT_AWARE = True

    def physical_controls(self, state, time, grad_value):
        return self.solve_game(state, grad_value)[1:3]

    # The solver's hot path. Everything that depends on the state alone -- the constraint, the
    # contender's chord vertices and the candidates' offsets -- is computed once per grid node
    # before the time loop (:meth:`state_terms`, appended to the solver grid's states by
    # ``synthesize.solve_tube``); per gradient only the 6 inner LPs remain. The terms are kept
    # few (12 floats per node; the box corners are recomputed, emptiness is "no valid
    # candidate") because the solver reads them for every node at every Runge-Kutta stage.
    N_STATE_TERMS = 12

    def state_terms(self, state):
        """(12,) gradient-independent terms at one state: ``G (2), r (6), chord ends (2x2)``.

        ``r_k = c + H u_B_k`` for the candidates (4 box corners of ``U_B``, then the 2 chord
        ends); NaN where candidate ``k`` is not a vertex of ``U~_B(s)``, and all NaN where
        ``U~_B(s)`` is empty (the WC-HJ fallback).
        """
        box_a, box_b = boxes.boxes(state, self.spec)
        G, H, c = self.constraint(state)
        g_max, corners, slack = reply_slack(box_a, box_b, G, H, c)
        start, end, chord_ok = _chord(H, -(c + g_max), *box_b)
        cand_b = jnp.concatenate([corners, start[None], end[None]])
        valid = jnp.concatenate([slack >= 0, jnp.stack([chord_ok, chord_ok])]) & (jnp.max(slack) >= 0)
        r = jnp.where(valid, c + cand_b @ H, jnp.nan)
        return jnp.concatenate([G, r, start, end])

    def physical_hamiltonian(self, state, time, value, grad_value):
        """``H(s, p)`` at a physical state (6,) or (6 + 12,) with :meth:`state_terms` appended
        (:meth:`hamiltonian` maps the chart's state and gradient here)."""
        del time, value
        terms = state[6:] if state.shape[0] > 6 else self.state_terms(state)
        state = state[:6]
        G, r, ends = terms[:2], terms[2:8], terms[8:12]
        (lo_a, hi_a), (lo_b, hi_b) = boxes.boxes(state, self.spec)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        # contender candidates: the 4 corners of U_B, then the 2 chord ends (scalar form)
        b0 = (lo_b[0], lo_b[0], hi_b[0], hi_b[0], ends[0], ends[2])
        b1 = (lo_b[1], hi_b[1], lo_b[1], hi_b[1], ends[1], ends[3])
        offsets = [jnp.nan_to_num(r[k]) for k in range(6)]
        inner = cut_box_values(q_a, lo_a, hi_a, G, offsets)
        best = jnp.inf
        for k in range(6):
            total = inner[k] + q_b[0] * b0[k] + q_b[1] * b1[k]
            best = jnp.minimum(best, jnp.where(jnp.isnan(r[k]), jnp.inf, total))
        wc = boxes.box_max(q_a, lo_a, hi_a)[0] + boxes.box_min(q_b, lo_b, hi_b)[0]
        return drift + jnp.where(jnp.isinf(best), wc, best)

    def fallback(self, state):
        """True where the learned ``U~_B(s)`` is empty (no contender control leaves the ego a reply): where
        the WC-HJ Hamiltonian or the least-violation relaxation applies."""
        return jnp.max(reply_slack(*boxes.boxes(state, self.spec), *self.learned_constraint(state))[2]) < 0

    def partial_max_magnitudes(self, state, time, value, grad_value_box):
        """Bound on ``|dH/dq_i|`` (..., 6) over the node's gradient box, at chart state(s) (..., 6 + 12)
        with :meth:`state_terms` appended (or (..., 6): the terms are then computed here).

        A TRUE upper bound, not an approximation. At a fixed state the Hamiltonian is a min-max of
        affine functions of ``p``: ``H = p.f + min_k max_j (q_a.u_A^kj + q_b.u_B^k)`` over the vertices
        ``u_B^k`` of ``U~_B(s)`` (valid candidates of :meth:`state_terms`) and the vertices ``u_A^kj`` of
        the ego's cut box ``{u_A in U_A : G u_A + r_k >= 0}``, all state-only. So ``H`` is Lipschitz in
        ``p`` and, almost everywhere, ``dH/dp_i = f_i(s, u_A^kj, u_B^k)`` of an active piece; a bound
        over the pieces that can be active somewhere in the box bounds ``|dH/dp_i|`` on the box. Pieces
        are dropped only where another kept piece is never worse for its player anywhere in the box:

        - ego, per contender candidate ``k``: the box corners the signs of ``q_a`` allow over the box
          (as WC-HJ); if one of them violates the cut ``G u_A + r_k >= 0``, also the cut's chord
          through the box (an LP with one cut has its optimum at the box optimum or on the cut), whose
          accelerations span ``[min, max]`` of its two ends;
        - contender: all valid candidates, except that where ``p_vB > 0`` on the box an upper-accel
          corner is dropped for the lower-accel corner of the same steering (if valid), provided the
          ego's best reply there is no worse: ``r`` no smaller, or the ego unconstrained at the upper
          corner (the reply's value ``Psi(r)`` is nondecreasing in ``r`` and at most the box max); so
          ``phi(upper) - phi(lower) >= p_vB (a_hi - a_lo) >= 0``. Symmetrically where ``p_vB <= 0``
          (ties as WC-HJ's).

        Rows: positions the drift (exact); headings ``|v| / L max|w|``; ``v_A`` the largest ``|a_A|``
        and ``dv`` (relative chart) the largest ``|a_B - a_A|`` over the kept pairs (``v_B``: ``|a_B|``).
        Where ``U~_B(s)`` is empty the WC-HJ Hamiltonian applies, and so does WC-HJ's bound. In the
        unconstrained interior (every pair feasible) this IS WC-HJ's bound. Rank-polymorphic; no loops
        over states (the loops below run over the 6 candidates).
        """
        del time, value
        spec = self.spec
        if state.shape[-1] < 6 + self.N_STATE_TERMS:
            flat = state.reshape(-1, state.shape[-1])
            terms = jax.vmap(lambda x: self.state_terms(self.to_physical(x)[:6]))(flat)
            state = jnp.concatenate([flat[:, :6], terms], -1).reshape(state.shape[:-1] + (-1,))
        # columns read one by one (no chart map of the whole (..., 18) array: that would copy it)
        v_a = state[..., 3]
        v_b = state[..., 5] + v_a if self.chart == "relative" else state[..., 5]
        G0, G1 = state[..., 6], state[..., 7]
        r = [state[..., 8 + k] for k in range(6)]
        drift = boxes.drift_magnitudes(jnp.stack([state[..., 0], state[..., 1], state[..., 2], v_a, state[..., 4],
                                                  v_b], -1))
        lo_a, hi_a = _accel_box(spec.accel_bounds_a, v_a, spec.speed_range)
        lo_b, hi_b = _accel_box(spec.accel_bounds_b, v_b, spec.speed_range)
        w_lo, w_hi = spec.steer_bounds_a
        q_lo, q_hi = grad_value_box.lo, grad_value_box.hi
        (pa_lo, pa_hi), (pb_lo, pb_hi) = speed_gradient_ranges(grad_value_box, self.chart == "relative")
        # ego: the allowed box corners (q_a0 = p_thA v_A / L has p_thA's sign; v_A = 0 gives q_a0 = 0)
        k_a = jnp.abs(v_a) / spec.wheelbase
        w1, w2 = _candidates_max(q_lo[..., 2] * k_a, q_hi[..., 2] * k_a, w_lo, w_hi)
        a1, a2 = _candidates_max(pa_lo, pa_hi, lo_a, hi_a)
        # the smallest G.u_A over the allowed corners: the ego is unconstrained at candidate k iff r_k + it >= 0
        g_min = jnp.minimum(G0 * w1, G0 * w2) + jnp.minimum(G1 * a1, G1 * a2)
        # the cut G.u_A = -r_k meets the steering edges at accels (-r_k - G0 w) / G1: its chord through the
        # box spans those, clipped into [lo_a, hi_a] (G1 = 0: a vertical cut, any accel)
        has_g1 = G1 != 0
        inv_g1 = jnp.where(has_g1, 1.0 / jnp.where(has_g1, G1, 1.0), 0.0)
        e_lo, e_hi = -G0 * w_lo * inv_g1, -G0 * w_hi * inv_g1
        m_lo = jnp.where(has_g1, jnp.minimum(e_lo, e_hi), -jnp.inf)
        m_hi = jnp.where(has_g1, jnp.maximum(e_lo, e_hi), jnp.inf)
        valid = [~jnp.isnan(r[k]) for k in range(6)]
        free = [r[k] + g_min >= 0 for k in range(6)]
        keep = list(valid)
        # contender corners 0..3 = (lo, lo), (lo, hi), (hi, lo), (hi, hi): pairs (0, 1) and (2, 3) share a steering
        for low, up in ((0, 1), (2, 3)):
            no_worse_up = (r[up] >= r[low]) | free[up]  # Psi(r_up) >= Psi(r_low)
            no_worse_low = (r[low] >= r[up]) | free[low]
            # ties as WC-HJ's _candidates_min (at p_vB = 0 its minimizer is the upper corner)
            keep[up] = keep[up] & ~((pb_lo > 0) & valid[low] & no_worse_up)
            keep[low] = keep[low] & ~((pb_hi <= 0) & valid[up] & no_worse_low)
        a_b = [lo_b, hi_b, lo_b, hi_b, state[..., 15], state[..., 17]]  # the chord ends' accels (state_terms)
        a_min, a_max = jnp.minimum(a1, a2), jnp.maximum(a1, a2)
        mag_a = jnp.maximum(jnp.abs(a1), jnp.abs(a2))
        last = jnp.zeros_like(v_a)
        for k in range(6):
            # the ego's accels against candidate k span [lo_k, hi_k]: its allowed corners, and the chord if cut
            chord = keep[k] & ~free[k]
            shift = r[k] * inv_g1
            lo_k = jnp.where(chord, jnp.minimum(a_min, jnp.clip(m_lo - shift, lo_a, hi_a)), a_min)
            hi_k = jnp.where(chord, jnp.maximum(a_max, jnp.clip(m_hi - shift, lo_a, hi_a)), a_max)
            b = a_b[k]
            # max |a_B - a_A| over a_A in [lo_k, hi_k] (relative chart), else |a_B|
            gap = jnp.maximum(b - lo_k, hi_k - b) if self.chart == "relative" else jnp.abs(b)
            last = jnp.maximum(last, jnp.where(keep[k], gap, 0.0))
            mag_a = jnp.maximum(mag_a, jnp.where(chord, jnp.maximum(-lo_k, hi_k), 0.0))
        # U~_B empty: the WC-HJ Hamiltonian, and its gradient-aware bound
        empty = ~(valid[0] | valid[1] | valid[2] | valid[3] | valid[4] | valid[5])
        b1, b2 = _candidates_min(pb_lo, pb_hi, lo_b, hi_b)
        wc_a, wc_last = speed_rates(a1, a2, b1, b2, self.chart == "relative")
        mag_a = jnp.where(empty, wc_a, mag_a)
        last = jnp.where(empty, wc_last, last)
        return drift + coefficient_rows(v_a, v_b, mag_a, last, spec)
