"""Ordered (ego, contender) pairs of an agent-state frame: the 6-D joint states of docs/design.md §3.

For every frame of every log, every ordered pair of distinct agents (A = ego, B = contender)
whose relative position ``dx = x_B - x_A``, ``dy = y_B - y_A`` (road frame, metres) lies in the
window, with

    log_id, frame, t, ego_id, other_id, dx, dy, theta_a, v_a, theta_b, v_b,
    ego_lane, other_lane, lane_relation ("same" | "adjacent" | "other" | null), x_a, y_a

Algorithm (a fused band join, memory bounded): rows are sorted by (log, frame, agent), and
each frame's rows also by x. Two numba passes, parallel over rows, scan each ego's x band
[x + dx_lo, x + dx_hi] outwards from its own position: the first counts the contenders that
also pass the dy test, the second writes them, sorted by agent id, together with the pair's
float columns (the six state coordinates in the (6, N) layout the table lookup reads, and the
ego's position). Rows are expanded in chunks of at most ``chunk_pairs`` pairs (whole frames
where possible), so peak memory is O(rows + chunk_pairs) whatever the density of a frame.
:func:`iter_pairs` yields the chunks (for streaming scorers); :func:`extract_pairs`
concatenates them; :func:`pair_blocks` gives the raw arrays the scorer uses.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any, NamedTuple

import numba
import numpy as np
import polars as pl

DEFAULT_WINDOW = ((-20.0, 20.0), (-8.0, 8.0))
CHUNK_PAIRS = 4_000_000
PAIR_COLUMNS = ("log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "theta_a", "v_a", "theta_b", "v_b",
                "ego_lane", "other_lane", "lane_relation", "x_a", "y_a")

# The agent-frame columns the pair join reads.
INPUT_COLUMNS = ("log_id", "agent_id", "frame", "t", "x", "y", "heading", "speed", "lane")

Window = tuple[tuple[float, float], tuple[float, float]]


def default_window() -> Window:
    """The dx/dy extent of the shipped value tables (union over tables.default_dir()), else
    dx in [-20, 20] m, dy in [-8, 8] m. Reads only the tables' headers."""
    try:
        from loganalytics.tables.format import default_dir, read_header, table_files

        files = table_files(default_dir())
        lo_x = lo_y = np.inf
        hi_x = hi_y = -np.inf
        for file in files:
            axes = read_header(file)["axes"]
            lo_x, hi_x = min(lo_x, float(axes[0]["lo"])), max(hi_x, float(axes[0]["hi"]))
            lo_y, hi_y = min(lo_y, float(axes[1]["lo"])), max(hi_y, float(axes[1]["hi"]))
        if files and np.isfinite([lo_x, hi_x, lo_y, hi_y]).all():
            return (lo_x, hi_x), (lo_y, hi_y)
    except Exception:  # no tables package, no shipped tables, an unreadable header: the documented fallback
        pass
    return DEFAULT_WINDOW


def as_window(window: Any) -> Window:
    """``None`` -> :func:`default_window`; ``((dx_lo, dx_hi), (dy_lo, dy_hi))``; or a mapping
    with keys ``dx``, ``dy``; or a ValueTable (its first two axes)."""
    if window is None:
        return default_window()
    if hasattr(window, "axes"):
        ax = window.axes
        return (float(ax[0][0]), float(ax[0][-1])), (float(ax[1][0]), float(ax[1][-1]))
    if isinstance(window, Mapping):
        window = (window["dx"], window["dy"])
    (a, b), (c, d) = window
    a, b, c, d = float(a), float(b), float(c), float(d)
    if not (np.isfinite([a, b, c, d]).all() and a <= b and c <= d):
        raise ValueError(f"pair window needs finite lo <= hi, got dx=({a}, {b}), dy=({c}, {d})")
    return (a, b), (c, d)


# -- the band join -----------------------------------------------------------------------------
FLOAT_ROWS = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b", "x_a", "y_a")  # rows of PairBlock.floats


