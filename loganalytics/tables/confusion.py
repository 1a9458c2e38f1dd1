"""Volumetric confusion matrices (paper Table II, docs/design.md §7).

Over the reference table's grid points whose speeds ``v_a, v_b`` lie in ``speed`` and headings
``theta_a, theta_b`` in ``heading`` (all dx, dy), the percentage of points that are safe
(``V >= 0``) or unsafe (``V < 0``) under the reference (WC-HJ) and under each concept.
A concept on the reference's grid is compared point by point; a concept on another grid is
evaluated at the reference's grid points with its multilinear lookup, and region points that
fall outside its grid are reported in ``not_covered`` (percent) rather than dropped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from loganalytics.tables.table import KNOWN_CONCEPTS, ValueTable

COLUMNS = ("concept", "ref_safe_safe", "ref_safe_unsafe", "ref_unsafe_safe", "ref_unsafe_unsafe")
# Region bounds are inclusive, widened by this much so that float32-rounded grid bounds count.
_REGION_ATOL = 1e-6


def _axis_mask(axis: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    lo, hi = float(bounds[0]), float(bounds[1])
    return (axis >= lo - _REGION_ATOL) & (axis <= hi + _REGION_ATOL)


def region_index(table: ValueTable, speed=(15.0, 30.0), heading=(-0.4 * math.pi, 0.4 * math.pi)):
    """Per-axis index arrays of the table's grid points inside the region (dx, dy: all points).

    In the relative chart the last axis (dv) keeps every node here; :func:`region_nodes` then
    applies the v_b = v_a + dv bound per node."""
    masks = [np.ones(table.axes[0].size, bool), np.ones(table.axes[1].size, bool)]
    masks += [_axis_mask(table.axes[2], heading), _axis_mask(table.axes[3], speed)]
    masks += [_axis_mask(table.axes[4], heading),
              np.ones(table.axes[5].size, bool) if table.relative else _axis_mask(table.axes[5], speed)]
    return [np.flatnonzero(m) for m in masks]


def region_nodes(table: ValueTable, speed=(15.0, 30.0), heading=(-0.4 * math.pi, 0.4 * math.pi)):
    """``(index, keep, states)``: :func:`region_index`, a flat mask over its ``np.ix_`` product
    (the v_b bound in the relative chart; all True otherwise) and the kept nodes' physical states."""
    index = region_index(table, speed, heading)
    states = table.node_states(index)
    keep = _axis_mask(states[:, 5], speed)
    return index, keep, states[keep]


def _order(names) -> list[str]:
    known = [c for c in KNOWN_CONCEPTS if c in names]
    return known + sorted(set(names) - set(known))


def confusion(tables: Mapping[str, ValueTable], reference: str = "wc-hj", speed=(15.0, 30.0),
              heading=(-0.4 * math.pi, 0.4 * math.pi)):
    """One row per concept (the reference first): percent of region points per (reference, concept) class.

    Columns: ``concept, ref_safe_safe, ref_safe_unsafe, ref_unsafe_safe, ref_unsafe_unsafe``
    (``ref_<reference class>_<concept class>``), then ``not_covered`` (percent of region points
    outside the concept's grid), ``n_points`` (region size) and ``same_grid`` (compared at
    nodes without interpolation).
    """
    import polars as pl

    if reference not in tables:
        raise ValueError(f"no {reference!r} table to compare against (have {sorted(tables)})")
    ref = tables[reference]
    index, keep, states = region_nodes(ref, speed, heading)
    n_points = int(np.count_nonzero(keep))
    if n_points == 0:
        raise ValueError(f"the {reference!r} grid has no points with speeds in {tuple(speed)} m/s and "
                         f"headings in {tuple(heading)} rad")
    ref_safe = ref.values[np.ix_(*index)].reshape(-1)[keep] >= 0
    rows = []
    for name in _order(tables):
        table = tables[name]
        same = table.chart == ref.chart and all(a.shape == b.shape and np.array_equal(a, b)
                                                for a, b in zip(table.axes, ref.axes, strict=True))
        if same:
            v = table.values[np.ix_(*index)].reshape(-1)[keep]
            covered = np.ones(n_points, bool)
        else:
            v, covered = table.lookup(states)
        safe = v >= 0
        unsafe = v < 0  # NaN (not covered) is neither
        pct = 100.0 / n_points
        rows.append({
            "concept": name,
            "ref_safe_safe": pct * np.count_nonzero(ref_safe & safe),
            "ref_safe_unsafe": pct * np.count_nonzero(ref_safe & unsafe),
            "ref_unsafe_safe": pct * np.count_nonzero(~ref_safe & safe),
            "ref_unsafe_unsafe": pct * np.count_nonzero(~ref_safe & unsafe),
            "not_covered": pct * np.count_nonzero(~covered),
            "n_points": n_points,
            "same_grid": same,
        })
    return pl.DataFrame(rows, schema={
        **{c: (pl.Utf8 if c == "concept" else pl.Float64) for c in COLUMNS},
        "not_covered": pl.Float64, "n_points": pl.Int64, "same_grid": pl.Boolean,
    })
