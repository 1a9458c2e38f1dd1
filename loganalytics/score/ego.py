"""The per-ego minimum over contenders: how safe each ego was in each frame, per concept."""

from __future__ import annotations

import polars as pl

from loganalytics.score.columns import KEY_COLUMNS, scored_suffixes


def ego_safety(scored: pl.DataFrame | pl.LazyFrame) -> pl.DataFrame | pl.LazyFrame:
    """Per ``(log_id, frame, ego_id)``: the minimum over contenders, per concept.

    Columns: ``log_id, frame, t, ego_id, n_contenders`` and per concept suffix ``c``:
    ``min_value_<c>`` (null when no contender was inside the grid), ``worst_other_<c>`` (the
    contender attaining it, lowest id on ties), ``unsafe_<c>`` (``min_value_<c> < 0``),
    ``n_unsafe_<c>`` and ``n_inside_<c>``. Returns the same kind (eager or lazy) it was given.
    """
    lazy = scored.lazy()
    names = lazy.collect_schema().names()
    aggs: list[pl.Expr] = [pl.col("t").first(), pl.len().cast(pl.UInt32).alias("n_contenders")]
    post: list[pl.Expr] = []
    suffixes = scored_suffixes(names)
    for s in suffixes:
        v = pl.col(f"value_{s}")
        aggs += [
            v.min().alias(f"min_value_{s}"),
            pl.col("other_id").sort_by(v, nulls_last=True, maintain_order=True).first().alias(f"worst_other_{s}"),
            pl.col(f"unsafe_{s}").sum().cast(pl.UInt32).alias(f"n_unsafe_{s}"),
            pl.col(f"inside_{s}").sum().cast(pl.UInt32).alias(f"n_inside_{s}"),
        ]
        post += [
            pl.when(pl.col(f"min_value_{s}").is_not_null()).then(pl.col(f"worst_other_{s}")).alias(f"worst_other_{s}"),
            (pl.col(f"min_value_{s}") < 0).alias(f"unsafe_{s}"),
        ]
    out = (
        lazy.sort(list(KEY_COLUMNS))
        .group_by(["log_id", "frame", "ego_id"], maintain_order=True)
        .agg(aggs)
        .with_columns(post)
        .select(["log_id", "frame", "t", "ego_id", "n_contenders",
                 *[f"{k}_{s}" for s in suffixes
                   for k in ("min_value", "worst_other", "unsafe", "n_unsafe", "n_inside")]])
    )
    return out.collect() if isinstance(scored, pl.DataFrame) else out
