"""Per-state control boxes of the pairwise game, with speed saturation (docs/design.md §3).

At the physical speed limits ``spec.speed_range`` an acceleration that would push the
speed out of range has no effect (:func:`loganalytics.dynamics.saturate_accel`). For a
control-affine game that is exactly a state-dependent box: at ``v <= v_min`` the
acceleration interval becomes ``[0, hi]``, at ``v >= v_max`` it becomes ``[lo, 0]``.
Everything here works on ONE state (the solver vmaps over the grid), except
:func:`drift_magnitudes`, which broadcasts. The dissipation bounds are
``games.PairwiseGame.partial_max_magnitudes``.
"""

from __future__ import annotations

import jax.numpy as jnp

from loganalytics.spec import ConceptSpec


def effective_box(bounds_steer, bounds_accel, speed, speed_range):
    """``(lo (2,), hi (2,))`` of one car's (steer, accel) box at ``speed`` (m/s)."""
    v_lo, v_hi = speed_range
    a_lo = jnp.where(speed <= v_lo, 0.0, bounds_accel[0])
    a_hi = jnp.where(speed >= v_hi, 0.0, bounds_accel[1])
    lo = jnp.stack([jnp.asarray(bounds_steer[0], jnp.float32), a_lo.astype(jnp.float32)])
    hi = jnp.stack([jnp.asarray(bounds_steer[1], jnp.float32), a_hi.astype(jnp.float32)])
    return lo, hi


def boxes(state, spec: ConceptSpec):
    """Ego and contender boxes ``((lo_a, hi_a), (lo_b, hi_b))`` at one joint state (6,)."""
    return (
        effective_box(spec.steer_bounds_a, spec.accel_bounds_a, state[3], spec.speed_range),
        effective_box(spec.steer_bounds_b, spec.accel_bounds_b, state[5], spec.speed_range),
    )


def box_max(q, lo, hi):
    """``max_{lo <= u <= hi} q.u`` and its maximizer (ties go to ``hi``)."""
    u = jnp.where(q >= 0, hi, lo)
    return q @ u, u


def box_min(q, lo, hi):
    """``min_{lo <= u <= hi} q.u`` and its minimizer (ties go to ``lo``)."""
    u = jnp.where(q > 0, lo, hi)
    return q @ u, u


def gains(state, grad_value, spec: ConceptSpec):
    """``(p.f, p.g (2,), p.h (2,))`` of the pairwise dynamics at one state, ``p = grad V``."""
    th_a, v_a, th_b, v_b = state[2], state[3], state[4], state[5]
    p = grad_value
    drift = p[0] * (v_b * jnp.cos(th_b) - v_a * jnp.cos(th_a)) + p[1] * (v_b * jnp.sin(th_b) - v_a * jnp.sin(th_a))
    q_a = jnp.stack([p[2] * v_a / spec.wheelbase, p[3]])
    q_b = jnp.stack([p[4] * v_b / spec.wheelbase, p[5]])
    return drift, q_a, q_b


def drift_magnitudes(state):
    """``|f(s)|`` in the two position rows (m/s), zeros elsewhere: shape (..., 6) for states (..., 6)."""
    th_a, v_a, th_b, v_b = state[..., 2], state[..., 3], state[..., 4], state[..., 5]
    zero = jnp.zeros_like(v_a)
    return jnp.stack(
        [
            jnp.abs(v_b * jnp.cos(th_b) - v_a * jnp.cos(th_a)),
            jnp.abs(v_b * jnp.sin(th_b) - v_a * jnp.sin(th_a)),
            zero, zero, zero, zero,
        ],
        axis=-1,
    )
