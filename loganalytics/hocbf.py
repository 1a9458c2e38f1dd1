"""High-order control barrier functions (docs/design.md §4), by JAX autodiff.

For a control-affine system ``x' = f(x) + g(x) u_A + h(x) u_B`` and a barrier ``b``, the psi
chain is ``psi_0 = b`` and ``psi_i = L_f psi_{i-1} + alpha_i(psi_{i-1})`` for ``i < m``, where
``m`` is the relative degree (found numerically by :func:`relative_degree`, never assumed).
The HOCBF condition ``psi_m >= 0`` is affine in both controls::

    G(x) u_A + H(x) u_B + c(x; p) >= 0
    G = L_g psi_{m-1},  H = L_h psi_{m-1},  c = L_f psi_{m-1} + alpha_m(psi_{m-1})

``psi_{m-1}`` is the effective CBF. All Lie derivatives come from ``jax.grad`` of the chain,
so the ``O(b)`` terms of the paper appear by themselves and any barrier/dynamics works.

The alpha families (extended class-K by construction; parameters must be positive and are
stored in this constrained form, see :data:`FAMILIES`):

- ``linear``: ``p x``
- ``power``:  ``p1 sign(x) |x|^p2``
- ``cubic``:  ``p x^3``
- ``lc``:     ``p1 x + p2 tanh(p3 x) + p4 x^3``

Learned-parameter mappings look like ``{"family": "linear", "alpha1": [p], "alpha2": [p]}``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from loganalytics import dynamics
from loganalytics.spec import ConceptSpec, as_spec

Array = jax.Array
StateFn = Callable[[Array], Array]

# --------------------------------------------------------------------------- alpha families


def _linear(p, x):
    return p[0] * x


def _power(p, x):
    # sign(x)|x|^p2 with a gradient that stays finite at x = 0 for p2 < 1.
    nonzero = x != 0
    safe = jnp.where(nonzero, jnp.abs(x), 1.0)
    return jnp.where(nonzero, p[0] * jnp.sign(x) * safe ** p[1], 0.0)


def _cubic(p, x):
    return p[0] * x**3


def _lc(p, x):
    return p[0] * x + p[1] * jnp.tanh(p[2] * x) + p[3] * x**3


@dataclasses.dataclass(frozen=True)
class AlphaFamily:
    """A family of extended class-K functions ``alpha(p, x)`` with ``n_params`` positive parameters."""

    name: str
    n_params: int
    fn: Callable[[Array, Array], Array]
    formula: str

    def __call__(self, params, x):
        return self.fn(jnp.asarray(params), x)

    @staticmethod
    def constrain(raw):
        """Unconstrained -> positive parameters (softplus), for gradient-based learning."""
        return jax.nn.softplus(raw) + 1e-6

    @staticmethod
    def unconstrain(params):
        """Inverse of :meth:`constrain` (inverse softplus)."""
        p = jnp.maximum(jnp.asarray(params, jnp.float32) - 1e-6, 1e-12)
        return p + jnp.log(-jnp.expm1(-p))


FAMILIES: dict[str, AlphaFamily] = {
    fam.name: fam
    for fam in (
        AlphaFamily("linear", 1, _linear, "p x"),
        AlphaFamily("power", 2, _power, "p1 sign(x) |x|^p2"),
        AlphaFamily("cubic", 1, _cubic, "p x^3"),
        AlphaFamily("lc", 4, _lc, "p1 x + p2 tanh(p3 x) + p4 x^3"),
    )
}


def alpha_family(name: str) -> AlphaFamily:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown alpha family {name!r}; choose one of {sorted(FAMILIES)}") from None


# --------------------------------------------------------------------------- systems and barriers


@dataclasses.dataclass(frozen=True)
class ControlAffineSystem:
    """``x' = f(x) + g(x) u + h(x) d`` on single states; ``h`` is None without a contender."""

    f: StateFn
    g: StateFn
    h: StateFn | None = None


