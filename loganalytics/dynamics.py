"""Simple-car and pairwise joint dynamics (docs/design.md §3), as pure JAX functions.

Single car, state ``(x, y, theta, v)``, control ``(w, a)`` with ``w = tan(delta)``::

    [x', y', theta', v'] = [v cos theta, v sin theta, (v / L) w, a]

Pairwise joint state (road frame), ego A and contender B::

    s = (dx, dy, theta_A, v_A, theta_B, v_B),  dx = x_B - x_A,  dy = y_B - y_A
    s' = f(s) + g(s) u_A + h(s) u_B

Every function takes a single state (shape ``(6,)`` or ``(4,)``) and broadcasts over
leading batch axes, so ``f(states)`` with ``states`` of shape ``(N, 6)`` returns ``(N, 6)``
and ``g(states)`` returns ``(N, 6, 2)``.

Speeds saturate at the physical limits ``spec.speed_range`` (a car neither reverses nor
exceeds v_max): :func:`saturate_accel` zeroes an acceleration that would push the speed
out of range. ``f, g, h`` are the unsaturated control-affine terms (exact in the interior
of the speed range); :func:`pairwise_dynamics` applies the saturation.
"""

from __future__ import annotations

import jax.numpy as jnp

from loganalytics.spec import ConceptSpec, as_spec

STATE_NAMES = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")
STATE_UNITS = ("m", "m", "rad", "m/s", "rad", "m/s")
CONTROL_NAMES = ("steer", "accel")  # steer = tan(delta) [-], accel [m/s^2]
STATE_DIM = 6
CONTROL_DIM = 2


def car_dynamics(state, control, spec: ConceptSpec | None = None):
    """Simple car. state (..., 4) = (x, y, theta, v); control (..., 2) = (w, a) -> (..., 4)."""
    spec = as_spec(spec)
    state, control = jnp.asarray(state), jnp.asarray(control)
    theta, v = state[..., 2], state[..., 3]
    w, a = control[..., 0], control[..., 1]
    a = saturate_accel(v, a, spec.speed_range)
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), v / spec.wheelbase * w, a], axis=-1)


def saturate_accel(v, a, speed_range):
    """Zero the part of acceleration ``a`` that would drive speed ``v`` out of ``speed_range``."""
    lo, hi = speed_range
    a = jnp.where((v <= lo) & (a < 0), 0.0, a)
    return jnp.where((v >= hi) & (a > 0), 0.0, a)


def f(state):
    """Drift term (..., 6): the relative velocity of B with respect to A."""
    state = jnp.asarray(state)
    th_a, v_a, th_b, v_b = state[..., 2], state[..., 3], state[..., 4], state[..., 5]
    zero = jnp.zeros_like(v_a)
    return jnp.stack(
        [
            v_b * jnp.cos(th_b) - v_a * jnp.cos(th_a),
            v_b * jnp.sin(th_b) - v_a * jnp.sin(th_a),
            zero,
            zero,
            zero,
            zero,
        ],
        axis=-1,
    )


def _input_matrix(speed, theta_row: int, speed_row: int, wheelbase: float):
    """(..., 6, 2) matrix mapping (w, a) to the rates of one car's heading and speed."""
    speed = jnp.asarray(speed)
    out = jnp.zeros(speed.shape + (6, 2), dtype=jnp.result_type(speed, jnp.float32))
    out = out.at[..., theta_row, 0].set(speed / wheelbase)
    return out.at[..., speed_row, 1].set(1.0)


def g(state, spec: ConceptSpec | None = None):
    """Ego input matrix (..., 6, 2): columns (0,0,v_A/L,0,0,0) and (0,0,0,1,0,0)."""
    return _input_matrix(jnp.asarray(state)[..., 3], 2, 3, as_spec(spec).wheelbase)


def h(state, spec: ConceptSpec | None = None):
    """Contender input matrix (..., 6, 2): columns (0,0,0,0,v_B/L,0) and (0,0,0,0,0,1)."""
    return _input_matrix(jnp.asarray(state)[..., 5], 4, 5, as_spec(spec).wheelbase)


def pairwise_dynamics(state, u_a, u_b, spec: ConceptSpec | None = None):
    """Joint state derivative (..., 6) with each car's speed saturated at ``spec.speed_range``."""
    spec = as_spec(spec)
    state, u_a, u_b = jnp.asarray(state), jnp.asarray(u_a), jnp.asarray(u_b)
    u_a = u_a.at[..., 1].set(saturate_accel(state[..., 3], u_a[..., 1], spec.speed_range))
    u_b = u_b.at[..., 1].set(saturate_accel(state[..., 5], u_b[..., 1], spec.speed_range))
    return (
        f(state)
        + jnp.einsum("...ij,...j->...i", g(state, spec), u_a)
        + jnp.einsum("...ij,...j->...i", h(state, spec), u_b)
    )


def joint_state(ego, contender):
    """Pairwise state (..., 6) from two road-frame car states (..., 4) = (x, y, theta, v)."""
    ego, contender = jnp.asarray(ego), jnp.asarray(contender)
    return jnp.stack(
        [
            contender[..., 0] - ego[..., 0],
            contender[..., 1] - ego[..., 1],
            ego[..., 2],
            ego[..., 3],
            contender[..., 2],
            contender[..., 3],
        ],
        axis=-1,
    )
