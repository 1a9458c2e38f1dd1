"""Physically impossible motion never imports silently: one check of every reader's normalized frame.

The agent-state frame is sorted by ``(log_id, agent_id, frame)`` (:func:`.frame.validate_frame`), so
two consecutive rows of one vehicle are one *step*. Every check is a polars expression over the
whole frame; nothing loops over rows in Python. Thresholds are the named constants below (their
reasons are in docs/io.md, "Plausibility").

Errors (:class:`~loganalytics.errors.InputError` naming the log, vehicle and frame):

- a coordinate ``|x|`` or ``|y|`` above :data:`MAX_COORDINATE`;
- time that does not increase from one frame of a vehicle to its next.

Warnings (one ``warning:`` line per kind naming up to :data:`MAX_LISTED` vehicles and frames, and a
count in ``meta["warnings"]``), the rows kept as they are:

- ``implausible_steps``: a step whose length ``d`` disagrees with the logged speeds ``v0, v1`` over
  the frame interval ``dt``: ``|d - (v0 + v1) / 2 * dt| > STEP_TOLERANCE + MAX_ACCEL * dt**2 / 4
  + length * |sin(dheading / 2)|``. The second term is the most a speed changing at
  ``|a| <= MAX_ACCEL`` moves the distance travelled away from the trapezoid ``(v0 + v1) / 2 * dt``;
  the third is the most the vehicle centre moves relative to the log's own reference point (front
  centre, rear axle: anywhere on the body) when the heading turns;
- ``dimension_changes``: a vehicle whose length or width departs from its first value by more
  than :data:`DIMENSION_TOLERANCE` (relative);
- ``unknown_lanes``: a lane id that the site's documented layout (:func:`.sites.lane_ids`) lacks.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics.errors import InputError
from loganalytics.io import frame as fr
from loganalytics.io import sites

#: m. No projected earth coordinate is larger (UTM northings stay below 1e7 m, state-plane and
#: local road frames are smaller): a larger |x| or |y| is a corrupted number, not a position.
MAX_COORDINATE = 1.0e7
#: m. Two positions, each off by the NGSIM I-80 metadata's stated Y accuracy (about 4 ft = 1.2 m),
#: make one step up to 2.4 m longer or shorter than the speed says.
STEP_TOLERANCE = 2.5
#: Relative change of a vehicle's length or width from its first frame that is flagged (a tracked
#: vehicle's size is one number in every NGSIM and traffic-weaving log).
DIMENSION_TOLERANCE = 0.2
#: Examples named per kind in a warning line (all of them are counted).
MAX_LISTED = 5

THRESHOLDS = {"max_coordinate_m": MAX_COORDINATE, "step_tolerance_m": STEP_TOLERANCE,
              "accel_bound_m_s2": fr.MAX_ACCEL, "dimension_tolerance": DIMENSION_TOLERANCE}
KINDS = ("implausible_steps", "dimension_changes", "unknown_lanes")

_SAME_VEHICLE = (pl.col("log_id") == pl.col("log_id").shift(1)) & (pl.col("agent_id") == pl.col("agent_id").shift(1))


@dataclasses.dataclass(frozen=True)
class Findings:
    """What :func:`check` found: ``counts`` per kind, one ``warnings`` line per non-zero kind, and
    the first :data:`MAX_LISTED` ``examples`` of each kind (dicts naming log, vehicle, frame)."""

    counts: dict[str, int]
    warnings: list[str]
    examples: dict[str, list[dict[str, Any]]]

    def meta(self) -> dict[str, Any]:
        return {"thresholds": dict(THRESHOLDS), "counts": dict(self.counts), "examples": self.examples}


def _prev(name: str) -> pl.Expr:
    return pl.col(name).shift(1)


def _step_excess() -> pl.Expr:
    """How far (m) a step's length lies outside the band the logged speeds allow (> 0: flagged)."""
    dt = pl.col("t") - _prev("t")
    d = ((pl.col("x") - _prev("x")) ** 2 + (pl.col("y") - _prev("y")) ** 2).sqrt()
    travelled = 0.5 * (pl.col("speed") + _prev("speed")) * dt
    turn = pl.max_horizontal("length", _prev("length")) * ((pl.col("heading") - _prev("heading")) / 2).sin().abs()
    return (d - travelled).abs() - (STEP_TOLERANCE + fr.MAX_ACCEL * dt**2 / 4 + turn)