@numba.njit(inline="always")
def _scan(p, a, b, by_x, x, y, dx_lo, dx_hi, dy_lo, dy_hi, out, n_out):
    """The contenders of the ego at x-position ``p`` of its frame's x-sorted rows ``by_x[a:b]``.

    Writes their row indices to ``out[n_out:]`` (when ``out`` has room) and returns the new
    count. Walks left then right from ``p`` and stops at the first row past the band (NaN x
    sort last and stop the walk, so neither a NaN ego nor a NaN contender makes a pair).
    """
    i = by_x[p]
    xi, yi = x[i], y[i]
    q = p - 1
    while q >= a:
        j = by_x[q]
        d = x[j] - xi
        if not d >= dx_lo:
            break
        e = y[j] - yi
        if d <= dx_hi and e >= dy_lo and e <= dy_hi:
            if n_out < out.shape[0]:
                out[n_out] = j
            n_out += 1
        q -= 1
    q = p + 1
    while q < b:
        j = by_x[q]
        d = x[j] - xi
        if not d <= dx_hi:
            break
        e = y[j] - yi
        if d >= dx_lo and e >= dy_lo and e <= dy_hi:
            if n_out < out.shape[0]:
                out[n_out] = j
            n_out += 1
        q += 1
    return n_out


@numba.njit(parallel=True, cache=True, nogil=True)
def _sort_frames_by_x(starts, x):
    """(by_x, pos): the rows of each frame ``starts[g]:starts[g + 1]`` sorted by x (stable, NaN
    last), and the inverse permutation (row -> its position in ``by_x``)."""
    n = x.shape[0]
    by_x = np.empty(n, np.int64)
    pos = np.empty(n, np.int64)
    for g in numba.prange(starts.shape[0] - 1):
        a, b = starts[g], starts[g + 1]
        order = np.argsort(x[a:b], kind="mergesort")
        for k in range(b - a):
            by_x[a + k] = a + order[k]
            pos[a + order[k]] = a + k
    return by_x, pos


@numba.njit(parallel=True, cache=True, nogil=True)
def _band_counts(group, starts, by_x, pos, x, y, dx_lo, dx_hi, dy_lo, dy_hi):
    """(N,) int64: the number of in-window contenders of every row."""
    n = x.shape[0]
    counts = np.empty(n, np.int64)
    none = np.empty(0, np.int64)
    for i in numba.prange(n):
        g = group[i]
        counts[i] = _scan(pos[i], starts[g], starts[g + 1], by_x, x, y, dx_lo, dx_hi, dy_lo, dy_hi, none, 0)
    return counts


@numba.njit(parallel=True, cache=True, nogil=True)
def _band_fill(r0, r1, offsets, group, starts, by_x, pos, x, y, heading, speed, dx_lo, dx_hi, dy_lo, dy_hi):
    """The pairs of ego rows ``[r0, r1)``: (ego rows, contender rows, floats (8, M)) in key order.

    ``offsets[i]`` is the first output slot of row ``i`` (cumulative counts). Each ego's
    contenders are sorted by row index, which is agent-id order within a frame. ``floats``
    rows follow :data:`FLOAT_ROWS`.
    """
    base = offsets[r0]
    m = offsets[r1] - base
    ego = np.empty(m, np.int64)
    other = np.empty(m, np.int64)
    floats = np.empty((8, m), np.float64)
    for i in numba.prange(r0, r1):
        lo = offsets[i] - base
        hi = offsets[i + 1] - base
        g = group[i]
        _scan(pos[i], starts[g], starts[g + 1], by_x, x, y, dx_lo, dx_hi, dy_lo, dy_hi, other[lo:hi], 0)
        for k in range(lo + 1, hi):  # insertion sort: a handful of contenders per ego
            v = other[k]
            q = k - 1
            while q >= lo and other[q] > v:
                other[q + 1] = other[q]
                q -= 1
            other[q + 1] = v
        for k in range(lo, hi):
            j = other[k]
            ego[k] = i
            floats[0, k] = x[j] - x[i]
            floats[1, k] = y[j] - y[i]
            floats[2, k] = heading[i]
            floats[3, k] = speed[i]
            floats[4, k] = heading[j]
            floats[5, k] = speed[j]
            floats[6, k] = x[i]
            floats[7, k] = y[i]
    return ego, other, floats


