"""Rerun timelines of a scored log (rerun-sdk 0.41): a road you can read, episode views, score series.

Layout of a recording (timelines ``frame``, a sequence, and ``time``, a duration in s from the
log's first frame):

- ``world/road/lane_lines``, ``world/road/edges``  static LineStrips2D from the lane layout
  (:mod:`loganalytics.viz.road`);
- ``world/vehicles``      Boxes2D per frame: every vehicle at its real length x width, coloured by
                          its current minimum V under the chosen concept over the pairs it is in
                          (one colour scale, :func:`value_rgba`, stated in ``legend``);
- ``world/labels``        Points2D labelled with the ids of the vehicles in an unsafe pair (only
                          those, so dense traffic stays legible);
- ``world/unsafe_pairs``  LineStrips2D from ego to contender for each unsafe pair;
- ``world/unsafe_region`` LineStrips2D: at each frame with an unsafe pair, the chosen concept's zero
                          level set on the dx-dy slice at the worst pair's headings and speeds,
                          drawn around its ego (the region where a contender would be unsafe);
- ``scores/min_value/<c>`` and ``scores/n_unsafe/<c>``  Scalars per frame for every concept, shown in
                          two plots (separate axes), one colour and line width per concept;
                          ``min_value`` is NaN (a break in the line) at frames without an in-grid pair;
- ``events/unsafe``       one TextLog (WARN) per unsafe episode under the chosen concept, at its
                          onset, carrying the episode id of :func:`loganalytics.events.events`;
- ``about``, ``legend``   static TextDocuments.

The default blueprint shows the whole road section on top, one tab per worst episode below
(view bounds framing the pair at the episode's minimum), and the score plots, the episode log
and the legend on the right. The 2-D view's y axis points down, so positions are logged as
``(x, -y)``: travel runs to the right and the driver's left is up.

Recordings are deterministic in content: the recording id is derived from the log id, every
chunk and row id from its position in the recording, the blueprint's view ids from their place
in the layout, and no wall-clock time or recording properties are written. rerun 0.41's file
encoder still writes two things of its own that vary between runs (a store-info message id and
the order of Arrow field metadata, which comes from a hash map), so two .rrd files of the same
inputs are equal chunk by chunk, not byte for byte (see docs/events.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import uuid
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from loganalytics.score import suffix, unsafe_column, value_column

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.score import ScoredFile

APPLICATION_ID = "loganalytics"
DEFAULT_MAX_WORLD_ROWS = 3_000_000
FRAMES_PER_SEND = 2_000
NOMINAL_SIZE = (4.5, 1.8)  # m, used for boxes when only the pair frame's ego positions are known
MAX_EPISODE_VIEWS = 6  # tabs of the worst episodes in the default blueprint
MAX_REGION_FRAMES = 20_000  # frames with an unsafe-region contour (the worst ones), to bound the recording
REGION_GRID = (121, 49)  # dx x dy samples of the table for each contour
EPISODE_VIEW_HALF_WIDTH = 22.0  # m of road shown either side of an episode's pair
DEFAULT_BIND = "127.0.0.1"

# one colour scale for V: piecewise linear between these stops (V, RGB); grey: no pair in the grid
VALUE_STOPS = (-1.0, 0.0, 0.5, 1.0, 3.0, 8.0)
VALUE_COLORS = ((128, 0, 38), (227, 26, 28), (253, 141, 60), (254, 217, 118), (158, 202, 225), (66, 146, 198))
NO_VALUE_RGBA = (175, 175, 175, 255)
PAIR_RGBA = (200, 0, 0, 255)
REGION_RGBA = (200, 0, 120, 255)
LANE_RGBA = (150, 150, 150, 255)
EDGE_RGBA = (60, 60, 60, 255)
SERIES_WIDTHS = (5.0, 3.5, 2.2, 1.2)  # in drawing order: widest at the bottom, so a series under another shows


def value_rgba(values) -> np.ndarray:
    """(N, 4) uint8 colours of V values on the scale of :data:`VALUE_STOPS` (clamped); NaN: grey."""
    v = np.asarray(values, dtype=np.float64)
    stops = np.asarray(VALUE_STOPS)
    colors = np.asarray(VALUE_COLORS, dtype=np.float64)
    rgb = np.column_stack([np.interp(np.nan_to_num(v), stops, colors[:, k]) for k in range(3)])
    out = np.concatenate([np.rint(rgb), np.full((v.size, 1), 255.0)], axis=1).astype(np.uint8)
    out[np.isnan(v)] = NO_VALUE_RGBA
    return out


def legend_markdown(label: str) -> str:
    """The colour scale and the marks of the road view, as markdown."""
    stops = ", ".join(f"{s:g}" for s in VALUE_STOPS)
    return (f"# How to read the road view\n\nVehicles are drawn at their real length and width. Their colour is "
            f"their **current minimum V under {label}** over the pairs they are in (V < 0 is unsafe): "
            f"dark red at V <= -1, **red at V = 0**, orange at 0.5, yellow at 1, light blue at 3, blue at V >= 8 "
            f"(linear between the stops {stops}); grey: no pair inside the table's grid.\n\n"
            "Red segments join the ego and contender of each unsafe pair; the magenta curve is the concept's "
            "unsafe region around the worst pair's ego (the zero level set of its value table on the dx-dy "
            "plane at the pair's current headings and speeds): a contender whose centre is inside it is unsafe. "
            "Grey lines are lane lines, dark lines the road edges.\n\nPlots: minimum V over all pairs and the "
            "number of unsafe pairs per frame, one colour per concept (wider lines first, so a concept that "
            "coincides with another stays visible).")


# -- reductions of the scored rows ----------------------------------------------------------------
UNSAFE_COLUMNS = ("log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "x_a", "y_a", "theta_a", "v_a",
                  "theta_b", "v_b", "value")


def unsafe_rows(scored: pl.DataFrame | pl.LazyFrame, concept: str) -> pl.DataFrame:
    """The rows unsafe under ``concept`` (those of :data:`UNSAFE_COLUMNS` present, ``value`` = its V), in key order."""
    names = scored.lazy().collect_schema().names()
    cols = [c for c in UNSAFE_COLUMNS[:-1] if c in names]
    return (scored.lazy().filter(pl.col(unsafe_column(concept)).fill_null(False))
            .select(*cols, pl.col(value_column(concept)).alias("value"))
            .sort("log_id", "frame", "ego_id", "other_id").collect())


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
    Each onset starts one episode of :func:`loganalytics.events.events`.
    """
    frames = scored.lazy().select("log_id", "frame").unique().collect()
    return onsets_from(unsafe_rows(scored, concept), frames)


