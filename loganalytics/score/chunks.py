"""Chunk planning: a log's agent frame cut into windows of whole frames, scored independently.

Pairs live within one frame, so a log is scored in chunks of consecutive frames (no overlap):
:func:`plan_chunks` cuts an agent frame sorted by :func:`order_for_chunks` into :class:`Chunk`
windows, bounded in frames, in candidate pairs ``n (n - 1)`` and in :func:`frame_pair_bounds`
(an upper bound on each frame's in-window pairs from its vehicles' x positions alone, computed
before the pair join). A frame whose bound exceeds ``max_pairs`` is a *dense frame*: the scorer
cuts its egos into parts of at most ``max_pairs`` pairs (:func:`loganalytics.score.run.score_parts`),
so memory is bounded by ``max_pairs`` pair states per part whatever the input.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import polars as pl

DEFAULT_CHUNK_FRAMES = 600
# Upper bound on candidate ordered pairs sum_f n_f (n_f - 1) per chunk before the pair window
# is applied; a chunk also ends after ``chunk_frames`` frames.
DEFAULT_MAX_CANDIDATES = 4_000_000
# Pair states scored (and held, encoded, written) at once: a chunk's parts hold at most this many
# (whole egos; one ego's contenders are never cut): with the writer's 4 parts in flight, about 0.3 GiB
# above the process's own 0.3 GiB for 3,000 vehicles at one spot (tests/test_reliability_memory.py).
DEFAULT_MAX_PAIRS = 500_000


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A window of whole frames of one log: rows ``[offset, offset + length)`` of the ordered frame."""

    log_id: str
    first_frame: int
    last_frame: int
    offset: int
    length: int
    candidates: int  # sum over its frames of n_f (n_f - 1): ordered pairs before the window
    pair_bound: int = 0  # sum over its frames of frame_pair_bounds: at least its in-window pairs


def order_for_chunks(frame: pl.DataFrame) -> pl.DataFrame:
    """The agent frame sorted by ``log_id, frame, agent_id``: the order :func:`plan_chunks` slices."""
    return frame.sort(["log_id", "frame", "agent_id"])


@numba.njit(parallel=True, cache=True, nogil=True)
def _band_bounds(starts, x, dx_lo, dx_hi):
    """Per frame ``starts[g]:starts[g + 1]``: the number of ordered pairs (i, j), i != j, both x finite,
    with ``dx_lo <= x[j] - x[i] <= dx_hi``. The pair join's dx test, evaluated the same way, on sorted x
    with two pointers (the differences are monotone in j for fixed i and in i for fixed j)."""
    n_frames = starts.shape[0] - 1
    out = np.zeros(n_frames, np.int64)
    for g in numba.prange(n_frames):
        xs = np.sort(x[starts[g]:starts[g + 1]])  # NaN last
        m = 0
        while m < xs.shape[0] and not np.isnan(xs[m]):
            m += 1
        left = right = 0
        total = 0
        for i in range(m):
            while left < m and not xs[left] - xs[i] >= dx_lo:
                left += 1
            if right < left:
                right = left
            while right < m and xs[right] - xs[i] <= dx_hi:
                right += 1
            total += right - left - (1 if left <= i < right else 0)
        out[g] = total
    return out


def frame_pair_bounds(ordered: pl.DataFrame, window) -> np.ndarray:
    """(frames,) int64 per ``(log_id, frame)`` of a frame sorted by :func:`order_for_chunks`, in order:
    how many ordered pairs lie in ``window``'s dx band, an upper bound on the in-window pairs
    (the dy test can only remove pairs). O(n log n) per frame, without forming any pair.
    ``window`` None: ``n (n - 1)``, the bound for any window.
    """
    if ordered.height == 0:
        return np.zeros(0, np.int64)
    new = (pl.col("log_id") != pl.col("log_id").shift(1)) | (pl.col("frame") != pl.col("frame").shift(1))
    starts = np.append(np.flatnonzero(ordered.select(new.fill_null(True)).to_series().to_numpy()),
                       ordered.height).astype(np.int64)
    if window is None:
        n = np.diff(starts)
        return n * (n - 1)
    from loganalytics.pairs import as_window

    (dx_lo, dx_hi), _ = as_window(window)
    x = np.ascontiguousarray(ordered.get_column("x").cast(pl.Float64).to_numpy(), dtype=np.float64)
    return _band_bounds(starts, x, float(dx_lo), float(dx_hi))


