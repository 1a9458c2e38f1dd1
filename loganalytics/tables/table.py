"""The :class:`ValueTable` type: one safety concept's HJ value function on one uniform 6-D grid.

A table is immutable: its values are a read-only float32 array and its JSON parts (spec,
params, metadata) are normalized to plain JSON types at construction, so a table built in
memory and the same table loaded from disk compare equal and have the same
:attr:`ValueTable.checksum`.

States are PHYSICAL, in docs/design.md order ``(dx, dy, theta_a, v_a, theta_b, v_b)`` in SI units.
The stored axes are a chart of that space: ``"physical"`` stores the state itself, ``"relative"``
stores ``(dx, dy, theta_a, v_a, theta_b, dv = v_b - v_a)`` (the closing speed on its own axis;
without steering the game depends on it alone). Lookups, gradients and safe controls take and
return physical quantities either way (the chain rule is in the kernels). Each axis
must be uniformly spaced (the lookup computes cell indices arithmetically); it is stored
canonically as ``np.linspace(lo, hi, n)`` in float64, which agrees with
``hj.Grid.coordinate_vectors`` (float32 in JAX) to float32 precision.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables.controls import SafeControls

AXIS_NAMES = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")
AXIS_UNITS = ("m", "m", "rad", "m/s", "rad", "m/s")
# The relative-speed chart's stored axes: the last is dv = v_b - v_a.
RELATIVE_AXIS_NAMES = ("dx", "dy", "theta_a", "v_a", "theta_b", "dv")
CHARTS = {"physical": AXIS_NAMES, "relative": RELATIVE_AXIS_NAMES}
KNOWN_CONCEPTS = ("wc-hj", "hocbf-hj", "brake", "constant")
NDIM = 6

# An axis is "uniform" when every spacing is within this fraction of the mean spacing; loose
# enough for float32 grids (hj_reachability builds coordinate vectors in float32).
_UNIFORM_RTOL = 1e-4
_CONCEPT_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if dataclasses.is_dataclass(obj) and hasattr(obj, "to_dict"):
        return obj.to_dict()
    raise TypeError(f"{type(obj).__name__} is not JSON-serializable")


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces, no NaN/inf): the checksum's text form."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=_json_default)


def _as_json(name: str, obj: Any) -> Any:
    """Normalize ``obj`` to plain JSON types (tuples -> lists, numpy scalars -> Python)."""
    try:
        return json.loads(canonical_json(obj))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"value table {name} must be JSON-serializable with finite numbers: {exc}") from None


def axis_record(axis: np.ndarray, name: str, unit: str) -> dict[str, Any]:
    """The on-disk description of one axis: ``{name, unit, lo, hi, n}``."""
    return {"name": name, "unit": unit, "lo": float(axis[0]), "hi": float(axis[-1]), "n": int(axis.size)}


def to_chart(states: np.ndarray, chart: str) -> np.ndarray:
    """Physical states (N, 6) -> the chart's stored coordinates (N, 6) float64 (a copy)."""
    out = np.array(states, dtype=np.float64, copy=True)
    if chart == "relative":
        out[:, 5] -= out[:, 3]
    return out


def from_chart(coords: np.ndarray, chart: str) -> np.ndarray:
    """The chart's stored coordinates (N, 6) -> physical states (N, 6) float64 (a copy)."""
    out = np.array(coords, dtype=np.float64, copy=True)
    if chart == "relative":
        out[:, 5] += out[:, 3]
    return out


