"""Independent references for the fixed-control concepts (tests/test_reach_closed_form.py, and the
figures of docs/closed_forms.md): the trajectory at absolute time from the braking-distance formula,
then (1) dense time sampling with golden-section refinement, (2) numpy's polynomial roots (companion
eigenvalues) of dl/dt in absolute time. Neither shares code or algebra with the numba kernels."""

from __future__ import annotations

import itertools

import numpy as np

from loganalytics.spec import ConceptSpec

GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def travel(v0, t, decel, v_min):
    """Distance (m) a car braking from ``v0`` at ``decel`` down to ``v_min`` covers by time ``t``
    (after that it rolls at ``min(v0, v_min)``: a car at or below ``v_min`` keeps its speed)."""
    stop = np.maximum(v0 - v_min, 0.0) / decel
    tt = np.minimum(t, stop)
    return v0 * tt - 0.5 * decel * tt**2 + np.minimum(v0, v_min) * np.maximum(t - stop, 0.0)


def l_at(states: np.ndarray, t: np.ndarray, spec: ConceptSpec, brake: bool) -> np.ndarray:
    """``l(s(t))`` for states (n, 6) at times ``t`` (n, k)."""
    dx, dy, th_a, v_a, th_b, v_b = (c[:, None] for c in states.T)
    a, b = spec.ellipse
    if brake:
        s_a = travel(v_a, t, spec.brake_decel, spec.speed_range[0])
        s_b = travel(v_b, t, spec.brake_decel, spec.speed_range[0])
    else:
        s_a, s_b = v_a * t, v_b * t
    x = dx + s_b * np.cos(th_b) - s_a * np.cos(th_a)
    y = dy + s_b * np.sin(th_b) - s_a * np.sin(th_a)
    return (x / a) ** 2 + (y / b) ** 2 - 1.0


def stop_times(states: np.ndarray, spec: ConceptSpec) -> np.ndarray:
    """(n, 2): each car's time to brake to ``v_min``, clipped to [0, T]."""
    v = states[:, [3, 5]]
    return np.clip((v - spec.speed_range[0]) / spec.brake_decel, 0.0, spec.horizon)


def sampled_min_l(states, spec: ConceptSpec, brake: bool, n_times: int = 20001, refine: int = 3,
                  chunk: int = 256) -> np.ndarray:
    """``min_t l`` by brute force: ``l`` on ``n_times`` uniform times plus both stopping times; the
    ``refine`` lowest discrete local minima are each refined by 80 golden-section steps in the bracket
    of one sample spacing either side (so two nearly equal minima cannot hide one another)."""
    states = np.asarray(states, np.float64)
    T = spec.horizon
    grid = np.linspace(0.0, T, n_times)
    h = T / (n_times - 1)
    out = np.empty(len(states))
    for i in range(0, len(states), chunk):
        s = states[i:i + chunk]
        n = len(s)
        t = np.concatenate([np.broadcast_to(grid, (n, n_times)), stop_times(s, spec)], axis=1) if brake else \
            np.broadcast_to(grid, (n, n_times))
        l = l_at(s, t, spec, brake)
        best = l.min(axis=1)
        g = l[:, :n_times]
        pad = np.pad(g, ((0, 0), (1, 1)), constant_values=np.inf)
        is_min = (g <= pad[:, :-2]) & (g <= pad[:, 2:])
        ranked = np.argsort(np.where(is_min, g, np.inf), axis=1)[:, :refine]
        centre = grid[ranked]
        lo, hi = np.maximum(centre - h, 0.0), np.minimum(centre + h, T)
        for _ in range(80):
            x1, x2 = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
            f1 = l_at(s, x1, spec, brake)
            f2 = l_at(s, x2, spec, brake)
            left = f1 < f2
            hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        refined = l_at(s, 0.5 * (lo + hi), spec, brake)
        out[i:i + chunk] = np.minimum(best, refined.min(axis=1))
    return out


def polynomial_min_l(states, spec: ConceptSpec, brake: bool) -> np.ndarray:
    """``min_t l`` from the roots of dl/dt: on each piece between stopping times, x(t) and y(t) are
    polynomials in absolute time t (numpy.polynomial), l is their scaled square norm, and the minimum
    is over the piece ends and the real roots of l' in the piece (numpy's companion eigenvalues)."""
    from numpy.polynomial import Polynomial as P

    a, b = spec.ellipse
    d, v_min, T = spec.brake_decel, spec.speed_range[0], spec.horizon
    out = np.empty(len(states))
    for k, (dx, dy, th_a, v_a, th_b, v_b) in enumerate(np.asarray(states, np.float64)):
        if not np.all(np.isfinite([dx, dy, th_a, v_a, th_b, v_b])):
            out[k] = np.nan
            continue
        row = np.array([[dx, dy, th_a, v_a, th_b, v_b]])
        cuts = sorted({0.0, T, *stop_times(row, spec)[0]}) if brake else [0.0, T]
        best = np.inf
        for t0, t1 in itertools.pairwise(cuts):
            mid = 0.5 * (t0 + t1)
            dist = []
            for v0 in (v_a, v_b):
                stop = max(v0 - v_min, 0.0) / d
                if not brake:
                    dist.append(P([0.0, v0]))
                elif mid < stop:
                    dist.append(P([0.0, v0, -0.5 * d]))
                else:
                    dist.append(P([v0 * stop - 0.5 * d * stop**2 - min(v0, v_min) * stop, min(v0, v_min)]))
            x = dx + dist[1] * np.cos(th_b) - dist[0] * np.cos(th_a)
            y = dy + dist[1] * np.sin(th_b) - dist[0] * np.sin(th_a)
            l = (x / a) ** 2 + (y / b) ** 2 - 1.0
            cand = [t0, t1]
            deriv = l.deriv()
            if np.any(deriv.coef != 0):
                roots = deriv.roots()
                cand += [r.real for r in roots if abs(r.imag) <= 1e-7 * (1 + abs(r)) and t0 <= r.real <= t1]
            best = min(best, float(l_at(row, np.array([cand]), spec, brake).min()))
        out[k] = best
    return out