def _step_may_exceed() -> pl.Expr:
    """A cheap superset of the flagged steps: outside the band with the smallest allowance,
    STEP_TOLERANCE (no sine, each column shifted once). Only rows it marks can have
    ``_step_excess() > 0``."""
    d = ((pl.col("x") - _prev("x")) ** 2 + (pl.col("y") - _prev("y")) ** 2).sqrt()
    return (d - 0.5 * (pl.col("speed") + _prev("speed")) * (pl.col("t") - _prev("t"))).abs() > STEP_TOLERANCE


def _first_of_vehicle(name: str) -> pl.Expr:
    """The vehicle's value in its first frame, on every row (a forward fill over the sorted frame)."""
    return pl.when(~_SAME_VEHICLE.fill_null(False)).then(pl.col(name)).forward_fill()


@functools.lru_cache(maxsize=64)
def _masks(site_of: tuple[tuple[str, str | None], ...]) -> dict[str, pl.Expr]:
    """Row flags of every check (errors first), as expressions over the sorted frame, for the
    ``(log_id, site)`` pairs given (expressions are immutable: built once per set of sites)."""
    same = _SAME_VEHICLE.fill_null(False)
    relative = [(pl.col(c) / _first_of_vehicle(c) - 1).abs() > DIMENSION_TOLERANCE for c in ("length", "width")]
    lanes = [(pl.col("log_id") == log_id) & pl.col("lane").is_not_null() & ~pl.col("lane").is_in(sorted(ids))
             for log_id, ids in ((k, sites.lane_ids(v)) for k, v in site_of) if ids is not None]
    return {
        "far": (pl.col("x").abs() > MAX_COORDINATE) | (pl.col("y").abs() > MAX_COORDINATE),
        "backwards": same & (pl.col("t") <= _prev("t")),
        "implausible_steps": same & (_step_excess() > 0),
        "dimension_changes": pl.any_horizontal(relative),
        "unknown_lanes": pl.any_horizontal(lanes) if lanes else pl.lit(False),
    }


#: Cheap supersets of the warning masks, for the one pass over a frame that usually has no findings:
#: a step outside the smallest band; any change of size within a vehicle.
_MAY_BE_FLAGGED = {
    "implausible_steps": _SAME_VEHICLE.fill_null(False) & _step_may_exceed(),
    "dimension_changes": _SAME_VEHICLE.fill_null(False) & ((pl.col("length") != _prev("length"))
                                                           | (pl.col("width") != _prev("width"))),
}


def _raise_errors(frame: pl.DataFrame, masks: Mapping[str, pl.Expr], source: str | Path | None) -> None:
    far_row, back_row = frame.select(masks["far"].fill_null(False).arg_true().first(),
                                     masks["backwards"].fill_null(False).arg_true().first()).row(0)
    if far_row is not None:
        r = frame.row(int(far_row), named=True)
        raise InputError(source, f"vehicle {r['agent_id']} of log {r['log_id']!r} at frame {r['frame']}: position "
                                 f"({r['x']:.6g}, {r['y']:.6g}) m is beyond +-{MAX_COORDINATE:.0e} m, "
                                 "not a road coordinate")
    if back_row is not None:
        r, q = frame.row(int(back_row) - 1, named=True), frame.row(int(back_row), named=True)
        raise InputError(source, f"vehicle {q['agent_id']} of log {q['log_id']!r}: t goes from {r['t']:.6g} s at "
                                 f"frame {r['frame']} to {q['t']:.6g} s at frame {q['frame']}; time must increase "
                                 "with the frame")


def _listed(n: int, items: list[str]) -> str:
    more = f"; and {n - len(items)} more" if n > len(items) else ""
    return "; ".join(items) + more


