"""Shared check of the dissipation bounds: the largest |dH/dq| seen at gradients sampled in the boxes."""

import jax
import numpy as np


def sampled_partials_max(game, states, lo, hi, rng, draws: int) -> np.ndarray:
    """(N, 6) max over ``draws`` uniform gradients in ``[lo, hi]`` (N, 6) of ``|dH/dq|`` at ``states`` (N, >= 6)."""
    dh = jax.jit(jax.vmap(jax.grad(lambda q, x: game.hamiltonian(x, 0.0, 0.0, q))))
    worst = np.zeros(lo.shape, np.float64)
    for _ in range(draws):
        q = (lo + rng.uniform(size=lo.shape) * (hi - lo)).astype(np.float32)
        worst = np.maximum(worst, np.abs(np.asarray(dh(q, states))))
    return worst
