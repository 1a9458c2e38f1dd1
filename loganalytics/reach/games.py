"""WC-HJ: the worst-case pairwise game (docs/design.md §6, paper eq. hji pde), in a chosen chart.

The ego (A) maximizes and the contender (B) minimizes ``grad V . s'`` over their control
boxes; the game is control-affine, so both play bang-bang::

    H(s, p) = p.f + max_{u_A in U_A} p.g u_A + min_{u_B in U_B} p.h u_B

Charts. The solver's grid is either the physical state ``(dx, dy, theta_A, v_A, theta_B, v_B)``
(``chart="physical"``) or the relative-speed chart ``(dx, dy, theta_A, v_A, theta_B, dv)``,
``dv = v_B - v_A`` (``chart="relative"``, what the shipped tables use: without steering the
game depends on the closing speed alone, so its error no longer depends on the absolute-speed
spacing). In the relative chart ``d(dv)/dt = a_B - a_A`` and a chart gradient ``q`` equals the
physical gradient ``p = (q0, q1, q2, q3 - q5, q4, q5)``, so :meth:`PairwiseGame.hamiltonian`
maps state and gradient to physical ones and every concept's game is written once, physically
(:meth:`physical_hamiltonian`).

Dissipation. :meth:`PairwiseGame.partial_max_magnitudes` bounds ``|dH/dq_i|`` over the local
gradient box it is given (local-local Lax-Friedrichs, :func:`local_local_lf`): the candidate
optimal accelerations follow from the signs the box allows for the physical speed gradients
(the ego takes the bound the sign of ``p_vA`` picks, the contender the one ``p_vB`` picks), so
where both play the same extreme acceleration the dv axis gets no dissipation. A game whose
optimal controls are not picked by those signs overrides the bound (HOCBF-HJ:
:meth:`loganalytics.reach.hocbf_game.HocbfGame.partial_max_magnitudes`, over its own candidate
controls) or sets ``GRADIENT_AWARE = False`` (the full control boxes). Everything is
rank-polymorphic (``[..., k]`` indexing): one state or a whole grid at once.

Dynamics objects are frozen dataclasses of a :class:`~loganalytics.spec.ConceptSpec`
(hashable by value), so two games of equal specs share one compiled solver step.
"""

from __future__ import annotations

import dataclasses

import hj_reachability as hj
import jax.numpy as jnp

from loganalytics import dynamics
from loganalytics.reach import boxes
from loganalytics.spec import ConceptSpec

CHARTS = ("physical", "relative")


def local_local_lf(partial_max_magnitudes, states, time, values, left_grad_values, right_grad_values):
    """Local-local Lax-Friedrichs coefficients, grid shape + (6,): ``partial_max_magnitudes`` called
    ONCE on the whole grid with each node's own gradient box ``[min(l, r), max(l, r)]``.

    Same coefficients as ``hj.artificial_dissipation.local_local_lax_friedrichs`` (which vmaps a
    per-state call and crashed with SIGSEGV on grids of >= 120k nodes here); needs a
    ``partial_max_magnitudes`` that broadcasts over leading axes.
    """
    box = hj.sets.Box(jnp.minimum(left_grad_values, right_grad_values),
                      jnp.maximum(left_grad_values, right_grad_values))
    coefficients = partial_max_magnitudes(states, time, values, box)
    game = getattr(partial_max_magnitudes, "__self__", None)
    if getattr(game, "GODUNOV_STEERING", False):
        coefficients = game.godunov_steering_coefficients(states, left_grad_values, right_grad_values, coefficients)
    return coefficients


def _godunov_coefficient(term, p_left, p_right):
    """The LF coefficient ``alpha`` that turns ``term(avg) - alpha (p_R - p_L) / 2`` into Godunov's flux
    of a 1-D ``term`` that is linear on each side of 0: its min over ``[p_L, p_R]`` if ``p_L <= p_R``,
    else its max over ``[p_R, p_L]`` (the extremes sit at the ends or at 0). ``alpha >= 0``."""
    f_l, f_r = term(p_left), term(p_right)
    zero_inside = (jnp.minimum(p_left, p_right) <= 0) & (jnp.maximum(p_left, p_right) >= 0)
    f_0 = term(jnp.zeros_like(p_left))
    lo = jnp.minimum(jnp.minimum(f_l, f_r), jnp.where(zero_inside, f_0, jnp.inf))
    hi = jnp.maximum(jnp.maximum(f_l, f_r), jnp.where(zero_inside, f_0, -jnp.inf))
    godunov = jnp.where(p_left <= p_right, lo, hi)
    jump = p_right - p_left
    safe = jnp.where(jump != 0, jump, 1.0)
    return jnp.where(jump != 0, jnp.maximum(2.0 * (term(0.5 * (p_left + p_right)) - godunov) / safe, 0.0), 0.0)


