"""Rerun timelines of a scored log (rerun-sdk 0.41, columnar ``send_columns``).

Layout of a recording (timelines ``frame``, a sequence, and ``time``, a duration in s from the
log's first frame):

- ``world/vehicles``      Boxes2D per frame: vehicle centres and length x width, red when the
                          vehicle is in an unsafe pair under the chosen concept, labelled by id;
- ``world/unsafe_pairs``  LineStrips2D from ego to contender for each unsafe pair;
- ``scores/<c>/min_value`` and ``scores/<c>/n_unsafe``  Scalars per frame for every concept ``c``;
- ``events/unsafe``       one TextLog (level WARN) per unsafe onset under the chosen concept;
- ``about``               a static TextDocument: sources, concept, decimation.

The 2-D view's y axis points down, so positions are logged as ``(x, -y)``: travel runs to the
right and the driver's left is up. Bulk data goes out in chunks of frames, so memory stays
bounded; a world view above ``max_world_rows`` boxes keeps every k-th frame (scores and events
are never decimated).
"""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import polars as pl

from loganalytics.score import unsafe_column, value_column

DEFAULT_MAX_WORLD_ROWS = 3_000_000
FRAMES_PER_SEND = 2_000
NOMINAL_SIZE = (4.5, 1.8)  # m, used for boxes when only the pair frame's ego positions are known
SAFE_RGBA = (90, 140, 200, 255)
UNSAFE_RGBA = (220, 40, 40, 255)


UNSAFE_COLUMNS = ("log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "x_a", "y_a", "value")


def unsafe_rows(scored: pl.DataFrame | pl.LazyFrame, concept: str) -> pl.DataFrame:
    """The rows unsafe under ``concept`` (``UNSAFE_COLUMNS``, ``value`` = its V), in key order."""
    names = scored.lazy().collect_schema().names()
    cols = [c for c in UNSAFE_COLUMNS[:-1] if c in names]
    return (scored.lazy().filter(pl.col(unsafe_column(concept)).fill_null(False))
            .select(*cols, pl.col(value_column(concept)).alias("value")).collect())


def onsets_from(unsafe: pl.DataFrame, frames: pl.DataFrame) -> pl.DataFrame:
    """Onsets among ``unsafe`` rows given every scored ``(log_id, frame)`` (the frames present in each log)."""
    order = (frames.lazy().select("log_id", "frame").unique().sort("log_id", "frame")
             .with_columns(pl.col("frame").shift(1).over("log_id").alias("prev_frame")))
    previous = unsafe.lazy().select("log_id", pl.col("frame").alias("prev_frame"), "ego_id", "other_id")
    return (unsafe.lazy().join(order, on=["log_id", "frame"], how="left")
            .join(previous, on=["log_id", "prev_frame", "ego_id", "other_id"], how="anti")
            .select("log_id", "frame", "t", "ego_id", "other_id", "value")
            .sort("log_id", "frame", "ego_id", "other_id").collect())


def unsafe_onsets(scored: pl.DataFrame | pl.LazyFrame, concept: str) -> pl.DataFrame:
    """Unsafe onsets: rows where pair ``(ego, other)`` is unsafe and was not unsafe (or absent) the frame before.

    "The frame before" is the previous frame index present in that log (frames need not be
    consecutive integers). Returns ``log_id, frame, t, ego_id, other_id, value`` sorted by key.
    """
    frames = scored.lazy().select("log_id", "frame").unique().collect()
    return onsets_from(unsafe_rows(scored, concept), frames)


def frame_series(scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str],
                 frames: pl.DataFrame | None = None) -> pl.DataFrame:
    """Per frame: ``frame, t, n_pairs`` and per concept ``min_value_<c>`` (null: no in-grid pair), ``n_unsafe_<c>``.

    ``frames`` (``frame, t``) lists every frame to report (frames without pairs get zero counts).
    """
    from loganalytics.score import suffix

    agg = scored.lazy().group_by("frame").agg(
        pl.col("t").first(), pl.len().alias("n_pairs"),
        *(pl.col(value_column(c)).min().alias(f"min_value_{suffix(c)}") for c in concepts),
        *(pl.col(unsafe_column(c)).sum().alias(f"n_unsafe_{suffix(c)}") for c in concepts))
    if frames is not None:
        agg = frames.lazy().select("frame", "t").unique("frame").join(agg.drop("t"), on="frame", how="left")
        agg = agg.with_columns(pl.col("n_pairs").fill_null(0),
                               *(pl.col(f"n_unsafe_{suffix(c)}").fill_null(0) for c in concepts))
    return agg.sort("frame").collect()


