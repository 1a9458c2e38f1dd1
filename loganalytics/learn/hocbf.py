"""Learn HOCBF alpha parameters from demonstrations (paper §IV-B, docs/design.md §5).

Given demonstrations ``(x_j, u_A_j)`` of a control-affine system ``x' = f + g u_A + h u_B`` and a
barrier ``b`` of relative degree ``m``, find the parameters ``p`` of ``alpha_1..alpha_m`` such that
every demonstration satisfies the HOCBF constraint ``r_j = G u_A_j + H u_B_j + c(x_j; p) >= 0``
and lies in the effective-CBF safe set ``psi_{m-1}(x_j; p) >= 0``, as tightly as possible:

    loss(p) = mean_j[ -b1 min(r_j, 0) + b2 max(tanh r_j, 0)
                      + b3 (-min(psi_j, 0) + b4 max(tanh psi_j, 0)) ]  + b5 |p|^2

The tanh terms reward tightness (without them a steep alpha trivially satisfies everything);
saturating them keeps far-away, very safe samples from dominating. ``|p|^2`` is over the
constrained (positive) parameters. Optional negative examples add
``mean_k[ b1 max(r_k, 0) + b3 max(psi_k, 0) ]`` (averaged over the negatives alone), pushing both
the constraint and the effective CBF of a negative sample below zero (paper, "Negative examples").

The contender's control ``u_B`` enters through a per-sample interval ``[lo_j, hi_j]``: a given
control is the degenerate interval ``lo = hi``; the worst case over a box or over predicted
intervals is the vertex minimizing ``H u_B`` in closed form, ``u_B = where(H >= 0, lo, hi)``
(:func:`worst_case_contender`). Systems without a contender use ``m_B = 0``.

Parameters are learned in unconstrained form ``raw`` (shape ``(m, n_params)``); the positive
parameters are ``AlphaFamily.constrain(raw)`` (softplus), so every alpha stays extended class-K.
Optimization is full-batch Adam (optax) by default, jit-compiled as a ``lax.scan`` over chunks of
steps, vmapped over configurations (:func:`fit_many` learns several beta/lr/seed settings at once
for the price of one compilation). It stops early when the chunk-mean loss changes by less than
``tol`` (relative) between consecutive chunks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from loganalytics import hocbf as core
from loganalytics.hocbf import AlphaFamily, ControlAffineSystem, StateFn

PAPER_BETAS = (1.0, 0.001, 1.0, 0.001, 0.001)
DEFAULT_TOL = 1e-5
DEFAULT_CHUNK = 1000

# --------------------------------------------------------------------------- contender control


def worst_case_contender(H, lo, hi):
    """The vertex of the box ``[lo, hi]`` minimizing ``H . u_B`` (broadcasts over leading axes).

    ``H, lo, hi`` (..., m_B) -> (..., m_B). Ties (``H = 0``) take ``lo``; the product is the same.
    """
    return jnp.where(jnp.asarray(H) >= 0, lo, hi)


def contender_intervals(u_b, n: int, m_b: int) -> tuple[np.ndarray, np.ndarray, str]:
    """Normalize a contender spec to per-sample intervals ``lo, hi`` (n, m_b) and a mode name.

    ``u_b`` is ``None`` (no contender, ``m_b`` must be 0), an array (n, m_b) (given controls),
    ``("box", lo (m_b,), hi (m_b,))`` or ``("interval", lo (n, m_b), hi (n, m_b))``.
    """
    if u_b is None:
        if m_b:
            raise ValueError(f"the system has a contender with {m_b} controls: pass u_b (given, box or interval)")
        z = np.zeros((n, 0), np.float32)
        return z, z, "none"
    if isinstance(u_b, tuple) and len(u_b) == 3 and isinstance(u_b[0], str):
        mode, lo, hi = u_b
        if mode not in ("box", "interval"):
            raise ValueError(f"contender mode must be 'box' or 'interval', got {mode!r}")
        want = (m_b,) if mode == "box" else (n, m_b)
        lo, hi = (np.asarray(v, np.float32) for v in (lo, hi))
        if lo.shape != want or hi.shape != want:
            raise ValueError(f"{mode} bounds must have shape {want}, got {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"{mode} bounds must be finite")
        if np.any(lo > hi):
            raise ValueError(f"{mode} bounds need lo <= hi")
        lo, hi = np.broadcast_to(lo, (n, m_b)), np.broadcast_to(hi, (n, m_b))
        return np.ascontiguousarray(lo), np.ascontiguousarray(hi), mode
    given = np.asarray(u_b, np.float32)
    if given.shape != (n, m_b):
        raise ValueError(f"given contender controls must have shape {(n, m_b)}, got {given.shape}")
    if not np.all(np.isfinite(given)):
        raise ValueError("given contender controls contain NaN or inf")
    return given, given, "given"


def _contender_dim(system: ControlAffineSystem, states: np.ndarray) -> int:
    if system.h is None:
        return 0
    return int(np.shape(system.h(jnp.asarray(states[0])))[-1])


# --------------------------------------------------------------------------- batches


def make_batch(states, u_a, *, system: ControlAffineSystem, u_b=None, negatives=None) -> tuple[dict, str]:
    """Pack demonstrations (and optional negatives) into the array batch :func:`hocbf_loss` reads.

    Returns ``(batch, contender_mode)``; ``batch`` holds ``states`` (N, n), ``u_a`` (N, m),
    ``u_b_lo``/``u_b_hi`` (N, m_B) and the weights ``w_pos``/``w_neg`` (N,) (1 for a positive
    resp. negative sample, else 0). ``negatives`` is ``(states, u_a)`` or ``(states, u_a, u_b)``
    with ``u_b`` in any form :func:`contender_intervals` accepts (default: the same form as the
    positives' when that is a box, else required).
    """
    states = _as_2d(states, "states")
    u_a = _as_2d(u_a, "u_a")
    if u_a.shape[0] != states.shape[0]:
        raise ValueError(f"states and u_a disagree on the sample count: {states.shape[0]} vs {u_a.shape[0]}")
    if states.shape[0] == 0:
        raise ValueError("no demonstrations")
    m_b = _contender_dim(system, states)
    lo, hi, mode = contender_intervals(u_b, states.shape[0], m_b)
    parts = [(states, u_a, lo, hi, np.ones(len(states), np.float32), np.zeros(len(states), np.float32))]
    if negatives is not None:
        if len(negatives) not in (2, 3):
            raise ValueError("negatives must be (states, u_a) or (states, u_a, u_b)")
        n_states, n_u = _as_2d(negatives[0], "negative states"), _as_2d(negatives[1], "negative u_a")
        if n_states.shape[1:] != states.shape[1:] or n_u.shape[1:] != u_a.shape[1:] or len(n_states) != len(n_u):
            raise ValueError("negative examples must match the positives' state and control dimensions")
        n_ub = negatives[2] if len(negatives) == 3 else (u_b if mode in ("none", "box") else None)
        if n_ub is None and m_b:
            raise ValueError("negatives need their own contender controls (states, u_a, u_b) unless u_b is a box")
        n_lo, n_hi, _ = contender_intervals(n_ub, len(n_states), m_b)
        parts.append((n_states, n_u, n_lo, n_hi, np.zeros(len(n_states), np.float32),
                      np.ones(len(n_states), np.float32)))
    cat = [np.concatenate(cols) for cols in zip(*parts, strict=True)]
    keys = ("states", "u_a", "u_b_lo", "u_b_hi", "w_pos", "w_neg")
    return {k: jnp.asarray(v) for k, v in zip(keys, cat, strict=True)}, mode


def _as_2d(x, name: str) -> np.ndarray:
    x = np.asarray(x, np.float32)
    if x.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, dim), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} contain NaN or inf")
    return x


# --------------------------------------------------------------------------- the loss


def _family(family: str | AlphaFamily) -> AlphaFamily:
    return family if isinstance(family, AlphaFamily) else core.alpha_family(family)


def _alphas(family: AlphaFamily, p):
    return [functools.partial(family.fn, p[i]) for i in range(p.shape[0])]


def lie_jet(states, barrier: StateFn, system: ControlAffineSystem) -> dict[str, jax.Array]:
    """The parameter-free Lie derivatives a relative-degree-2 constraint is made of, per sample.

    ``b, Lf b, Lf^2 b`` (N,), ``Lg b, Lg Lf b`` (N, m), ``Lh b, Lh Lf b`` (N, m_B). With them,
    ``psi_1 = Lf b + alpha_1(b)``, ``G = Lg Lf b + alpha_1'(b) Lg b``, ``H = Lh Lf b + alpha_1'(b) Lh b``,
    ``c = Lf^2 b + alpha_1'(b) Lf b + alpha_2(psi_1)``: exactly :func:`loganalytics.hocbf.constraint_terms`
    for ``m = 2``, but the autodiff through the barrier runs once instead of at every step.
    """
    lf = core.lie_derivative(barrier, system.f)

    def one(x):
        b, db = jax.value_and_grad(barrier)(x)
        lfb, dlfb = jax.value_and_grad(lf)(x)
        fx, gx = system.f(x), system.g(x)
        hx = system.h(x) if system.h is not None else jnp.zeros((x.shape[0], 0), x.dtype)
        return {"b": b, "lfb": lfb, "lf2b": dlfb @ fx, "lgb": db @ gx, "lglfb": dlfb @ gx, "lhb": db @ hx,
                "lhlfb": dlfb @ hx}

    return jax.jit(jax.vmap(one))(jnp.asarray(states))


def prepare(batch: Mapping[str, Any], barrier: StateFn, system: ControlAffineSystem, degree: int) -> dict:
    """Add the :func:`lie_jet` to a batch when ``degree == 2`` (the fast path); else return it as is."""
    if degree != 2 or "jet" in batch:
        return dict(batch)
    return dict(batch) | {"jet": lie_jet(batch["states"], barrier, system)}


def sample_terms(p, batch: Mapping[str, Any], barrier: StateFn, system: ControlAffineSystem, family):
    """Per-sample constraint value ``r`` (N,) and effective CBF ``psi_{m-1}`` (N,) for constrained
    parameters ``p`` (m, n_params), with the contender at its worst case in each sample's interval.

    Uses the batch's precomputed ``jet`` (see :func:`prepare`) when present, else differentiates
    the psi chain of any relative degree at every call.
    """
    fam = _family(family)
    alphas = _alphas(fam, p)
    lo, hi, u_a = batch["u_b_lo"], batch["u_b_hi"], batch["u_a"]
    if "jet" in batch:
        if p.shape[0] != 2:
            raise ValueError(f"the batch's jet is for relative degree 2, got {p.shape[0]} alpha rows")
        j = batch["jet"]
        a1, da1 = jax.vmap(jax.value_and_grad(alphas[0]))(j["b"])
        psi = j["lfb"] + a1
        G = j["lglfb"] + da1[:, None] * j["lgb"]
        H = j["lhlfb"] + da1[:, None] * j["lhb"]
        c = j["lf2b"] + da1 * j["lfb"] + alphas[1](psi)
        r = jnp.sum(G * u_a, axis=1) + jnp.sum(H * worst_case_contender(H, lo, hi), axis=1) + c
        return r, psi

    def one(x, u_a, lo, hi):
        G, H, c, psi = core.constraint_terms(x, barrier, system, alphas)
        return G @ u_a + H @ worst_case_contender(H, lo, hi) + c, psi

    return jax.vmap(one)(batch["states"], u_a, lo, hi)


def loss_terms(r, psi, w_pos, w_neg, betas):
    """The data part of the loss from per-sample ``r``, ``psi`` and weights: scalar."""
    b1, b2, b3, b4 = betas[0], betas[1], betas[2], betas[3]
    pos = -b1 * jnp.minimum(r, 0.0) + b2 * jnp.maximum(jnp.tanh(r), 0.0)
    pos = pos + b3 * (-jnp.minimum(psi, 0.0) + b4 * jnp.maximum(jnp.tanh(psi), 0.0))
    neg = b1 * jnp.maximum(r, 0.0) + b3 * jnp.maximum(psi, 0.0)
    pos_mean = jnp.sum(w_pos * pos) / jnp.maximum(jnp.sum(w_pos), 1e-12)
    neg_mean = jnp.sum(w_neg * neg) / jnp.maximum(jnp.sum(w_neg), 1.0)
    return pos_mean + neg_mean


def hocbf_loss(raw_params, batch, barrier: StateFn, system: ControlAffineSystem, family, betas) -> jax.Array:
    """The HOCBF learning loss (module docstring; docs/design.md §5). jit- and grad-able in ``raw_params``.

    ``raw_params`` (m, n_params) unconstrained (softplus) parameters, row i for ``alpha_{i+1}``;
    ``batch`` from :func:`make_batch`; ``betas`` (5,) = (b1, b2, b3, b4, b5).
    """
    fam = _family(family)
    betas = jnp.asarray(betas, jnp.float32)
    p = fam.constrain(raw_params)
    r, psi = sample_terms(p, batch, barrier, system, fam)
    return loss_terms(r, psi, batch["w_pos"], batch["w_neg"], betas) + betas[4] * jnp.sum(p**2)


# --------------------------------------------------------------------------- optimization engine


@functools.lru_cache(maxsize=32)
def _chunk_runner(barrier: StateFn, system: ControlAffineSystem, family_name: str, chunk: int, batch_size: int | None):
    """A jitted function running ``chunk`` Adam steps for K configurations at once (vmapped).

    Cached per (barrier, system, family, chunk, batch size); jit caches per array shapes, so
    repeated :func:`fit` calls on same-shaped data compile once.
    """
    fam = core.alpha_family(family_name)
    adam = optax.scale_by_adam()

    def loss_fn(raw, batch, betas):
        return hocbf_loss(raw, batch, barrier, system, fam, betas)

    def run_one(raw, opt_state, step0, active, key, batch, betas, lr):
        n = batch["states"].shape[0]

        def body(carry, step):
            raw, opt_state = carry
            if batch_size is None:
                sub = batch
            else:
                idx = jax.random.randint(jax.random.fold_in(key, step), (batch_size,), 0, n)
                sub = jax.tree_util.tree_map(lambda a: a[idx], batch)
            loss, grad = jax.value_and_grad(loss_fn)(raw, sub, betas)
            updates, new_state = adam.update(grad, opt_state)
            new_raw = raw - lr * updates
            keep = lambda new, old: jnp.where(active, new, old)  # noqa: E731
            return (keep(new_raw, raw), jax.tree_util.tree_map(keep, new_state, opt_state)), loss

        (raw, opt_state), losses = jax.lax.scan(body, (raw, opt_state), step0 + jnp.arange(chunk))
        return raw, opt_state, losses

    run = jax.vmap(run_one, in_axes=(0, 0, None, 0, 0, None, 0, 0))
    return jax.jit(run), jax.jit(jax.vmap(adam.init))


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`.

    ``params``: the learned-parameter mapping in constrained form, ready for
    :func:`loganalytics.hocbf.save_params` (``family``, ``alpha1..alpha_m`` and a ``training``
    provenance record); ``loss_history`` (steps,) the loss before each step; ``steps`` the number of
    steps taken; ``converged`` whether the stopping rule fired (else the step budget ran out or
    the loss became non-finite, see ``provenance["status"]``).
    """

    params: dict[str, Any]
    loss_history: np.ndarray
    steps: int
    converged: bool
    provenance: dict[str, Any]

    @property
    def final_loss(self) -> float:
        return float(self.loss_history[-1]) if len(self.loss_history) else math.nan


#: Default starting parameters: every family starts near alpha(x) = x (for lc, the tanh and cubic
#: terms start small: with all four at 1 the cubic term dominates on the data's scale and the
#: optimizer settles in a cubic-like local minimum; see docs/learn.md).
DEFAULT_INIT = {"linear": [1.0], "power": [1.0, 1.0], "cubic": [1.0], "lc": [1.0, 0.1, 1.0, 0.001]}


def _init_raw(family: AlphaFamily, degree: int, init, seed: int) -> np.ndarray:
    if init is None:
        # DEFAULT_INIT with a seeded 5 % jitter in raw (softplus) space.
        start = DEFAULT_INIT.get(family.name, [1.0] * family.n_params)
        raw = np.asarray(AlphaFamily.unconstrain(jnp.asarray([start] * degree, jnp.float32)))
        jitter = np.random.default_rng(seed).normal(0.0, 0.05, raw.shape)
        return (raw + jitter).astype(np.float32)
    if isinstance(init, Mapping):
        valid = core.validate_params({"family": family.name,
                                      **{k: v for k, v in init.items() if k != "family"}}, degree)
        p = np.asarray([valid[f"alpha{i}"] for i in range(1, degree + 1)], np.float32)
        return np.asarray(AlphaFamily.unconstrain(p))
    raise ValueError("init must be None or a parameter mapping {'alpha1': [...], ...} (constrained, positive)")


def _params_from_raw(family: AlphaFamily, raw: np.ndarray) -> dict[str, Any]:
    p = np.asarray(AlphaFamily.constrain(jnp.asarray(raw)), np.float64)
    return {"family": family.name, **{f"alpha{i + 1}": [float(v) for v in row] for i, row in enumerate(p)}}


def fit_many(
    states,
    u_a,
    *,
    barrier: StateFn,
    system: ControlAffineSystem,
    family: str,
    configs: Sequence[Mapping[str, Any]],
    u_b=None,
    steps: int = 150_000,
    negatives=None,
    tol: float = DEFAULT_TOL,
    chunk: int = DEFAULT_CHUNK,
    batch_size: int | None = None,
    degree: int | None = None,
    description: str | None = None,
    progress: bool = True,
) -> list[FitResult]:
    """Learn several configurations on the same data at once (vmapped; one compilation).

    ``configs`` is a sequence of mappings with any of ``betas`` (5,), ``lr``, ``seed``, ``init``
    (defaults as in :func:`fit`). Each configuration stops on its own convergence (its parameters
    freeze); the run ends when all have stopped or ``steps`` is reached. Returns one
    :class:`FitResult` per configuration, in order. Other arguments as in :func:`fit`.
    """
    fam = core.alpha_family(family)
    if not configs:
        raise ValueError("configs is empty")
    if steps < 1 or chunk < 1:
        raise ValueError("steps and chunk must be positive")
    batch, mode = make_batch(states, u_a, system=system, u_b=u_b, negatives=negatives)
    n_pos = int(np.sum(np.asarray(batch["w_pos"])))
    if degree is None:
        spread = np.linspace(0, n_pos - 1, min(n_pos, 256)).astype(int)  # generic states, not one trajectory's start
        degree = core.relative_degree(barrier, system, np.asarray(batch["states"])[spread])
    if batch_size is not None and not 0 < batch_size:
        raise ValueError("batch_size must be positive")
    cfgs = [dict(betas=PAPER_BETAS, lr=1e-3, seed=0, init=None) | dict(c) for c in configs]
    for c in cfgs:
        unknown = set(c) - {"betas", "lr", "seed", "init"}
        if unknown:
            raise ValueError(f"unknown config key(s) {sorted(unknown)}")
        c["betas"] = tuple(float(b) for b in c["betas"])
        if len(c["betas"]) != 5 or not all(math.isfinite(b) and b >= 0 for b in c["betas"]):
            raise ValueError(f"betas must be 5 non-negative numbers, got {c['betas']}")
        if not (math.isfinite(float(c["lr"])) and float(c["lr"]) > 0):
            raise ValueError(f"lr must be positive, got {c['lr']}")
    batch = prepare(batch, barrier, system, degree)
    chunk = min(chunk, steps)
    runner, init_state = _chunk_runner(barrier, system, fam.name, chunk, batch_size)

    raw = jnp.asarray(np.stack([_init_raw(fam, degree, c["init"], int(c["seed"])) for c in cfgs]))
    betas = jnp.asarray([c["betas"] for c in cfgs], jnp.float32)
    lrs = jnp.asarray([float(c["lr"]) for c in cfgs], jnp.float32)
    keys = jnp.stack([jax.random.PRNGKey(int(c["seed"])) for c in cfgs])
    opt_state = init_state(raw)
    K = len(cfgs)
    active = np.ones(K, bool)
    status = ["max_steps"] * K
    stop_step = np.full(K, 0, np.int64)
    histories: list[np.ndarray] = []
    prev_mean = np.full(K, np.nan)
    started = time.perf_counter()

    bar = _progress_bar() if progress else None
    done = 0
    with bar if bar is not None else contextlib.nullcontext():
        task = bar.add_task(f"learn {fam.name}", total=steps) if bar is not None else None
        while done < steps and active.any():
            before = raw
            raw, opt_state, losses = runner(raw, opt_state, done, jnp.asarray(active), keys, batch, betas, lrs)
            losses = np.asarray(losses, np.float64)  # (K, chunk)
            take = min(chunk, steps - done)
            losses = losses[:, :take]
            histories.append(losses)
            chunk_mean = losses.mean(axis=1)
            for k in np.flatnonzero(active):
                if not np.all(np.isfinite(losses[k])):
                    raw = raw.at[k].set(before[k])
                    active[k], status[k] = False, "nonfinite_loss"
                elif (math.isfinite(prev_mean[k])
                      and abs(prev_mean[k] - chunk_mean[k]) <= tol * max(abs(prev_mean[k]), 1e-12)):
                    active[k], status[k] = False, "converged"
                stop_step[k] = done + take
            prev_mean = chunk_mean
            done += take
            if bar is not None:
                bar.update(task, advance=take, description=f"learn {fam.name} loss {np.nanmin(chunk_mean):.4g}")
    wall = time.perf_counter() - started
    history = np.concatenate(histories, axis=1) if histories else np.zeros((K, 0))
    raw = np.asarray(raw)

    results = []
    for k, c in enumerate(cfgs):
        hist = history[k, : stop_step[k]].astype(np.float32)
        params = _params_from_raw(fam, raw[k])
        prov = {
            "family": fam.name,
            "degree": degree,
            "seed": int(c["seed"]),
            "lr": float(c["lr"]),
            "betas": list(c["betas"]),
            "steps": int(stop_step[k]),
            "max_steps": int(steps),
            "tol": float(tol),
            "chunk": int(chunk),
            "batch_size": batch_size,
            "final_loss": float(hist[-1]) if len(hist) else None,
            "status": status[k],
            "converged": status[k] == "converged",
            "contender": mode,
            "n_positive": n_pos,
            "n_negative": int(np.sum(np.asarray(batch["w_neg"]))),
            "init": "default" if c["init"] is None else "given",
            "data": description,
            "optimizer": ("adam (optax.scale_by_adam), full batch" if batch_size is None
                          else f"adam, minibatch {batch_size}"),
            "wall_s": round(wall, 3),
        }
        params["training"] = prov
        results.append(FitResult(params, hist, int(stop_step[k]), status[k] == "converged", prov))
    return results


def fit(
    states,
    u_a,
    *,
    barrier: StateFn,
    system: ControlAffineSystem,
    family: str,
    u_b=None,
    betas: Sequence[float] = PAPER_BETAS,
    lr: float = 1e-3,
    steps: int = 150_000,
    seed: int = 0,
    init: Mapping[str, Any] | None = None,
    negatives=None,
    tol: float = DEFAULT_TOL,
    progress: bool = True,
    chunk: int = DEFAULT_CHUNK,
    batch_size: int | None = None,
    degree: int | None = None,
    description: str | None = None,
) -> FitResult:
    """Learn the alpha parameters of ``family`` from demonstrations ``states`` (N, n), ``u_a`` (N, m).

    ``u_b``: the contender's control (see :func:`contender_intervals`); ``None`` for a system
    without one. ``betas`` (b1..b5), ``lr`` (Adam), ``steps`` (budget), ``seed`` (init jitter and
    minibatch sampling), ``init`` (constrained starting parameters, default :data:`DEFAULT_INIT`),
    ``negatives`` (see :func:`make_batch`). Stops when the mean loss of a chunk of ``chunk`` steps
    differs from the previous chunk's by at most ``tol`` (relative). ``batch_size=None`` is full
    batch. ``degree`` defaults to :func:`loganalytics.hocbf.relative_degree` on the data.
    ``description`` is recorded in the provenance.
    """
    config = {"betas": betas, "lr": lr, "seed": seed, "init": init}
    return fit_many(
        states, u_a, barrier=barrier, system=system, family=family, configs=[config], u_b=u_b, steps=steps,
        negatives=negatives, tol=tol, chunk=chunk, batch_size=batch_size, degree=degree,
        description=description, progress=progress,
    )[0]


def _progress_bar():
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from loganalytics import progress

    return progress.bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())


