"""Chunk planning: a log's agent frame cut into windows of whole frames, scored independently.

Pairs live within one frame, so a log is scored in chunks of consecutive frames (no overlap):
:func:`plan_chunks` cuts an agent frame sorted by :func:`order_for_chunks` into :class:`Chunk`
windows, bounded in frames and in candidate pairs, so memory is bounded by one chunk's pairs.
"""

from __future__ import annotations

import dataclasses

import polars as pl

DEFAULT_CHUNK_FRAMES = 600
# Upper bound on candidate ordered pairs sum_f n_f (n_f - 1) per chunk before the pair window
# is applied; a chunk also ends after ``chunk_frames`` frames. One frame is never split.
DEFAULT_MAX_CANDIDATES = 4_000_000


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A window of whole frames of one log: rows ``[offset, offset + length)`` of the ordered frame."""

    log_id: str
    first_frame: int
    last_frame: int
    offset: int
    length: int
    candidates: int  # sum over its frames of n_f (n_f - 1): ordered pairs before the window


def order_for_chunks(frame: pl.DataFrame) -> pl.DataFrame:
    """The agent frame sorted by ``log_id, frame, agent_id``: the order :func:`plan_chunks` slices."""
    return frame.sort(["log_id", "frame", "agent_id"])


def plan_chunks(ordered: pl.DataFrame, chunk_frames: int = DEFAULT_CHUNK_FRAMES,
                max_candidates: int = DEFAULT_MAX_CANDIDATES) -> list[Chunk]:
    """Cut a frame sorted by :func:`order_for_chunks` into windows of whole frames.

    A chunk holds at most ``chunk_frames`` frames of one log and, beyond its first frame, fewer
    than ``max_candidates`` candidate ordered pairs, so a frame with thousands of vehicles gets
    a chunk of its own instead of blowing up memory. The plan depends only on the data.
    """
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
    if ordered.height == 0:
        return []
    per_frame = (
        ordered.lazy()
        .group_by(["log_id", "frame"], maintain_order=True)
        .agg(pl.len().alias("n"))
        .with_columns(
            pl.col("n").cum_sum().over("log_id").alias("end"),
            (pl.col("n") * (pl.col("n") - 1)).alias("cand"),
            pl.int_range(pl.len()).over("log_id").alias("rank"),
        )
        .with_columns(
            (pl.col("rank") // chunk_frames).alias("by_frames"),
            (pl.col("cand").cum_sum().over("log_id") // max(1, max_candidates)).alias("by_pairs"),
        )
        .with_columns(
            (
                (pl.col("log_id") != pl.col("log_id").shift(1))
                | (pl.col("by_frames") != pl.col("by_frames").shift(1))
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
        )
        .with_columns((pl.col("length").cum_sum() - pl.col("length")).alias("offset"))
    )
    return [
        Chunk(str(r["log_id"]), int(r["first_frame"]), int(r["last_frame"]), int(r["offset"]),
              int(r["length"]), int(r["candidates"]))
        for r in groups.iter_rows(named=True)
    ]


def chunk_rows(ordered: pl.DataFrame, chunk: Chunk) -> pl.DataFrame:
    """The agent rows of ``chunk`` (a zero-copy slice of the ordered frame)."""
    return ordered.slice(chunk.offset, chunk.length)