@dataclasses.dataclass(frozen=True)
class TimelineData:
    """What a timeline needs from a scored log, small compared with the scored rows.

    ``series``: :func:`frame_series` over the frames with pairs; ``unsafe``: :func:`unsafe_rows`
    under the chosen concept; ``egos``: ``frame, t, agent_id, x, y`` of every ego (pair-frame positions).
    """

    series: pl.DataFrame
    unsafe: pl.DataFrame
    egos: pl.DataFrame

    @classmethod
    def reduce(cls, scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str], concept: str) -> "TimelineData":
        egos = (scored.lazy().select("frame", "t", pl.col("ego_id").alias("agent_id"), pl.col("x_a").alias("x"),
                                     pl.col("y_a").alias("y")).unique(["frame", "agent_id"], keep="first").collect())
        return cls(frame_series(scored, concepts), unsafe_rows(scored, concept), egos)

    @classmethod
    def combine(cls, parts: Sequence["TimelineData"], concepts: Sequence[str]) -> "TimelineData":
        """Merge reductions of disjoint row sets (a frame may be split between parts)."""
        from loganalytics.score import suffix

        if len(parts) == 1:
            return parts[0]
        series = pl.concat([p.series for p in parts]).group_by("frame").agg(
            pl.col("t").first(), pl.col("n_pairs").sum(),
            *(pl.col(f"min_value_{suffix(c)}").min() for c in concepts),
            *(pl.col(f"n_unsafe_{suffix(c)}").sum() for c in concepts)).sort("frame")
        unsafe = pl.concat([p.unsafe for p in parts]).sort("log_id", "frame", "ego_id", "other_id")
        egos = pl.concat([p.egos for p in parts]).unique(["frame", "agent_id"], keep="first")
        return cls(series.select(parts[0].series.columns), unsafe, egos)

    def onsets(self, log_id: str) -> pl.DataFrame:
        frames = self.series.select(pl.lit(log_id).alias("log_id"), "frame")
        return onsets_from(self.unsafe, frames)


def _participants(unsafe: pl.DataFrame) -> pl.DataFrame:
    """``(frame, agent_id)`` of every vehicle that is ego or contender in an unsafe pair."""
    return pl.concat([unsafe.select("frame", pl.col("ego_id").alias("agent_id")),
                      unsafe.select("frame", pl.col("other_id").alias("agent_id"))]).unique().with_columns(
        pl.lit(True).alias("unsafe"))


def world_rows(data: TimelineData, agents: pl.DataFrame | None) -> pl.DataFrame:
    """Boxes to draw: ``frame, t, agent_id, x, y, length, width, unsafe`` sorted by frame, agent.

    From the log's agent rows when given, else from the pair frame's ego positions with the
    nominal size :data:`NOMINAL_SIZE`.
    """
    if agents is not None:
        base = agents.select("frame", "t", "agent_id", "x", "y", "length", "width")
    else:
        base = data.egos.with_columns(pl.lit(NOMINAL_SIZE[0]).alias("length"), pl.lit(NOMINAL_SIZE[1]).alias("width"))
    return (base.join(_participants(data.unsafe), on=["frame", "agent_id"], how="left")
            .with_columns(pl.col("unsafe").fill_null(False)).sort("frame", "agent_id"))


def decimation(n_rows: int, max_rows: int) -> int:
    """Keep every k-th frame so that about ``max_rows`` boxes remain (k = 1: no decimation)."""
    return max(1, math.ceil(n_rows / max(1, max_rows)))


def blueprint(concepts: Sequence[str], chosen: str, labels: Mapping[str, str]):
    """Road view left; per-concept score plots (chosen concept first) and the onset log right."""
    import rerun.blueprint as rrb

    order = [chosen] + [c for c in concepts if c != chosen]
    plots = [rrb.TimeSeriesView(origin=f"scores/{c}", name=f"{labels.get(c, c)}: min V, unsafe pairs") for c in order]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="world", name="road (x along travel, left up)"),
            rrb.Vertical(rrb.Tabs(*plots), rrb.TextLogView(origin="events", name="unsafe onsets"), row_shares=[3, 2]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _rgba(hex_color: str) -> tuple[int, int, int, int]:
    h = hex_color.lstrip("#")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16), 255) if len(h) == 6 else (128, 128, 128, 255)