def frame_series(scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str],
                 frames: pl.DataFrame | None = None) -> pl.DataFrame:
    """Per frame: ``frame, t, n_pairs`` and per concept ``min_value_<c>`` (null: no in-grid pair), ``n_unsafe_<c>``.

    ``frames`` (``frame, t``) lists every frame to report (frames without pairs get zero counts).
    """
    agg = scored.lazy().group_by("frame").agg(
        pl.col("t").first(), pl.len().alias("n_pairs"),
        *(pl.col(value_column(c)).min().alias(f"min_value_{suffix(c)}") for c in concepts),
        *(pl.col(unsafe_column(c)).sum().alias(f"n_unsafe_{suffix(c)}") for c in concepts))
    if frames is not None:
        agg = frames.lazy().select("frame", "t").unique("frame").join(agg.drop("t"), on="frame", how="left")
        agg = agg.with_columns(pl.col("n_pairs").fill_null(0),
                               *(pl.col(f"n_unsafe_{suffix(c)}").fill_null(0) for c in concepts))
    return agg.sort("frame").collect()


def vehicle_minimum(scored: pl.DataFrame | pl.LazyFrame, concept: str) -> pl.DataFrame:
    """``frame, agent_id, min_value``: each vehicle's lowest V under ``concept`` over the pairs it is in (either
    role)."""
    lazy = scored.lazy()
    v = pl.col(value_column(concept))
    roles = [lazy.group_by("frame", pl.col(k).alias("agent_id")).agg(v.min().alias("min_value"))
             for k in ("ego_id", "other_id")]
    return pl.concat(roles).group_by("frame", "agent_id").agg(pl.col("min_value").min()).collect()


@dataclasses.dataclass(frozen=True)
class TimelineData:
    """What a timeline needs from a scored log, small compared with the scored rows.

    ``series``: :func:`frame_series` over the frames with pairs; ``unsafe``: :func:`unsafe_rows`
    under the chosen concept; ``egos``: ``frame, t, agent_id, x, y`` of every ego (pair-frame
    positions); ``vehicles``: :func:`vehicle_minimum` under the chosen concept.
    """

    series: pl.DataFrame
    unsafe: pl.DataFrame
    egos: pl.DataFrame
    vehicles: pl.DataFrame

    @classmethod
    def reduce(cls, scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str], concept: str) -> TimelineData:
        egos = (scored.lazy().select("frame", "t", pl.col("ego_id").alias("agent_id"), pl.col("x_a").alias("x"),
                                     pl.col("y_a").alias("y")).unique(["frame", "agent_id"], keep="first").collect())
        return cls(frame_series(scored, concepts), unsafe_rows(scored, concept), egos, vehicle_minimum(scored, concept))

    @classmethod
    def combine(cls, parts: Sequence[TimelineData], concepts: Sequence[str]) -> TimelineData:
        """Merge reductions of disjoint row sets (a frame may be split between parts)."""
        if len(parts) == 1:
            return parts[0]
        series = pl.concat([p.series for p in parts]).group_by("frame").agg(
            pl.col("t").first(), pl.col("n_pairs").sum(),
            *(pl.col(f"min_value_{suffix(c)}").min() for c in concepts),
            *(pl.col(f"n_unsafe_{suffix(c)}").sum() for c in concepts)).sort("frame")
        unsafe = pl.concat([p.unsafe for p in parts]).sort("log_id", "frame", "ego_id", "other_id")
        egos = pl.concat([p.egos for p in parts]).unique(["frame", "agent_id"], keep="first")
        vehicles = pl.concat([p.vehicles for p in parts]).group_by("frame", "agent_id").agg(pl.col("min_value").min())
        return cls(series.select(parts[0].series.columns), unsafe, egos, vehicles)

    def frames(self, log_id: str) -> pl.DataFrame:
        return self.series.select(pl.lit(log_id).alias("log_id"), "frame")

    def onsets(self, log_id: str) -> pl.DataFrame:
        return onsets_from(self.unsafe, self.frames(log_id))

    def episodes(self, log_id: str, concept: str) -> pl.DataFrame:
        """:func:`loganalytics.events.events` of the chosen concept, from the unsafe rows and the log's frames."""
        from loganalytics.events import events

        s = suffix(concept)
        rows = self.unsafe.with_columns(pl.col("value").alias(f"value_{s}"), pl.lit(True).alias(f"unsafe_{s}"))
        return events(rows, [concept], frames=self.frames(log_id))