def plan_chunks(ordered: pl.DataFrame, chunk_frames: int = DEFAULT_CHUNK_FRAMES,
                max_candidates: int = DEFAULT_MAX_CANDIDATES, *, window=None,
                max_pairs: int = DEFAULT_MAX_PAIRS, bounds: np.ndarray | None = None) -> list[Chunk]:
    """Cut a frame sorted by :func:`order_for_chunks` into windows of whole frames.

    A chunk holds at most ``chunk_frames`` frames of one log and, beyond its first frame, fewer
    than ``max_candidates`` candidate ordered pairs and a :func:`frame_pair_bounds` sum
    (``window``'s) below ``max_pairs``, so a frame with thousands of vehicles gets a chunk of its
    own. The plan depends only on the data and the window. ``bounds``: ``frame_pair_bounds(ordered,
    window)`` when already computed.
    """
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
    if ordered.height == 0:
        return []
    bounds = frame_pair_bounds(ordered, window) if bounds is None else bounds
    per_frame = (
        ordered.lazy()
        .group_by(["log_id", "frame"], maintain_order=True)
        .agg(pl.len().alias("n"))
        .with_columns(pl.Series("bound", bounds, dtype=pl.Int64))
        .with_columns(
            (pl.col("n") * (pl.col("n") - 1)).alias("cand"),
            pl.int_range(pl.len()).over("log_id").alias("rank"),
        )
        .with_columns(
            (pl.col("rank") // chunk_frames).alias("by_frames"),
            (pl.col("cand").cum_sum().over("log_id") // max(1, max_candidates)).alias("by_candidates"),
            (pl.col("bound").cum_sum().over("log_id") // max(1, max_pairs)).alias("by_pairs"),
        )
        .with_columns(
            (
                (pl.col("log_id") != pl.col("log_id").shift(1))
                | (pl.col("by_frames") != pl.col("by_frames").shift(1))
                | (pl.col("by_candidates") != pl.col("by_candidates").shift(1))
                | (pl.col("by_pairs") != pl.col("by_pairs").shift(1))
            ).fill_null(True).cum_sum().alias("chunk")
        )
        .collect()
    )
    groups = (
        per_frame.group_by("chunk", maintain_order=True)
        .agg(
            pl.col("log_id").first(),
            pl.col("frame").first().alias("first_frame"),
            pl.col("frame").last().alias("last_frame"),
            pl.col("n").sum().alias("length"),
            pl.col("cand").sum().alias("candidates"),
            pl.col("bound").sum().alias("pair_bound"),
        )
        .with_columns((pl.col("length").cum_sum() - pl.col("length")).alias("offset"))
    )
    return [
        Chunk(str(r["log_id"]), int(r["first_frame"]), int(r["last_frame"]), int(r["offset"]),
              int(r["length"]), int(r["candidates"]), int(r["pair_bound"]))
        for r in groups.iter_rows(named=True)
    ]


def dense_frames(ordered: pl.DataFrame, bounds: np.ndarray, max_pairs: int = DEFAULT_MAX_PAIRS,
                 limit: int = 10) -> dict[str, object]:
    """The frames whose pair bound (``bounds``, :func:`frame_pair_bounds`) alone exceeds ``max_pairs``,
    whose egos are scored in several parts: ``{"count", "max_pairs", "examples": [{"log_id", "frame",
    "pair_bound"}, ...]}`` with at most ``limit`` examples, the densest first (ties by log and frame)."""
    if ordered.height == 0:
        return {"count": 0, "max_pairs": int(max_pairs), "examples": []}
    per_frame = (ordered.group_by(["log_id", "frame"], maintain_order=True).agg()
                 .with_columns(pl.Series("pair_bound", bounds, dtype=pl.Int64))
                 .filter(pl.col("pair_bound") > max_pairs))
    top = per_frame.sort(["pair_bound", "log_id", "frame"], descending=[True, False, False]).head(limit)
    return {"count": per_frame.height, "max_pairs": int(max_pairs),
            "examples": [{"log_id": str(r["log_id"]), "frame": int(r["frame"]), "pair_bound": int(r["pair_bound"])}
                         for r in top.iter_rows(named=True)]}


def chunk_rows(ordered: pl.DataFrame, chunk: Chunk) -> pl.DataFrame:
    """The agent rows of ``chunk`` (a zero-copy slice of the ordered frame)."""
    return ordered.slice(chunk.offset, chunk.length)