def _times(frames: np.ndarray, t: np.ndarray):
    import rerun as rr

    return [rr.TimeColumn("frame", sequence=frames.astype(np.int64)), rr.TimeColumn("time", duration=t.astype(np.float64))]


def send_world(rec, world: pl.DataFrame, unsafe: pl.DataFrame, stride: int) -> int:
    """Send boxes and unsafe-pair links, a block of frames at a time; returns the number of frames drawn."""
    import rerun as rr

    frames = world.select("frame", "t").unique("frame", keep="first").sort("frame")
    if stride > 1:
        frames = frames.gather_every(stride)
    links = unsafe.select("frame", "x_a", "y_a", "dx", "dy").sort("frame")
    world = world.join(frames.select("frame"), on="frame", how="semi")
    links = links.join(frames.select("frame"), on="frame", how="semi")
    for start in range(0, frames.height, FRAMES_PER_SEND):
        block = frames.slice(start, FRAMES_PER_SEND)
        lo, hi = block["frame"][0], block["frame"][-1]
        boxes = world.filter(pl.col("frame").is_between(lo, hi))
        counts = block.join(boxes.group_by("frame").len(), on="frame", how="left")["len"].fill_null(0).to_numpy()
        centers = np.column_stack([boxes["x"].to_numpy(), -boxes["y"].to_numpy()])
        half = 0.5 * np.column_stack([boxes["length"].to_numpy(), boxes["width"].to_numpy()])
        colors = np.where(boxes["unsafe"].to_numpy()[:, None], UNSAFE_RGBA, SAFE_RGBA).astype(np.uint8)
        labels = boxes["agent_id"].cast(pl.String).to_list()
        index = _times(block["frame"].to_numpy(), block["t"].to_numpy())
        rr.send_columns("world/vehicles", indexes=index, recording=rec,
                        columns=rr.Boxes2D.columns(centers=centers, half_sizes=half, colors=colors,
                                                   labels=labels).partition(counts))
        seg = links.filter(pl.col("frame").is_between(lo, hi))
        seg_counts = block.join(seg.group_by("frame").len(), on="frame", how="left")["len"].fill_null(0).to_numpy()
        xa, ya = seg["x_a"].to_numpy(), -seg["y_a"].to_numpy()
        strips = np.stack([np.column_stack([xa, ya]), np.column_stack([xa + seg["dx"].to_numpy(),
                                                                        ya - seg["dy"].to_numpy()])], axis=1)
        rr.send_columns("world/unsafe_pairs", indexes=index, recording=rec,
                        columns=rr.LineStrips2D.columns(strips=strips.reshape(-1, 2, 2),
                                                        colors=np.tile(UNSAFE_RGBA, (len(strips), 1)).astype(np.uint8),
                                                        ).partition(seg_counts))
    return frames.height


def send_scores(rec, series: pl.DataFrame, concepts: Sequence[str], labels: Mapping[str, str],
                colors: Mapping[str, str]) -> None:
    """Per concept: static series styling, then ``min_value`` (frames with an in-grid pair) and ``n_unsafe``."""
    import rerun as rr

    from loganalytics.score import suffix

    for c in concepts:
        s = suffix(c)
        rgba = _rgba(colors.get(c, "#808080"))
        rec.log(f"scores/{c}/min_value", rr.SeriesLines(colors=[rgba], names=[f"{labels.get(c, c)} min V"]), static=True)
        rec.log(f"scores/{c}/n_unsafe", rr.SeriesPoints(colors=[rgba], names=[f"{labels.get(c, c)} unsafe pairs"],
                                                        marker_sizes=[1.5]), static=True)
        have = series.filter(pl.col(f"min_value_{s}").is_not_null())
        for start in range(0, max(have.height, 1), 1 << 16):
            part = have.slice(start, 1 << 16)
            if part.height:
                rr.send_columns(f"scores/{c}/min_value", indexes=_times(part["frame"].to_numpy(), part["t"].to_numpy()),
                                columns=rr.Scalars.columns(scalars=part[f"min_value_{s}"].cast(pl.Float64).to_numpy()),
                                recording=rec)
        for start in range(0, series.height, 1 << 16):
            part = series.slice(start, 1 << 16)
            rr.send_columns(f"scores/{c}/n_unsafe", indexes=_times(part["frame"].to_numpy(), part["t"].to_numpy()),
                            columns=rr.Scalars.columns(scalars=part[f"n_unsafe_{s}"].cast(pl.Float64).to_numpy()),
                            recording=rec)


