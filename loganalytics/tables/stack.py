"""Several concepts' tables on one grid, interleaved, looked up in one fused pass.

Scoring asks every table for the same states. When the tables share a grid, a state's cell
and fractional position are the same for all of them, so :class:`TableStack` stores their
values interleaved, shape ``(*grid, C)`` (the C values of a grid node side by side in memory),
and :meth:`TableStack.lookup` locates each state once and blends its 64 corners for all C
concepts: the C values of a corner share a cache line, so C tables cost about as many memory
misses as one. Results are bit-identical to :meth:`ValueTable.lookup` of each table (the same
blend code, in the same order, per concept). :class:`TableSet` is the ``{concept: table}``
mapping the scorer passes around: it builds its stack once and falls back to one lookup per
table when the grids differ.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

import numba
import numpy as np

from loganalytics.tables import lookup as _lk

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables.table import ValueTable


@dataclasses.dataclass(frozen=True, eq=False)
class TableStack:
    """The tables of ``concepts`` (same axes, same chart) with values interleaved as ``(*grid, C)`` float32."""

    concepts: tuple[str, ...]
    lo: np.ndarray  # (6,) float64, stored axes
    hi: np.ndarray  # (6,) float64, stored axes
    values: np.ndarray  # (*grid, C) float32, read-only
    rel: int = 0  # 1: the last stored axis is dv = v_b - v_a (lookup.chart_flag)

    @classmethod
    def of(cls, tables: Mapping[str, ValueTable]) -> TableStack | None:
        """Stack ``tables`` (``{concept: table}``), or ``None`` when they do not all share one grid and chart."""
        items = list(tables.items())
        if not items:
            return None
        first = items[0][1]
        if any(t.shape != first.shape or _lk.chart_flag(t) != _lk.chart_flag(first)
               or not all(np.array_equal(a, b) for a, b in zip(t.axes, first.axes, strict=True)) for _, t in items[1:]):
            return None
        values = np.stack([t.values for _, t in items], axis=-1)
        values.setflags(write=False)
        return cls(tuple(c for c, _ in items), first.lo.copy(), first.hi.copy(), values, _lk.chart_flag(first))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.values.shape[:-1]

    def lookup(self, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``columns`` (6, N) float64, the physical state coordinates as rows (dx, dy, theta_a, v_a, theta_b, v_b)
        -> (values (C, N) float32, NaN outside; inside (N,) bool), with the grid policy of
        :mod:`loganalytics.tables.lookup` (finite and in the float32-tolerant closed box)."""
        columns = np.ascontiguousarray(columns, dtype=np.float64)
        if columns.ndim != 2 or columns.shape[0] != _lk.NDIM:
            raise ValueError(f"columns must have shape (6, N), got {columns.shape}")
        n, c = columns.shape[1], len(self.concepts)
        tol = _lk.BOUND_RTOL * (self.hi - self.lo)
        nm1 = np.array(self.shape, dtype=np.int64) - 1
        inv_h = nm1 / (self.hi - self.lo)
        strides = np.array(self.values.strides[:-1], dtype=np.int64) // self.values.itemsize
        out_v = np.empty((c, n), dtype=np.float32)
        out_in = np.empty(n, dtype=np.bool_)
        if n:
            # States in the scorer's key order (frame, ego, contender) already revisit nearby cells:
            # measured on NGSIM-like pairs, the (dx, dy) slab order of ValueTable.lookup is slower here.
            _stack_kernel(columns, self.values.reshape(-1), c, self.lo, self.lo - tol, self.hi + tol,
                          inv_h, nm1, strides, self.rel, out_v, out_in)
        return out_v, out_in


class TableSet(Mapping):
    """A read-only, ordered ``{concept: ValueTable}`` mapping that looks up all its tables in one pass.

    The interleaved :class:`TableStack` is built on first use and kept (it is never pickled: a
    copy sent to another process rebuilds it there).
    """

    def __init__(self, tables: Mapping[str, ValueTable]):
        self._tables = dict(tables)
        self._stack: TableStack | None | bool = False  # False: not built yet

    def __getitem__(self, concept: str) -> ValueTable:
        return self._tables[concept]

    def __iter__(self) -> Iterator[str]:
        return iter(self._tables)

    def __len__(self) -> int:
        return len(self._tables)

    def __repr__(self) -> str:
        return f"TableSet({list(self._tables)})"

    def __reduce__(self):
        return TableSet, (self._tables,)

    @property
    def stack(self) -> TableStack | None:
        """The tables interleaved (built once), or ``None`` when their grids differ."""
        if self._stack is False:
            self._stack = TableStack.of(self._tables)
        return self._stack

    def lookup(self, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``columns`` (6, N) float64 -> (values (C, N) float32, NaN outside; inside (C, N) bool), C in
        mapping order; the same numbers as each table's :meth:`ValueTable.lookup`."""
        columns = np.ascontiguousarray(columns, dtype=np.float64)
        stack = self.stack
        if stack is not None:
            values, inside = stack.lookup(columns)
            return values, np.broadcast_to(inside, values.shape)
        states = np.ascontiguousarray(columns.T)
        found = [table.lookup(states) for table in self._tables.values()]
        n = columns.shape[1]
        values = np.stack([v for v, _ in found]) if found else np.empty((0, n), np.float32)
        inside = np.stack([i for _, i in found]) if found else np.empty((0, n), bool)
        return values, inside


@numba.njit(parallel=True, cache=True, nogil=True)
def _stack_kernel(columns, values, n_concepts, lo, lo_tol, hi_tol, inv_h, nm1, strides, rel, out_v, out_in):
    """:func:`loganalytics.tables.lookup._lookup_kernel` with C interleaved tables: locate once, blend C times.

    States are read in chunks into a small row-major buffer (three loops of independent memory
    accesses, as there); the C values of a corner are adjacent in ``values``.
    """
    n = columns.shape[1]
    for ch in numba.prange((n + _lk._CHUNK - 1) // _lk._CHUNK):
        first = ch * _lk._CHUNK
        m = min(n, first + _lk._CHUNK) - first
        buf = np.empty((m, 6))
        for j in range(m):
            k = first + j
            for d in range(6):
                buf[j, d] = columns[d, k]
        vals = np.empty((m, n_concepts))
        ins = np.empty(m, np.bool_)
        for j in range(m):
            ok, o, t0, t1, t2, t3, t4, t5 = _lk._locate_cell(buf[j], lo, lo_tol, hi_tol, inv_h, nm1, strides, rel)
            ins[j] = ok
            for c in range(n_concepts):
                vals[j, c] = _lk._blend6(values, o + c, strides, t0, t1, t2, t3, t4, t5) if ok else np.nan
        for j in range(m):
            k = first + j
            out_in[k] = ins[j]
            for c in range(n_concepts):
                out_v[c, k] = vals[j, c]


__all__ = ["TableSet", "TableStack"]
