"""Grid presets for the pairwise problem (DESIGN.md order: dx, dy, theta_a, v_a, theta_b, v_b).

A preset is ``(lo, hi, shape)``: per-axis bounds (m, m, rad, m/s, rad, m/s) and node counts.
The speed axis is a numerical domain, not a physical wall: speed saturation at
``spec.speed_range`` belongs to the dynamics, and states leaving the grid are the solver's
(extrapolating) boundary condition. Axes are uniform with both end points included, so a
table's axes equal ``hj.Grid.coordinate_vectors``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# The shipped domain: dx +-20 m (the paper's Table III window), dy +-8 m (two lanes either
# side), headings +-0.4 pi (the confusion region of paper Table II), speeds 0-30 m/s.
_LO = (-20.0, -8.0, -0.4 * math.pi, 0.0, -0.4 * math.pi, 0.0)
_HI = (20.0, 8.0, 0.4 * math.pi, 30.0, 0.4 * math.pi, 30.0)

PRESETS: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]]] = {
    # Tests and smoke runs: seconds on two cores.
    "test": (_LO, _HI, (11, 7, 5, 5, 5, 5)),
    # The shipped tables (value_tables/): see value_tables/README.md for the build time.
    "default": (_LO, _HI, (31, 13, 7, 7, 7, 7)),
}


def grid_preset(name: str) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """``(lo (6,), hi (6,), shape (6,))`` of a named preset."""
    try:
        lo, hi, shape = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown grid preset {name!r}; choose one of {sorted(PRESETS)} or give 6 node counts") from None
    return np.array(lo, np.float64), np.array(hi, np.float64), tuple(shape)


def parse_grid(grid: "str | Sequence[int]") -> tuple[np.ndarray, np.ndarray, tuple[int, ...], str]:
    """Resolve a preset name, a shape like ``"11,7,5,5,5,5"`` or a 6-sequence of node counts.

    Returns ``(lo, hi, shape, label)``; a bare shape uses the default preset's domain.
    """
    if isinstance(grid, str) and "," not in grid:
        lo, hi, shape = grid_preset(grid.strip())
        return lo, hi, shape, grid.strip()
    if isinstance(grid, str):
        try:
            counts = tuple(int(n) for n in grid.split(","))
        except ValueError:
            raise ValueError(f"grid shape {grid!r} must be 6 comma-separated integers") from None
    else:
        counts = tuple(int(n) for n in grid)
    if len(counts) != 6 or any(n < 3 for n in counts):
        raise ValueError(f"grid shape needs 6 node counts, each >= 3, got {counts}")
    lo, hi, _ = grid_preset("default")
    return lo, hi, counts, ",".join(map(str, counts))


def axes_of(lo, hi, shape) -> tuple[np.ndarray, ...]:
    """The 6 uniform float64 coordinate vectors of a grid."""
    return tuple(np.linspace(l, h, n) for l, h, n in zip(lo, hi, shape))


def hj_grid(lo, hi, shape):
    """The ``hj_reachability`` grid (no periodic axes: headings span less than 2 pi)."""
    import hj_reachability as hj

    return hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.asarray(lo, np.float32), np.asarray(hi, np.float32)), tuple(shape)
    )
