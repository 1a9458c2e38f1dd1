"""Fused multilinear lookups on the uniform 6-D grid: numba kernels and a numpy reference.

For each state the kernel locates the cell arithmetically (uniform axes: ``u = (s - lo) / h``,
``i = min(floor(u), n - 2)``, ``t = u - i``) and blends the cell's 64 corners (the weight of a
corner is ``prod_d (t_d if corner_d else 1 - t_d)``, evaluated as 63 nested lerps in float64),
in one ``prange`` pass that also writes the inside flag. No index arrays or corner gathers are
materialized. On tables larger than the cache the states are visited grouped by their (dx, dy)
cell (an O(N) counting sort), so neighbouring states reuse the same slabs of the table, in
chunks that gather their states, interpolate and scatter the results (see _lookup_kernel).

Charts: states are always physical ``(dx, dy, theta_a, v_a, theta_b, v_b)``. A table in the
relative chart stores its last axis as ``dv = v_b - v_a``; the kernels form that coordinate per
state (``rel`` = 1) and return gradients w.r.t. the physical state by the chain rule
(``dV/dv_a = V_{v_a} - V_{dv}``, ``dV/dv_b = V_{dv}``).

Out-of-grid policy: a state is *inside* when all six chart coordinates are finite and within the
closed grid box ``[lo, hi]``, widened by ``BOUND_RTOL`` of each axis' span so that a bound
rounded to float32 (pair frames are float32) still counts as on the boundary. Outside
states get value NaN and gradient NaN; inside states are clamped into the box.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables.table import ValueTable

NDIM = 6
BOUND_RTOL = 1e-6
# Visit states grouped by cell when the table is larger than this and there are this many states.
ORDER_MIN_TABLE_BYTES = 2 << 20
ORDER_MIN_STATES = 1 << 15
_CHUNK = 2048  # states per gather/interpolate/scatter chunk of the lookup kernel


def as_states(states) -> np.ndarray:
    """Validate ``states`` as a C-contiguous (N, 6) float32/float64 array (other numbers -> float64)."""
    arr = np.asarray(states)
    if arr.ndim != 2 or arr.shape[1] != NDIM:
        raise ValueError(f"states must have shape (N, {NDIM}) in the order (dx, dy, theta_a, v_a, theta_b, v_b), "
                         f"got shape {arr.shape}")
    if arr.dtype not in (np.float32, np.float64):
        if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
            raise ValueError(f"states must be numeric, got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
    return np.ascontiguousarray(arr)


def chart_flag(table: ValueTable) -> int:
    """1 when the table's last axis is ``dv = v_b - v_a`` (the kernels' ``rel`` argument), else 0."""
    return 1 if getattr(table, "relative", False) else 0


def grid_params(table: ValueTable):
    """(lo, hi, lo - tol, hi + tol, 1 / spacing, n - 1, element strides, flat values) for the kernels
    (bounds of the stored axes; see :func:`chart_flag` for the chart)."""
    lo, hi = table.lo, table.hi
    tol = BOUND_RTOL * (hi - lo)
    nm1 = np.array([a.size - 1 for a in table.axes], dtype=np.int64)
    inv_h = nm1 / (hi - lo)
    strides = np.array(table.values.strides, dtype=np.int64) // table.values.itemsize
    return lo, hi, lo - tol, hi + tol, inv_h, nm1, strides, table.values.reshape(-1)


@numba.njit(inline="always")
def _locate(x, lo, lo_tol, hi_tol, inv_h, nm1):
    """(inside, cell index, fractional position) of coordinate ``x`` on one axis."""
    if not (x >= lo_tol and x <= hi_tol):  # False for NaN
        return False, 0, 0.0
    u = (x - lo) * inv_h
    u = min(max(u, 0.0), float(nm1))
    i = min(int(u), nm1 - 1)
    return True, i, u - i


@numba.njit(inline="always")
def _locate_cell(row, lo, lo_tol, hi_tol, inv_h, nm1, strides, rel):
    """(inside, flat offset of the cell's lowest corner, t0..t5) of one physical state ``row`` (6,);
    ``rel`` = 1: the last stored axis is ``row[5] - row[3]``."""
    x5 = row[5] - row[3] if rel != 0 else row[5]
    ok0, i0, t0 = _locate(row[0], lo[0], lo_tol[0], hi_tol[0], inv_h[0], nm1[0])
    ok1, i1, t1 = _locate(row[1], lo[1], lo_tol[1], hi_tol[1], inv_h[1], nm1[1])
    ok2, i2, t2 = _locate(row[2], lo[2], lo_tol[2], hi_tol[2], inv_h[2], nm1[2])
    ok3, i3, t3 = _locate(row[3], lo[3], lo_tol[3], hi_tol[3], inv_h[3], nm1[3])
    ok4, i4, t4 = _locate(row[4], lo[4], lo_tol[4], hi_tol[4], inv_h[4], nm1[4])
    ok5, i5, t5 = _locate(x5, lo[5], lo_tol[5], hi_tol[5], inv_h[5], nm1[5])
    o = (i0 * strides[0] + i1 * strides[1] + i2 * strides[2] + i3 * strides[3] + i4 * strides[4]
         + i5 * strides[5])
    return ok0 and ok1 and ok2 and ok3 and ok4 and ok5, o, t0, t1, t2, t3, t4, t5


@numba.njit(inline="always")
def _lerp(a, b, t):
    return a + t * (b - a)


# The 64-corner blend as nested lerps, innermost axis first. inline="always" unrolls it into
# straight-line code (64 independent loads, 63 lerps, no branches), so the CPU can keep many
# cache misses in flight; that is most of the speed on tables larger than the cache.
@numba.njit(inline="always")
def _blend2(v, o, s4, s5, t4, t5):
    # float64 before subtracting: b - a in float32 would round
    a, b = np.float64(v[o]), np.float64(v[o + s5])
    c, d = np.float64(v[o + s4]), np.float64(v[o + s4 + s5])
    return _lerp(_lerp(a, b, t5), _lerp(c, d, t5), t4)


@numba.njit(inline="always")
def _blend3(v, o, s3, s4, s5, t3, t4, t5):
    return _lerp(_blend2(v, o, s4, s5, t4, t5), _blend2(v, o + s3, s4, s5, t4, t5), t3)


@numba.njit(inline="always")
def _blend4(v, o, s2, s3, s4, s5, t2, t3, t4, t5):
    return _lerp(_blend3(v, o, s3, s4, s5, t3, t4, t5), _blend3(v, o + s2, s3, s4, s5, t3, t4, t5), t2)


@numba.njit(inline="always")
def _blend5(v, o, s1, s2, s3, s4, s5, t1, t2, t3, t4, t5):
    return _lerp(_blend4(v, o, s2, s3, s4, s5, t2, t3, t4, t5), _blend4(v, o + s1, s2, s3, s4, s5, t2, t3, t4, t5), t1)


# Value-safe fast-math flags (no 'nnan'/'ninf': table values are finite by construction, and the
# NaN tests on states live outside this function): fused multiply-adds, ~8% faster.
_BLEND_FASTMATH = {"contract", "reassoc", "nsz", "arcp", "afn"}


@numba.njit(cache=True, nogil=True, fastmath=_BLEND_FASTMATH)
def _blend6(values, o, strides, t0, t1, t2, t3, t4, t5):
    """The 64-corner blend of the cell at flat offset ``o`` (its own function: compiled once for
    both state dtypes, which halves the kernels' compile time)."""
    s0, s1, s2, s3, s4, s5 = strides[0], strides[1], strides[2], strides[3], strides[4], strides[5]
    return _lerp(_blend5(values, o, s1, s2, s3, s4, s5, t1, t2, t3, t4, t5),
                 _blend5(values, o + s0, s1, s2, s3, s4, s5, t1, t2, t3, t4, t5), t0)


@numba.njit(cache=True, nogil=True)
def _slab_order(states, lo, inv_h, nm1):  # dx, dy are the same in every chart
    """Permutation grouping the states by their (dx, dy) cell: a counting sort, O(N).

    Consecutive states then share the table's two outermost slabs (a few hundred KiB), so the
    corner loads hit the cache instead of main memory. Non-finite coordinates go to slab 0.
    """
    n = states.shape[0]
    n_slabs = nm1[0] * nm1[1]
    keys = np.empty(n, np.int64)
    start = np.zeros(n_slabs + 1, np.int64)
    for k in range(n):
        u0 = (states[k, 0] - lo[0]) * inv_h[0]
        u1 = (states[k, 1] - lo[1]) * inv_h[1]
        i0 = int(min(max(u0, 0.0), nm1[0] - 1.0)) if np.isfinite(u0) else 0  # clamp before int()
        i1 = int(min(max(u1, 0.0), nm1[1] - 1.0)) if np.isfinite(u1) else 0
        keys[k] = i0 * nm1[1] + i1
        start[keys[k] + 1] += 1
    for b in range(n_slabs):
        start[b + 1] += start[b]
    order = np.empty(n, np.int64)
    for k in range(n):
        order[start[keys[k]]] = k
        start[keys[k]] += 1
    return order


@numba.njit(parallel=True, cache=True, nogil=True)
def _lookup_kernel(states, order, values, lo, lo_tol, hi_tol, inv_h, nm1, strides, rel, out_v, out_in):
    """Values and inside flags of ``states`` visited in ``order``, in chunks of ``_CHUNK`` states.

    Each chunk gathers its states into a small buffer, interpolates, then scatters the results:
    three loops of independent memory accesses instead of one chain (state load -> cell index
    -> 64 corner loads), which keeps many cache misses in flight.
    """
    n = states.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        first = c * _CHUNK
        m = min(n, first + _CHUNK) - first
        buf = np.empty((m, 6))
        for j in range(m):
            k = order[first + j]
            for d in range(6):
                buf[j, d] = states[k, d]
        vals = np.empty(m)
        ins = np.empty(m, np.bool_)
        for j in range(m):
            ok, o, t0, t1, t2, t3, t4, t5 = _locate_cell(buf[j], lo, lo_tol, hi_tol, inv_h, nm1, strides, rel)
            ins[j] = ok
            if ok:
                vals[j] = _blend6(values, o, strides, t0, t1, t2, t3, t4, t5)
            else:
                vals[j] = np.nan
        for j in range(m):
            k = order[first + j]
            out_v[k] = vals[j]
            out_in[k] = ins[j]


@numba.njit(parallel=True, cache=True, nogil=True)
def _inside_kernel(states, lo_tol, hi_tol, rel, out_in):
    for k in numba.prange(states.shape[0]):
        ok = True
        for d in range(6):
            x = states[k, 5] - states[k, 3] if (rel != 0 and d == 5) else states[k, d]
            if not (x >= lo_tol[d] and x <= hi_tol[d]):
                ok = False
        out_in[k] = ok


@numba.njit(parallel=True, cache=True, nogil=True)
def _gradient_kernel(states, values, lo, lo_tol, hi_tol, inv_h, nm1, strides, rel, out_g):
    """The interpolant is affine in each t_d, so dV/dt_d = V(t_d = 1) - V(t_d = 0): two facet blends;
    in the relative chart the speed rows are then mapped to physical ones (chain rule)."""
    for k in numba.prange(states.shape[0]):
        ok, o, t0, t1, t2, t3, t4, t5 = _locate_cell(states[k], lo, lo_tol, hi_tol, inv_h, nm1, strides, rel)
        if not ok:
            for d in range(6):
                out_g[k, d] = np.nan
            continue
        v, st = values, strides
        out_g[k,
              0] = (_blend6(v, o, st, 1.0, t1, t2, t3, t4, t5) - _blend6(v, o, st, 0.0, t1, t2, t3, t4, t5)) * inv_h[0]
        out_g[k,
              1] = (_blend6(v, o, st, t0, 1.0, t2, t3, t4, t5) - _blend6(v, o, st, t0, 0.0, t2, t3, t4, t5)) * inv_h[1]
        out_g[k,
              2] = (_blend6(v, o, st, t0, t1, 1.0, t3, t4, t5) - _blend6(v, o, st, t0, t1, 0.0, t3, t4, t5)) * inv_h[2]
        out_g[k,
              3] = (_blend6(v, o, st, t0, t1, t2, 1.0, t4, t5) - _blend6(v, o, st, t0, t1, t2, 0.0, t4, t5)) * inv_h[3]
        out_g[k,
              4] = (_blend6(v, o, st, t0, t1, t2, t3, 1.0, t5) - _blend6(v, o, st, t0, t1, t2, t3, 0.0, t5)) * inv_h[4]
        out_g[k,
              5] = (_blend6(v, o, st, t0, t1, t2, t3, t4, 1.0) - _blend6(v, o, st, t0, t1, t2, t3, t4, 0.0)) * inv_h[5]
        if rel:
            out_g[k, 3] -= out_g[k, 5]


def lookup(table: ValueTable, states, order: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N,6) -> (values (N,) float32, inside (N,) bool); NaN value where not inside.

    ``order`` visits the states grouped by (dx, dy) cell (:func:`_slab_order`); the results are
    identical either way. Default: on when the table outgrows the cache and N is large.
    """
    states = as_states(states)
    lo, _, lo_tol, hi_tol, inv_h, nm1, strides, flat = grid_params(table)
    n = states.shape[0]
    out_v = np.empty(n, dtype=np.float32)
    out_in = np.empty(n, dtype=np.bool_)
    if order is None:
        order = table.values.nbytes > ORDER_MIN_TABLE_BYTES and n >= ORDER_MIN_STATES
    if n:
        perm = _slab_order(states, lo, inv_h, nm1) if order else np.arange(n)
        _lookup_kernel(states, perm, flat, lo, lo_tol, hi_tol, inv_h, nm1, strides, chart_flag(table), out_v, out_in)
    return out_v, out_in


def inside(table: ValueTable, states) -> np.ndarray:
    """(N,6) -> (N,) bool: finite and within the (float32-tolerant) closed grid box."""
    states = as_states(states)
    _, _, lo_tol, hi_tol, *_ = grid_params(table)
    out_in = np.empty(states.shape[0], dtype=np.bool_)
    if states.shape[0]:
        _inside_kernel(states, lo_tol, hi_tol, chart_flag(table), out_in)
    return out_in


def gradient(table: ValueTable, states) -> np.ndarray:
    """(N,6) -> (N,6) float64: the exact gradient of the multilinear interpolant (per-cell).

    Inside a cell, dV/ds_d is the multilinear blend of the cell's forward differences along d
    (divided by the spacing); on a cell face the cell of lower index wins, except at the upper
    bound where the last cell is used. NaN rows where the state is not inside.
    """
    states = as_states(states)
    lo, _, lo_tol, hi_tol, inv_h, nm1, strides, flat = grid_params(table)
    out_g = np.empty((states.shape[0], NDIM), dtype=np.float64)
    if states.shape[0]:
        _gradient_kernel(states, flat, lo, lo_tol, hi_tol, inv_h, nm1, strides, chart_flag(table), out_g)
    return out_g


# -- pure-numpy reference (tests; slow but obviously correct) ---------------------------------
def _locate_numpy(table: ValueTable, states: np.ndarray):
    lo, hi, lo_tol, hi_tol, inv_h, nm1, _, _ = grid_params(table)
    if chart_flag(table):
        states = states.astype(np.float64).copy()
        states[:, 5] -= states[:, 3]
    with np.errstate(invalid="ignore"):
        ok = np.all((states >= lo_tol) & (states <= hi_tol), axis=1)
    u = np.clip((np.nan_to_num(states.astype(np.float64)) - lo) * inv_h, 0.0, nm1.astype(np.float64))
    idx = np.minimum(np.floor(u).astype(np.int64), nm1 - 1)
    return ok, idx, u - idx


def lookup_numpy(table: ValueTable, states) -> tuple[np.ndarray, np.ndarray]:
    """Reference for :func:`lookup`: an explicit loop over the 64 corners, vectorized over N."""
    states = as_states(states)
    ok, idx, t = _locate_numpy(table, states)
    acc = np.zeros(states.shape[0])
    for corner in range(2**NDIM):
        bits = np.array([(corner >> d) & 1 for d in range(NDIM)])
        weight = np.prod(np.where(bits == 1, t, 1.0 - t), axis=1)
        acc += weight * table.values[tuple((idx + bits).T)]
    return np.where(ok, acc, np.nan).astype(np.float32), ok


def gradient_numpy(table: ValueTable, states) -> np.ndarray:
    """Reference for :func:`gradient`: per-axis difference of the two facet interpolants."""
    states = as_states(states)
    ok, idx, t = _locate_numpy(table, states)
    _, _, _, _, inv_h, _, _, _ = grid_params(table)
    grad = np.zeros((states.shape[0], NDIM))
    for corner in range(2**NDIM):
        bits = np.array([(corner >> d) & 1 for d in range(NDIM)])
        f = np.where(bits == 1, t, 1.0 - t)
        v = table.values[tuple((idx + bits).T)].astype(np.float64)
        for d in range(NDIM):
            others = np.prod(np.delete(f, d, axis=1), axis=1)
            grad[:, d] += (1.0 if bits[d] else -1.0) * others * v
    grad *= inv_h
    if chart_flag(table):
        grad[:, 3] -= grad[:, 5]
    grad[~ok] = np.nan
    return grad