def check(frame: pl.DataFrame, site_of: Mapping[str, str | None] | None = None,
          source: str | Path | None = None) -> Findings:
    """Check a validated, sorted agent-state frame (see the module docstring).

    ``site_of`` maps log_id -> site name (``meta["logs"][id]["site"]``), for the lane check.
    Raises InputError for the errors; returns the warnings' counts, lines and examples.
    """
    masks = _masks(tuple(sorted((str(k), None if v is None else str(v)) for k, v in (site_of or {}).items())))
    first_pass = {**masks, **_MAY_BE_FLAGGED}  # lazy: common subexpressions (the shifts) are computed once
    flagged = frame.lazy().select(m.fill_null(False).any().alias(k) for k, m in first_pass.items()).collect()
    flagged = flagged.row(0, named=True)
    if flagged["far"] or flagged["backwards"]:
        _raise_errors(frame, masks, source)
    if not any(flagged[k] for k in KINDS):  # the common case: one pass over the frame, nothing to report
        return Findings(dict.fromkeys(KINDS, 0), [], {k: [] for k in KINDS})
    where = f"{source}: " if source is not None else ""
    # details, only for a frame with findings: one pass for every derived column, then small filters
    marked = frame.with_columns(
        _prev("frame").alias("from_frame"), (pl.col("t") - _prev("t")).alias("dt"),
        ((pl.col("x") - _prev("x")) ** 2 + (pl.col("y") - _prev("y")) ** 2).sqrt().alias("step"),
        (0.5 * (pl.col("speed") + _prev("speed"))).alias("mean_speed"),
        _first_of_vehicle("length").alias("first_length"), _first_of_vehicle("width").alias("first_width"),
        *(masks[k].fill_null(False).alias(f"_{k}") for k in KINDS))
    found = {
        "implausible_steps": marked.filter("_implausible_steps").select(
            "log_id", "agent_id", "from_frame", "frame", "step", "dt", "mean_speed"),
        "dimension_changes": marked.filter("_dimension_changes").group_by("log_id", "agent_id", maintain_order=True)
        .agg(pl.col("frame", "length", "width", "first_length", "first_width").first()),
        "unknown_lanes": marked.filter("_unknown_lanes").select("log_id", "agent_id", "frame", "lane"),
    }
    steps, dims, lanes = (found[k] for k in KINDS)

    counts = {kind: found[kind].height for kind in KINDS}
    examples = {kind: found[kind].head(MAX_LISTED).to_dicts() for kind in KINDS}
    lines = []
    if steps.height:
        items = [f"log {r['log_id']!r} vehicle {r['agent_id']} frame {r['from_frame']}->{r['frame']}: "
                 f"{r['step']:.4g} m in {r['dt']:.4g} s at {r['mean_speed']:.4g} m/s"
                 for r in examples["implausible_steps"]]
        lines.append(f"{where}{steps.height} position step(s) disagree with the logged speed by more than "
                     f"{STEP_TOLERANCE} m (plus the acceleration and turning allowances of docs/io.md), rows kept: "
                     + _listed(steps.height, items))
    if dims.height:
        items = [f"log {r['log_id']!r} vehicle {r['agent_id']} frame {r['frame']}: "
                 f"{r['length']:.4g} x {r['width']:.4g} m, first {r['first_length']:.4g} x {r['first_width']:.4g} m"
                 for r in examples["dimension_changes"]]
        lines.append(f"{where}{dims.height} vehicle(s) change length or width by more than "
                     f"{DIMENSION_TOLERANCE:.0%} of their first value, rows kept: " + _listed(dims.height, items))
    if lanes.height:
        items = [f"log {r['log_id']!r} vehicle {r['agent_id']} frame {r['frame']}: lane {r['lane']}"
                 for r in examples["unknown_lanes"]]
        lines.append(f"{where}{lanes.height} row(s) of {lanes['agent_id'].n_unique()} vehicle(s) have a lane id the "
                     "site's documented layout lacks (docs/io.md, lane meanings), rows kept: "
                     + _listed(lanes.height, items))
    return Findings(counts, lines, examples)


def apply(log, source: str | Path | None = None):
    """Run :func:`check` on an :class:`~loganalytics.io.ImportedLog`: counts go to ``meta["warnings"]``
    (replacing those of an earlier check stored in a re-imported frame), the lines to
    ``log.warnings``, the details to ``meta["plausibility"]``. Returns ``log``."""
    site_of = {k: (v or {}).get("site") for k, v in (log.meta.get("logs") or {}).items() if isinstance(v, Mapping)}
    found = check(log.frame, site_of, source if source is not None else log.meta.get("source"))
    log.meta["warnings"] = {**(log.meta.get("warnings") or {}), **found.counts}
    log.meta["plausibility"] = found.meta()
    log.warnings.extend(found.warnings)
    return log
