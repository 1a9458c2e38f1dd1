"""Unsafe episodes of a scored frame: which moments, which pair, how bad (issue 16).

An **episode** under concept ``c`` is a maximal run of consecutive frames of one log in which
one ordered pair ``(ego_id, other_id)`` is unsafe (``unsafe_<c>`` true). "Consecutive" means
successive entries of the log's own frame sequence (the frames present in the scored input
for that log), so a log sampled every 5 frames still has runs; a frame at which the pair is
absent from the pair window, outside the grid (``unsafe_<c>`` null) or safe ends the run.
This is exactly the onset rule of :func:`loganalytics.viz.timeline.unsafe_onsets`: the
episodes of a concept are its onsets, one row each.

:func:`events` returns one row per episode per concept (columns :data:`EVENT_COLUMNS`):

- ``episode_id``   ``"<log_id>/<concept>/<ego>><other>@<frame_start>"``: stable (a function
                   of the episode alone, not of the rest of the input) and unique;
- ``frame_start``, ``frame_end``, ``t_start``, ``t_end`` (s), ``duration = t_end - t_start``
  (0 for a one-frame episode), ``frames`` (unsafe pair states in it);
- ``min_value`` (the episode's lowest V, < 0), ``frame_min``, ``t_min`` (its first frame);
- ``lane_relation``, ``ego_lane``, ``other_lane`` at ``frame_min`` (null when the input lacks them);
- ``min_ttc`` (s): the lowest ``ttc`` over the episode's states (:mod:`loganalytics.ssm`), null
  when the input has no ``ttc`` column or no state of the episode has one;
- ``oversize``: any state of the episode involved a vehicle the collision ellipse does not
  cover (:mod:`loganalytics.geometry`), null without an ``oversize`` column;
- ``contender_left_learned_set`` / ``ego_left_safe_set``: whether, at any pair state of the same
  ordered pair with ``t_start - lookback_s <= t < t_start``, the per-state flags
  ``contender_outside_learned_set`` / ``ego_outside_safe_set`` (:mod:`loganalytics.responsibility`)
  were true; null when the input lacks the column or no flagged state lies in that window;
  ``lookback_states`` counts the pair states looked at.

The per-state flags come from the input when it has them; otherwise, given ``tables`` with a
HOCBF-HJ table (and its learned parameters), :func:`events` computes them from the scored rows'
states, the ego's observed controls (``accel_a, steer_a``, stored by the scorer), the
contender's (its own row as ego at the same frame, :func:`contender_controls`) and
``value_hocbf_hj``, with :func:`loganalytics.responsibility.state_columns`, at the pair states of
the lookback windows only (:func:`lookback_rows`, :func:`state_flags`): a few per episode instead
of every scored state, which keeps scoring at its speed (the safe sets cost about 4 us per state).

Everything is polars expressions over the (lazy) scored rows, and vectorized numpy for the
flags; no Python loop over rows.
"""

from __future__ import annotations

from collections.abc import Sequence

import polars as pl

from loganalytics._callable import callable_as

KEY = ("log_id", "ego_id", "other_id")
LOOKBACK_S = 1.0  # s: the responsibility window before an onset (issue 16)
TIME_SLACK_S = 1e-6  # s: times are sums of frame steps (0.1 * k is not exact); window edges allow this much
STATE_FLAGS = {"contender_left_learned_set": "contender_outside_learned_set",
               "ego_left_safe_set": "ego_outside_safe_set"}  # episode column -> per-state column it aggregates
EVENT_COLUMNS = ("concept", "log_id", "ego_id", "other_id", "episode_id", "frame_start", "frame_end", "t_start",
                 "t_end", "duration", "frames", "min_value", "frame_min", "t_min", "lane_relation", "ego_lane",
                 "other_lane", "min_ttc", "oversize", *STATE_FLAGS, "lookback_states")
