"""Surrogate safety measures per pair state: time to collision, time headway, deceleration to avoid a crash.

Defined for a contender ahead in the same lane (``lane_relation == "same"`` and ``dx > 0``;
road frame, centres, docs/design.md §2), with

    gap     = dx - (length_a + length_b) / 2                         (m, bumper to bumper)
    closing = v_a cos(theta_a) - v_b cos(theta_b)                    (m/s, > 0: the ego gains)

- ``ttc``  = gap / closing          (s)     when closing > 0 and gap > 0, else null;
- ``thw``  = gap / (v_a cos theta_a) (s)    when v_a cos theta_a > :data:`MIN_HEADWAY_SPEED` and gap > 0, else null;
- ``drac`` = closing^2 / (2 gap)   (m/s^2) when closing > 0 and gap > 0, else 0;

and null (all three) for every other pair: other lane relations, an unknown relation, a
contender behind or level (``dx <= 0``). ``gap <= 0`` in the same lane means the two boxes
overlap along the road (in NGSIM, usually a length or position error): ttc and thw are null
and drac is 0 there, as defined; count such states with ``gap`` before reading drac's zeros.

:func:`surrogate_measures` is the array kernel (numpy, vectorized); :func:`with_ssm` adds the
columns to a pair frame that carries ``length_a`` and ``length_b``; :func:`ssm_percentiles` is
the report's summary in the percentile table's columns; :func:`ttc_share` the share of unsafe
episodes whose minimum TTC was below a threshold.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl

MIN_HEADWAY_SPEED = 0.1  # m/s: below this the headway is not defined (a stopped ego)
TTC_THRESHOLD_S = 1.5  # s: the usual critical TTC of the traffic-conflict literature
MEASURES = ("ttc", "thw", "drac")
UNITS = {"ttc": "s", "thw": "s", "drac": "m/s^2"}
PERCENTILES = (0, 5, 50, 95, 100)  # as loganalytics.report.PERCENTILES
PERCENTILE_COLUMNS = ("concept", "mean", *(f"p{q}" for q in PERCENTILES), "n")


def surrogate_measures(dx, theta_a, v_a, theta_b, v_b, length_a, length_b, same_lane) -> tuple[np.ndarray, ...]:
    """``(ttc, thw, drac)``, each (N,) float64 with NaN where the measure is null (see the module docstring).

    Inputs broadcast to (N,): ``dx`` (m), headings (rad), speeds (m/s), lengths (m), ``same_lane`` bool.
    """
    dx, theta_a, v_a, theta_b, v_b, length_a, length_b = (np.asarray(v, dtype=np.float64) for v in
                                                          (dx, theta_a, v_a, theta_b, v_b, length_a, length_b))
    same_lane = np.asarray(same_lane, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        ahead = same_lane & (dx > 0)
        gap = dx - 0.5 * (length_a + length_b)
        ego_speed = v_a * np.cos(theta_a)
        closing = ego_speed - v_b * np.cos(theta_b)
        open_gap = ahead & (gap > 0)
        approaching = open_gap & (closing > 0)
        ttc = np.where(approaching, gap / closing, np.nan)
        thw = np.where(open_gap & (ego_speed > MIN_HEADWAY_SPEED), gap / ego_speed, np.nan)
        drac = np.where(approaching, closing * closing / (2.0 * gap), np.where(ahead, 0.0, np.nan))
    return ttc, thw, drac


def ssm_series(dx, theta_a, v_a, theta_b, v_b, length_a, length_b, same_lane) -> list[pl.Series]:
    """:func:`surrogate_measures` as three Float64 series named ``ttc, thw, drac`` with nulls (not NaN)."""
    return [pl.Series(name, values, dtype=pl.Float64, nan_to_null=True)
            for name, values in zip(MEASURES, surrogate_measures(dx, theta_a, v_a, theta_b, v_b, length_a,
                                                                 length_b, same_lane), strict=True)]


def with_ssm(pairs: pl.DataFrame) -> pl.DataFrame:
    """``pairs`` plus ``ttc, thw, drac``.

    Needs ``dx, theta_a, v_a, theta_b, v_b, length_a, length_b, lane_relation``."""
    missing = [c for c in ("dx", "theta_a", "v_a", "theta_b", "v_b", "length_a", "length_b", "lane_relation")
               if c not in pairs.columns]
    if missing:
        raise ValueError(f"with_ssm: the pair frame lacks {', '.join(missing)} (pairs must carry the vehicle lengths)")
    col = {c: pairs.get_column(c).cast(pl.Float64).to_numpy()
           for c in ("dx", "theta_a", "v_a", "theta_b", "v_b", "length_a", "length_b")}
    same = (pairs.get_column("lane_relation") == "same").fill_null(False).to_numpy()
    return pairs.with_columns(ssm_series(**col, same_lane=same))


def ssm_percentiles(scored: pl.DataFrame | pl.LazyFrame, measures: Sequence[str] = MEASURES) -> pl.DataFrame:
    """One row per measure (``concept`` = its name), ``mean, p0, p5, p50, p95, p100, n`` over its non-null
    values, with the same estimator as ``report.percentile_table`` (linear interpolation), so the rows
    can be appended to the concepts' table. Measures absent from ``scored`` are left out."""
    lazy = scored.lazy()
    names = lazy.collect_schema().names()
    rows = []
    for m in (m for m in measures if m in names):
        v = pl.col(m).cast(pl.Float64).drop_nulls()
        stats = [v.mean().alias("mean"), *(v.quantile(q / 100, interpolation="linear").alias(f"p{q}")
                                           for q in PERCENTILES), v.len().cast(pl.Int64).alias("n")]
        rows.append(lazy.select(stats).collect().with_columns(pl.lit(m).alias("concept")))
    schema = {"concept": pl.String, **{k: pl.Float64 for k in PERCENTILE_COLUMNS[1:-1]}, "n": pl.Int64}
    return pl.concat(rows).select(PERCENTILE_COLUMNS).cast(schema) if rows else pl.DataFrame(schema=schema)


def ttc_share(episodes: pl.DataFrame, threshold_s: float = TTC_THRESHOLD_S) -> pl.DataFrame:
    """Per concept of an :func:`loganalytics.events.events` frame: ``episodes``, ``with_ttc`` (episodes with a
    defined TTC at some state), ``below`` (minimum TTC < ``threshold_s``) and ``share_below`` = below / episodes
    (null without episodes). Concepts keep their order of first appearance."""
    return (episodes.group_by("concept", maintain_order=True)
            .agg(pl.len().cast(pl.Int64).alias("episodes"),
                 pl.col("min_ttc").is_not_null().sum().cast(pl.Int64).alias("with_ttc"),
                 (pl.col("min_ttc") < threshold_s).sum().cast(pl.Int64).alias("below"))
            .with_columns(pl.lit(float(threshold_s)).alias("threshold_s"),
                          pl.when(pl.col("episodes") > 0).then(pl.col("below") / pl.col("episodes"))
                            .alias("share_below")))


__all__ = ["MEASURES", "MIN_HEADWAY_SPEED", "PERCENTILE_COLUMNS", "TTC_THRESHOLD_S", "UNITS", "ssm_percentiles",
           "ssm_series", "surrogate_measures", "ttc_share", "with_ssm"]
