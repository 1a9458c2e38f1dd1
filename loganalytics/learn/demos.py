"""Pairwise demonstrations for HOCBF learning from agent-state frames (the ``learn hocbf`` convention).

A demonstration log is any file :func:`loganalytics.io.read_log` reads (e.g. a traffic-weaving
trial, or a previously imported ``.parquet`` frame). In every log the **ego** is agent ``ego``
and the **contender** is agent ``other`` (default: the only other agent of the log; a log with
several others needs ``other``). Rows of the two agents are joined on ``(log_id, frame)``; each
joined frame is one sample:

- state ``s = (x_B - x_A, y_B - y_A, heading_A, speed_A, heading_B, speed_B)`` (docs/design.md §3),
- ``u_A = (steer_A, accel_A)`` from the ego's frame columns (``steer`` = tan delta),
- the contender's control, by ``contender`` mode:
  ``"given"``: ``u_B = (steer_B, accel_B)`` from its frame columns;
  ``"box"``: the worst case over the spec's ``steer_bounds_b x accel_bounds_b``;
  ``"interval"``: the worst case over ``mean -+ sigmas * std`` of per-frame predictions (a
  frame with columns ``log_id, agent_id, frame, mean_steer, std_steer, mean_accel, std_accel``,
  as ``loganalytics predict`` writes), joined on the contender's ``(log_id, agent_id, frame)``.

Samples outside the ``window`` (``|dx| <= wx`` and ``|dy| <= wy``, metres) and, in interval mode,
frames without a prediction are excluded and counted (``counts``), never dropped silently.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.errors import InputError
from loganalytics.spec import ConceptSpec, as_spec

CONTENDER_MODES = ("given", "box", "interval")
PREDICTION_COLUMNS = ("log_id", "agent_id", "frame", "mean_steer", "std_steer", "mean_accel", "std_accel")


@dataclasses.dataclass(frozen=True)
class PairDemos:
    """Arrays for :func:`loganalytics.learn.hocbf.fit`: ``states`` (N, 6), ``u_a`` (N, 2), ``u_b``
    (a given array, a ``("box", lo, hi)`` or an ``("interval", lo, hi)`` spec), and ``counts``."""

    states: np.ndarray
    u_a: np.ndarray
    u_b: Any
    counts: dict[str, Any]


def pair_demonstrations(frame, *, ego: int, other: int | None = None, contender: str = "given", predictions=None,
                        sigmas: float = 3.0, spec: ConceptSpec | None = None,
                        window: tuple[float, float] | None = (20.0, 8.0),
                        source: str | Path | None = None) -> PairDemos:
    """Demonstrations of one agent-state frame (module docstring). ``source`` names the file in errors."""
    import polars as pl

    spec = as_spec(spec)
    if contender not in CONTENDER_MODES:
        raise ValueError(f"contender mode must be one of {CONTENDER_MODES}, got {contender!r}")
    if contender == "interval" and predictions is None:
        raise ValueError("contender mode 'interval' needs predictions (mean/std of the contender's controls)")
    agents = frame.group_by("log_id").agg(pl.col("agent_id").unique().sort().alias("agents")).sort("log_id")
    pairs = []
    for log_id, present in agents.iter_rows():
        if ego not in present:
            raise InputError(source, f"log {log_id!r} has no agent {ego} (--ego); agents present: {present}")
        others = [a for a in present if a != ego]
        if other is None:
            if len(others) != 1:
                raise InputError(source, f"log {log_id!r} has {len(others)} agents besides the ego {ego} ({others}): "
                                         "choose the contender with --other")
            pairs.append((log_id, others[0]))
        elif other in others:
            pairs.append((log_id, other))
        else:
            raise InputError(source, f"log {log_id!r} has no agent {other} (--other); agents present: {present}")
    pair_df = pl.DataFrame({"log_id": [p[0] for p in pairs], "other_id": [p[1] for p in pairs]},
                           schema={"log_id": pl.String, "other_id": pl.Int64})
    cols = ["log_id", "agent_id", "frame", "x", "y", "heading", "speed", "steer", "accel"]
    a = frame.filter(pl.col("agent_id") == ego).select(cols)
    b = frame.select(cols).join(pair_df, left_on=["log_id", "agent_id"], right_on=["log_id", "other_id"])
    joined = a.join(b, on=["log_id", "frame"], suffix="_b").sort("log_id", "frame")
    counts: dict[str, Any] = {"logs": len(pairs), "ego_rows": a.height, "joined_frames": joined.height}
    if window is not None:
        wx, wy = window
        inside = ((pl.col("x_b") - pl.col("x")).abs() <= wx) & ((pl.col("y_b") - pl.col("y")).abs() <= wy)
        n0 = joined.height
        joined = joined.filter(inside)
        counts["outside_window"] = n0 - joined.height
        counts["window_m"] = [float(wx), float(wy)]
    if contender == "interval":
        pred = _predictions(predictions, source)
        n0 = joined.height
        joined = joined.join(pred, left_on=["log_id", "agent_id_b", "frame"], right_on=["log_id", "agent_id", "frame"],
                             how="inner")
        counts["without_prediction"] = n0 - joined.height
    if joined.height == 0:
        raise InputError(source, f"no demonstration samples (ego {ego}; counts {counts})")
    states = joined.select(
        (pl.col("x_b") - pl.col("x")), (pl.col("y_b") - pl.col("y")), "heading", "speed", "heading_b", "speed_b"
    ).to_numpy().astype(np.float32)
    u_a = joined.select("steer", "accel").to_numpy().astype(np.float32)
    if contender == "given":
        u_b: Any = joined.select("steer_b", "accel_b").to_numpy().astype(np.float32)
    elif contender == "box":
        u_b = ("box", np.array([spec.steer_bounds_b[0], spec.accel_bounds_b[0]], np.float32),
               np.array([spec.steer_bounds_b[1], spec.accel_bounds_b[1]], np.float32))
    else:
        mean = joined.select("mean_steer", "mean_accel").to_numpy().astype(np.float32)
        std = joined.select("std_steer", "std_accel").to_numpy().astype(np.float32)
        u_b = ("interval", mean - sigmas * std, mean + sigmas * std)
        counts["sigmas"] = float(sigmas)
    lo = np.array([spec.steer_bounds_a[0], spec.accel_bounds_a[0]])
    hi = np.array([spec.steer_bounds_a[1], spec.accel_bounds_a[1]])
    counts["ego_controls_outside_bounds"] = int(np.any((u_a < lo) | (u_a > hi), axis=1).sum())
    counts["samples"] = int(len(states))
    return PairDemos(states, u_a, u_b, counts)


def _predictions(predictions, source):
    import polars as pl

    if isinstance(predictions, (str, Path)):
        path = Path(predictions)
        try:
            predictions = pl.read_parquet(path)
        except FileNotFoundError:
            raise InputError(path, "no such file") from None
        except Exception as exc:  # polars raises several types for a non-parquet file
            raise InputError(path, f"not a readable parquet file of predictions ({exc.__class__.__name__})") from None
        source = path
    missing = [c for c in PREDICTION_COLUMNS if c not in predictions.columns]
    if missing:
        raise InputError(source, f"predictions lack column(s) {', '.join(missing)}")
    pred = predictions.select(
        pl.col("log_id").cast(pl.String), pl.col("agent_id").cast(pl.Int64), pl.col("frame").cast(pl.Int64),
        *(pl.col(c).cast(pl.Float32) for c in PREDICTION_COLUMNS[3:]),
    )
    bad = pred.filter(pl.any_horizontal(*(~pl.col(c).is_finite() | pl.col(c).is_null() for c in PREDICTION_COLUMNS[3:]))
                      | (pl.col("std_steer") < 0) | (pl.col("std_accel") < 0))
    if bad.height:
        row = bad.row(0, named=True)
        raise InputError(source, f"{bad.height} prediction row(s) with NaN/negative std, first at log "
                                 f"{row['log_id']!r} agent {row['agent_id']} frame {row['frame']}")
    if pred.select(pl.struct("log_id", "agent_id", "frame").is_duplicated().any()).item():
        raise InputError(source, "predictions repeat a (log_id, agent_id, frame)")
    return pred


def concat(demos: Sequence[PairDemos]) -> PairDemos:
    """Concatenate demonstrations of several files (same contender mode)."""
    if len(demos) == 1:
        return demos[0]
    states = np.concatenate([d.states for d in demos])
    u_a = np.concatenate([d.u_a for d in demos])
    first = demos[0].u_b
    if isinstance(first, tuple) and first[0] == "box":
        u_b: Any = first
    elif isinstance(first, tuple):
        u_b = ("interval", np.concatenate([d.u_b[1] for d in demos]), np.concatenate([d.u_b[2] for d in demos]))
    else:
        u_b = np.concatenate([d.u_b for d in demos])
    counts: dict[str, Any] = {}
    for d in demos:
        for k, v in d.counts.items():
            counts[k] = counts.get(k, 0) + v if isinstance(v, int) else v
    return PairDemos(states, u_a, u_b, counts)