def world_rows(data: TimelineData, agents: pl.DataFrame | None) -> pl.DataFrame:
    """Boxes to draw: ``frame, t, agent_id, x, y, length, width, min_value, unsafe`` sorted by frame, agent.

    From the log's agent rows when given, else from the pair frame's ego positions with the
    nominal size :data:`NOMINAL_SIZE`. ``unsafe``: the vehicle is ego or contender of an unsafe pair.
    """
    if agents is not None:
        base = agents.select("frame", "t", "agent_id", "x", "y", "length", "width")
    else:
        base = data.egos.with_columns(pl.lit(NOMINAL_SIZE[0]).alias("length"), pl.lit(NOMINAL_SIZE[1]).alias("width"))
    participants = pl.concat([data.unsafe.select("frame", pl.col(k).alias("agent_id")) for k in ("ego_id", "other_id")])
    return (base.join(data.vehicles, on=["frame", "agent_id"], how="left")
            .join(participants.unique().with_columns(pl.lit(True).alias("unsafe")), on=["frame", "agent_id"],
                  how="left")
            .with_columns(pl.col("unsafe").fill_null(False)).sort("frame", "agent_id"))


def decimation(n_rows: int, max_rows: int) -> int:
    """Keep every k-th frame so that about ``max_rows`` boxes remain (k = 1: no decimation)."""
    return max(1, math.ceil(n_rows / max(1, max_rows)))


# -- the unsafe region ----------------------------------------------------------------------------
def region_segments(table, state: Sequence[float], grid: tuple[int, int] = REGION_GRID) -> np.ndarray:
    """(M, 2, 2) segments of ``table``'s zero level set on the dx-dy plane at ``state``'s headings and speeds
    (``state`` = (dx, dy, theta_a, v_a, theta_b, v_b); only the last four are used), in pair coordinates (m)."""
    from loganalytics.viz.contour import zero_segments

    nx, ny = grid
    dx = np.linspace(table.lo[0], table.hi[0], nx)
    dy = np.linspace(table.lo[1], table.hi[1], ny)
    DX, DY = np.meshgrid(dx, dy, indexing="ij")
    exact = table.concept in ("brake", "constant")  # scored by their closed forms: drawn by them, unclamped
    fixed = [float(state[k]) if exact else min(max(float(state[k]), table.lo[k]), table.hi[k]) for k in (2, 3, 4, 5)]
    states = np.column_stack([DX.ravel(), DY.ravel(), *(np.full(DX.size, v) for v in fixed)])
    if exact:
        from loganalytics.reach.closed_form import closed_form_value
        from loganalytics.score.kernel import table_spec

        values = closed_form_value(table.concept, states, table_spec(table)).reshape(DX.shape)
    else:
        values = np.asarray(table.value(states), dtype=np.float64).reshape(DX.shape)
    return zero_segments(values, dx, dy)


def worst_pairs(unsafe: pl.DataFrame, max_frames: int = MAX_REGION_FRAMES) -> pl.DataFrame:
    """Per frame with an unsafe pair, the pair with the lowest V (lowest ids on ties); at most the ``max_frames``
    frames whose worst V is lowest, in frame order."""
    worst = (unsafe.sort("frame", "value", "ego_id", "other_id").group_by("frame", maintain_order=True).first())
    if worst.height > max_frames:
        worst = worst.sort("value", "frame").head(max_frames).sort("frame")
    return worst


# -- deterministic chunks ---------------------------------------------------------------------------
_ID_BASE = 1 << 40  # chunk and row ids are TUIDs (time_ns, counter); a fixed epoch keeps them reproducible


