"""Zero level sets of a sampled 2-D field by marching squares (vectorized numpy; no scikit-image needed).

:func:`zero_segments` returns the contour ``V = 0`` of a field sampled on a rectilinear grid as
line segments, linearly interpolated along the cell edges. Saddle cells (opposite corners of the
same sign) are split by the cell centre's mean value, the usual asymptotic-free choice. Cells with
a NaN corner (outside a table's grid) produce nothing.
"""

from __future__ import annotations

import numpy as np

# edges of a cell: 0 bottom (v00-v10), 1 right (v10-v11), 2 top (v01-v11), 3 left (v00-v01)
# case bits: 1 v00 < 0, 2 v10 < 0, 4 v11 < 0, 8 v01 < 0; each case's segments as edge pairs
_CASES = {1: [(3, 0)], 2: [(0, 1)], 3: [(3, 1)], 4: [(1, 2)], 6: [(0, 2)], 7: [(3, 2)], 8: [(2, 3)], 9: [(0, 2)],
          11: [(1, 2)], 12: [(1, 3)], 13: [(0, 1)], 14: [(3, 0)]}
_SADDLES = {  # (centre < 0, centre >= 0)
    5: ([(0, 1), (2, 3)], [(3, 0), (1, 2)]),
    10: ([(3, 0), (1, 2)], [(0, 1), (2, 3)]),
}


def _crossing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Fraction along an edge from value ``a`` to ``b`` where the linear interpolant is zero."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(a / (a - b), 0.0, 1.0)


def zero_segments(values: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(M, 2, 2) float64 segments ``[[x0, y0], [x1, y1]]`` of the zero level set of ``values`` (nx, ny),
    sampled at ``xs`` (nx,) x ``ys`` (ny,) (increasing). Negative values are inside."""
    v = np.asarray(values, dtype=np.float64)
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    if v.shape != (xs.size, ys.size):
        raise ValueError(f"values must have shape ({xs.size}, {ys.size}), got {v.shape}")
    if v.shape[0] < 2 or v.shape[1] < 2:
        return np.zeros((0, 2, 2))
    v00, v10, v11, v01 = v[:-1, :-1], v[1:, :-1], v[1:, 1:], v[:-1, 1:]
    x0, x1 = xs[:-1, None], xs[1:, None]
    y0, y1 = ys[None, :-1], ys[None, 1:]
    shape = v00.shape
    edges = np.empty((4, *shape, 2))
    t = _crossing(v00, v10)
    edges[0] = np.stack(np.broadcast_arrays(x0 + t * (x1 - x0), y0), axis=-1)
    t = _crossing(v10, v11)
    edges[1] = np.stack(np.broadcast_arrays(x1, y0 + t * (y1 - y0)), axis=-1)
    t = _crossing(v01, v11)
    edges[2] = np.stack(np.broadcast_arrays(x0 + t * (x1 - x0), y1), axis=-1)
    t = _crossing(v00, v01)
    edges[3] = np.stack(np.broadcast_arrays(x0, y0 + t * (y1 - y0)), axis=-1)
    with np.errstate(invalid="ignore"):
        case = (v00 < 0) * 1 + (v10 < 0) * 2 + (v11 < 0) * 4 + (v01 < 0) * 8
    case = np.where(np.isnan(v00) | np.isnan(v10) | np.isnan(v11) | np.isnan(v01), 0, case)
    centre_negative = (v00 + v10 + v11 + v01) < 0
    out = []
    for code, pairs in _CASES.items():
        cells = case == code
        for a, b in pairs:
            out.append(np.stack([edges[a][cells], edges[b][cells]], axis=1))
    for code, (negative, positive) in _SADDLES.items():
        for centre, pairs in ((True, negative), (False, positive)):
            cells = (case == code) & (centre_negative == centre)
            for a, b in pairs:
                out.append(np.stack([edges[a][cells], edges[b][cells]], axis=1))
    return np.concatenate(out, axis=0) if out else np.zeros((0, 2, 2))


__all__ = ["zero_segments"]