def _canonical_axis(d: int, axis: Any, names=AXIS_NAMES) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    name = names[d]
    if a.ndim != 1 or a.size < 2:
        raise ValueError(f"axis {name!r} must be a 1-D array of at least 2 points, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"axis {name!r} has non-finite points")
    steps = np.diff(a)
    if not np.all(steps > 0):
        raise ValueError(f"axis {name!r} must be strictly increasing")
    mean = (a[-1] - a[0]) / (a.size - 1)
    worst = float(np.max(np.abs(steps - mean)) / mean)
    if worst > _UNIFORM_RTOL:
        raise ValueError(f"axis {name!r} must be uniformly spaced (spacing varies by {worst:.2g} of its mean)")
    out = np.linspace(a[0], a[-1], a.size)
    out.flags.writeable = False
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class ValueTable:
    """HJ value ``V(s, t=-T)`` of one concept on a uniform 6-D grid (docs/design.md §7).

    ``V < 0`` means unsafe under the concept. Lookups take physical states of shape ``(N, 6)``
    in DESIGN order and SI units (float32 or float64) and interpolate multilinearly in the
    stored chart (``chart``: ``"physical"`` or ``"relative"``, see the module docstring).
    """

    concept: str
    axes: tuple[np.ndarray, ...]
    values: np.ndarray
    spec: dict
    params: dict | None = None
    metadata: dict = dataclasses.field(default_factory=dict)
    chart: str = "physical"

    def __post_init__(self) -> None:
        if self.chart not in CHARTS:
            raise ValueError(f"chart must be one of {sorted(CHARTS)}, got {self.chart!r}")
        if not isinstance(self.concept, str) or not _CONCEPT_RE.match(self.concept):
            raise ValueError(f"concept must be a lowercase name like 'wc-hj', got {self.concept!r}")
        axes = tuple(self.axes)
        if len(axes) != NDIM:
            raise ValueError(f"a value table has {NDIM} axes {AXIS_NAMES}, got {len(axes)}")
        axes = tuple(_canonical_axis(d, a, CHARTS[self.chart]) for d, a in enumerate(axes))
        values = np.asarray(self.values)
        if not (np.issubdtype(values.dtype, np.floating) or np.issubdtype(values.dtype, np.integer)):
            raise ValueError(f"values must be numeric, got dtype {values.dtype}")
        values = np.array(values, dtype=np.float32, order="C", copy=True)
        shape = tuple(a.size for a in axes)
        if values.shape != shape:
            raise ValueError(f"values have shape {values.shape}, the axes need {shape}")
        bad = int(values.size - np.count_nonzero(np.isfinite(values)))
        if bad:
            raise ValueError(f"values contain {bad} non-finite entries")
        values.flags.writeable = False
        spec = self.spec.to_dict() if hasattr(self.spec, "to_dict") else self.spec
        if not isinstance(spec, Mapping):
            raise ValueError(f"spec must be a mapping (ConceptSpec.to_dict()), got {type(spec).__name__}")
        params = self.params
        if params is not None and not isinstance(params, Mapping):
            raise ValueError(f"params must be a mapping or None, got {type(params).__name__}")
        metadata = {} if self.metadata is None else self.metadata
        if not isinstance(metadata, Mapping):
            raise ValueError(f"metadata must be a mapping, got {type(metadata).__name__}")
        set_ = object.__setattr__
        set_(self, "axes", axes)
        set_(self, "values", values)
        set_(self, "spec", _as_json("spec", dict(spec)))
        set_(self, "params", None if params is None else _as_json("params", dict(params)))
        set_(self, "metadata", _as_json("metadata", dict(metadata)))

    # -- grid description -------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        return self.values.shape

    @property
    def axis_names(self) -> tuple[str, ...]:
        """The stored axes' names (the last is ``"dv"`` in the relative chart)."""
        return CHARTS[self.chart]

    @property
    def relative(self) -> bool:
        """True when the last stored axis is ``dv = v_b - v_a``."""
        return self.chart == "relative"

    def to_chart(self, states) -> np.ndarray:
        """Physical states (N, 6) -> stored-axis coordinates (N, 6) float64."""
        return to_chart(states, self.chart)

    def node_states(self, index=None) -> np.ndarray:
        """Physical states (M, 6) float64 of the grid nodes (all, or the ``np.ix_`` product of
        per-axis ``index`` arrays), in C order of the values."""
        axes = self.axes if index is None else [a[i] for a, i in zip(self.axes, index, strict=True)]
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, NDIM)
        return from_chart(mesh, self.chart)

    @property
    def lo(self) -> np.ndarray:
        """(6,) lower bounds of the grid box (stored axes)."""
        return np.array([a[0] for a in self.axes])

    @property
    def hi(self) -> np.ndarray:
        """(6,) upper bounds of the grid box (inclusive)."""
        return np.array([a[-1] for a in self.axes])

    @property
    def spacing(self) -> np.ndarray:
        """(6,) grid spacing per axis."""
        return np.array([(a[-1] - a[0]) / (a.size - 1) for a in self.axes])

    def header(self) -> dict[str, Any]:
        """Everything but the values, as plain JSON: what the checksum covers besides the values."""
        return {
            "concept": self.concept,
            "axes": [axis_record(a, n, u) for a, n, u in zip(self.axes, self.axis_names, AXIS_UNITS, strict=True)],
            "spec": self.spec,
            "params": self.params,
            "metadata": self.metadata,
        }

    @functools.cached_property
    def checksum(self) -> str:
        """``sha256:<hex>`` over the little-endian float32 values and the canonical JSON header."""
        digest = hashlib.sha256()
        digest.update(self.values.astype("<f4", copy=False).tobytes(order="C"))
        digest.update(b"\0")
        digest.update(canonical_json(self.header()).encode("utf-8"))
        return "sha256:" + digest.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ValueTable):
            return NotImplemented
        return self.checksum == other.checksum

    def __hash__(self) -> int:
        return hash(self.checksum)

    def __repr__(self) -> str:
        grid = "x".join(str(n) for n in self.shape)
        return f"ValueTable(concept={self.concept!r}, grid={grid}, checksum={self.checksum[:19]}...)"

    # -- lookups (fused numba kernels in loganalytics.tables.lookup) --------------------------
    def lookup(self, states) -> tuple[np.ndarray, np.ndarray]:
        """(N,6) -> (values (N,) float32, inside (N,) bool) in one pass; NaN where not inside."""
        from loganalytics.tables import lookup

        return lookup.lookup(self, states)

    def value(self, states) -> np.ndarray:
        """(N,6) -> (N,) float32 multilinear interpolation of V; NaN outside the grid box."""
        return self.lookup(states)[0]

    def inside(self, states) -> np.ndarray:
        """(N,6) -> (N,) bool: the state is finite and its chart coordinates lie in the closed grid box."""
        from loganalytics.tables import lookup

        return lookup.inside(self, states)

    def gradient(self, states) -> np.ndarray:
        """(N,6) -> (N,6) float64 gradient of the multilinear interpolant w.r.t. the physical state;
        NaN rows outside."""
        from loganalytics.tables import lookup

        return lookup.gradient(self, states)

    def safe_controls(self, states) -> SafeControls:
        """The ego's safety-preserving controls at each state: the box cut by one half-plane."""
        from loganalytics.tables import controls

        return controls.safe_controls(self, states)
