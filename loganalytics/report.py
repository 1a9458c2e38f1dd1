"""Report tables and the dashboard of a scored file (paper Tables II and III, docs/design.md §7-8).

- :func:`percentile_table`: per concept, mean and the 0/5/50/95/100th percentiles of ``V`` over
  the in-grid pair states (numpy's default linear interpolation between order statistics), and
  their count ``n`` (paper Table III);
- :func:`log_confusion`: Table II's safe/unsafe cross-classification against the reference
  (WC-HJ), counted over the log's own pair states inside both grids, in percent;
- :func:`write_report`: ``percentiles.csv`` (the concepts' rows, then those of the surrogate
  safety measures ttc, thw, drac, :func:`loganalytics.ssm.ssm_percentiles`), ``percentiles.md``,
  ``confusion.csv`` (the tables' volumetric matrix, :func:`loganalytics.tables.confusion`),
  ``log_confusion.csv``, ``events.csv`` (one row per unsafe episode per concept,
  :func:`loganalytics.events.events`, with the responsibility columns), ``ttc_share.csv`` (per
  concept, the share of its episodes whose minimum TTC was below 1.5 s, :func:`loganalytics.ssm.ttc_share`),
  ``counts.csv`` (pair-state, oversize and episode counts per concept, :func:`loganalytics.events.counts`),
  ``compliance.csv`` (per concept with a safe set, how often the ego's observed control lay in it where
  ``|V| <= 0.5``, :func:`loganalytics.responsibility.compliance_summary`)
  and ``dashboard.html`` into one directory, atomically.

The module is also callable: ``loganalytics.report(scored, out)`` is :func:`loganalytics.api.report`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics._callable import callable_as
from loganalytics.errors import InputError
from loganalytics.score import STATE_COLUMNS, inside_column, unsafe_column, value_column

PERCENTILES = (0, 5, 50, 95, 100)
PERCENTILE_COLUMNS = ("concept", "mean", *(f"p{q}" for q in PERCENTILES), "n")
CONFUSION_COLUMNS = ("concept", "ref_safe_safe", "ref_safe_unsafe", "ref_unsafe_safe", "ref_unsafe_unsafe")
REPORT_FILES = ("percentiles.csv", "percentiles.md", "confusion.csv", "log_confusion.csv", "events.csv",
                "ttc_share.csv", "counts.csv", "compliance.csv", "dashboard.html")
#: The per-pair measures whose percentiles follow the concepts' in percentiles.csv, with their units.
MEASURE_LABELS = {"ttc": "TTC (s)", "thw": "THW (s)", "drac": "DRAC (m/s^2)"}


def percentile_table(scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str]) -> pl.DataFrame:
    """One row per concept: ``concept, mean, p0, p5, p50, p95, p100, n`` over non-null ``value_<c>``.

    Statistics are computed in float64 from the stored float32 values; a concept without any
    in-grid state gets nulls and ``n = 0``.
    """
    lazy = scored.lazy()
    rows = []
    for c in concepts:
        v = pl.col(value_column(c)).cast(pl.Float64).drop_nulls()
        stats = [v.mean().alias("mean"),
                 *(v.quantile(q / 100, interpolation="linear").alias(f"p{q}") for q in PERCENTILES),
                 v.len().cast(pl.Int64).alias("n")]
        rows.append(lazy.select(stats).collect().with_columns(pl.lit(c).alias("concept")))
    schema = {"concept": pl.String, **{k: pl.Float64 for k in PERCENTILE_COLUMNS[1:-1]}, "n": pl.Int64}
    if not rows:
        return pl.DataFrame(schema=schema)
    return pl.concat(rows).select(PERCENTILE_COLUMNS).cast(schema)


def percentiles_markdown(table: pl.DataFrame, labels: Mapping[str, str] | None = None, digits: int = 2) -> str:
    """Paper Table III as a markdown table (values rounded to ``digits``)."""
    labels = labels or {}
    head = "| concept | mean | " + " | ".join(f"p{q}" for q in PERCENTILES) + " | n |"
    rule = "| --- " * (len(PERCENTILES) + 3) + "|"
    lines = [head, rule]
    for row in table.iter_rows(named=True):
        cells = [labels.get(row["concept"], row["concept"])]
        cells += ["" if row[k] is None else f"{row[k]:.{digits}f}" for k in PERCENTILE_COLUMNS[1:-1]]
        cells.append(f"{row['n']:,}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def log_confusion(scored: pl.DataFrame | pl.LazyFrame, concepts: Sequence[str],
                  reference: str = "wc-hj") -> pl.DataFrame:
    """Table II's form over the log's pair states (percent), the reference concept first.

    Counted over the pair states inside both the reference's and the concept's grid
    (``n_pairs``); ``not_covered`` is the percent of the reference's in-grid states that lie
    outside the concept's grid. ``ref_<reference class>_<concept class>``; safe means ``V >= 0``.
    """
    if reference not in concepts:
        raise ValueError(f"log_confusion needs the reference concept {reference!r}; scored: {', '.join(concepts)}")
    lazy = scored.lazy()
    ref_u, ref_in = pl.col(unsafe_column(reference)), pl.col(inside_column(reference))
    order = [reference] + [c for c in concepts if c != reference]
    rows = []
    for c in order:
        u, both = pl.col(unsafe_column(c)), ref_in & pl.col(inside_column(c))
        n = both.sum()

        def pct(mask: pl.Expr, n: pl.Expr = n, both: pl.Expr = both) -> pl.Expr:
            return pl.when(n > 0).then(100.0 * (both & mask).sum() / n)

        rows.append(lazy.select(
            pl.lit(c).alias("concept"),
            pct(~ref_u & ~u).alias("ref_safe_safe"),
            pct(~ref_u & u).alias("ref_safe_unsafe"),
            pct(ref_u & ~u).alias("ref_unsafe_safe"),
            pct(ref_u & u).alias("ref_unsafe_unsafe"),
            pl.when(ref_in.sum() > 0).then(100.0 * (ref_in & ~pl.col(inside_column(c))).sum() / ref_in.sum())
              .alias("not_covered"),
            n.cast(pl.Int64).alias("n_pairs"),
        ).collect())
    schema = {"concept": pl.String, **{k: pl.Float64 for k in CONFUSION_COLUMNS[1:]},
              "not_covered": pl.Float64, "n_pairs": pl.Int64}
    return pl.concat(rows).cast(schema)


def report_columns(meta: Mapping[str, Any], available: Sequence[str]) -> list[str]:
    """The scored columns the report reads (keys, time, lanes, measures, per-concept triples)."""
    want = ["log_id", "frame", "t", "ego_id", "other_id", "ego_lane", "other_lane", "lane_relation", "ttc", "thw",
            "drac", "oversize", *STATE_COLUMNS, "steer_a", "accel_a"]  # states and controls: compliance.csv
    for c in meta["concepts"]:
        want += [value_column(c), unsafe_column(c), inside_column(c)]
    return [c for c in want if c in available]


def resolve_tables_dir(meta: Mapping[str, Any], tables_dir: str | os.PathLike | None) -> Path:
    """``tables_dir`` if given, else the directory the scores were made from (if it still exists), else the default."""
    from loganalytics import tables as tables_mod

    if tables_dir is not None:
        return Path(tables_dir)
    recorded = meta.get("tables_dir")
    if recorded and Path(recorded).is_dir():
        return Path(recorded)
    return tables_mod.default_dir()


def _csv(frame: pl.DataFrame) -> str:
    return frame.write_csv(float_precision=6)


def _check_replaceable(out_dir: Path) -> None:
    """The report replaces ``out_dir`` whole: refuse a file, or a directory holding anything but a report."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(out_dir, "exists and is not a directory")
    if out_dir.is_dir():
        foreign = sorted(p.name for p in out_dir.iterdir() if p.name not in (*REPORT_FILES, "png"))
        if foreign:
            raise InputError(out_dir, f"is not empty and not a previous report (holds {', '.join(foreign[:3])}"
                                      f"{', ...' if len(foreign) > 3 else ''}); choose a new directory")