def pairwise_system(spec: ConceptSpec | Mapping[str, Any] | None = None) -> ControlAffineSystem:
    """The 6-D pairwise joint dynamics of docs/design.md §3 (unsaturated control-affine form)."""
    spec = as_spec(spec)
    return ControlAffineSystem(
        f=dynamics.f,
        g=lambda x: dynamics.g(x, spec),
        h=lambda x: dynamics.h(x, spec),
    )


def ellipse_barrier(a: float, b: float) -> StateFn:
    """``b(s) = (dx/a)^2 + (dy/b)^2 - 1``: negative inside the collision ellipse."""

    def barrier(state):
        return (state[0] / a) ** 2 + (state[1] / b) ** 2 - 1.0

    return barrier


def pairwise_barrier(spec: ConceptSpec | Mapping[str, Any] | None = None) -> StateFn:
    a, b = as_spec(spec).ellipse
    return ellipse_barrier(a, b)


# --------------------------------------------------------------------------- Lie derivatives


def lie_derivative(fn: StateFn, field: StateFn) -> StateFn:
    """``x -> grad fn(x) . field(x)``; ``field`` may return a vector (n,) or a matrix (n, m)."""

    def lie(x):
        return jnp.tensordot(jax.grad(fn)(x), field(x), axes=1)

    return lie


def relative_degree(
    barrier: StateFn,
    system: ControlAffineSystem,
    sample_states: Array,
    max_degree: int = 4,
    tol: float = 1e-6,
) -> int:
    """Smallest ``m`` with ``L_g L_f^{m-1} b`` (or ``L_h L_f^{m-1} b``) nonzero on the samples.

    ``sample_states`` (N, n) should be generic states (random, away from singular points).
    Raises ValueError if no control enters within ``max_degree`` derivatives.
    """
    samples = jnp.asarray(sample_states, jnp.float32)
    fn = barrier
    for m in range(1, max_degree + 1):
        fields = [system.g] + ([system.h] if system.h is not None else [])
        scale = jnp.maximum(jnp.max(jnp.abs(jax.vmap(jax.grad(fn))(samples))), 1.0)
        for field in fields:
            gain = jax.vmap(lie_derivative(fn, field))(samples)
            if float(jnp.max(jnp.abs(gain))) > tol * float(scale):
                return m
        fn = lie_derivative(fn, system.f)
    raise ValueError(f"no control enters the barrier's first {max_degree} derivatives")


def psi_chain(barrier: StateFn, system: ControlAffineSystem, alphas: Sequence[Callable]) -> list[StateFn]:
    """``[psi_0, ..., psi_{m-1}]`` for ``m = len(alphas)`` (the last alpha enters only the constraint)."""
    chain = [barrier]
    for alpha in alphas[:-1]:
        prev = chain[-1]
        drift = lie_derivative(prev, system.f)
        chain.append(lambda x, prev=prev, drift=drift, alpha=alpha: drift(x) + alpha(prev(x)))
    return chain


def constraint_terms(x, barrier: StateFn, system: ControlAffineSystem, alphas: Sequence[Callable]):
    """``(G, H, c, psi_{m-1})`` at one state: the constraint ``G u_A + H u_B + c >= 0``.

    ``H`` has shape (0,) when the system has no contender.
    """
    psi = psi_chain(barrier, system, alphas)[-1]
    value, grad = jax.value_and_grad(psi)(x)
    G = grad @ system.g(x)
    H = grad @ system.h(x) if system.h is not None else jnp.zeros((0,), grad.dtype)
    c = grad @ system.f(x) + alphas[-1](value)
    return G, H, c, value


# --------------------------------------------------------------------------- learned parameters

PARAMS_FORMAT = "loganalytics.hocbf-params"
PARAMS_VERSION = 1


