"""Exact solution of tiny strictly convex QPs by active-set enumeration, in JAX.

``min_z 0.5 z^T P z + q^T z  s.t.  A z <= b`` with ``n`` variables (P positive definite) and
``k`` inequality rows. The optimum is the solution of the equality-constrained QP on its
active set; every active set of at most ``n`` rows is solved from its KKT system at once
(vmapped, no branches), candidates that are not primal feasible (or whose KKT system is
singular) are masked, and the feasible candidate with the least objective is the optimum
(any feasible point costs at least the optimum, and the optimum is among the candidates).
``feasible = False`` when no candidate is feasible, i.e. the constraints are inconsistent.

Meant for a handful of variables (a planner's 2 controls + 1 slack: 42 active sets of 6 rows);
it jit-compiles and vmaps over problems, so a batch of rollouts solves in one call.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np


@functools.lru_cache(maxsize=16)
def active_sets(n: int, k: int) -> np.ndarray:
    """All subsets of at most ``n`` of ``k`` rows, as a 0/1 mask array (S, k)."""
    masks = [np.isin(np.arange(k), c) for size in range(n + 1) for c in itertools.combinations(range(k), size)]
    return np.asarray(masks, np.float32)


def solve_qp(P, q, A, b, tol: float = 2e-5):
    """Solve one QP (shapes P (n, n), q (n,), A (k, n), b (k,)). Returns ``(z (n,), feasible bool)``.

    Rows of ``A`` with zero norm are kept (they are feasible iff ``b >= 0``). ``tol`` is the
    primal-feasibility tolerance on row-normalized constraints. Where infeasible, ``z`` is the
    least-violating candidate (smallest largest normalized violation), never NaN.
    """
    P, q, A, b = (jnp.asarray(v, jnp.float32) for v in (P, q, A, b))
    n, k = P.shape[0], A.shape[0]
    norm = jnp.linalg.norm(A, axis=1)
    scale = jnp.where(norm > 0, norm, 1.0)
    An, bn = A / scale[:, None], b / scale
    masks = jnp.asarray(active_sets(n, k))
    # a zero row cannot be active (its KKT system would be singular)
    masks = masks * (norm > 0)[None, :]

    def candidate(m):
        Am = An * m[:, None]
        kkt = jnp.block([[P, Am.T], [Am, jnp.diag(m - 1.0)]])
        rhs = jnp.concatenate([-q, bn * m])
        sol = jnp.linalg.solve(kkt, rhs)
        sol = sol + jnp.linalg.solve(kkt, rhs - kkt @ sol)  # one step of iterative refinement (float32)
        resid = jnp.max(jnp.abs(kkt @ sol - rhs)) / (1.0 + jnp.max(jnp.abs(rhs)))
        z = sol[:n]
        ok = jnp.all(jnp.isfinite(sol)) & (resid < 1e-3)
        return z, ok

    z, ok = jax.vmap(candidate)(masks)
    z = jnp.where(ok[:, None], z, 0.0)
    violation = jnp.max(An @ z.T - bn[:, None], axis=0)  # (S,)
    violation = jnp.where(ok, violation, jnp.inf)
    feasible_each = violation <= tol * (1.0 + jnp.max(jnp.abs(bn)))
    cost = 0.5 * jnp.einsum("si,ij,sj->s", z, P, z) + z @ q
    best = jnp.argmin(jnp.where(feasible_each, cost, jnp.inf))
    least_bad = jnp.argmin(violation)
    feasible = jnp.any(feasible_each)
    return jnp.where(feasible, z[best], z[least_bad]), feasible