def write_report(scored_path: str | os.PathLike, out_dir: str | os.PathLike, tables_dir=None,
                 dashboard: str | os.PathLike | None = None, png: bool = False, reference: str = "wc-hj",
                 notify=None) -> list[Path]:
    """Write the report of a scored file into ``out_dir`` (replaced atomically); returns the files' paths.

    The tables (``tables_dir``, see :func:`resolve_tables_dir`) must be the ones the scores were
    made with (checksums are compared). ``png`` also exports each dashboard panel as a PNG when
    kaleido and a Chromium are available; otherwise ``notify`` gets a one-line reason.
    """
    from loganalytics import tables as tables_mod
    from loganalytics.score import ScoredFile
    from loganalytics.viz import dashboard as dash

    scored_file = ScoredFile(scored_path)
    definition = dash.load_definition(dashboard)
    _check_reference(scored_file.concepts, reference, scored_file.path)
    directory = resolve_tables_dir(scored_file.meta, tables_dir)
    tables = tables_mod.load_dir(directory)
    scored_file.check_tables(tables, directory)
    columns = report_columns(scored_file.meta, scored_file.columns)
    groups = list(scored_file.row_groups(columns))  # one group converted at a time
    frame = pl.concat(groups, how="vertical", rechunk=False) if groups else scored_file.read(columns)
    del groups
    episodes = file_events(scored_file, frame, tables)
    return write_frame_report(frame, scored_file.meta, tables, out_dir, definition=definition, png=png,
                              reference=reference, notify=notify, episodes=episodes)


