"""Closed-form values of the fixed-control concepts: ``V(s) = min_{t in [0, T]} l(s(t))``.

Brake and Constant play one open-loop control, so the HJ value is the minimum of the
target function ``l = (dx/a)^2 + (dy/b)^2 - 1`` along a single trajectory (DESIGN.md §6).

- Constant: ``(dx, dy)`` moves at the constant relative velocity ``f(s)``; ``l`` is a
  quadratic in ``t`` and its minimum over ``[0, T]`` is analytic.
- Brake: each car brakes at ``spec.brake_decel`` with zero steering until it reaches
  ``spec.speed_range[0]``; ``l`` is piecewise quartic in ``t``, minimized by sampling plus a
  golden-section refinement of the best bracket.
"""

from __future__ import annotations

import numpy as np

from loganalytics.spec import ConceptSpec, as_spec


def _states(states) -> np.ndarray:
    s = np.asarray(states, np.float64)
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError(f"states must have shape (N, 6), got {s.shape}")
    return s


def constant_value(states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Constant concept, analytic: (N, 6) -> (N,) float64."""
    spec, s = as_spec(spec), _states(states)
    a, b = spec.ellipse
    dx, dy, th_a, v_a, th_b, v_b = s.T
    rx = v_b * np.cos(th_b) - v_a * np.cos(th_a)
    ry = v_b * np.sin(th_b) - v_a * np.sin(th_a)
    quad = (rx / a) ** 2 + (ry / b) ** 2
    lin = dx * rx / a**2 + dy * ry / b**2
    t = np.clip(np.where(quad > 0, -lin / np.where(quad > 0, quad, 1.0), 0.0), 0.0, spec.horizon)
    return ((dx + rx * t) / a) ** 2 + ((dy + ry * t) / b) ** 2 - 1.0


def _braking_distance(v0, t, decel, v_min):
    """Distance (m) covered by a car braking from ``v0`` at ``decel`` down to ``v_min``."""
    tau = np.maximum(v0 - v_min, 0.0) / decel
    tt = np.minimum(t, tau)
    # after tau the car rolls at min(v0, v_min) (a car at or below v_min cannot slow down)
    return v0 * tt - 0.5 * decel * tt**2 + np.minimum(v0, v_min) * np.maximum(t - tau, 0.0)


def _brake_l(cols, t, spec: ConceptSpec):
    """``l`` at times ``t`` (n, k) for states given as columns (each (n, 1))."""
    dx, dy, th_a, v_a, th_b, v_b = cols
    a, b = spec.ellipse
    d, v_min = spec.brake_decel, spec.speed_range[0]
    s_a, s_b = _braking_distance(v_a, t, d, v_min), _braking_distance(v_b, t, d, v_min)
    x = dx + s_b * np.cos(th_b) - s_a * np.cos(th_a)
    y = dy + s_b * np.sin(th_b) - s_a * np.sin(th_a)
    return (x / a) ** 2 + (y / b) ** 2 - 1.0


def brake_value(states, spec: ConceptSpec | None = None, n_times: int = 257, chunk: int = 16384) -> np.ndarray:
    """Brake concept: (N, 6) -> (N,) float64.

    ``l(t)`` is sampled at ``n_times`` uniform times plus both stopping times; the best sample's
    bracket (one sample spacing either side) is then refined by 40 golden-section steps, which
    pins an interior minimum to ~1e-9 s (``l`` is C^1 in t: speeds are continuous).
    """
    spec, s = as_spec(spec), _states(states)
    d, v_min, T = spec.brake_decel, spec.speed_range[0], spec.horizon
    grid = np.linspace(0.0, T, n_times)
    h = T / (n_times - 1)
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    out = np.empty(len(s))
    for i in range(0, len(s), chunk):
        cols = tuple(col[:, None] for col in s[i : i + chunk].T)
        n = len(cols[0])
        stops = np.clip(np.concatenate([(cols[3] - v_min) / d, (cols[5] - v_min) / d], axis=1), 0.0, T)
        t = np.concatenate([np.broadcast_to(grid, (n, n_times)), stops], axis=1)
        l = _brake_l(cols, t, spec)
        k = np.argmin(l, axis=1)
        best = l[np.arange(n), k]
        centre = t[np.arange(n), k][:, None]
        lo, hi = np.maximum(centre - h, 0.0), np.minimum(centre + h, T)
        x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        f1, f2 = _brake_l(cols, x1, spec), _brake_l(cols, x2, spec)
        for _ in range(40):
            left = f1 < f2  # the minimum lies in [lo, x2]
            hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
            x2, f2, x1, f1 = np.where(left, x1, lo + ratio * (hi - lo)), np.where(left, f1, np.nan), \
                np.where(left, hi - ratio * (hi - lo), x2), np.where(left, np.nan, f2)
            f1 = np.where(left, _brake_l(cols, x1, spec), f1)
            f2 = np.where(left, f2, _brake_l(cols, x2, spec))
        out[i : i + chunk] = np.minimum(best, np.minimum(f1, f2)[:, 0])
    return out


def closed_form_value(concept: str, states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Open-loop ``min_t l(s(t))`` of ``"brake"`` or ``"constant"``: (N, 6) -> (N,) float64."""
    if concept == "brake":
        return brake_value(states, spec)
    if concept == "constant":
        return constant_value(states, spec)
    raise ValueError(f"no closed form for concept {concept!r}; only 'brake' and 'constant' have fixed controls")