EVENT_SCHEMA = {"concept": pl.String, "log_id": pl.String, "ego_id": pl.Int64, "other_id": pl.Int64,
                "episode_id": pl.String, "frame_start": pl.Int64, "frame_end": pl.Int64, "t_start": pl.Float64,
                "t_end": pl.Float64, "duration": pl.Float64, "frames": pl.UInt32, "min_value": pl.Float64,
                "frame_min": pl.Int64, "t_min": pl.Float64, "lane_relation": pl.String, "ego_lane": pl.Int64,
                "other_lane": pl.Int64, "min_ttc": pl.Float64, "oversize": pl.Boolean,
                "contender_left_learned_set": pl.Boolean, "ego_left_safe_set": pl.Boolean,
                "lookback_states": pl.UInt32}


def _suffix(concept: str) -> str:
    return concept.replace("-", "_")


def concepts_of(columns: Sequence[str]) -> list[str]:
    """Concept names of a scored frame's ``value_<c>`` columns (``_`` read back as ``-``)."""
    return [c[len("value_"):].replace("_", "-") for c in columns if c.startswith("value_")]


def frame_index(scored: pl.LazyFrame) -> pl.LazyFrame:
    """``log_id, frame, frame_index``: each log's frames present in ``scored``, numbered 0, 1, ... in order."""
    return (scored.select("log_id", "frame").unique().sort("log_id", "frame")
            .with_columns(pl.int_range(pl.len(), dtype=pl.Int64).over("log_id").alias("frame_index")))


def _optional(names: Sequence[str], column: str, dtype) -> pl.Expr:
    return pl.col(column).cast(dtype) if column in names else pl.lit(None, dtype=dtype).alias(column)


def episodes_of(scored: pl.LazyFrame, concept: str, frames: pl.LazyFrame) -> pl.LazyFrame:
    """The episodes of one concept (all :data:`EVENT_COLUMNS` but the responsibility ones).

    ``frames`` is :func:`frame_index` of the same input (shared between concepts).
    """
    names = scored.collect_schema().names()
    s = _suffix(concept)
    value, unsafe = f"value_{s}", f"unsafe_{s}"
    rows = (scored.filter(pl.col(unsafe).fill_null(False))
            .select(*KEY, "frame", "t", pl.col(value).cast(pl.Float64).alias("value"),
                    _optional(names, "lane_relation", pl.String), _optional(names, "ego_lane", pl.Int64),
                    _optional(names, "other_lane", pl.Int64), _optional(names, "ttc", pl.Float64),
                    _optional(names, "oversize", pl.Boolean))
            .join(frames, on=["log_id", "frame"], how="left")
            .sort(*KEY, "frame"))
    same_pair = pl.all_horizontal(pl.col(k) == pl.col(k).shift(1) for k in KEY)
    starts = (~(same_pair & (pl.col("frame_index") - pl.col("frame_index").shift(1) == 1))).fill_null(True)
    # the first frame attaining it (arg_min's tie order is unspecified)
    is_min = pl.col("value") == pl.col("value").min()

    def at_min(column: str) -> pl.Expr:
        return pl.col(column).filter(is_min).first()

    return (rows.with_columns(starts.cum_sum().alias("_run"))
            .group_by("_run")
            .agg(*(pl.col(k).first() for k in KEY),
                 pl.col("frame").first().alias("frame_start"), pl.col("frame").last().alias("frame_end"),
                 pl.col("t").first().alias("t_start"), pl.col("t").last().alias("t_end"),
                 pl.len().alias("frames"), pl.col("value").min().alias("min_value"),
                 at_min("frame").alias("frame_min"), at_min("t").alias("t_min"),
                 *(at_min(c).alias(c) for c in ("lane_relation", "ego_lane", "other_lane")),
                 pl.col("ttc").min().alias("min_ttc"),
                 pl.when(pl.col("oversize").is_null().all()).then(None).otherwise(pl.col("oversize").any())
                   .alias("oversize"))
            .drop("_run")
            .with_columns(pl.lit(concept).alias("concept"),
                          (pl.col("t_end") - pl.col("t_start")).alias("duration"),
                          pl.format("{}/{}/{}>{}@{}", "log_id", pl.lit(concept), "ego_id", "other_id", "frame_start")
                            .alias("episode_id")))


