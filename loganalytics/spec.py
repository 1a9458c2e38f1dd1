"""The concept spec: every physical bound a safety concept depends on.

A :class:`ConceptSpec` is recorded in each value table it produced, so a table is
self-describing. Units are SI (docs/design.md §2). Steering is ``w = tan(delta)``.

Default values (highway driving, justified from the shipped data; see docs/spec.md):

- ``wheelbase = 2.7 m``: a mid-size passenger car (the traffic-weaving simulator car is
  4.22 m long; NGSIM I-80 autos are 4.0-5.0 m long).
- ``accel_bounds = (-6, 4) m/s^2``: the 0.5 / 99.5 percentiles of the accelerations
  inferred from the 72 traffic-weaving trials are -6.0 / 4.4 m/s^2 (robot car) and
  -7.1 / 4.5 (human car); NGSIM I-80 stays within +-3.4 m/s^2.
- ``steer_bounds = (-0.05, 0.05)``: the largest |tan delta| inferred from the
  traffic-weaving trials (with L = 2.7 m) is 0.039; 0.05 leaves margin. At 25 m/s this
  allows a 0.46 rad/s yaw rate.
- ``speed_range = (0, 45) m/s``: cars do not reverse; traffic-weaving peaks at 43 m/s.
- ``brake_decel = 6 m/s^2``: the Brake concept's deceleration, equal to the lower accel bound.
- ``ellipse = (5.4, 2.4) m`` and ``horizon = 2 s``: from the paper.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

Interval = tuple[float, float]

_INTERVAL_FIELDS = (
    "steer_bounds_a",
    "steer_bounds_b",
    "accel_bounds_a",
    "accel_bounds_b",
    "speed_range",
    "ellipse",
)


@dataclasses.dataclass(frozen=True)
class ConceptSpec:
    """Physical bounds of the pairwise problem (ego A, contender B). SI units."""

    wheelbase: float = 2.7
    horizon: float = 2.0
    steer_bounds_a: Interval = (-0.05, 0.05)
    steer_bounds_b: Interval = (-0.05, 0.05)
    accel_bounds_a: Interval = (-6.0, 4.0)
    accel_bounds_b: Interval = (-6.0, 4.0)
    speed_range: Interval = (0.0, 45.0)
    ellipse: Interval = (5.4, 2.4)
    brake_decel: float = 6.0

    def __post_init__(self) -> None:
        for name in _INTERVAL_FIELDS:
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"spec field {name!r} must be a (lo, hi) pair, got {value!r}") from None
            object.__setattr__(self, name, (lo, hi))
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"spec field {name!r} must be finite, got {(lo, hi)}")
            if name == "ellipse":
                if lo <= 0 or hi <= 0:
                    raise ValueError(f"spec field 'ellipse' needs positive semi-axes, got {(lo, hi)}")
            elif name.startswith("steer_bounds"):
                if not lo <= hi:  # (0, 0) is legal: a car that cannot steer
                    raise ValueError(f"spec field {name!r} needs lo <= hi, got {(lo, hi)}")
            elif not lo < hi:
                raise ValueError(f"spec field {name!r} needs lo < hi, got {(lo, hi)}")
        for name in ("steer_bounds_a", "steer_bounds_b", "accel_bounds_a", "accel_bounds_b"):
            lo, hi = getattr(self, name)
            if not lo <= 0.0 <= hi:
                raise ValueError(f"spec field {name!r} must contain 0, got {(lo, hi)}")
        for name in ("wheelbase", "horizon", "brake_decel"):
            value = float(getattr(self, name))
            object.__setattr__(self, name, value)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"spec field {name!r} must be a positive number, got {value!r}")
        if self.speed_range[0] < 0:
            raise ValueError(f"spec field 'speed_range' must start at or above 0, got {self.speed_range}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (JSON-ready): intervals become two-element lists."""
        out: dict[str, Any] = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            out[field.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ConceptSpec:
        """Inverse of :meth:`to_dict`. Unknown keys are an error; missing keys take defaults."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown concept-spec field(s) {unknown}; known: {sorted(known)}")
        kwargs = {k: tuple(v) if k in _INTERVAL_FIELDS else v for k, v in data.items()}
        return cls(**kwargs)

    def replace(self, **changes: Any) -> ConceptSpec:
        return dataclasses.replace(self, **changes)


def load_spec(path) -> ConceptSpec:
    """Read a concept-spec JSON file (the :meth:`ConceptSpec.to_dict` form).

    Raises :class:`~loganalytics.errors.InputError` naming the file when it is missing, not
    JSON, or not a valid spec.
    """
    from pathlib import Path

    from loganalytics import jsonfile
    from loganalytics.errors import InputError

    path = Path(path)
    data = jsonfile.load(path, "not a valid concept spec")
    if not isinstance(data, Mapping):
        raise InputError(path, "not a valid concept spec: expected a JSON object")
    try:
        return ConceptSpec.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise InputError(path, f"not a valid concept spec: {exc}") from None


def as_spec(spec: ConceptSpec | Mapping[str, Any] | None) -> ConceptSpec:
    """Accept a ConceptSpec, its dict form, or None (the defaults)."""
    if spec is None:
        return ConceptSpec()
    if isinstance(spec, ConceptSpec):
        return spec
    return ConceptSpec.from_dict(spec)
