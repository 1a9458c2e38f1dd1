"""Grid presets for the pairwise problem, in the relative-speed chart
``(dx, dy, theta_a, v_a, theta_b, dv = v_b - v_a)`` (see :mod:`loganalytics.reach.games`).

A preset is ``(lo, hi, shape)``: per-axis bounds (m, m, rad, m/s, rad, m/s) and node counts.
:data:`PHYSICAL_DOMAIN` is the same box with a v_b axis, for comparisons in the physical chart.
The speed axis is a numerical domain, not a physical wall: speed saturation at
``spec.speed_range`` belongs to the dynamics, and states leaving the grid are the solver's
(extrapolating) boundary condition. Axes are uniform with both end points included, so a
table's axes equal ``hj.Grid.coordinate_vectors``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# The shipped domain: dx +-20 m (the paper's Table III window), dy +-8 m (two lanes either
# side), headings +-HEADING_MAX (highway headings stay within +-0.2 rad, traffic-weaving within
# 0.18), v_a 0-45 m/s (the spec's speed range) and dv +-15 m/s (traffic-weaving: |dv| <= 12.3 m/s).
# The heading box is narrow on purpose: the pursuit oracle (docs/verify.md) showed the steering game
# limited by the heading spacing, not by the box (+-0.6 -> +-0.3 at 9 nodes took WC-HJ's excess on the
# pursuit slice from +0.35 to -0.06; +-1.2 vs +-0.6 at equal spacing had changed nothing).
HEADING_MAX = 0.3
DV_MAX = 15.0
CHART = "relative"
_LO = (-20.0, -8.0, -HEADING_MAX, 0.0, -HEADING_MAX, -DV_MAX)
_HI = (20.0, 8.0, HEADING_MAX, 45.0, HEADING_MAX, DV_MAX)
PHYSICAL_DOMAIN = (_LO[:5] + (0.0,), _HI[:5] + (45.0,))

PRESETS: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]]] = {
    # Tests and smoke runs: seconds on two cores.
    "test": (_LO, _HI, (11, 7, 5, 5, 5, 5)),
    # The shipped tables (value_tables/): see value_tables/README.md for the build time.
    "default": (_LO, _HI, (31, 13, 9, 10, 9, 7)),
}


def grid_preset(name: str) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """``(lo (6,), hi (6,), shape (6,))`` of a named preset."""
    try:
        lo, hi, shape = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown grid preset {name!r}; choose one of {sorted(PRESETS)} "
                         "or give 6 node counts") from None
    return np.array(lo, np.float64), np.array(hi, np.float64), tuple(shape)


def parse_grid(grid: str | Sequence[int]) -> tuple[np.ndarray, np.ndarray, tuple[int, ...], str]:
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
    return tuple(np.linspace(l, h, n) for l, h, n in zip(lo, hi, shape, strict=True))


def constant_extrapolation(x, pad_width: int):
    """Ghost values equal to the end value (zero normal derivative): a 1-D pad for ``hj.Grid``."""
    import jax.numpy as jnp

    return jnp.pad(x, ((pad_width, pad_width),), mode="edge")


def hj_grid(lo, hi, shape, heading_bc: str = "constant"):
    """The ``hj_reachability`` grid (no periodic axes: headings span less than 2 pi).

    Boundary ghost values: constant extrapolation (zero normal derivative) on the heading axes.
    hj's default ``extrapolate_away_from_zero`` and plain linear extrapolation both keep the edge
    slope, and the contender's steering term ``-|p_thB| v_B / L max|w|`` then feeds on it: the
    edge value drops, the slope grows, the edge drops faster (V = -3.4 and -13.5 at heading-edge
    nodes of a 21x9x5x7x5x5 WC-HJ solve, where the exact V >= -1; docs/reach.md). The heading
    box reaches beyond the analysed headings, so the flat ghosts sit in the margin. Other axes:
    hj's default. ``heading_bc`` "linear" / "away" / "all-linear" exist for comparisons.
    """
    import hj_reachability as hj
    from hj_reachability import boundary_conditions as bc

    if heading_bc == "all-linear":
        conds = (bc.extrapolate,) * 6
    else:
        heading = {"linear": bc.extrapolate, "away": bc.extrapolate_away_from_zero,
                   "constant": constant_extrapolation}[heading_bc]
        conds = (bc.extrapolate_away_from_zero, bc.extrapolate_away_from_zero, heading,
                 bc.extrapolate_away_from_zero, heading, bc.extrapolate_away_from_zero)
    return hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.asarray(lo, np.float32), np.asarray(hi, np.float32)), tuple(shape), boundary_conditions=conds
    )