def _responsibility(scored: pl.LazyFrame, episodes: pl.LazyFrame, lookback_s: float) -> pl.LazyFrame:
    """Per ``episode_id``: the responsibility flags over the pair's states in ``[t_start - lookback_s, t_start)``."""
    names = scored.collect_schema().names()
    have = {out: col for out, col in STATE_FLAGS.items() if col in names}
    window = episodes.select("episode_id", *KEY, "t_start")
    states = (scored.select(*KEY, "t", *have.values())
              .join(window.select(*KEY).unique(), on=list(KEY), how="semi")
              .join(window, on=list(KEY), how="inner")
              .filter((pl.col("t") < pl.col("t_start") - TIME_SLACK_S)
                      & (pl.col("t") >= pl.col("t_start") - lookback_s - TIME_SLACK_S)))
    flags = [pl.when(pl.col(col).is_null().all()).then(None).otherwise(pl.col(col).any()).alias(out)
             for out, col in have.items()]
    per_episode = states.group_by("episode_id").agg(*flags, pl.len().alias("lookback_states"))
    missing = [pl.lit(None, dtype=pl.Boolean).alias(out) for out in STATE_FLAGS if out not in have]
    return (episodes.join(per_episode, on="episode_id", how="left")
            .with_columns(*missing, pl.col("lookback_states").fill_null(0)))


#: The scored columns the per-state flags are computed from (besides KEY, frame, t): the state, the ego's
#: controls, and the contender's (not stored by the scorer: :func:`contender_controls` finds them).
FLAG_INPUTS = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b", "steer_a", "accel_a", "steer_b", "accel_b")
EGO_CONTROLS = ("accel_a", "steer_a")


def _in_window(lookback_s: float) -> pl.Expr:
    return ((pl.col("t") < pl.col("t_start") - TIME_SLACK_S)
            & (pl.col("t") >= pl.col("t_start") - lookback_s - TIME_SLACK_S))


def lookback_rows(rows: pl.DataFrame | pl.LazyFrame, episodes: pl.DataFrame | pl.LazyFrame,
                  lookback_s: float = LOOKBACK_S) -> pl.DataFrame:
    """The rows of ``rows`` (scored rows with ``KEY, frame, t``) that lie in the lookback window
    ``[t_start - lookback_s, t_start)`` of some episode of the same ordered pair, each row once, in key order.
    Memory: the matching rows only, so a scored file can be passed one row group at a time."""
    window = episodes.lazy().select(*KEY, "t_start").unique()
    names = rows.lazy().collect_schema().names()
    return (rows.lazy().join(window, on=list(KEY), how="inner").filter(_in_window(lookback_s)).select(names)
            .unique(subset=[*KEY, "frame"], keep="first").sort("log_id", "frame", "ego_id", "other_id").collect())


def contender_controls(rows: pl.DataFrame | pl.LazyFrame, episodes: pl.DataFrame | pl.LazyFrame,
                       lookback_s: float = LOOKBACK_S) -> pl.DataFrame:
    """``log_id, frame, ego_id, other_id, accel_b, steer_b``: the contender's observed controls at the states of
    the episodes' lookback windows, read from the contender's own rows as ego (the reversed pair ``(B, A)`` at
    the same frame, whose ``accel_a, steer_a`` are B's), as the scorer stores only the ego's. A state whose
    reversed pair was not scored (outside an asymmetric pair window) has none: its flags stay null. Like
    :func:`lookback_rows`, it can be applied to one row group at a time and the parts concatenated."""
    window = (episodes.lazy().select("log_id", pl.col("ego_id").alias("other_id"), pl.col("other_id").alias("ego_id"),
                                     "t_start").unique())
    return (rows.lazy().select(*KEY, "frame", "t", *EGO_CONTROLS).join(window, on=list(KEY), how="inner")
            .filter(_in_window(lookback_s))
            .select("log_id", "frame", pl.col("other_id").alias("ego_id"), pl.col("ego_id").alias("other_id"),
                    pl.col("accel_a").alias("accel_b"), pl.col("steer_a").alias("steer_b"))
            .unique(subset=["log_id", "frame", "ego_id", "other_id"], keep="first").collect())


def with_contender_controls(window: pl.DataFrame, controls: pl.DataFrame) -> pl.DataFrame:
    """``window`` (:func:`lookback_rows`) with ``accel_b, steer_b`` from :func:`contender_controls` (null where
    the reversed pair has no row); row order kept."""
    return window.drop("accel_b", "steer_b", strict=False).join(controls, on=["log_id", "frame", "ego_id", "other_id"],
                                                                 how="left", maintain_order="left")


