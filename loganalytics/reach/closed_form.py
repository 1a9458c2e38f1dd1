"""Closed-form values of the fixed-control concepts: ``V(s) = min_{t in [0, T]} l(s(t))``.

Brake and Constant play one open-loop control, so the HJ value is the minimum of the target
function ``l = (dx/a)^2 + (dy/b)^2 - 1`` along a single trajectory (docs/design.md §6), taken here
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

CONCEPTS = ("brake", "constant")  # the concepts with a closed form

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
    positive = (c0 > 0.0) & (b1 > 0.0) & (b2 > 0.0) & (b3 > 0.0)
    negative = (c0 < 0.0) & (b1 < 0.0) & (b2 < 0.0) & (b3 < 0.0)
    return not (positive | negative | ((c0 > 0.0) & (b3 < 0.0)))


# -- one piece: Q(u) = q + w u + h u^2 in the ellipse's scaled frame --------------------------------
# The functions below up to the kernel are branch-free (selects, guarded divisions), so that the
# kernel's per-state pass vectorizes; only the cubic solve branches, and it runs on few pieces.
@numba.njit(inline="always")
def _sq_norm(qx, qy, wx, wy, hx, hy, u):
    x = qx + u * (wx + u * hx)
    y = qy + u * (wy + u * hy)
    return x * x + y * y


@numba.njit(inline="always")
def _piece_cubic(qx, qy, wx, wy, hx, hy, length):
    """Coefficients (c3, c2, c1, c0) of ``(q + w u + h u^2) . (w + 2 h u)``, half the derivative of
    ``|Q|^2``, in the piece's unit time ``u = length z`` (so that they are comparable in size)."""
    # = 2|h|^2 u^3 + 3 (w.h) u^2 + (|w|^2 + 2 q.h) u + q.w
    return (2.0 * (hx * hx + hy * hy) * length * length * length, 3.0 * (wx * hx + wy * hy) * length * length,
            (wx * wx + wy * wy + 2.0 * (qx * hx + qy * hy)) * length, qx * wx + qy * wy)


@numba.njit(cache=True, nogil=True)  # a real call, not inlined: it is needed on few pieces, and compiles once
def quartic_interior_min(qx, qy, wx, wy, hx, hy, length):
    """``min |q + w u + h u^2|^2`` over the cubic's candidates in ``[0, length]`` (2-vectors): with the
    piece's two ends, its minimum (:func:`cubic_min_candidates` on :func:`_piece_cubic`)."""
    c3, c2, c1, c0 = _piece_cubic(qx, qy, wx, wy, hx, hy, length)
    z0, z1 = cubic_min_candidates(c3, c2, c1, c0)
    return min(_sq_norm(qx, qy, wx, wy, hx, hy, min(max(z0, 0.0), 1.0) * length),
               _sq_norm(qx, qy, wx, wy, hx, hy, min(max(z1, 0.0), 1.0) * length))


@numba.njit(inline="always")
def _needs_solve(qx, qy, wx, wy, hx, hy, length):
    """Whether the quartic piece may have a minimum strictly inside (else its ends hold it)."""
    c3, c2, c1, c0 = _piece_cubic(qx, qy, wx, wy, hx, hy, length)
    return (length > 0.0) & _may_have_interior_min(c3, c2, c1, c0)


@numba.njit(inline="always")
def quadratic_piece_min(qx, qy, wx, wy, length):
    """``min |q + w u|^2`` over ``u`` in ``[0, length]``: the clipped vertex of a convex quadratic."""
    ww = wx * wx + wy * wy
    u = -(qx * wx + qy * wy) / (ww if ww > 0.0 else 1.0)
    u = min(max(u, 0.0), length) if ww > 0.0 else 0.0
    return _sq_norm(qx, qy, wx, wy, 0.0, 0.0, u)


# -- the concepts, per state -------------------------------------------------------------------------
@numba.njit(inline="always")
def _finite(dx, dy, th_a, v_a, th_b, v_b):
    return (math.isfinite(dx) & math.isfinite(dy) & math.isfinite(th_a) & math.isfinite(v_a)
            & math.isfinite(th_b) & math.isfinite(v_b))


@numba.njit(inline="always")
def _constant(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, horizon):
    """Constant at one state; ``ia, ib`` are the reciprocal semi-axes (1/m)."""
    wx = (v_b * cb - v_a * ca) * ia
    wy = (v_b * sb - v_a * sa) * ib
    return quadratic_piece_min(dx * ia, dy * ib, wx, wy, horizon) - 1.0