def _tuid(high: int, low: int) -> bytes:
    return high.to_bytes(8, "big") + low.to_bytes(8, "big")


def identified(chunks: Sequence[Any]) -> list[Any]:
    """The chunks with ids set from their position: chunk k gets TUID (base + k, 0), its rows (base + k, row)."""
    import pyarrow as pa
    from rerun.chunk import Chunk

    out = []
    for k, chunk in enumerate(chunks):
        batch = chunk.to_record_batch()
        meta = dict(batch.schema.metadata or {})
        meta[b"rerun:id"] = b"chunk_" + _tuid(_ID_BASE + k, 0).hex().upper().encode()
        row_field = batch.schema.field(0)
        rows = pa.array([_tuid(_ID_BASE + k, i) for i in range(batch.num_rows)], type=row_field.type)
        batch = pa.RecordBatch.from_arrays([rows, *batch.columns[1:]], schema=batch.schema.with_metadata(meta))
        (chunk,) = Chunk.from_record_batch(batch)
        out.append(chunk)
    return out


def _times(frames: np.ndarray, t: np.ndarray):
    import rerun as rr

    return [rr.TimeColumn("frame", sequence=frames.astype(np.int64)),
            rr.TimeColumn("time", duration=t.astype(np.float64))]


def _counts(block: pl.DataFrame, rows: pl.DataFrame) -> np.ndarray:
    return block.join(rows.group_by("frame").len(), on="frame", how="left")["len"].fill_null(0).to_numpy()


def world_chunks(world: pl.DataFrame, unsafe: pl.DataFrame, stride: int, regions: pl.DataFrame | None) -> list:
    """Chunks of boxes, labels, unsafe-pair links and unsafe regions, a block of frames at a time."""
    import rerun as rr
    from rerun.chunk import Chunk

    frames = world.select("frame", "t").unique("frame", keep="first").sort("frame")
    if stride > 1:
        frames = frames.gather_every(stride)
    world = world.join(frames.select("frame"), on="frame", how="semi")
    links = unsafe.join(frames.select("frame"), on="frame", how="semi").sort("frame")
    out = []
    for start in range(0, frames.height, FRAMES_PER_SEND):
        block = frames.slice(start, FRAMES_PER_SEND)
        lo, hi = block["frame"][0], block["frame"][-1]
        index = _times(block["frame"].to_numpy(), block["t"].to_numpy())
        boxes = world.filter(pl.col("frame").is_between(lo, hi))
        centers = np.column_stack([boxes["x"].to_numpy(), -boxes["y"].to_numpy()])
        half = 0.5 * np.column_stack([boxes["length"].to_numpy(), boxes["width"].to_numpy()])
        colors = value_rgba(boxes["min_value"].cast(pl.Float64).to_numpy())
        out.append(Chunk.from_columns("world/vehicles", index, rr.Boxes2D.columns(
            centers=centers, half_sizes=half, colors=colors).partition(_counts(block, boxes))))
        named = boxes.filter(pl.col("unsafe"))
        out.append(Chunk.from_columns("world/labels", index, rr.Points2D.columns(
            positions=np.column_stack([named["x"].to_numpy(), -named["y"].to_numpy()]),
            labels=named["agent_id"].cast(pl.String).to_list(), radii=np.full(named.height, 0.2),
            colors=np.tile(PAIR_RGBA, (named.height, 1)).astype(np.uint8)).partition(_counts(block, named))))
        seg = links.filter(pl.col("frame").is_between(lo, hi))
        xa, ya = seg["x_a"].to_numpy(), -seg["y_a"].to_numpy()
        strips = np.stack([np.column_stack([xa, ya]),
                           np.column_stack([xa + seg["dx"].to_numpy(), ya - seg["dy"].to_numpy()])], axis=1)
        out.append(Chunk.from_columns("world/unsafe_pairs", index, rr.LineStrips2D.columns(
            strips=strips.reshape(-1, 2, 2), colors=np.tile(PAIR_RGBA, (len(strips), 1)).astype(np.uint8),
            radii=np.full(len(strips), 0.15)).partition(_counts(block, seg))))
        if regions is not None:
            reg = regions.filter(pl.col("frame").is_between(lo, hi))
            counts = block.join(reg.select("frame", "n"), on="frame", how="left")["n"].fill_null(0).to_numpy()
            pts = np.concatenate(reg["segments"].to_list()) if reg.height else np.zeros((0, 2, 2))
            out.append(Chunk.from_columns("world/unsafe_region", index, rr.LineStrips2D.columns(
                strips=pts, colors=np.tile(REGION_RGBA, (len(pts), 1)).astype(np.uint8),
                radii=np.full(len(pts), 0.12)).partition(counts)))
    return out