def state_flags(rows: pl.DataFrame, tables) -> pl.DataFrame:
    """``rows`` (with :data:`FLAG_INPUTS`, and ``value_hocbf_hj`` when scored) plus the per-state flags
    ``contender_outside_learned_set`` and ``ego_outside_safe_set`` of HOCBF-HJ
    (:func:`loganalytics.responsibility.state_columns`, with its default tolerances and margin); null flags
    when ``tables`` has no HOCBF-HJ table with learned parameters or a row's control is unknown."""
    from loganalytics import responsibility

    hocbf = tables.get("hocbf-hj") if tables is not None else None
    missing = [c for c in FLAG_INPUTS if c not in rows.columns]
    if hocbf is None or not hocbf.params or missing or rows.height == 0:
        return rows.with_columns(pl.lit(None, dtype=pl.Boolean).alias(c) for c in STATE_FLAGS.values())
    states = rows.select(FLAG_INPUTS[:6]).cast(pl.Float64).to_numpy()
    u_a = rows.select("steer_a", "accel_a").cast(pl.Float64).fill_null(float("nan")).to_numpy()
    u_b = rows.select("steer_b", "accel_b").cast(pl.Float64).fill_null(float("nan")).to_numpy()
    values = None
    if "value_hocbf_hj" in rows.columns:
        values = {"hocbf-hj": rows["value_hocbf_hj"].cast(pl.Float64).fill_null(float("nan")).to_numpy()}
    flags = responsibility.state_columns({"hocbf-hj": hocbf}, states, u_a, u_b, values)
    return rows.with_columns(flags.get_column(c) for c in STATE_FLAGS.values())


def with_responsibility(episodes: pl.DataFrame, flagged: pl.DataFrame | pl.LazyFrame,
                        lookback_s: float = LOOKBACK_S) -> pl.DataFrame:
    """``episodes`` (an :func:`events` frame) with the responsibility columns recomputed from ``flagged``:
    pair states carrying the per-state flags (e.g. :func:`state_flags` of :func:`lookback_rows`). Row order kept."""
    if episodes.height == 0:
        return episodes
    base = episodes.drop([*STATE_FLAGS, "lookback_states"]).with_row_index("_row")
    out = _responsibility(flagged.lazy(), base.lazy(), float(lookback_s)).sort("_row").drop("_row")
    return out.select(EVENT_COLUMNS).collect().cast(EVENT_SCHEMA)


def events(scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str] | None = None, *,
           lookback_s: float = LOOKBACK_S, frames: pl.DataFrame | pl.LazyFrame | None = None,
           tables=None) -> pl.DataFrame:
    """One row per unsafe episode per concept (see the module docstring), worst first within a concept.

    ``scored``: a scored frame (eager, or lazy such as ``pl.scan_parquet`` of a scored file)
    with at least ``log_id, frame, t, ego_id, other_id`` and ``value_<c>, unsafe_<c>`` per concept.
    ``concepts``: which (default: every ``value_<c>`` column, in column order). Rows are ordered
    by concept (as given), then ``min_value`` ascending, then ``log_id, t_start, ego_id, other_id``.
    ``frames`` (``log_id, frame``): each log's frame sequence, when ``scored`` holds only some of its rows
    (e.g. only the unsafe ones); default: the frames present in ``scored``. ``tables``: value tables (a
    mapping with ``"hocbf-hj"``) to compute the per-state responsibility flags from when ``scored`` lacks them.
    """
    if not lookback_s >= 0:
        raise ValueError(f"lookback_s must be >= 0, got {lookback_s}")
    lazy = scored.lazy()
    names = lazy.collect_schema().names()
    concepts = list(concepts) if concepts is not None else concepts_of(names)
    for c in concepts:
        for col in (f"value_{_suffix(c)}", f"unsafe_{_suffix(c)}"):
            if col not in names:
                raise ValueError(f"events: the scored frame has no column {col!r} (concept {c!r})")
    if not concepts:
        return pl.DataFrame(schema=EVENT_SCHEMA)
    frames = frame_index(lazy if frames is None else frames.lazy()).cache()
    order = pl.DataFrame({"concept": concepts, "_order": range(len(concepts))}).lazy()
    episodes = pl.concat([episodes_of(lazy, c, frames) for c in concepts], how="diagonal_relaxed").cache()
    flagged = lazy
    if tables is not None and not all(c in names for c in STATE_FLAGS.values()):
        needed = [c for c in (*KEY, "frame", "t", *FLAG_INPUTS, "value_hocbf_hj") if c in names]
        window = lookback_rows(lazy.select(needed), episodes, float(lookback_s))
        if not {"accel_b", "steer_b"} <= set(names) and set(EGO_CONTROLS) <= set(names):
            window = with_contender_controls(window, contender_controls(lazy, episodes, float(lookback_s)))
        flagged = state_flags(window, tables).lazy()
    out = (_responsibility(flagged, episodes, float(lookback_s))
           .join(order, on="concept", how="left")
           .sort("_order", "min_value", "log_id", "t_start", "ego_id", "other_id")
           .select(EVENT_COLUMNS))
    return out.collect().cast(EVENT_SCHEMA)