class PairBlock:
    """One chunk of pairs as arrays: ``ego`` / ``other`` (row indices into the frame's rows sorted
    by log, frame, agent), ``floats`` (8, M) float64 with rows :data:`FLOAT_ROWS` (``floats[:6]``
    is the joint state, one row per coordinate), and :meth:`frame` to build the pair frame."""

    def __init__(self, rows: _Rows, ego: np.ndarray, other: np.ndarray, floats: np.ndarray):
        self._rows, self.ego, self.other, self.floats = rows, ego, other, floats

    def __len__(self) -> int:
        return int(self.ego.shape[0])

    @property
    def states(self) -> np.ndarray:
        """(6, M) float64: dx, dy, theta_a, v_a, theta_b, v_b (a view of :attr:`floats`)."""
        return self.floats[:6]

    def frame(self) -> pl.DataFrame:
        """The pair frame of this chunk (columns :data:`PAIR_COLUMNS`, sorted by key)."""
        rows, ego, other = self._rows, self.ego, self.other
        first, last = np.searchsorted(rows.log_starts, [ego[0], ego[-1]], side="right") - 1
        if first == last:  # one log (the scorer's chunks): no string gather
            log_id = pl.repeat(rows.log_names[first], len(ego), eager=True, dtype=pl.String)
        else:
            log_id = rows.log_id.gather(ego)
        ego_lane, other_lane = rows.lane.gather(ego), rows.lane.gather(other)
        floats = dict(zip(FLOAT_ROWS, self.floats, strict=True))
        columns = {
            "log_id": log_id,
            "frame": rows.frame[ego],
            "t": rows.t[ego],
            "ego_id": rows.agent[ego],
            "other_id": rows.agent[other],
            **{k: floats[k] for k in ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")},
            "ego_lane": ego_lane,
            "other_lane": other_lane,
            "lane_relation": rows.relation(ego, other),
            "x_a": floats["x_a"],
            "y_a": floats["y_a"],
        }
        return pl.DataFrame(columns).select(PAIR_COLUMNS)


class _Rows(NamedTuple):
    """The agent rows of :func:`pair_blocks` (sorted by log, frame, agent) that pair columns gather from."""

    log_id: pl.Series
    lane: pl.Series
    frame: np.ndarray
    t: np.ndarray
    agent: np.ndarray
    log_starts: np.ndarray  # first row of each log
    log_names: list[str]
    relation: Any  # (ego rows, contender rows) -> lane_relation


# -- lane relation ------------------------------------------------------------------------------
_RELATIONS = ("same", "adjacent", "other")


def _adjacent_matrix(pairs) -> tuple[int, np.ndarray]:
    """``(lowest lane, M)`` with ``M[a - lowest, b - lowest]`` true for the adjacent ordered pairs."""
    lanes = sorted({lane for pair in pairs for lane in pair})
    if not lanes:
        return 0, np.zeros((0, 0), bool)
    low = lanes[0]
    m = np.zeros((lanes[-1] - low + 1,) * 2, bool)
    for a, b in pairs:
        m[a - low, b - low] = True
    return low, m


_NO_MATRIX = np.zeros((0, 0), np.bool_)


@numba.njit(parallel=True, cache=True, nogil=True)
def _relation_codes(ego, other, lane, lane_ok, low, adjacent, out):
    """Lane relation codes of pairs: -1 null, 0 same, 1 adjacent, 2 other. ``adjacent[a - low, b - low]``
    says which ordered lane pairs are adjacent; an empty matrix means "ids differ by one"."""
    size = adjacent.shape[0]
    for k in numba.prange(ego.shape[0]):
        i, j = ego[k], other[k]
        if not (lane_ok[i] and lane_ok[j]):
            out[k] = -1
            continue
        a, b = lane[i], lane[j]
        if a == b:
            out[k] = 0
        elif size == 0:
            out[k] = 1 if abs(a - b) == 1 else 2
        else:
            ia, ib = a - low, b - low
            out[k] = 1 if (0 <= ia < size and 0 <= ib < size and adjacent[ia, ib]) else 2


def _relation_fn(adjacency: Mapping[str, str | None] | str | None, lanes: pl.Series, log_starts: np.ndarray,
                 log_names: list[str]):
    """``(ego rows, contender rows) -> lane_relation`` (String, null where a lane is).

    ``adjacency`` None: lanes are adjacent when their ids differ by one. A site name (all logs)
    or ``{log_id: site}``: the site's lane layout (:func:`loganalytics.io.sites.adjacent_pairs`);
    a log the mapping does not name gets the generic rule for lane ids 0-99. ``log_starts`` /
    ``log_names``: the first row and the id of each log in the sorted rows, ``lanes`` their lanes.
    """
    lane = lanes.fill_null(0).cast(pl.Int64).to_numpy()
    lane_ok = lanes.is_not_null().to_numpy()
    matrices = None
    if adjacency is not None:
        from loganalytics.io.sites import adjacent_pairs

        def site_of(lid):
            return adjacency.get(lid) if isinstance(adjacency, Mapping) else adjacency

        matrices = [_adjacent_matrix(adjacent_pairs(site_of(lid)) if site_of(lid)
                                     else adjacent_pairs(None, range(0, 100)))
                    for lid in log_names]

    def relation(ego: np.ndarray, other: np.ndarray) -> pl.Series:
        import pyarrow as pa

        code = np.empty(len(ego), np.int8)
        if matrices is None:
            _relation_codes(ego, other, lane, lane_ok, 0, _NO_MATRIX, code)
        else:  # ego rows increase and rows are sorted by log, so each log's pairs are one slice
            cuts = np.append(np.searchsorted(ego, log_starts), len(ego))
            for (low, m), p0, p1 in zip(matrices, cuts[:-1], cuts[1:], strict=True):
                _relation_codes(ego[p0:p1], other[p0:p1], lane, lane_ok, low, m, code[p0:p1])
        arrow = pa.DictionaryArray.from_arrays(pa.array(code, mask=code < 0), pa.array(_RELATIONS))
        return pl.from_arrow(arrow).cast(pl.String).alias("lane_relation")

    return relation


# -- public API --------------------------------------------------------------------------------
def pair_blocks(frame: pl.DataFrame, window: Any = None, *, adjacency: Mapping[str, str | None] | str | None = None,
                chunk_pairs: int = CHUNK_PAIRS) -> Iterator[PairBlock]:
    """The pairs of ``frame`` as :class:`PairBlock` chunks in key order (see :func:`iter_pairs`)."""
    (dx_lo, dx_hi), (dy_lo, dy_hi) = as_window(window)
    if chunk_pairs < 1:
        raise ValueError(f"chunk_pairs must be >= 1, got {chunk_pairs}")
    f = frame.select(INPUT_COLUMNS).sort("log_id", "frame", "agent_id")
    n = f.height
    if n == 0:
        return
    new_log = f.select((pl.col("log_id") != pl.col("log_id").shift(1)).fill_null(True)).to_series().to_numpy()
    new_group = new_log | np.concatenate([[True], np.diff(f["frame"].to_numpy()) != 0])
    group = np.cumsum(new_group) - 1
    starts = np.append(np.flatnonzero(new_group), n).astype(np.int64)
    log_starts = np.flatnonzero(new_log)
    log_names = [str(v) for v in f["log_id"].gather(log_starts).to_list()]
    x = np.ascontiguousarray(f["x"].cast(pl.Float64).to_numpy(), dtype=np.float64)
    y = np.ascontiguousarray(f["y"].cast(pl.Float64).to_numpy(), dtype=np.float64)
    heading = np.ascontiguousarray(f["heading"].cast(pl.Float64).to_numpy(), dtype=np.float64)
    speed = np.ascontiguousarray(f["speed"].cast(pl.Float64).to_numpy(), dtype=np.float64)
    by_x, pos = _sort_frames_by_x(starts, x)
    win = (float(dx_lo), float(dx_hi), float(dy_lo), float(dy_hi))
    counts = _band_counts(group, starts, by_x, pos, x, y, *win)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = _Rows(f["log_id"], f["lane"], f["frame"].to_numpy(), f["t"].to_numpy(), f["agent_id"].to_numpy(),
                 log_starts, log_names, _relation_fn(adjacency, f["lane"], log_starts, log_names))
    for r0, r1 in _chunk_bounds(offsets, starts, chunk_pairs):
        if offsets[r1] == offsets[r0]:
            continue
        ego, other, floats = _band_fill(r0, r1, offsets, group, starts, by_x, pos, x, y, heading, speed, *win)
        yield PairBlock(rows, ego, other, floats)


def _chunk_bounds(offsets: np.ndarray, starts: np.ndarray, chunk_pairs: int) -> list[tuple[int, int]]:
    """Row ranges ``[r0, r1)`` of at most about ``chunk_pairs`` pairs: whole frames while they fit,
    a frame with more pairs than that cut at the first ego row past the budget."""
    bounds = [0]
    for s in starts[1:-1]:  # one entry per frame; cheap compared with the pairs themselves
        if offsets[s] - offsets[bounds[-1]] > chunk_pairs:
            bounds.append(int(s))
    bounds.append(int(starts[-1]))
    refined = [bounds[0]]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        while offsets[b] - offsets[a] > chunk_pairs and b - a > 1:
            cut = int(np.searchsorted(offsets, offsets[a] + chunk_pairs, side="right")) - 1
            cut = min(max(cut, a + 1), b)
            refined.append(cut)
            a = cut
        refined.append(b)
    refined = sorted(set(refined))
    return list(zip(refined[:-1], refined[1:], strict=True))


def iter_pairs(frame: pl.DataFrame, window: Any = None, *, adjacency: Mapping[str, str | None] | str | None = None,
               chunk_pairs: int = CHUNK_PAIRS) -> Iterator[pl.DataFrame]:
    """Yield the pair frame in chunks (each sorted by log_id, frame, ego_id, other_id; chunks in
    key order). ``adjacency``: None (lanes adjacent when ids differ by one), an NGSIM site name
    for all logs, or a mapping log_id -> site (see :mod:`loganalytics.io.sites`)."""
    for block in pair_blocks(frame, window, adjacency=adjacency, chunk_pairs=chunk_pairs):
        yield block.frame()


def extract_pairs(frame: pl.DataFrame, window: Any = None, *, adjacency: Mapping[str, str | None] | str | None = None,
                  chunk_pairs: int = CHUNK_PAIRS) -> pl.DataFrame:
    """All in-window ordered pairs of ``frame`` (see the module docstring), sorted by
    (log_id, frame, ego_id, other_id). ``window``: None (the shipped tables' dx/dy extent),
    ``((dx_lo, dx_hi), (dy_lo, dy_hi))`` in metres (inclusive), a ``{"dx": .., "dy": ..}``
    mapping, or a ValueTable."""
    chunks = list(iter_pairs(frame, window, adjacency=adjacency, chunk_pairs=chunk_pairs))
    return pl.concat(chunks) if chunks else empty_pairs()


def empty_pairs() -> pl.DataFrame:
    schema = {"log_id": pl.String, "frame": pl.Int64, "t": pl.Float64, "ego_id": pl.Int64, "other_id": pl.Int64,
              **{c: pl.Float64 for c in ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")},
              "ego_lane": pl.Int64, "other_lane": pl.Int64, "lane_relation": pl.String, "x_a": pl.Float64,
              "y_a": pl.Float64}
    return pl.DataFrame(schema=schema)