def validate_params(params: Mapping[str, Any], degree: int = 2) -> dict[str, Any]:
    """Check a learned-parameter mapping; return a normalized copy (lists of floats)."""
    if not isinstance(params, Mapping):
        raise ValueError(f"HOCBF parameters must be a mapping, got {type(params).__name__}")
    if "family" not in params:
        raise ValueError("HOCBF parameters lack the 'family' field")
    family = alpha_family(params["family"])
    out = dict(params)
    for i in range(1, degree + 1):
        key = f"alpha{i}"
        if key not in params:
            raise ValueError(f"HOCBF parameters lack {key!r} (relative degree {degree} needs alpha1..alpha{degree})")
        raw = params[key]
        if isinstance(raw, (int, float)):
            raw = [raw]
        try:
            values = [float(v) for v in raw]
        except (TypeError, ValueError):
            raise ValueError(f"HOCBF parameter {key!r} must be a list of numbers, got {raw!r}") from None
        if len(values) != family.n_params:
            raise ValueError(
                f"HOCBF parameter {key!r} has {len(values)} value(s); family {family.name!r} needs {family.n_params}"
            )
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"HOCBF parameter {key!r} must be finite and positive (class-K), got {values}")
        out[key] = values
    return out


def alphas_from_params(params: Mapping[str, Any], degree: int = 2) -> list[Callable]:
    """The alpha functions ``[alpha_1, ..., alpha_m]`` of a validated parameter mapping."""
    params = validate_params(params, degree)
    family = alpha_family(params["family"])
    return [
        (lambda x, p=jnp.asarray(params[f"alpha{i}"], jnp.float32): family(p, x)) for i in range(1, degree + 1)
    ]


def _params_checksum(params: Mapping[str, Any]) -> str:
    body = {k: v for k, v in params.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def save_params(path: str | Path, params: Mapping[str, Any], **provenance: Any) -> Path:
    """Write a learned-parameter JSON atomically, with format version and checksum."""
    from loganalytics.atomic import atomic_write_text

    body = validate_params(params)
    body.update(provenance)
    body["format"] = PARAMS_FORMAT
    body["format_version"] = PARAMS_VERSION
    body["checksum"] = _params_checksum(body)
    return atomic_write_text(path, json.dumps(body, indent=2, sort_keys=True) + "\n")


def load_params(path: str | Path) -> dict[str, Any]:
    """Read a learned-parameter JSON. A hand-written file may omit format/checksum; when present
    they must match (a flipped byte or a future version is refused)."""
    from loganalytics import jsonfile
    from loganalytics.errors import InputError

    path = Path(path)
    params = jsonfile.load(path)
    if not isinstance(params, dict):
        raise InputError(path, "HOCBF parameters must be a JSON object")
    version = params.get("format_version", PARAMS_VERSION)
    if version != PARAMS_VERSION:
        raise InputError(path, f"parameter file format version {version!r}, this tool reads {PARAMS_VERSION}")
    if "checksum" in params and params["checksum"] != _params_checksum(params):
        raise InputError(path, "checksum mismatch: the parameter file was modified or corrupted")
    try:
        return validate_params(params)
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


# --------------------------------------------------------------------------- pairwise public API


def _pairwise_terms(states, params, spec):
    spec = as_spec(spec)
    system = pairwise_system(spec)
    barrier = pairwise_barrier(spec)
    alphas = alphas_from_params(params, degree=2)
    terms = jax.jit(jax.vmap(lambda x: constraint_terms(x, barrier, system, alphas)))
    states = jnp.asarray(np.asarray(states, np.float32))
    if states.ndim != 2 or states.shape[1] != dynamics.STATE_DIM:
        raise ValueError(f"states must have shape (N, 6), got {tuple(states.shape)}")
    return terms(states)


def pairwise_constraint(states, params: Mapping[str, Any], spec=None):
    """HOCBF constraint of the pair: ``G (N,2), H (N,2), c (N,)`` with ``G.u_A + H.u_B + c >= 0``.

    ``states`` (N, 6) in DESIGN order; ``params`` a learned-parameter mapping; ``spec`` a
    :class:`~loganalytics.spec.ConceptSpec` or its dict (default: the highway defaults).
    """
    G, H, c, _ = _pairwise_terms(states, params, spec)
    return np.asarray(G), np.asarray(H), np.asarray(c)


def effective_cbf(states, params: Mapping[str, Any], spec=None):
    """``psi_1 = L_f b + alpha_1(b)`` of the pair, shape (N,)."""
    return np.asarray(_pairwise_terms(states, params, spec)[3])
