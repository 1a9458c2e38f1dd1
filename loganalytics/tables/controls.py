"""The ego's safety-preserving control set from a value table (paper §III, docs/design.md §7).

Along the joint dynamics ``s' = f(s) + g(s) u_A + h(s) u_B`` the value changes at
``dV/dt = p.f + p.g u_A + p.h u_B`` with ``p = grad V(s)``. The ego keeps ``V`` from
decreasing against every contender control when::

    U_A_safe(s) = { u_A in U_A : p.f + p.g u_A + min_{u_B in U_B} p.h u_B >= 0 }

which is the ego box ``U_A = [w_lo, w_hi] x [a_lo, a_hi]`` cut by one half-plane
``normal . u_A + offset >= 0`` with::

    normal = (p_theta_a v_A / L,  p_v_a)                         # 1/(unit of w), s
    offset = p.f + sum_j min(c_j lo_j, c_j hi_j),  c = (p_theta_b v_B / L,  p_v_b)

(the min over the contender box is attained coordinate-wise at a vertex). ``p`` is the
gradient of the table's multilinear interpolant (:meth:`ValueTable.gradient`). The terms
are the unsaturated control-affine dynamics (exact in the interior of the speed range).
For HOCBF-HJ this is the cut against the contender's full box, as docs/design.md §7 defines it;
the HOCBF-feasible ego controls additionally satisfy ``hocbf.pairwise_constraint``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from loganalytics.spec import ConceptSpec

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables.table import ValueTable


@dataclasses.dataclass(frozen=True, eq=False)
class SafeControls:
    """Per state, ``{u in [lo, hi] : normal . u + offset >= 0}``; controls are ``(w = tan delta, a m/s^2)``.

    ``normal`` (N, 2) and ``offset`` (N,) are NaN for states outside the table's grid; such
    states contain no control. ``lo``/``hi`` (2,) are the ego's control box.
    """

    normal: np.ndarray
    offset: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def __len__(self) -> int:
        return self.offset.shape[0]

    def _controls(self, u_a) -> np.ndarray:
        u = np.asarray(u_a, dtype=np.float64)
        if u.shape == (2,):
            u = np.broadcast_to(u, (len(self), 2))
        if u.shape != (len(self), 2):
            raise ValueError(f"u_a must have shape (2,) or ({len(self)}, 2) = (steer, accel), got {u.shape}")
        return u

    def margin(self, u_a) -> np.ndarray:
        """(N,) worst-case ``dV/dt`` under ego control ``u_a`` ((2,) or (N, 2)); NaN outside."""
        u = self._controls(u_a)
        return np.einsum("nj,nj->n", self.normal, u) + self.offset

    def contains(self, u_a, atol: float = 0.0) -> np.ndarray:
        """(N,) bool: ``u_a`` lies in the box and keeps ``dV/dt >= -atol`` against every contender."""
        u = self._controls(u_a)
        with np.errstate(invalid="ignore"):
            in_box = np.all((u >= self.lo) & (u <= self.hi), axis=1)
            return in_box & (self.margin(u) >= -atol)

    @property
    def best(self) -> np.ndarray:
        """(N, 2) the box vertex maximizing ``normal . u`` (the worst-case-optimal ego control).

        A zero normal component picks 0 (inside the box, which always contains 0); NaN outside.
        """
        pick = np.where(self.normal > 0, self.hi, np.where(self.normal < 0, self.lo, 0.0))
        return np.where(np.isnan(self.normal), np.nan, pick)

    @property
    def empty(self) -> np.ndarray:
        """(N,) bool: no ego control keeps V from decreasing (or the state is outside the grid)."""
        with np.errstate(invalid="ignore"):
            return ~(self.margin(np.nan_to_num(self.best)) >= 0)


def _spec(table: ValueTable) -> ConceptSpec:
    known = {f.name for f in dataclasses.fields(ConceptSpec)}
    return ConceptSpec.from_dict({k: v for k, v in table.spec.items() if k in known})


def safe_controls(table: ValueTable, states) -> SafeControls:
    """The half-plane cut of the ego box at each of the (N, 6) states (see module docstring)."""
    from loganalytics.tables.lookup import as_states

    states = as_states(states).astype(np.float64, copy=False)
    p = table.gradient(states)
    spec = _spec(table)
    wheelbase = spec.wheelbase
    _, _, th_a, v_a, th_b, v_b = states.T
    drift = p[:, 0] * (v_b * np.cos(th_b) - v_a * np.cos(th_a)) + p[:, 1] * (v_b * np.sin(th_b) - v_a * np.sin(th_a))
    normal = np.stack([p[:, 2] * v_a / wheelbase, p[:, 3]], axis=1)
    c = np.stack([p[:, 4] * v_b / wheelbase, p[:, 5]], axis=1)
    lo_b = np.array([spec.steer_bounds_b[0], spec.accel_bounds_b[0]])
    hi_b = np.array([spec.steer_bounds_b[1], spec.accel_bounds_b[1]])
    contender = np.minimum(c * lo_b, c * hi_b).sum(axis=1)
    lo_a = np.array([spec.steer_bounds_a[0], spec.accel_bounds_a[0]])
    hi_a = np.array([spec.steer_bounds_a[1], spec.accel_bounds_a[1]])
    for arr in (lo_a, hi_a):
        arr.flags.writeable = False
    return SafeControls(normal=normal, offset=drift + contender, lo=lo_a, hi=hi_a)