def adversarial_states(rng: np.random.Generator, n: int, spec: ConceptSpec) -> dict[str, np.ndarray]:
    """Named groups of ``n`` states each where a minimizer is easy to get wrong."""
    d, v_min, T = spec.brake_decel, spec.speed_range[0], spec.horizon
    a, b = spec.ellipse

    def base():
        s = np.empty((n, 6))
        s[:, 0], s[:, 1] = rng.uniform(-20, 20, n), rng.uniform(-8, 8, n)
        s[:, 2], s[:, 4] = rng.normal(0, 0.03, n), rng.normal(0, 0.03, n)
        s[:, 3], s[:, 5] = rng.uniform(0, 35, n), rng.uniform(0, 35, n)
        return s

    groups = {}
    s = base()  # head-on, nearly in line
    s[:, 0], s[:, 1] = rng.uniform(5, 40, n), rng.normal(0, 1, n)
    s[:, 2], s[:, 4] = rng.normal(0, 1e-3, n), np.pi + rng.normal(0, 1e-3, n)
    groups["head-on"] = s
    s = base()  # one or both stopped
    s[:, 3] = np.where(rng.random(n) < 0.5, 0.0, s[:, 3])
    s[:, 5] = np.where(rng.random(n) < 0.7, 0.0, s[:, 5])
    groups["stopped"] = s
    s = base()  # at or below v_min (meaningful when v_min > 0), some exactly at it
    s[:, 3] = rng.uniform(0, v_min, n) if v_min > 0 else 0.0
    s[::3, 3] = v_min
    groups["below v_min"] = s
    s = base()  # equal speeds, equal headings: l constant in t (Brake and Constant)
    s[:, 4], s[:, 5] = s[:, 2], s[:, 3]
    groups["rigid"] = s
    s = base()  # equal headings, nearly equal speeds; relative headings down to 1e-12
    s[:, 4] = s[:, 2] + 10.0 ** rng.uniform(-12, -2, n) * rng.choice([-1, 1], n)
    s[:, 5] = s[:, 3] + rng.normal(0, 0.5, n)
    groups["near-parallel"] = s
    s = base()  # tangential passes: lateral offset +-b, straight relative motion along x
    s[:, 1] = b * rng.choice([-1, 1], n)
    s[:, 2] = s[:, 4] = 0.0
    groups["tangential"] = s
    s = base()  # stopping exactly at 0 or at T, and equal stopping times
    s[:, 3] = rng.choice([v_min, v_min + d * T, v_min + d * T / 2], n)
    s[:, 5] = np.where(rng.random(n) < 0.5, s[:, 3], rng.choice([v_min, v_min + d * T], n))
    s[:, 4] = rng.uniform(-np.pi, np.pi, n)
    groups["stop at 0 / T"] = s
    s = base()  # B overtaken from behind or pulling away: minimum at t = 0 or at t = T
    s[:, 0] = rng.uniform(-20, 20, n)
    s[:, 5] = s[:, 3] + np.sign(s[:, 0]) * rng.uniform(0.1, 10, n) * rng.choice([-1, 1], n)
    s[:, 5] = np.abs(s[:, 5])
    groups["ends"] = s
    s = base()  # dl/dt = 0 exactly at A's stopping time: dy solved for it, B crossing at v <= v_min
    s[:, 2], s[:, 4] = 0.0, rng.uniform(0.5, 2.5, n)
    s[:, 3] = v_min + rng.uniform(0.5, d * T - 0.5, n)
    s[:, 5] = rng.uniform(0.2, 1.0, n) * v_min if v_min > 0 else 0.0
    stop = (s[:, 3] - v_min) / d
    s_a = s[:, 3] * stop - 0.5 * d * stop**2
    x = s[:, 0] + s[:, 5] * stop * np.cos(s[:, 4]) - s_a
    vx, vy = s[:, 5] * np.cos(s[:, 4]) - v_min, s[:, 5] * np.sin(s[:, 4])
    # x vx / a^2 + y vy / b^2 = 0 at the stop, y = dy + v_b stop sin(th_b)
    y = np.where(vy != 0, -x * vx * b**2 / (a**2 * np.where(vy != 0, vy, 1.0)), 0.0)
    s[:, 1] = y - s[:, 5] * stop * np.sin(s[:, 4])
    groups["root at a stop"] = s
    return groups