COUNT_COLUMNS = ("concept", "pair_states", "oversize", "unsafe", "unsafe_oversize", "episodes", "episodes_oversize",
                 "contender_left_learned_set", "ego_left_safe_set", "responsibility_unknown")


def counts(scored: pl.DataFrame | pl.LazyFrame, episodes: pl.DataFrame, concepts: Sequence[str]) -> pl.DataFrame:
    """Per concept, the counts a report shows beside its shares (columns :data:`COUNT_COLUMNS`).

    ``pair_states``: with a value (in the grid; every finite state for a closed-form concept);
    ``oversize``: those of them with an oversize vehicle; ``unsafe`` / ``unsafe_oversize``: unsafe pair
    states, all and those with an oversize vehicle (both oversize counts null without an ``oversize``
    column); ``episodes`` / ``episodes_oversize``; the episodes
    whose contender left the learned set, whose ego left the safe set, and whose responsibility is unknown
    (either flag null).
    """
    lazy = scored.lazy()
    names = lazy.collect_schema().names()
    rows = []
    for c in concepts:
        s = _suffix(c)
        unsafe = pl.col(f"unsafe_{s}").fill_null(False)
        has = "oversize" in names
        over = pl.col("oversize").fill_null(False) if has else None
        big = (unsafe & over).sum() if has else pl.lit(None)
        scored_big = (pl.col(f"value_{s}").is_not_null() & over).sum() if has else pl.lit(None)
        states = lazy.select(pl.col(f"value_{s}").is_not_null().sum().alias("pair_states"),
                             scored_big.alias("oversize"), unsafe.sum().alias("unsafe"),
                             big.alias("unsafe_oversize")).collect()
        mine = episodes.filter(pl.col("concept") == c)
        rows.append({"concept": c, **states.row(0, named=True), "episodes": mine.height,
                     "episodes_oversize": (int(mine["oversize"].sum() or 0)
                                           if mine["oversize"].null_count() < mine.height else None),
                     "contender_left_learned_set": int(mine["contender_left_learned_set"].sum() or 0),
                     "ego_left_safe_set": int(mine["ego_left_safe_set"].sum() or 0),
                     "responsibility_unknown": mine.filter(pl.col("contender_left_learned_set").is_null()
                                                           | pl.col("ego_left_safe_set").is_null()).height})
    schema = {"concept": pl.String, **{k: pl.Int64 for k in COUNT_COLUMNS[1:]}}
    return pl.DataFrame(rows, schema=schema) if rows else pl.DataFrame(schema=schema)


__all__ = ["COUNT_COLUMNS", "EGO_CONTROLS", "EVENT_COLUMNS", "EVENT_SCHEMA", "FLAG_INPUTS", "LOOKBACK_S", "STATE_FLAGS",
           "concepts_of", "contender_controls", "counts", "episodes_of", "events", "frame_index", "lookback_rows",
           "state_flags", "with_contender_controls", "with_responsibility"]

callable_as(__name__, "loganalytics.api:events")  # loganalytics.events(scored) is the API's events