@numba.njit(inline="always")
def _brake_pieces(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min, horizon):
    """Brake at one state, all but the cubic solves: ``(best, piece1, solve1, piece2, solve2)``.

    The stopping times cut ``[0, horizon]`` into ``[0, t1]`` (both cars braking), ``[t1, t2]``
    (the later one braking, the other rolling at its end speed) and ``[t2, horizon]`` (both
    rolling); an empty piece has length 0. ``best`` is ``|Q|^2`` minimized over everything that
    needs no root: t = 0, every piece end, the last piece (a quadratic) and the second piece when
    its rolling car is at rest (a straight path along the braking car, on which the distance it
    covers only grows: a quadratic in that distance). ``piece1``/``piece2`` are ``(q, w, h, length)``
    of the two quartic pieces (7 floats); ``solveK`` says whether :func:`quartic_interior_min` may
    find a lower value inside piece K.
    """
    half = 0.5 * decel
    stop_a, stop_b = max(v_a - v_min, 0.0) / decel, max(v_b - v_min, 0.0) / decel
    end_a, end_b = min(v_a, v_min), min(v_b, v_min)
    t1 = min(min(stop_a, stop_b), horizon)
    t2 = min(max(stop_a, stop_b), horizon)
    # piece 1: both brake; at t = 0 the relative position is (dx, dy), the velocity v_B e_B - v_A e_A
    q1x, q1y = dx * ia, dy * ib
    w1x, w1y = (v_b * cb - v_a * ca) * ia, (v_b * sb - v_a * sa) * ib
    h1x, h1y = half * (ca - cb) * ia, half * (sa - sb) * ib
    len1 = t1
    best = min(q1x * q1x + q1y * q1y, _sq_norm(q1x, q1y, w1x, w1y, h1x, h1y, len1))
    solve1 = _needs_solve(q1x, q1y, w1x, w1y, h1x, h1y, len1)
    # piece 2: from Q(t1); the car stopping later keeps braking, the other rolls at its end speed
    q2x = q1x + len1 * (w1x + len1 * h1x)
    q2y = q1y + len1 * (w1y + len1 * h1y)
    a_later = stop_a > stop_b
    vel_a = v_a - decel * t1 if a_later else end_a
    vel_b = end_b if a_later else v_b - decel * t1
    w2x, w2y = (vel_b * cb - vel_a * ca) * ia, (vel_b * sb - vel_a * sa) * ib
    h2x = (half * ca if a_later else -half * cb) * ia
    h2y = (half * sa if a_later else -half * sb) * ib
    len2 = t2 - t1
    best = min(best, _sq_norm(q2x, q2y, w2x, w2y, h2x, h2y, len2))
    # straight when the rolling car is at rest: Q = Q(t1) + g s, s in [0, reach] the braking car's distance
    at_rest = (end_b if a_later else end_a) == 0.0
    g = -1.0 if a_later else 1.0
    reach = max(len2 * ((vel_a if a_later else vel_b) - half * len2), 0.0)
    straight = quadratic_piece_min(q2x, q2y, g * (ca if a_later else cb) * ia, g * (sa if a_later else sb) * ib,
                                   reach)
    best = min(best, straight if at_rest else np.inf)
    solve2 = (not at_rest) & _needs_solve(q2x, q2y, w2x, w2y, h2x, h2y, len2)
    # piece 3: both roll at their end speeds: a quadratic
    q3x = q2x + len2 * (w2x + len2 * h2x)
    q3y = q2y + len2 * (w2y + len2 * h2y)
    w3x, w3y = (end_b * cb - end_a * ca) * ia, (end_b * sb - end_a * sa) * ib
    best = min(best, quadratic_piece_min(q3x, q3y, w3x, w3y, horizon - t2))
    return (best, (q1x, q1y, w1x, w1y, h1x, h1y, len1), solve1, (q2x, q2y, w2x, w2y, h2x, h2y, len2), solve2)


@numba.njit(inline="always")
def _brake(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min, horizon):
    best, piece1, solve1, piece2, solve2 = _brake_pieces(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min,
                                                         horizon)
    if solve1:
        q1x, q1y, w1x, w1y, h1x, h1y, len1 = piece1
        best = min(best, quartic_interior_min(q1x, q1y, w1x, w1y, h1x, h1y, len1))
    if solve2:
        q2x, q2y, w2x, w2y, h2x, h2y, len2 = piece2
        best = min(best, quartic_interior_min(q2x, q2y, w2x, w2y, h2x, h2y, len2))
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
# States per chunk of fill_range. The buffers (27 CHUNK floats, 54 KiB) stay in L2 and come from the
# heap: at 1024 they went past glibc's mmap threshold, and the fresh pages of every chunk cost ~30 ns
# per state.
CHUNK = 256
_RANGE = 8 * CHUNK  # states per parallel task of the kernel


@numba.njit(cache=True, nogil=True, error_model="numpy")
def fill_range(states, by_rows, first, stop, a, b, decel, v_min, horizon, out_brake, out_constant):
    """Brake and Constant of the states ``first .. stop - 1`` of ``states`` ((N, 6) when ``by_rows``
    else (6, N); the caller keeps the range inside it) into ``out_brake[first:stop]`` and
    ``out_constant[first:stop]`` (float64), in chunks of :data:`CHUNK` states.

    The values are those of :func:`fixed_control_min_l`, computed in three passes per chunk:
    (1) gather the coordinates and the heading cosines and sines; (2) one branch-free pass, which
    the compiler vectorizes, of :func:`_brake_pieces` and Constant, keeping the pieces that need a
    cubic; (3) solve those. A parallel caller gives each thread its own ranges.
    """
    col = np.empty(9 * CHUNK)
    work = np.empty(18 * CHUNK)
    for start in range(first, stop, CHUNK):
        _fill_chunk(states, by_rows, start, min(stop, start + CHUNK) - start, a, b, decel, v_min, horizon, col, work,
                    out_brake, out_constant)