def file_events(scored_file, frame: pl.DataFrame, tables: Mapping[str, Any]) -> pl.DataFrame:
    """:func:`loganalytics.events.events` of a scored file whose report columns are ``frame``, with the
    responsibility flags computed at the pair states of the episodes' lookback windows, read one row group
    at a time (the states and controls of every row are never in memory together)."""
    from loganalytics import events as events_mod

    concepts = list(scored_file.concepts)
    episodes = events_mod.events(frame, concepts)
    needed = [c for c in ("log_id", "frame", "t", "ego_id", "other_id", *events_mod.FLAG_INPUTS, "value_hocbf_hj")
              if c in scored_file.columns]
    stored_b = {"accel_b", "steer_b"} <= set(needed)
    required = (*events_mod.FLAG_INPUTS[:6], *events_mod.EGO_CONTROLS)  # the states and the ego's controls
    if episodes.height == 0 or any(c not in needed for c in required):
        return episodes
    windows, contender = [], []
    for group in scored_file.row_groups(needed):  # a dense frame's reversed pair may sit in another group
        windows.append(events_mod.lookback_rows(group, episodes))
        if not stored_b:
            contender.append(events_mod.contender_controls(group, episodes))
    window = pl.concat(windows, how="vertical") if windows else scored_file.read(needed).head(0)
    if not stored_b:
        controls = pl.concat(contender, how="vertical").unique(subset=["log_id", "frame", "ego_id", "other_id"],
                                                               keep="first")
        window = events_mod.with_contender_controls(window, controls)
    return events_mod.with_responsibility(episodes, events_mod.state_flags(window, tables))