def region_frames(table, unsafe: pl.DataFrame, max_frames: int = MAX_REGION_FRAMES) -> pl.DataFrame:
    """``frame, n, segments``: the worst pair's unsafe region per frame in the viewer's world frame (x, -y)."""
    worst = worst_pairs(unsafe, max_frames)
    rows = []
    for r in worst.iter_rows(named=True):
        seg = region_segments(table, (0.0, 0.0, r["theta_a"], r["v_a"], r["theta_b"], r["v_b"]))
        world = np.stack([r["x_a"] + seg[..., 0], -(r["y_a"] + seg[..., 1])], axis=-1)
        rows.append((r["frame"], len(world), world))
    return pl.DataFrame({"frame": [f for f, _, _ in rows], "n": [n for _, n, _ in rows],
                         "segments": pl.Series([w for _, _, w in rows], dtype=pl.Object)},
                        schema_overrides={"frame": pl.Int64, "n": pl.Int64})


def road_chunks(layout) -> list:
    import rerun as rr
    from rerun.chunk import Chunk

    out = []
    for which, rgba, radius in (("lane_lines", LANE_RGBA, 0.08), ("edges", EDGE_RGBA, 0.15)):
        strips = layout.strips(which)
        out.append(Chunk.from_columns(f"world/road/{which}", [], rr.LineStrips2D.columns(  # one static row: all strips
            strips=strips, colors=np.tile(rgba, (len(strips), 1)).astype(np.uint8),
            radii=np.full(len(strips), radius)).partition([len(strips)])))
    return out


def score_chunks(series: pl.DataFrame, concepts: Sequence[str], labels: Mapping[str, str],
                 colors: Mapping[str, str]) -> list:
    """Per concept: static series styling, then ``min_value`` (NaN where no in-grid pair) and ``n_unsafe``."""
    import rerun as rr
    from rerun.chunk import Chunk

    out = []
    index = _times(series["frame"].to_numpy(), series["t"].to_numpy())
    drawn = sorted(concepts)  # the viewer draws a plot's series in entity-path order: the first widest, at the bottom
    for c in concepts:
        s = suffix(c)
        rgba = [_rgba(colors.get(c, "#808080"))]
        width = [SERIES_WIDTHS[min(drawn.index(c), len(SERIES_WIDTHS) - 1)]]
        for kind, what in (("min_value", "min V"), ("n_unsafe", "unsafe pairs")):
            out.append(Chunk.from_columns(f"scores/{kind}/{c}", [], rr.SeriesLines.columns(
                colors=rgba, names=[f"{labels.get(c, c)} {what}"], widths=width)))
        out.append(Chunk.from_columns(f"scores/min_value/{c}", index, rr.Scalars.columns(
            scalars=series[f"min_value_{s}"].cast(pl.Float64).fill_null(np.nan).to_numpy())))
        out.append(Chunk.from_columns(f"scores/n_unsafe/{c}", index, rr.Scalars.columns(
            scalars=series[f"n_unsafe_{s}"].cast(pl.Float64).to_numpy())))
    return out


def episode_texts(episodes: pl.DataFrame, label: str) -> list[str]:
    """One line per episode: its id, span, pair and minimum."""
    return [f"ego {r['ego_id']}, contender {r['other_id']}: {label} V < 0 for {r['t_start']:.1f}-{r['t_end']:.1f} s "
            f"(frames {r['frame_start']}-{r['frame_end']}), min {r['min_value']:.3f} at frame {r['frame_min']}; "
            f"episode {r['episode_id']}" for r in episodes.iter_rows(named=True)]


def onset_texts(onsets: pl.DataFrame, label: str) -> list[str]:
    """One line per onset naming the concept, frame, ego and contender."""
    return [f"unsafe onset under {label} at frame {f} (t = {t:.1f} s): ego {e}, contender {o}, V = {v:.3f}"
            for f, t, e, o, v in onsets.select("frame", "t", "ego_id", "other_id", "value").iter_rows()]


def event_chunks(episodes: pl.DataFrame, label: str) -> list:
    import rerun as rr
    from rerun.chunk import Chunk

    ordered = episodes.sort("frame_start", "ego_id", "other_id")
    if ordered.height == 0:
        return []
    return [Chunk.from_columns("events/unsafe",
                               _times(ordered["frame_start"].to_numpy(), ordered["t_start"].to_numpy()),
                               rr.TextLog.columns(text=episode_texts(ordered, label), level=["WARN"] * ordered.height))]


def _rgba(hex_color: str) -> tuple[int, int, int, int]:
    h = hex_color.lstrip("#")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16), 255) if len(h) == 6 else (128, 128, 128, 255)


# -- the blueprint ------------------------------------------------------------------------------------
def _bounds(x0: float, x1: float, y0: float, y1: float):
    import rerun.blueprint as rrb

    return rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])  # viewer frame: (x, -y)