# --------------------------------------------------------------------------- evaluation


def evaluate(params: Mapping[str, Any], states, u_a, *, barrier: StateFn, system: ControlAffineSystem, u_b=None,
             betas: Sequence[float] | None = None, atol: float = 1e-3) -> dict[str, Any]:
    """How well a parameter mapping explains demonstrations (contender as in :func:`fit`).

    Returns JSON-ready numbers: ``n``, the contender mode, ``frac_constraint_satisfied``
    (``r >= -atol``; demonstrations on the constraint boundary sit at ``r = 0`` up to float32
    rounding), ``frac_constraint_strict`` (``r >= 0``), ``frac_psi_nonneg`` (effective CBF
    ``>= -atol``), ``frac_both``, ``median_slack``/``min_slack``/``p05_slack`` (quantiles of r),
    ``median_psi``/``min_psi`` and, when ``betas`` is given, the loss (``loss``).
    """
    fam = core.alpha_family(params["family"])
    batch, mode = make_batch(states, u_a, system=system, u_b=u_b)
    m = sum(1 for k in params if k.startswith("alpha") and k[5:].isdigit())
    valid = core.validate_params(params, degree=m)
    p = jnp.asarray([valid[f"alpha{i}"] for i in range(1, m + 1)], jnp.float32)
    batch = prepare(batch, barrier, system, m)
    r_j, psi_j = _terms_jit(barrier, system, fam.name)(p, batch)
    r, psi = np.asarray(r_j, np.float64), np.asarray(psi_j, np.float64)
    ok_r, ok_psi = r >= -atol, psi >= -atol
    out = {
        "n": int(r.size),
        "contender": mode,
        "atol": float(atol),
        "frac_constraint_satisfied": float(np.mean(ok_r)),
        "frac_constraint_strict": float(np.mean(r >= 0)),
        "frac_psi_nonneg": float(np.mean(ok_psi)),
        "frac_both": float(np.mean(ok_r & ok_psi)),
        "median_slack": float(np.median(r)),
        "min_slack": float(np.min(r)),
        "p05_slack": float(np.quantile(r, 0.05)),
        "median_psi": float(np.median(psi)),
        "min_psi": float(np.min(psi)),
    }
    if betas is not None:
        betas = jnp.asarray(betas, jnp.float32)
        data = loss_terms(r_j, psi_j, batch["w_pos"], batch["w_neg"], betas)
        out["loss"] = float(data + betas[4] * jnp.sum(p**2))
    return out


@functools.lru_cache(maxsize=32)
def _terms_jit(barrier, system, family_name):
    return jax.jit(lambda p, batch: sample_terms(p, batch, barrier, system, family_name))