@numba.njit(inline="always")
def _fill_chunk(states, by_rows, first, m, a, b, decel, v_min, horizon, col, work, out_brake, out_constant):
    """:func:`fill_range` on ``m <= CHUNK`` states, with the buffers ``col`` (9 CHUNK) and ``work`` (18 CHUNK)."""
    ia, ib = 1.0 / a, 1.0 / b
    # Buffers of rows of CHUNK floats, indexed row * CHUNK + j: with a compile-time row stride the
    # vectorizer can tell that the rows do not overlap. col: dx, dy, v_a, v_b, cos and sin of theta_a
    # and of theta_b, finite (1 / 0).
    for j in range(m):
        k = first + j
        if by_rows:
            dx, dy, th_a, v_a, th_b, v_b = states[k, 0], states[k, 1], states[k, 2], states[k, 3], states[k, 4], \
                states[k, 5]
        else:
            dx, dy, th_a, v_a, th_b, v_b = states[0, k], states[1, k], states[2, k], states[3, k], states[4, k], \
                states[5, k]
        col[j], col[CHUNK + j], col[2 * CHUNK + j], col[3 * CHUNK + j] = dx, dy, v_a, v_b
        col[4 * CHUNK + j], col[5 * CHUNK + j] = math.cos(th_a), math.sin(th_a)
        col[6 * CHUNK + j], col[7 * CHUNK + j] = math.cos(th_b), math.sin(th_b)
        col[8 * CHUNK + j] = 1.0 if _finite(dx, dy, th_a, v_a, th_b, v_b) else 0.0
    # work: rows 0-6 and 7-13 the two quartic pieces (q, w, h, length), 14 the best value without
    # roots, 15-16 whether each piece needs the cubic (1 / 0), 17 Constant
    for j in range(m):
        ok = col[8 * CHUNK + j] != 0.0
        dx, dy, v_a, v_b = col[j], col[CHUNK + j], col[2 * CHUNK + j], col[3 * CHUNK + j]
        ca, sa, cb, sb = col[4 * CHUNK + j], col[5 * CHUNK + j], col[6 * CHUNK + j], col[7 * CHUNK + j]
        value, p1, s1, p2, s2 = _brake_pieces(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, decel, v_min, horizon)
        work[j], work[CHUNK + j], work[2 * CHUNK + j], work[3 * CHUNK + j] = p1[0], p1[1], p1[2], p1[3]
        work[4 * CHUNK + j], work[5 * CHUNK + j], work[6 * CHUNK + j] = p1[4], p1[5], p1[6]
        work[7 * CHUNK + j], work[8 * CHUNK + j], work[9 * CHUNK + j], work[10 * CHUNK + j] = p2[0], p2[1], p2[2], p2[3]
        work[11 * CHUNK + j], work[12 * CHUNK + j], work[13 * CHUNK + j] = p2[4], p2[5], p2[6]
        work[14 * CHUNK + j] = value if ok else np.nan
        work[15 * CHUNK + j] = 1.0 if s1 & ok else 0.0
        work[16 * CHUNK + j] = 1.0 if s2 & ok else 0.0
        work[17 * CHUNK + j] = _constant(dx, dy, ca, sa, v_a, cb, sb, v_b, ia, ib, horizon) if ok else np.nan
    for j in range(m):
        v = work[14 * CHUNK + j]
        for i in range(2):
            if work[(15 + i) * CHUNK + j] != 0.0:
                o = 7 * i * CHUNK + j
                v = min(v, quartic_interior_min(work[o], work[o + CHUNK], work[o + 2 * CHUNK], work[o + 3 * CHUNK],
                                                work[o + 4 * CHUNK], work[o + 5 * CHUNK], work[o + 6 * CHUNK]))
        out_brake[first + j] = v - 1.0
        out_constant[first + j] = work[17 * CHUNK + j]


@numba.njit(parallel=True, cache=True, nogil=True)
def _closed_form_kernel(states, by_rows, a, b, decel, v_min, horizon, out_brake, out_constant):
    """:func:`fill_range` over all of ``states`` ((N, 6) when ``by_rows`` else (6, N)), in parallel."""
    n = states.shape[0] if by_rows else states.shape[1]
    for c in numba.prange((n + _RANGE - 1) // _RANGE):
        first = c * _RANGE
        fill_range(states, by_rows, first, min(n, first + _RANGE), a, b, decel, v_min, horizon, out_brake,
                   out_constant)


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
    "CHUNK", "CONCEPTS", "brake_min_l", "brake_value", "closed_form_columns", "closed_form_rows", "closed_form_value",
    "constant_min_l", "constant_value", "cubic_min_candidates", "fill_range", "fixed_control_min_l", "kernel_params",
    "quartic_interior_min",
]