def episode_views(episodes: pl.DataFrame, unsafe: pl.DataFrame, road, n: int = MAX_EPISODE_VIEWS) -> list:
    """One Spatial2DView per worst episode, its bounds framing the pair at the episode's minimum."""
    import rerun.blueprint as rrb

    if episodes.height == 0:
        return []
    at_min = episodes.head(n).join(unsafe.select("frame", "ego_id", "other_id", "x_a", "y_a", "dx", "dy"),
                                   left_on=["frame_min", "ego_id", "other_id"],
                                   right_on=["frame", "ego_id", "other_id"],
                                   how="left")
    views = []
    for k, r in enumerate(at_min.iter_rows(named=True)):
        cx, cy = r["x_a"] + 0.5 * r["dx"], r["y_a"] + 0.5 * r["dy"]
        y0, y1 = (road.edges[1] - 2.0, road.edges[0] + 2.0) if road is not None else (cy - 10.0, cy + 10.0)
        half_h = max(0.5 * (y1 - y0), 0.2 * EPISODE_VIEW_HALF_WIDTH)
        cy_view = 0.5 * (y0 + y1)
        views.append(rrb.Spatial2DView(
            origin="world", name=f"{k + 1}: ego {r['ego_id']} / {r['other_id']}, frame {r['frame_min']} "
                                 f"(t = {r['t_min']:.1f} s), V = {r['min_value']:.2f}",
            visual_bounds=_bounds(cx - EPISODE_VIEW_HALF_WIDTH, cx + EPISODE_VIEW_HALF_WIDTH,
                                  cy_view - half_h, cy_view + half_h)))
    return views


def blueprint(concepts: Sequence[str], chosen: str, labels: Mapping[str, str], episodes: pl.DataFrame | None = None,
              unsafe: pl.DataFrame | None = None, road=None):
    """Whole road on top, the worst episodes as tabs below; min V, unsafe pairs, episode log and legend right.

    View and container ids are derived from their place in the layout (reproducible recordings).
    """
    import rerun.blueprint as rrb

    whole = rrb.Spatial2DView(origin="world", name="road: whole section (x along travel, left up)",
                              visual_bounds=(_bounds(road.x_range[0], road.x_range[1], road.edges[1] - 3.0,
                                                     road.edges[0] + 3.0) if road is not None else None))
    tabs = episode_views(episodes, unsafe, road) if episodes is not None and unsafe is not None else []
    left = rrb.Vertical(whole, rrb.Tabs(*tabs, name="worst episodes"), row_shares=[1, 4]) if tabs else whole
    label = labels.get(chosen, chosen)
    right = rrb.Vertical(
        rrb.TimeSeriesView(origin="scores/min_value", name="minimum V over all pairs, per concept"),
        rrb.TimeSeriesView(origin="scores/n_unsafe", name="unsafe pairs per frame, per concept"),
        rrb.TextLogView(origin="events", name=f"unsafe episodes under {label}"),
        rrb.TextDocumentView(origin="legend", name="how to read the road view"),
        row_shares=[2, 2, 2, 2])
    bp = rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                       rrb.TimePanel(timeline="frame", play_state="paused", state="collapsed"), collapse_panels=True)
    _fix_ids(bp.root_container, "root")
    return bp


def _fix_ids(node, path: str) -> None:
    node.id = uuid.uuid5(uuid.NAMESPACE_URL, f"loganalytics/timeline/{path}")
    if hasattr(node, "kind"):  # a container: recurse into its children (a view's ``contents`` is a query)
        for k, child in enumerate(node.contents):
            _fix_ids(child, f"{path}/{k}")


