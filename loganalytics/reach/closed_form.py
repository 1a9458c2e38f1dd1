"""Closed-form values of the fixed-control concepts: ``V(s) = min_{t in [0, T]} l(s(t))``.

Brake and Constant play one open-loop control, so the HJ value is the minimum of the
target function ``l = (dx/a)^2 + (dy/b)^2 - 1`` along a single trajectory (DESIGN.md §6).

- Constant: ``(dx, dy)`` moves at the constant relative velocity ``f(s)``; ``l`` is a
  quadratic in ``t`` and its minimum over ``[0, T]`` is analytic.
- Brake: each car brakes at ``spec.brake_decel`` with zero steering until it reaches
  ``spec.speed_range[0]``; ``l`` is piecewise quartic, minimized on a fine time grid
  (``n_times`` samples plus the two stopping times).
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


def brake_value(states, spec: ConceptSpec | None = None, n_times: int = 2001, chunk: int = 4096) -> np.ndarray:
    """Brake concept on a fine time grid: (N, 6) -> (N,) float64."""
    spec, s = as_spec(spec), _states(states)
    a, b = spec.ellipse
    d, v_min = spec.brake_decel, spec.speed_range[0]
    grid = np.linspace(0.0, spec.horizon, n_times)
    out = np.empty(len(s))
    for i in range(0, len(s), chunk):
        dx, dy, th_a, v_a, th_b, v_b = (col[:, None] for col in s[i : i + chunk].T)
        stops = np.clip(np.concatenate([(v_a - v_min) / d, (v_b - v_min) / d], axis=1), 0.0, spec.horizon)
        t = np.concatenate([np.broadcast_to(grid, (len(dx), n_times)), stops], axis=1)
        s_a, s_b = _braking_distance(v_a, t, d, v_min), _braking_distance(v_b, t, d, v_min)
        x = dx + s_b * np.cos(th_b) - s_a * np.cos(th_a)
        y = dy + s_b * np.sin(th_b) - s_a * np.sin(th_a)
        out[i : i + chunk] = np.min((x / a) ** 2 + (y / b) ** 2, axis=1) - 1.0
    return out


def closed_form_value(concept: str, states, spec: ConceptSpec | None = None) -> np.ndarray:
    """Open-loop ``min_t l(s(t))`` of ``"brake"`` or ``"constant"``: (N, 6) -> (N,) float64."""
    if concept == "brake":
        return brake_value(states, spec)
    if concept == "constant":
        return constant_value(states, spec)
    raise ValueError(f"no closed form for concept {concept!r}; only 'brake' and 'constant' have fixed controls")