def _max_term(p, a_lo, a_hi):
    """``max(a_lo p, a_hi p)`` (the maximizing player's steering term; convex, a_lo <= 0 <= a_hi)."""
    return jnp.maximum(a_lo * p, a_hi * p)


def _min_term(p, b_lo, b_hi):
    """``min(b_lo p, b_hi p)`` (the minimizing player's steering term; concave)."""
    return jnp.minimum(b_lo * p, b_hi * p)


def _candidates_max(q_lo, q_hi, lo, hi):
    """The two candidate maximizers of ``q u`` over ``[lo, hi]`` for ``q`` in ``[q_lo, q_hi]`` (ties: hi)."""
    return jnp.where(q_hi < 0, lo, hi), jnp.where(q_lo >= 0, hi, lo)


def _candidates_min(q_lo, q_hi, lo, hi):
    """The two candidate minimizers of ``q u`` over ``[lo, hi]`` for ``q`` in ``[q_lo, q_hi]`` (ties: lo)."""
    return jnp.where(q_lo > 0, lo, hi), jnp.where(q_hi <= 0, hi, lo)


def _mag(bounds):
    return max(abs(bounds[0]), abs(bounds[1]))


@dataclasses.dataclass(frozen=True)
class PairwiseGame(hj.Dynamics):
    """Base of the pairwise concepts: the chart, the joint dynamics and the dissipation bound.

    Subclasses implement :meth:`physical_hamiltonian` and :meth:`physical_controls` on physical
    states and gradients.
    """

    spec: ConceptSpec = ConceptSpec()
    chart: str = "physical"

    GRADIENT_AWARE = True  # the optimal accelerations are box vertices picked by gradient signs

    # -- chart maps (rank-polymorphic; extra state columns beyond 6 pass through) -------------
    def to_physical(self, state):
        """Chart state (..., >= 6) -> physical state (v_B = v_A + dv in the relative chart)."""
        if self.chart == "relative":
            return state.at[..., 5].add(state[..., 3])
        return state

    def grad_to_physical(self, grad_value):
        """Chart gradient (..., 6) -> physical gradient (p_vA = q_vA - q_dv in the relative chart)."""
        if self.chart == "relative":
            return grad_value.at[..., 3].add(-grad_value[..., 5])
        return grad_value

    def __call__(self, state, control, disturbance, time):
        """Chart state rate (..., 6) with speed saturation (loganalytics.dynamics.pairwise_dynamics)."""
        rate = dynamics.pairwise_dynamics(self.to_physical(state)[..., :6], control, disturbance, self.spec)
        if self.chart == "relative":
            rate = rate.at[..., 5].add(-rate[..., 3])
        return rate

    def hamiltonian(self, state, time, value, grad_value):
        return self.physical_hamiltonian(self.to_physical(state), time, value, self.grad_to_physical(grad_value))

    def optimal_control_and_disturbance(self, state, time, grad_value):
        return self.physical_controls(self.to_physical(state), time, self.grad_to_physical(grad_value))

    def physical_hamiltonian(self, state, time, value, grad_value):
        del value
        u_a, u_b = self.physical_controls(state, time, grad_value)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return drift + q_a @ u_a + q_b @ u_b

    def partial_max_magnitudes(self, state, time, value, grad_value_box):
        """Bound on ``|dH/dq_i|`` (..., 6) at chart state(s) over the gradient box (see module docstring).

        The position rows are the drift (exact); the heading rows ``|v| / L max|w|``; the speed rows
        the largest ``|a|`` (and, relative chart, ``|a_B - a_A|``) over the candidate optimal
        accelerations, inside the speed-saturated boxes.
        """
        del time, value
        spec = self.spec
        s = self.to_physical(state)
        v_a, v_b = s[..., 3], s[..., 5]
        drift = boxes.drift_magnitudes(s[..., :6])
        lo_a, hi_a = _accel_box(spec.accel_bounds_a, v_a, spec.speed_range)
        lo_b, hi_b = _accel_box(spec.accel_bounds_b, v_b, spec.speed_range)
        if self.GRADIENT_AWARE:
            (pa_lo, pa_hi), (pb_lo, pb_hi) = speed_gradient_ranges(grad_value_box, self.chart == "relative")
            a1, a2 = _candidates_max(pa_lo, pa_hi, lo_a, hi_a)
            b1, b2 = _candidates_min(pb_lo, pb_hi, lo_b, hi_b)
        else:
            a1, a2, b1, b2 = lo_a, hi_a, lo_b, hi_b
        mag_a, last = speed_rates(a1, a2, b1, b2, self.chart == "relative")
        return drift + coefficient_rows(v_a, v_b, mag_a, last, spec)