# -- the recording ------------------------------------------------------------------------------------
def recording_chunks(data: TimelineData, meta: Mapping[str, Any], *, log_id: str, concept: str,
                     agents: pl.DataFrame | None = None, max_world_rows: int = DEFAULT_MAX_WORLD_ROWS,
                     labels: Mapping[str, str] | None = None, colors: Mapping[str, str] | None = None,
                     table=None, road=None, episodes: pl.DataFrame | None = None) -> tuple[list, dict[str, Any]]:
    """All chunks of one scored log's recording (deterministic ids) and its counts."""
    import rerun as rr
    from rerun.chunk import Chunk

    concepts = list(meta["concepts"])
    labels, colors = dict(labels or {}), dict(colors or {})
    if agents is not None:
        agents = agents.filter(pl.col("log_id") == log_id)
    world = world_rows(data, agents)
    stride = decimation(world.height, max_world_rows)
    all_frames = pl.concat([world.select("frame", "t"), data.series.select("frame", "t")]).unique("frame")
    series = all_frames.join(data.series.drop("t"), on="frame", how="left").with_columns(
        pl.col("n_pairs").fill_null(0),
        *(pl.col(c).fill_null(0) for c in data.series.columns if c.startswith("n_unsafe_"))
    ).select(data.series.columns).sort("frame")
    if episodes is None:
        episodes = data.episodes(log_id, concept)
    regions = region_frames(table, data.unsafe) if table is not None and data.unsafe.height else None
    label = labels.get(concept, concept)
    n_region = 0 if regions is None else regions.height
    capped = data.unsafe.select("frame").n_unique() > n_region if regions is not None else False
    note = (f"# loganalytics timeline\n\nlog `{log_id}`; vehicle colours, episodes and unsafe regions under "
            f"**{label}**.\n\nworld positions from "
            f"{'the log' if agents is not None else 'the pair frame (ego centres, nominal 4.5 x 1.8 m boxes)'}; "
            + ("every frame" if stride == 1
               else f"every {stride}th frame (decimated to about {max_world_rows:,} boxes)")
            + f" in the road view; scores and events on every frame. "
            f"{'Lane lines from the lane layout. ' if road is not None else 'No lane ids: no lane lines. '}"
            f"{'Unsafe region: the value table was not available. ' if table is None else ''}"
            f"{f'Unsafe regions on the {n_region:,} frames with the lowest V only. ' if capped else ''}"
            f"\n\n{episodes.height:,} unsafe episodes; concepts: {', '.join(concepts)}; "
            f"loganalytics {meta.get('tool_version')}.")
    chunks = [Chunk.from_columns("about", [], rr.TextDocument.columns(text=[note], media_type=["text/markdown"])),
              Chunk.from_columns("legend", [], rr.TextDocument.columns(text=[legend_markdown(label)],
                                                                      media_type=["text/markdown"]))]
    if road is not None:
        chunks += road_chunks(road)
    if world.height:
        chunks += world_chunks(world, data.unsafe, stride, regions)
    chunks += score_chunks(series, concepts, labels, colors)
    chunks += event_chunks(episodes, label)
    drawn = world.select("frame").n_unique() if world.height else 0
    counts = {"log_id": log_id, "frames": series.height, "world_frames": math.ceil(drawn / stride) if drawn else 0,
              "stride": stride, "boxes": world.height, "onsets": episodes.height, "episodes": episodes.height,
              "region_frames": n_region}
    return identified(chunks), counts


def new_recording(log_id: str):
    """A recording stream with a deterministic id per log (re-runs open as the same recording), no properties."""
    import rerun as rr

    return rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid5(uuid.NAMESPACE_URL, f"loganalytics/{log_id}"),
                              send_properties=False)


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


def _concept_table(scored: ScoredFile, concept: str, notify):
    """The chosen concept's value table, if the scores' tables are at hand and match; else None (with a note)."""
    from loganalytics import report, tables
    from loganalytics.errors import InputError

    try:
        directory = report.resolve_tables_dir(scored.meta, None)
        found = tables.load_dir(directory)
        scored.check_tables(found, directory)
        return found[concept]
    except (InputError, OSError, KeyError, ValueError) as exc:  # it only costs the drawing of the unsafe region
        if notify:
            notify(f"note: no unsafe regions drawn ({' '.join(str(exc).split())[:160]})")
        return None


def _site_adjacency(meta: Mapping[str, Any], log_id: str):
    from loganalytics import score
    from loganalytics.io.sites import adjacent_pairs

    for record in meta.get("logs", []):
        sites = score.lane_adjacency(record.get("import"))
        if sites and log_id in sites:
            return adjacent_pairs(sites[log_id])
    return None


