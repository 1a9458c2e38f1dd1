"""Ordered (ego, contender) pairs of an agent-state frame: the 6-D joint states of DESIGN.md §3.

For every frame of every log, every ordered pair of distinct agents (A = ego, B = contender)
whose relative position ``dx = x_B - x_A``, ``dy = y_B - y_A`` (road frame, metres) lies in the
window, with

    log_id, frame, t, ego_id, other_id, dx, dy, theta_a, v_a, theta_b, v_b,
    ego_lane, other_lane, lane_relation ("same" | "adjacent" | "other" | null), x_a, y_a

Algorithm (sort-based band join, memory bounded): rows are sorted by (log, frame, x) and
given a key ``group * stride + x`` so that the contenders of an ego are one contiguous run of
the sorted array, found by two ``searchsorted`` calls (the x band). The runs are expanded in
chunks of at most ``chunk_pairs`` candidate pairs (whole frames where possible), then filtered
exactly on the dx/dy window. No Python loop over rows or frames; peak memory is O(rows +
chunk_pairs) whatever the density of a frame. :func:`iter_pairs` yields the chunks (for
streaming scorers); :func:`extract_pairs` concatenates them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import polars as pl

DEFAULT_WINDOW = ((-20.0, 20.0), (-8.0, 8.0))
CHUNK_PAIRS = 4_000_000
PAIR_COLUMNS = ("log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "theta_a", "v_a", "theta_b", "v_b",
                "ego_lane", "other_lane", "lane_relation", "x_a", "y_a")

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


def _relation(adjacency: Mapping[str, str | None] | str | None, log_ids: list[str]) -> tuple[pl.Expr, pl.DataFrame | None]:
    base = (pl.when(pl.col("ego_lane").is_null() | pl.col("other_lane").is_null()).then(None)
            .when(pl.col("ego_lane") == pl.col("other_lane")).then(pl.lit("same")))
    if adjacency is None:
        expr = base.when((pl.col("ego_lane") - pl.col("other_lane")).abs() == 1).then(pl.lit("adjacent")).otherwise(pl.lit("other"))
        return expr, None
    from loganalytics.io.sites import adjacency_table

    table = pl.DataFrame(adjacency_table(adjacency, log_ids), schema={"log_id": pl.String, "ego_lane": pl.Int64, "other_lane": pl.Int64})
    table = table.with_columns(pl.lit(True).alias("_adj"))
    expr = base.when(pl.col("_adj").fill_null(False)).then(pl.lit("adjacent")).otherwise(pl.lit("other"))
    return expr, table


def iter_pairs(frame: pl.DataFrame, window: Any = None, *, adjacency: Mapping[str, str | None] | str | None = None,
               chunk_pairs: int = CHUNK_PAIRS) -> Iterator[pl.DataFrame]:
    """Yield the pair frame in chunks (each sorted by log_id, frame, ego_id, other_id; chunks in
    frame order). ``adjacency``: None (lanes adjacent when ids differ by one), an NGSIM site name
    for all logs, or a mapping log_id -> site (see :mod:`loganalytics.io.sites`)."""
    (dx_lo, dx_hi), (dy_lo, dy_hi) = as_window(window)
    f = frame.select("log_id", "agent_id", "frame", "t", "x", "y", "heading", "speed", "lane").sort("log_id", "frame", "x")
    n = f.height
    if n == 0:
        return
    group = f.select(pl.struct("log_id", "frame").rank("dense") - 1).to_series().to_numpy().astype(np.int64)
    x = f["x"].to_numpy().astype(np.float64)
    y = f["y"].to_numpy().astype(np.float64)
    x0 = float(x.min())
    stride = float(x.max() - x0) + (dx_hi - dx_lo) + 2.0
    key = group * stride + (x - x0)
    eps = 1e-6 * max(1.0, stride)
    lo = np.searchsorted(key, key + dx_lo - eps, side="left")
    hi = np.searchsorted(key, key + dx_hi + eps, side="right")
    counts = (hi - lo).astype(np.int64)
    expr, adj = _relation(adjacency, f["log_id"].unique().to_list())

    # chunk boundaries: whole frames while they fit, single frames split by ego rows if needed
    cum = np.concatenate([[0], np.cumsum(counts)])
    gstart = np.flatnonzero(np.concatenate([[True], group[1:] != group[:-1]]))
    bounds = [0]
    for s in gstart[1:]:  # one entry per frame; cheap compared with the pairs themselves
        if cum[s] - cum[bounds[-1]] > chunk_pairs:
            bounds.append(int(s))
    bounds.append(n)
    refined = [bounds[0]]
    for a, b in zip(bounds[:-1], bounds[1:]):
        while cum[b] - cum[a] > chunk_pairs and b - a > 1:
            cut = int(np.searchsorted(cum, cum[a] + chunk_pairs, side="right")) - 1
            cut = min(max(cut, a + 1), b)
            refined.append(cut)
            a = cut
        refined.append(b)
    refined = sorted(set(refined))

    agent = f["agent_id"].to_numpy()
    heading = f["heading"].to_numpy()
    speed = f["speed"].to_numpy()
    for a, b in zip(refined[:-1], refined[1:]):
        c = counts[a:b]
        total = int(c.sum())
        if total == 0:
            continue
        ego = np.repeat(np.arange(a, b), c)
        offsets = np.repeat(np.cumsum(c) - c, c)
        other = np.repeat(lo[a:b], c) + (np.arange(total) - offsets)
        dx = x[other] - x[ego]
        dy = y[other] - y[ego]
        keep = (other != ego) & (group[other] == group[ego]) & (dx >= dx_lo) & (dx <= dx_hi) & (dy >= dy_lo) & (dy <= dy_hi)
        ego, other, dx, dy = ego[keep], other[keep], dx[keep], dy[keep]
        if len(ego) == 0:
            continue
        ego_idx = pl.Series(ego)
        other_idx = pl.Series(other)
        out = pl.DataFrame({
            "log_id": f["log_id"].gather(ego_idx),
            "frame": f["frame"].gather(ego_idx),
            "t": f["t"].gather(ego_idx),
            "ego_id": agent[ego],
            "other_id": agent[other],
            "dx": dx, "dy": dy,
            "theta_a": heading[ego], "v_a": speed[ego], "theta_b": heading[other], "v_b": speed[other],
            "ego_lane": f["lane"].gather(ego_idx), "other_lane": f["lane"].gather(other_idx),
            "x_a": x[ego], "y_a": y[ego],
        })
        if adj is not None:
            out = out.join(adj, on=["log_id", "ego_lane", "other_lane"], how="left")
        out = out.with_columns(expr.alias("lane_relation")).select(PAIR_COLUMNS)
        yield out.sort("log_id", "frame", "ego_id", "other_id")


def extract_pairs(frame: pl.DataFrame, window: Any = None, *, adjacency: Mapping[str, str | None] | str | None = None,
                  chunk_pairs: int = CHUNK_PAIRS) -> pl.DataFrame:
    """All in-window ordered pairs of ``frame`` (see the module docstring), sorted by
    (log_id, frame, ego_id, other_id). ``window``: None (the shipped tables' dx/dy extent),
    ``((dx_lo, dx_hi), (dy_lo, dy_hi))`` in metres (inclusive), a ``{"dx": .., "dy": ..}``
    mapping, or a ValueTable."""
    chunks = list(iter_pairs(frame, window, adjacency=adjacency, chunk_pairs=chunk_pairs))
    if not chunks:
        return empty_pairs()
    out = pl.concat(chunks)
    if len(chunks) > 1:
        out = out.sort("log_id", "frame", "ego_id", "other_id")
    return out


def empty_pairs() -> pl.DataFrame:
    schema = {"log_id": pl.String, "frame": pl.Int64, "t": pl.Float64, "ego_id": pl.Int64, "other_id": pl.Int64,
              **{c: pl.Float64 for c in ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")},
              "ego_lane": pl.Int64, "other_lane": pl.Int64, "lane_relation": pl.String, "x_a": pl.Float64, "y_a": pl.Float64}
    return pl.DataFrame(schema=schema)
