"""Closed-form values of the fixed-control concepts: ``V(s) = min_{t in [0, T]} l(s(t))``.

Brake and Constant play one open-loop control, so the HJ value is the minimum of the target
function ``l = (dx/a)^2 + (dy/b)^2 - 1`` along a single trajectory (DESIGN.md §6), taken here
exactly, without sampling time (docs/closed_forms.md has the derivation and the checks):

- Constant: ``(dx, dy)`` moves at the constant relative velocity ``f(s)``; ``l`` is a convex
  quadratic in ``t`` and its minimizer over ``[0, T]`` is the clipped vertex.
- Brake: each car brakes at ``spec.brake_decel`` with zero steering until its speed reaches
  ``v_min = spec.speed_range[0]``, then rolls on at ``min(v0, v_min)`` (a car already at or below
  ``v_min`` keeps its speed). The two stopping times cut ``[0, T]`` into at most three pieces on
  which the relative position is a quadratic in time, so ``l`` is a quartic there. Its minimum
  over a piece is at a piece end or at a real root of ``dl/dt``, a cubic with a non-negative
  leading coefficient, found in closed form (:func:`cubic_min_candidates`) and polished by Newton
  steps; exact sign tests skip the (many) pieces without an interior minimum, and pieces whose
  path is a straight line (neither car decelerating, or one braking while the other is at rest)
  are quadratics, like Constant.

Layers, from the inside out:

- scalar numba functions (``inline="always"``) any kernel can call inside its own loop:
  :func:`constant_min_l`, :func:`brake_min_l`, and :func:`fixed_control_min_l` (both at once,
  sharing the trigonometry);
- one parallel kernel over a state block in either layout, (N, 6) rows or the (6, N) columns of
  the pair extraction, read in place: :func:`closed_form_columns`, :func:`closed_form_rows`;
- the public numpy API, unchanged: :func:`closed_form_value`, :func:`brake_value`,
  :func:`constant_value`.

Every function computes in float64. A state with any non-finite coordinate gets NaN.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from loganalytics.spec import ConceptSpec, as_spec

# The cubic formula divides by the leading coefficient; below this fraction of the largest coefficient
# (on the unit interval) the cubic term is dropped, and the Newton steps restore it. Above it the
# trigonometric form can still lose digits when two roots are close on the scale of the third; the
# Newton steps restore those too (tests/test_reach_closed_form.py::test_cubic_candidates_*).
CUBIC_RTOL = 1e-3
NEWTON_STEPS = 2
_COS_2PI_3 = -0.5
_SIN_2PI_3 = math.sqrt(3.0) / 2.0


# -- the cubic -----------------------------------------------------------------------------------
@numba.njit(inline="always")
def _polish(c3, c2, c1, c0, z):
    """``z`` after :data:`NEWTON_STEPS` Newton steps on the cubic."""
    for _ in range(NEWTON_STEPS):
        slope = (3.0 * c3 * z + 2.0 * c2) * z + c1
        if slope != 0.0:
            z -= (((c3 * z + c2) * z + c1) * z + c0) / slope
    return z


@numba.njit(inline="always")
def cubic_min_candidates(c3, c2, c1, c0):
    """Two points near which ``p(z) = c3 z^3 + c2 z^2 + c1 z + c0`` (``c3 >= 0``) changes sign from -
    to +, i.e. where the quartic whose derivative is ``p`` has its local minima; not clipped to [0, 1].

    - ``c3`` significant (> :data:`CUBIC_RTOL` of the largest coefficient): the depressed cubic
      ``y^3 + P y + Q``. Three real roots (trigonometric form): the smallest and the largest
      (the middle one is a maximum of the quartic). One real root (Cardano, the cube root taken
      of a sum without cancellation): that root and the real part of the complex pair, where a
      near-double root lies if rounding has pushed the discriminant past zero (a safeguard: what
      it can recover is third order in the pair's split).
    - otherwise the cubic term is dropped: the two roots of the quadratic (the cancellation-free
      form), or its vertex when they are complex, or the root of the linear part when ``c2 = 0``.

    Then :data:`NEWTON_STEPS` Newton steps on the full cubic each. A candidate is only ever
    evaluated, never trusted, so a poor one costs accuracy nowhere. Both are 0 when ``p`` is 0.
    """
    m = max(max(abs(c3), abs(c2)), max(abs(c1), abs(c0)))
    if m == 0.0:
        return 0.0, 0.0
    if c3 > CUBIC_RTOL * m:
        inv = 1.0 / c3
        b, c, d = c2 * inv, c1 * inv, c0 * inv
        shift = b * (1.0 / 3.0)
        p = c - b * shift
        q = (2.0 * shift * shift - c) * shift + d
        disc = 0.25 * q * q + p * p * p * (1.0 / 27.0)
        if disc <= 0.0:  # three real roots (p <= 0)
            r = math.sqrt(-p * (1.0 / 3.0))
            if r == 0.0:
                z0 = z1 = -shift  # a triple root
            else:
                phi = math.acos(min(max(-0.5 * q / (r * r * r), -1.0), 1.0)) * (1.0 / 3.0)
                cos_phi, sin_phi = math.cos(phi), math.sin(phi)
                z0 = 2.0 * r * (cos_phi * _COS_2PI_3 - sin_phi * _SIN_2PI_3) - shift  # the smallest
                z1 = 2.0 * r * cos_phi - shift  # the largest
        else:  # one real root
            w = -0.5 * q - math.copysign(math.sqrt(disc), q)  # |w| = |q|/2 + sqrt(disc): no cancellation
            u = np.cbrt(w)
            y = u - p / (3.0 * u)
            z0, z1 = y - shift, -0.5 * y - shift
    elif c2 != 0.0:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc >= 0.0:
            k = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
            z0 = k / c2
            z1 = c0 / k if k != 0.0 else z0
        else:
            z0 = z1 = -0.5 * c1 / c2
    elif c1 != 0.0:
        z0 = z1 = -c0 / c1
    else:
        return 0.0, 0.0
    return _polish(c3, c2, c1, c0, z0), _polish(c3, c2, c1, c0, z1)


@numba.njit(inline="always")
def _may_have_interior_min(c3, c2, c1, c0):
    """False when the cubic ``p`` (``c3 >= 0``) cannot change sign from - to + inside [0, 1]:

    - its Bernstein coefficients on [0, 1] all have one strict sign (``p`` is their convex
      combination, so it has no root there: the quartic is monotone on the piece), or
    - ``p(0) > 0 > p(1)``: then 0 lies right of the smallest root, 1 left of the largest, so
      only the middle root (a maximum of the quartic) is inside.
    """
    b1 = c0 + c1 * (1.0 / 3.0)
    b2 = b1 + (c1 + c2) * (1.0 / 3.0)
    b3 = c0 + c1 + c2 + c3
    if c0 > 0.0:
        return not (b3 < 0.0 or (b1 > 0.0 and b2 > 0.0 and b3 > 0.0))
    return not (c0 < 0.0 and b1 < 0.0 and b2 < 0.0 and b3 < 0.0)


# -- one piece: Q(u) = q + w u + h u^2 in the ellipse's scaled frame --------------------------------
@numba.njit(inline="always")
def _sq_norm(qx, qy, wx, wy, hx, hy, u):
    x = qx + u * (wx + u * hx)
    y = qy + u * (wy + u * hy)
    return x * x + y * y


@numba.njit(inline="always")
def quartic_piece_min(qx, qy, wx, wy, hx, hy, length):
    """``min |q + w u + h u^2|^2`` over ``u`` in ``(0, length]`` (2-vectors; ``length >= 0``); the
    start ``u = 0`` is the caller's (it ends the previous piece).

    The derivative of the square norm is ``2 (q + w u + h u^2) . (w + 2 h u)``, a cubic with
    leading coefficient ``4 |h|^2 >= 0``; its coefficients are taken on the unit interval
    (``u = length z``) so that they are comparable in size.
    """
    best = _sq_norm(qx, qy, wx, wy, hx, hy, length)
    # (q + w u + h u^2) . (w + 2 h u) = 2|h|^2 u^3 + 3 (w.h) u^2 + (|w|^2 + 2 q.h) u + q.w
    c3 = 2.0 * (hx * hx + hy * hy) * length * length * length
    c2 = 3.0 * (wx * hx + wy * hy) * length * length
    c1 = (wx * wx + wy * wy + 2.0 * (qx * hx + qy * hy)) * length
    c0 = qx * wx + qy * wy
    if length > 0.0 and _may_have_interior_min(c3, c2, c1, c0):
        z0, z1 = cubic_min_candidates(c3, c2, c1, c0)
        best = min(best, _sq_norm(qx, qy, wx, wy, hx, hy, min(max(z0, 0.0), 1.0) * length))
        best = min(best, _sq_norm(qx, qy, wx, wy, hx, hy, min(max(z1, 0.0), 1.0) * length))
    return best


@numba.njit(inline="always")
def quadratic_piece_min(qx, qy, wx, wy, length):
    """``min |q + w u|^2`` over ``u`` in ``[0, length]``: the clipped vertex of a convex quadratic."""
    ww = wx * wx + wy * wy
    u = min(max(-(qx * wx + qy * wy) / ww, 0.0), length) if ww > 0.0 else 0.0
    return _sq_norm(qx, qy, wx, wy, 0.0, 0.0, u)


# -- the concepts, per state -------------------------------------------------------------------------
@numba.njit(inline="always")
def _finite(dx, dy, th_a, v_a, th_b, v_b):
    return (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(th_a) and math.isfinite(v_a)
            and math.isfinite(th_b) and math.isfinite(v_b))


@numba.njit(inline="always")
def _constant(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, horizon):
    """Constant at one state; ``ia, ib`` are the reciprocal semi-axes (1/m)."""
    wx = (v_b * cb - v_a * ca) * ia
    wy = (v_b * sb - v_a * sa) * ib
    return quadratic_piece_min(dx * ia, dy * ib, wx, wy, horizon) - 1.0


@numba.njit(inline="always")
def _car_at(v0, stop, v_end, decel, t):
    """(distance travelled in m, speed in m/s) at time ``t`` of a car that brakes at ``decel`` from
    ``v0`` until ``stop`` (s) and then rolls at ``v_end``."""
    if t <= stop:
        return t * (v0 - 0.5 * decel * t), v0 - decel * t
    return stop * (v0 - 0.5 * decel * stop) + v_end * (t - stop), v_end


@numba.njit(inline="always")
def _brake(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min, horizon):
    """Brake at one state: the pieces [0, t1], [t1, t2], [t2, horizon] between the stopping times
    (empty ones skipped), each a quartic in time, or a quadratic once neither car decelerates."""
    stop_a, stop_b = max(v_a - v_min, 0.0) / decel, max(v_b - v_min, 0.0) / decel
    end_a, end_b = min(v_a, v_min), min(v_b, v_min)
    t1 = min(min(stop_a, stop_b), horizon)
    t2 = min(max(stop_a, stop_b), horizon)
    qx, qy = dx * ia, dy * ib
    best, start = qx * qx + qy * qy, 0.0  # t = 0; each piece adds its interior and its end
    for piece in range(3):
        end = t1 if piece == 0 else (t2 if piece == 1 else horizon)
        if end > start:
            s_a, w_a = _car_at(v_a, stop_a, end_a, decel, start)
            s_b, w_b = _car_at(v_b, stop_b, end_b, decel, start)
            qx = (dx + s_b * cb - s_a * ca) * ia
            qy = (dy + s_b * sb - s_a * sa) * ib
            wx = (w_b * cb - w_a * ca) * ia
            wy = (w_b * sb - w_a * sa) * ib
            # a car decelerates on the piece when it stops at or after the piece's end
            h_a = -0.5 * decel if stop_a >= end else 0.0
            h_b = -0.5 * decel if stop_b >= end else 0.0
            if h_a == 0.0 and h_b == 0.0:
                best = min(best, quadratic_piece_min(qx, qy, wx, wy, end - start))
            elif w_a == 0.0 or w_b == 0.0:
                # one car at rest, the other braking (it stops at or after the piece's end): a straight
                # path along the braking car's heading, its distance travelled increasing, so |Q|^2 is
                # a quadratic in that distance
                sign, c, s, w = (1.0, cb, sb, w_b) if w_a == 0.0 else (-1.0, ca, sa, w_a)
                length = end - start
                best = min(best, quadratic_piece_min(qx, qy, sign * c * ia, sign * s * ib,
                                                     length * (w - 0.5 * decel * length)))
            else:
                hx = (h_b * cb - h_a * ca) * ia
                hy = (h_b * sb - h_a * sa) * ib
                best = min(best, quartic_piece_min(qx, qy, wx, wy, hx, hy, end - start))
        start = end
    return best - 1.0


@numba.njit(inline="always")
def constant_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, horizon):
    """Constant concept at one state: ``min_{t in [0, horizon]} l`` with both cars keeping speed and
    heading. Metres, radians, m/s, seconds; ``(a, b)`` the ellipse's semi-axes. NaN if not finite."""
    if not _finite(dx, dy, th_a, v_a, th_b, v_b):
        return np.nan
    return _constant(dx, dy, math.cos(th_a), math.sin(th_a), v_a, math.cos(th_b), math.sin(th_b), v_b,
                     1.0 / a, 1.0 / b, horizon)


@numba.njit(inline="always")
def brake_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, decel, v_min, horizon):
    """Brake concept at one state: ``min_{t in [0, horizon]} l`` with both cars braking at ``decel``
    (m/s^2, > 0) down to ``v_min`` (m/s) with zero steering. NaN if not finite."""
    if not _finite(dx, dy, th_a, v_a, th_b, v_b):
        return np.nan
    return _brake(dx, dy, math.cos(th_a), math.sin(th_a), v_a, math.cos(th_b), math.sin(th_b), v_b,
                  1.0 / a, 1.0 / b, decel, v_min, horizon)