def write_timeline(scored_path, *, log=None, log_id: str | None = None, concept: str = "wc-hj", format: str = "auto",
                   mode: str = "save", out=None, max_world_rows: int = DEFAULT_MAX_WORLD_ROWS, notify=None,
                   definition=None, bind: str = DEFAULT_BIND, grpc_port: int = 9876,
                   web_port: int = 9090) -> dict[str, Any]:
    """Read a scored file (and optionally its log), build the recording, and save/spawn/serve it.

    ``mode="save"`` writes ``out`` atomically (temporary file, flushed, renamed). ``mode="serve"``
    writes the recording to a private temporary file and serves it with the rerun viewer's own
    server (gRPC on ``grpc_port``, the web viewer on ``web_port``), bound to ``bind`` (loopback by
    default), until interrupted.
    """
    from pathlib import Path

    from loganalytics import score
    from loganalytics.atomic import atomic_path
    from loganalytics.errors import InputError
    from loganalytics.viz import dashboard
    from loganalytics.viz.road import road_layout

    scored_path = Path(scored_path)
    scored = score.ScoredFile(scored_path)
    meta = scored.meta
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
        if notify and not scored.scored_from(log):
            notify(f"note: {log.name} is not byte-identical to a log this file was scored from; positions come from it")
    chosen = _pick_log_id(scored_path, scored.log_ids(), log_id, from_log, notify)
    available = set(scored.columns)
    cols = [c for c in ("log_id", "frame", "t", "ego_id", "other_id", "dx", "dy", "x_a", "y_a", "theta_a", "v_a",
                        "theta_b", "v_b", "ego_lane") if c in available]
    cols += [c for k in meta["concepts"] for c in (score.value_column(k), score.unsafe_column(k))]
    parts = [TimelineData.reduce(group, meta["concepts"], concept)  # one row group in memory at a time
             for group in scored.row_groups(cols, log_id=chosen)]
    data = (TimelineData.combine(parts, meta["concepts"]) if parts
            else TimelineData.reduce(scored.read(cols, filters=[("log_id", "=", chosen)]), meta["concepts"], concept))
    if definition is None:
        definition = dashboard.load_definition()
    styles = {c: dashboard.concept_style(definition, c, i) for i, c in enumerate(meta["concepts"])}
    labels = {c: s["label"] for c, s in styles.items()}
    colors = {c: s["color"] for c, s in styles.items()}
    lane_rows = (agents.filter(pl.col("log_id") == chosen).select("x", "y", "lane") if agents is not None else None)
    road = road_layout(lane_rows, _site_adjacency(meta, chosen)) if lane_rows is not None else None
    table = _concept_table(scored, concept, notify) if {"theta_a", "v_a"} <= available else None
    episodes = data.episodes(chosen, concept)
    bp = blueprint(meta["concepts"], concept, labels, episodes, data.unsafe, road)
    chunks, result = recording_chunks(data, meta, log_id=chosen, concept=concept, agents=agents,
                                      max_world_rows=max_world_rows, labels=labels, colors=colors, table=table,
                                      road=road, episodes=episodes)
    rec = new_recording(chosen)
    if mode == "save":
        with atomic_path(out) as tmp:
            _save(rec, tmp, bp, chunks)
        return result
    if mode == "spawn":
        import rerun as rr

        rec.spawn(default_blueprint=bp)
        rr.send_chunks(chunks, recording=rec)
        rec.flush()
        return result
    if mode == "serve":
        serve(rec, bp, chunks, bind=bind, grpc_port=grpc_port, web_port=web_port, notify=notify)
        return result
    raise ValueError(f"unknown timeline mode {mode!r}")


def _save(rec, path, bp, chunks) -> None:
    import rerun as rr

    rec.save(path, default_blueprint=bp)
    try:
        rr.send_chunks(chunks, recording=rec)
        rec.flush()
    finally:
        rec.disconnect()


def _viewer_binary() -> str:
    """The rerun viewer binary that ships in the ``rerun-sdk`` wheel (``rerun_cli/rerun``)."""
    import os
    import sys
    from pathlib import Path

    import rerun_cli

    name = "rerun.exe" if sys.platform.startswith("win") else "rerun"
    return os.environ.get("RERUN_CLI_PATH") or str(Path(rerun_cli.__file__).parent / name)


@contextlib.contextmanager
def _sigterm_unwinds():
    """While serving: SIGTERM exits with status 143 through Python, so the server child is stopped and the
    temporary recording removed (only where nobody else handles SIGTERM, and only in the main thread)."""
    import signal
    import threading

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        yield
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def serve(rec, bp, chunks, *, bind: str, grpc_port: int, web_port: int, notify=None) -> None:
    """Serve the recording with the rerun CLI's server bound to ``bind`` until interrupted (then clean up).

    The SDK's own ``serve_grpc`` / ``serve_web_viewer`` listen on every interface and take no
    address, so the recording goes to a private temporary .rrd that ``rerun --serve-web --bind``
    serves.
    """
    import shutil
    import subprocess
    import tempfile
    from pathlib import Path
    from urllib.parse import quote

    directory = Path(tempfile.mkdtemp(prefix="loganalytics-timeline-"))
    try:
        path = directory / "timeline.rrd"
        _save(rec, str(path), bp, chunks)
        command = [_viewer_binary(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
                   "--web-viewer-port", str(web_port), str(path)]
        with _sigterm_unwinds(), subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL) as proc:
            host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
            grpc = quote(f"rerun+http://{host}:{grpc_port}/proxy", safe="")
            if notify:
                if bind not in ("127.0.0.1", "::1", "localhost"):  # the user asked for it with --bind
                    notify(f"note: serving on {bind}, reachable from other machines")
                notify(f"serving http://{host}:{web_port}/?url={grpc} (gRPC on {bind}:{grpc_port}); Ctrl-C to stop")
            try:
                proc.wait()
            finally:
                if proc.poll() is None:
                    proc.terminate()
                    try:
                        proc.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        proc.kill()
    finally:
        shutil.rmtree(directory, ignore_errors=True)


__all__ = ["APPLICATION_ID", "DEFAULT_BIND", "TimelineData", "blueprint", "decimation", "episode_texts",
           "frame_series", "identified", "legend_markdown", "onset_texts", "onsets_from", "recording_chunks",
           "region_segments", "serve", "unsafe_onsets", "unsafe_rows", "value_rgba", "vehicle_minimum",
           "world_rows", "write_timeline"]