def write_frame_report(frame: pl.DataFrame, meta: Mapping[str, Any], tables: Mapping[str, Any],
                       out_dir: str | os.PathLike, *, definition: Mapping[str, Any] | None = None, png: bool = False,
                       reference: str = "wc-hj", notify=None, episodes: pl.DataFrame | None = None) -> list[Path]:
    """Write the report of scored rows ``frame`` (metadata ``meta``, the scored file's, with its
    ``concepts``, ``tables`` and ``window``) made with ``tables`` into ``out_dir``, atomically.

    ``definition``: a loaded dashboard definition (default: the shipped one); ``episodes``: the
    :func:`loganalytics.events.events` table when already computed (default: from ``frame``, with
    the responsibility flags from ``tables``). See :func:`write_report`.
    """
    from loganalytics import events as events_mod
    from loganalytics import responsibility, ssm
    from loganalytics import tables as tables_mod
    from loganalytics.atomic import atomic_dir
    from loganalytics.viz import dashboard as dash

    definition = dash.load_definition() if definition is None else definition
    concepts = list(meta["concepts"])
    _check_reference(concepts, reference, None)
    all_tables = tables
    tables = {c: tables[c] for c in concepts}
    percentiles = percentile_table(frame, concepts)
    if episodes is None:
        episodes = events_mod.events(frame, concepts, tables=all_tables)
    measures = ssm.ssm_percentiles(frame)
    counts = events_mod.counts(frame, episodes, concepts)
    compliance = responsibility.compliance_summary(frame, tables)
    share = ssm.ttc_share(episodes).join(pl.DataFrame({"concept": concepts}), on="concept", how="right") \
        .select("concept", "episodes", "with_ttc", "below", "threshold_s", "share_below") \
        .with_columns(pl.col("episodes", "with_ttc", "below").fill_null(0),
                      pl.col("threshold_s").fill_null(ssm.TTC_THRESHOLD_S))
    labels = {c: dash.concept_style(definition, c, i)["label"] for i, c in enumerate(concepts)}
    table_confusion = tables_mod.confusion(tables, reference=reference)
    own_confusion = log_confusion(frame, concepts, reference)
    context = dash.Context(scored=frame, meta=meta, tables=tables, percentiles=percentiles,
                           log_confusion=own_confusion, table_confusion=table_confusion,
                           definition=definition, reference=reference, events=episodes, ssm=measures)
    figures = dash.build_figures(context)
    html = dash.render_html(context, figures)

    out_dir = Path(out_dir)
    _check_replaceable(out_dir)
    with atomic_dir(out_dir) as tmp:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; a report is an ordinary directory
        (tmp / "percentiles.csv").write_text(_csv(pl.concat([percentiles, measures])), encoding="utf-8")
        (tmp / "percentiles.md").write_text(percentiles_markdown(pl.concat([percentiles, measures]),
                                                                 {**labels, **MEASURE_LABELS}), encoding="utf-8")
        (tmp / "events.csv").write_text(_csv(episodes), encoding="utf-8")
        (tmp / "ttc_share.csv").write_text(_csv(share), encoding="utf-8")
        (tmp / "counts.csv").write_text(_csv(counts), encoding="utf-8")
        (tmp / "compliance.csv").write_text(_csv(compliance), encoding="utf-8")
        (tmp / "confusion.csv").write_text(_csv(table_confusion), encoding="utf-8")
        (tmp / "log_confusion.csv").write_text(_csv(own_confusion), encoding="utf-8")
        (tmp / "dashboard.html").write_text(html, encoding="utf-8")
        if png:
            reason = dash.export_png(figures, tmp / "png")
            if reason and notify:
                notify(f"PNG export skipped: {reason}")
    return sorted(p for p in out_dir.rglob("*") if p.is_file())


def _check_reference(concepts: Sequence[str], reference: str, path: Path | None) -> None:
    if reference not in concepts:
        raise InputError(path, f"{'was not' if path else 'not'} scored with the reference concept {reference!r} (has "
                               f"{', '.join(concepts)}); re-score with it to compare against it")


__all__ = ["CONFUSION_COLUMNS", "MEASURE_LABELS", "PERCENTILES", "PERCENTILE_COLUMNS", "REPORT_FILES", "file_events",
           "log_confusion",
           "percentile_table", "percentiles_markdown", "report_columns", "resolve_tables_dir", "write_frame_report",
           "write_report"]

callable_as(__name__, "loganalytics.api:report")  # loganalytics.report(scored, out) is the API's report
