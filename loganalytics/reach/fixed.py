"""Brake and Constant: fixed-control concepts through the same HJ solver (docs/design.md §6).

Both agents play a fixed open-loop control, so the Hamiltonian has no optimization:
``H(s, p) = p . s'(s, u_A, u_B)``. Brake: zero steering and ``-spec.brake_decel`` for both,
saturated at speed ``spec.speed_range[0]`` (a stopped car stays stopped). Constant: zero
controls. Their exact value is :func:`loganalytics.reach.closed_form.closed_form_value`;
the difference is the solver's accuracy check.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from loganalytics.reach.games import PairwiseGame


@dataclasses.dataclass(frozen=True)
class FixedControlGame(PairwiseGame):
    """Both agents apply ``(0, accel)``: ``accel = -brake_decel`` (Brake) or 0 (Constant)."""

    brake: bool = True

    def _accel(self):
        return -self.spec.brake_decel if self.brake else 0.0

    def physical_controls(self, state, time, grad_value):
        u = jnp.array([0.0, self._accel()], jnp.float32)
        return u, u

    def hamiltonian(self, state, time, value, grad_value):
        """``q . s'`` in the game's chart (``q`` the chart gradient); saturation at spec.speed_range."""
        del time, value
        return grad_value @ self(state, *self.physical_controls(state, None, None), None)

    def partial_max_magnitudes(self, state, time, value, grad_value_box):
        del time, value, grad_value_box
        u = jnp.broadcast_to(self.physical_controls(state, None, None)[0], state.shape[:-1] + (2,))
        return jnp.abs(self(state, u, u, None))  # exact: the control is fixed (broadcasts over states)


def brake_game(spec) -> FixedControlGame:
    return FixedControlGame(spec=spec, brake=True)


def constant_game(spec) -> FixedControlGame:
    return FixedControlGame(spec=spec, brake=False)
