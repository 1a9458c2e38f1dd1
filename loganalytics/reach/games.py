"""WC-HJ: the worst-case pairwise game (DESIGN.md §6, paper eq. hji pde).

The ego (A) maximizes and the contender (B) minimizes ``grad V . s'`` over their control
boxes; the game is control-affine, so both play bang-bang::

    H(s, p) = p.f + max_{u_A in U_A} p.g u_A + min_{u_B in U_B} p.h u_B

Dynamics objects are frozen dataclasses of a :class:`~loganalytics.spec.ConceptSpec`
(hashable by value), so two games of equal specs share one compiled solver step.
"""

from __future__ import annotations

import dataclasses

import hj_reachability as hj

from loganalytics import dynamics
from loganalytics.reach import boxes
from loganalytics.spec import ConceptSpec


@dataclasses.dataclass(frozen=True)
class PairwiseGame(hj.Dynamics):
    """Base of the pairwise concepts: the joint dynamics and the dissipation bound.

    Subclasses override :meth:`optimal_control_and_disturbance` and, where the optimum
    value is cheaper than the optimizers, :meth:`hamiltonian`.
    """

    spec: ConceptSpec = ConceptSpec()

    def __call__(self, state, control, disturbance, time):
        """Joint state rate (6,) with speed saturation (loganalytics.dynamics.pairwise_dynamics)."""
        return dynamics.pairwise_dynamics(state, control, disturbance, self.spec)

    def hamiltonian(self, state, time, value, grad_value):
        del value
        u_a, u_b = self.optimal_control_and_disturbance(state, time, grad_value)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return drift + q_a @ u_a + q_b @ u_b

    def partial_max_magnitudes(self, state, time, value, grad_value_box):
        del time, value, grad_value_box
        return boxes.game_partial_max_magnitudes(state, self.spec)


@dataclasses.dataclass(frozen=True)
class WorstCaseGame(PairwiseGame):
    """WC-HJ: ego maximizes, contender minimizes, over the (saturated) control boxes."""

    def optimal_control_and_disturbance(self, state, time, grad_value):
        (lo_a, hi_a), (lo_b, hi_b) = boxes.boxes(state, self.spec)
        _, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return boxes.box_max(q_a, lo_a, hi_a)[1], boxes.box_min(q_b, lo_b, hi_b)[1]

    def hamiltonian(self, state, time, value, grad_value):
        del time, value
        (lo_a, hi_a), (lo_b, hi_b) = boxes.boxes(state, self.spec)
        drift, q_a, q_b = boxes.gains(state, grad_value, self.spec)
        return drift + boxes.box_max(q_a, lo_a, hi_a)[0] + boxes.box_min(q_b, lo_b, hi_b)[0]