@numba.njit(inline="always")
def fixed_control_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, decel, v_min, horizon):
    """``(brake, constant)`` at one state: :func:`brake_min_l` and :func:`constant_min_l` sharing the
    heading cosines and sines."""
    if not _finite(dx, dy, th_a, v_a, th_b, v_b):
        return np.nan, np.nan
    ca, sa, cb, sb = math.cos(th_a), math.sin(th_a), math.cos(th_b), math.sin(th_b)
    ia, ib = 1.0 / a, 1.0 / b
    return (_brake(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min, horizon),
            _constant(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, horizon))


# -- the parallel kernel -------------------------------------------------------------------------------
@numba.njit(parallel=True, cache=True, nogil=True)
def _closed_form_kernel(states, by_rows, a, b, decel, v_min, horizon, out_brake, out_constant):
    """Fill ``out_brake`` and ``out_constant`` (N,) from ``states``, (N, 6) when ``by_rows`` else (6, N)."""
    n = states.shape[0] if by_rows else states.shape[1]
    for k in numba.prange(n):
        if by_rows:
            dx, dy, th_a, v_a = float(states[k, 0]), float(states[k, 1]), float(states[k, 2]), float(states[k, 3])
            th_b, v_b = float(states[k, 4]), float(states[k, 5])
        else:
            dx, dy, th_a, v_a = float(states[0, k]), float(states[1, k]), float(states[2, k]), float(states[3, k])
            th_b, v_b = float(states[4, k]), float(states[5, k])
        out_brake[k], out_constant[k] = fixed_control_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, decel, v_min, horizon)