def onset_texts(onsets: pl.DataFrame, label: str) -> list[str]:
    """One line per onset naming the concept, frame, ego and contender."""
    return [f"unsafe onset under {label} at frame {f} (t = {t:.1f} s): ego {e}, contender {o}, V = {v:.3f}"
            for f, t, e, o, v in onsets.select("frame", "t", "ego_id", "other_id", "value").iter_rows()]


def send_events(rec, onsets: pl.DataFrame, label: str) -> None:
    import rerun as rr

    for start in range(0, onsets.height, 1 << 16):
        part = onsets.slice(start, 1 << 16)
        rr.send_columns("events/unsafe", indexes=_times(part["frame"].to_numpy(), part["t"].to_numpy()), recording=rec,
                        columns=rr.TextLog.columns(text=onset_texts(part, label), level=["WARN"] * part.height))


def record(rec, data: TimelineData, meta: Mapping[str, Any], *, log_id: str, concept: str,
           agents: pl.DataFrame | None = None, max_world_rows: int = DEFAULT_MAX_WORLD_ROWS,
           labels: Mapping[str, str] | None = None, colors: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Log one scored log (its :class:`TimelineData`) into the recording stream ``rec``; returns counts."""
    import rerun as rr

    concepts = list(meta["concepts"])
    labels, colors = dict(labels or {}), dict(colors or {})
    if agents is not None:
        agents = agents.filter(pl.col("log_id") == log_id)
    world = world_rows(data, agents)
    stride = decimation(world.height, max_world_rows)
    all_frames = pl.concat([world.select("frame", "t"), data.series.select("frame", "t")]).unique("frame")
    series = all_frames.join(data.series.drop("t"), on="frame", how="left").with_columns(
        pl.col("n_pairs").fill_null(0), *(pl.col(c).fill_null(0) for c in data.series.columns if c.startswith("n_unsafe_"))
    ).select(data.series.columns).sort("frame")
    onsets = data.onsets(log_id)
    note = (f"# loganalytics timeline\n\nlog `{log_id}`, onsets and red vehicles under **{labels.get(concept, concept)}**."
            f"\n\nworld positions from {'the log' if agents is not None else 'the pair frame (ego centres, nominal 4.5 x 1.8 m boxes)'}"
            f"; {'every frame' if stride == 1 else f'every {stride}th frame (decimated to about {max_world_rows:,} boxes)'}"
            f" in the road view; scores and events on every frame.\n\nconcepts: {', '.join(concepts)}; "
            f"loganalytics {meta.get('tool_version')}.")
    rec.log("about", rr.TextDocument(note, media_type="text/markdown"), static=True)
    drawn = send_world(rec, world, data.unsafe, stride) if world.height else 0
    send_scores(rec, series, concepts, labels, colors)
    send_events(rec, onsets, labels.get(concept, concept))
    return {"log_id": log_id, "frames": series.height, "world_frames": drawn, "stride": stride,
            "boxes": world.height, "onsets": onsets.height}


def new_recording(log_id: str):
    """A recording stream with a deterministic id per log (so re-runs open as the same recording)."""
    import rerun as rr

    return rr.RecordingStream("loganalytics", recording_id=uuid.uuid5(uuid.NAMESPACE_URL, f"loganalytics/{log_id}"))


def _pick_log_id(path, available: Sequence[str], wanted: str | None, from_log: Sequence[str] | None, notify) -> str:
    from loganalytics.errors import InputError

    if not available:
        raise InputError(path, "the scored file has no pair states to show")
    if wanted is not None:
        if wanted not in available:
            raise InputError(path, f"has no log {wanted!r} (logs: {', '.join(available[:5])}"
                                   f"{', ...' if len(available) > 5 else ''})")
        return wanted
    candidates = [lid for lid in available if from_log is None or lid in from_log]
    if not candidates:
        raise InputError(path, f"none of the --log's log ids ({', '.join(from_log[:5])}) was scored in this file")
    if len(candidates) > 1 and notify:
        notify(f"note: {len(candidates)} logs; showing {candidates[0]!r} (choose one with --log-id)")
    return candidates[0]


def write_timeline(scored_path, *, log=None, log_id: str | None = None, concept: str = "wc-hj", format: str = "auto",
                   mode: str = "save", out=None, max_world_rows: int = DEFAULT_MAX_WORLD_ROWS, notify=None,
                   definition=None) -> dict[str, Any]:
    """Read a scored file (and optionally its log), build the recording, and save/spawn/serve it.

    ``mode="save"`` writes ``out`` atomically (temporary file, flushed, renamed).
    """
    from pathlib import Path

    import pyarrow.parquet as pq

    from loganalytics import score
    from loganalytics.atomic import atomic_path
    from loganalytics.errors import InputError
    from loganalytics.viz import dashboard

    scored_path = Path(scored_path)
    meta = score.read_scored_metadata(scored_path)
    if concept not in meta["concepts"]:
        raise InputError(scored_path, f"was not scored under {concept!r} (concepts: {', '.join(meta['concepts'])})")
    agents, from_log = None, None
    if log is not None:
        from loganalytics import io

        log = Path(log)
        if not log.exists():
            raise InputError(log, "no such file")
        imported = io.import_log(log, format=format)
        agents = imported.frame
        from_log = sorted(agents["log_id"].unique().to_list())
        known = {r.get("sha256") for r in meta.get("logs", [])}
        if notify and score.content_sha256(log) not in known:
            notify(f"note: {log.name} is not byte-identical to a log this file was scored from; positions come from it")
    log_ids = [lid for r in meta.get("logs", []) for lid in r.get("log_ids", [])]
    if not log_ids:
        log_ids = sorted(pq.read_table(scored_path, columns=["log_id"])["log_id"].unique().to_pylist())
    chosen = _pick_log_id(scored_path, sorted(log_ids), log_id, from_log, notify)
    cols = ["log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "x_a", "y_a"]
    cols += [c for k in meta["concepts"] for c in (score.value_column(k), score.unsafe_column(k))]
    parts = [TimelineData.reduce(group, meta["concepts"], concept)  # one row group in memory at a time
             for group in score.iter_scored_groups(scored_path, columns=cols, log_id=chosen)]
    data = (TimelineData.combine(parts, meta["concepts"]) if parts
            else TimelineData.reduce(score.read_scored(scored_path, columns=cols, filters=[("log_id", "=", chosen)])[0],
                                     meta["concepts"], concept))
    if definition is None:
        definition = dashboard.load_definition()
    styles = {c: dashboard.concept_style(definition, c, i) for i, c in enumerate(meta["concepts"])}
    labels = {c: s["label"] for c, s in styles.items()}
    colors = {c: s["color"] for c, s in styles.items()}
    bp = blueprint(meta["concepts"], concept, labels)
    rec = new_recording(chosen)
    kwargs = dict(log_id=chosen, concept=concept, agents=agents, max_world_rows=max_world_rows,
                  labels=labels, colors=colors)
    if mode == "save":
        with atomic_path(out) as tmp:
            rec.save(tmp, default_blueprint=bp)
            try:
                result = record(rec, data, meta, **kwargs)
                rec.flush()
            finally:
                rec.disconnect()
        return result
    if mode == "spawn":
        rec.spawn(default_blueprint=bp)
        result = record(rec, data, meta, **kwargs)
        rec.flush()
        return result
    if mode == "serve":
        import time

        import rerun as rr

        uri = rec.serve_grpc(default_blueprint=bp)
        result = record(rec, data, meta, **kwargs)
        rec.flush()
        rr.serve_web_viewer(connect_to=uri, open_browser=False)
        if notify:
            notify(f"serving {uri} (web viewer on http://localhost:9090); Ctrl-C to stop")
        while True:  # until Ctrl-C (the CLI turns it into exit status 130)
            time.sleep(3600)
    raise ValueError(f"unknown timeline mode {mode!r}")