def coefficient_rows(v_a, v_b, mag_a, last, spec: ConceptSpec):
    """(..., 6) the dissipation rows beyond the drift: none on dx, dy; ``|v| / L max|w|`` on the headings;
    ``mag_a`` on v_A and ``last`` on the last axis (from :func:`speed_rates`)."""
    return jnp.stack([0.0 * v_a, 0.0 * v_a, jnp.abs(v_a) / spec.wheelbase * _mag(spec.steer_bounds_a), mag_a,
                      jnp.abs(v_b) / spec.wheelbase * _mag(spec.steer_bounds_b), last], axis=-1)


def speed_gradient_ranges(grad_value_box, relative: bool):
    """``((p_vA lo, hi), (p_vB lo, hi))``: the physical speed gradients' ranges over a chart gradient box
    (relative chart: ``p_vA = q3 - q5`` ranges over ``[q3_lo - q5_hi, q3_hi - q5_lo]``, ``p_vB = q5``)."""
    q_lo, q_hi = grad_value_box.lo, grad_value_box.hi
    if relative:
        p_a = (q_lo[..., 3] - q_hi[..., 5], q_hi[..., 3] - q_lo[..., 5])
    else:
        p_a = (q_lo[..., 3], q_hi[..., 3])
    return p_a, (q_lo[..., 5], q_hi[..., 5])


def speed_rates(a1, a2, b1, b2, relative: bool):
    """``(max |a_A|, max rate of the last axis)`` over candidate accelerations ``a1, a2`` (ego) and ``b1, b2``
    (contender): the last axis is ``dv`` (rate ``a_B - a_A``) in the relative chart, else ``v_B`` (rate ``a_B``)."""
    mag_a = jnp.maximum(jnp.abs(a1), jnp.abs(a2))
    if relative:
        return mag_a, jnp.maximum(jnp.maximum(jnp.abs(b1 - a1), jnp.abs(b1 - a2)),
                                  jnp.maximum(jnp.abs(b2 - a1), jnp.abs(b2 - a2)))
    return mag_a, jnp.maximum(jnp.abs(b1), jnp.abs(b2))


def _accel_box(bounds, speed, speed_range):
    """The speed-saturated acceleration interval ``(lo, hi)`` (broadcast over ``speed``)."""
    lo = jnp.where(speed <= speed_range[0], 0.0, bounds[0])
    hi = jnp.where(speed >= speed_range[1], 0.0, bounds[1])
    return lo, hi


@dataclasses.dataclass(frozen=True)
class WorstCaseGame(PairwiseGame):
    """WC-HJ: ego maximizes, contender minimizes, over the (saturated) control boxes.

    Its Hamiltonian is separable in the heading gradients: ``p_thA`` and ``p_thB`` enter only
    through the steering terms ``max_w (v_A / L) w p_thA`` (convex) and ``min_w (v_B / L) w p_thB``
    (concave). On those two axes the flux is Godunov's, exact for a 1-D term: from the one-sided
    gradients ``(p_L, p_R)`` of a node, ``min`` of the term over ``[p_L, p_R]`` when ``p_L <= p_R``,
    else ``max`` over ``[p_R, p_L]`` (:meth:`godunov_steering_coefficients` writes it as the LF
    coefficient that yields it). Lax-Friedrichs there grows its dissipation with the steering
    bound and so let more contender steering RAISE V where V is concave in theta_B.
    """

    GODUNOV_STEERING = True

    def godunov_steering_coefficients(self, states, left, right, coefficients):
        """``coefficients`` (..., 6) with the heading rows replaced by the Godunov-equivalent ones.

        hj applies the flux to ``time_direction * H``; the tube runs backward (direction -1).
        """
        spec = self.spec
        s = self.to_physical(states)
        c_a, c_b = s[..., 3] / spec.wheelbase, s[..., 5] / spec.wheelbase
        def ego(p):
            return -_max_term(p, c_a * spec.steer_bounds_a[0], c_a * spec.steer_bounds_a[1])
        def contender(p):
            return -_min_term(p, c_b * spec.steer_bounds_b[0], c_b * spec.steer_bounds_b[1])
        out = coefficients
        for axis, term in ((2, ego), (4, contender)):
            out = out.at[..., axis].set(_godunov_coefficient(term, left[..., axis], right[..., axis]))
        return out

    def physical_controls(self, state, time, grad_value):
        (lo_a, hi_a), (lo_b, hi_b) = boxes.boxes(state, self.spec)
        _, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return boxes.box_max(q_a, lo_a, hi_a)[1], boxes.box_min(q_b, lo_b, hi_b)[1]

    def physical_hamiltonian(self, state, time, value, grad_value):
        del time, value
        (lo_a, hi_a), (lo_b, hi_b) = boxes.boxes(state, self.spec)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return drift + boxes.box_max(q_a, lo_a, hi_a)[0] + boxes.box_min(q_b, lo_b, hi_b)[0]