# -- numpy API -----------------------------------------------------------------------------------------
def kernel_params(spec: ConceptSpec | None = None) -> tuple[float, float, float, float, float]:
    """``(a, b, decel, v_min, horizon)`` of ``spec``: the trailing arguments of :func:`brake_min_l`
    (:func:`constant_min_l` takes ``a, b, horizon``)."""
    spec = as_spec(spec)
    a, b = spec.ellipse
    return float(a), float(b), float(spec.brake_decel), float(spec.speed_range[0]), float(spec.horizon)


def _as_block(states, axis: int, shape_text: str) -> np.ndarray:
    """``states`` as a C-contiguous float64 array: no copy when it already is one (the pair extraction's
    (6, N) block is); other dtypes and strides are copied once, so the kernel has one compiled form."""
    arr = np.asarray(states)
    if arr.ndim != 2 or arr.shape[axis] != 6:
        raise ValueError(f"states must have shape {shape_text} in the order (dx, dy, theta_a, v_a, theta_b, v_b), "
                         f"got shape {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"states must be real numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _run(block, by_rows: bool, spec):
    n = block.shape[0] if by_rows else block.shape[1]
    out_brake, out_constant = np.empty(n), np.empty(n)
    if n:
        _closed_form_kernel(block, by_rows, *kernel_params(spec), out_brake, out_constant)
    return out_brake, out_constant


def closed_form_columns(columns, spec: ConceptSpec | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``columns`` (6, N), the coordinates as rows (the pair extraction's layout, read in place)
    -> ``(brake, constant)``, each (N,) float64."""
    return _run(_as_block(columns, 0, "(6, N)"), False, spec)


def closed_form_rows(states, spec: ConceptSpec | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``states`` (N, 6) -> ``(brake, constant)``, each (N,) float64."""
    return _run(_as_block(states, 1, "(N, 6)"), True, spec)


def constant_value(states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Constant concept, exact: (N, 6) -> (N,) float64."""
    return _run(_as_block(states, 1, "(N, 6)"), True, spec)[1]


def brake_value(states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Brake concept, exact: (N, 6) -> (N,) float64."""
    return _run(_as_block(states, 1, "(N, 6)"), True, spec)[0]


def closed_form_value(concept: str, states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Open-loop ``min_t l(s(t))`` of ``"brake"`` or ``"constant"``: (N, 6) -> (N,) float64."""
    if concept == "brake":
        return brake_value(states, spec)
    if concept == "constant":
        return constant_value(states, spec)
    raise ValueError(f"no closed form for concept {concept!r}; only 'brake' and 'constant' have fixed controls")


__all__ = [
    "brake_min_l", "brake_value", "closed_form_columns", "closed_form_rows", "closed_form_value", "constant_min_l",
    "constant_value", "cubic_min_candidates", "fixed_control_min_l", "kernel_params",
]
