"""The Python API: the toolkit's jobs as functions, at the top level of ``loganalytics``.

>>> import loganalytics as la
>>> log = la.import_log("examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv")
>>> log.meta["format"], log.frame.columns[:4]
('ngsim-tidy', ['log_id', 'agent_id', 'frame', 't'])
>>> tables = la.load_tables()                       # the shipped value tables
>>> list(tables)
['wc-hj', 'hocbf-hj', 'brake', 'constant']
>>> scored = la.score(log, tables)                  # one row per ordered pair per frame
>>> scored.columns[:5], scored.height > 0
(['log_id', 'frame', 't', 'ego_id', 'other_id'], True)
>>> table = la.percentiles(scored)                  # paper Table III
>>> table.columns
['concept', 'mean', 'p0', 'p5', 'p50', 'p95', 'p100', 'n']
>>> bool((table["p0"] <= table["p50"]).all() and (table["p50"] <= table["p100"]).all())
True

>>> episodes = la.events(scored)                    # one row per unsafe episode per concept
>>> episodes.columns[:4]
['concept', 'log_id', 'ego_id', 'other_id']
>>> bool((episodes["duration"] >= 0).all() and (episodes["min_value"] < 0).all())
True

``la.report(scored, out)`` writes the report directory; ``la.timeline(scored_file, log,
save=...)`` a rerun recording of it; ``la.synthesize`` solves a concept into a value table
(:func:`loganalytics.reach.synthesize`, here the exact Brake closed form at the nodes of a
small grid):

>>> la.synthesize("brake", grid=(5, 5, 3, 3, 3, 3), method="closed-form", progress=False).shape
(5, 5, 3, 3, 3, 3)

``import_log`` is :func:`loganalytics.io.import_log` and ``synthesize`` is
:func:`loganalytics.reach.synthesize`; the others are defined here, each listed in
``loganalytics.API``.

Logs and frames come in once, at the boundary: a path (any format ``loganalytics import``
reads), an :class:`~loganalytics.io.ImportedLog`, or a polars or pandas frame in the normalized
agent-state schema (docs/design.md §8), checked and converted to polars before anything else.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import polars as pl

    from loganalytics.io import ImportedLog
    from loganalytics.tables import TableSet

PathLike = str | os.PathLike

__all__ = ["events", "load_tables", "percentiles", "report", "score", "timeline"]


def load_tables(directory: PathLike | None = None) -> TableSet:
    """Every value table of ``directory`` (default: the shipped ones), in the paper's concept order.

    >>> import loganalytics as la
    >>> t = la.load_tables()
    >>> t["wc-hj"].shape == t["brake"].shape
    True
    """
    from loganalytics.score import select_tables

    return select_tables(directory)[1]


def score(log: PathLike | ImportedLog | pl.DataFrame | Any, tables: TableSet | PathLike | None = None
          ) -> pl.DataFrame:
    """The scored frame of a log: one row per ordered pair (ego, contender) per frame in the pair
    window, with ``value_<c>`` (float32), ``unsafe_<c>`` and ``inside_<c>`` for every concept ``c``
    of ``tables`` (the HJ concepts looked up in their grids, null outside; Brake and Constant exact
    at every state, by their closed forms), the measures ``ttc``, ``thw``, ``drac``, ``oversize``
    and the observed controls (docs/score.md), sorted by log, frame, ego, contender.

    ``log``: a path, an :class:`~loganalytics.io.ImportedLog`, or a polars or pandas frame in the
    normalized schema. ``tables``: a :class:`~loganalytics.tables.TableSet`, a mapping of
    concepts to tables, or a directory (default: the shipped tables). A frame carries no site,
    so ``lane_relation`` counts lanes adjacent when their ids differ by one; a path or an
    ImportedLog follows the site's lane layout when the importer knew it.

    >>> import loganalytics as la, polars as pl
    >>> frame = pl.DataFrame({"log_id": "x", "agent_id": [1, 2], "frame": 0, "t": 0.0, "x": [0.0, 6.0],
    ...                       "y": 0.0, "heading": 0.0, "speed": [20.0, 10.0], "accel": 0.0, "steer": 0.0,
    ...                       "lane": 1, "length": 4.5, "width": 1.8})
    >>> row = la.score(frame).filter(pl.col("ego_id") == 1)     # ego 1 closes at 10 m/s on car 2, 6 m ahead
    >>> row["unsafe_brake"].item(), row["unsafe_constant"].item()
    (True, True)
    """
    from loganalytics.score import lane_adjacency, score_frame
    from loganalytics.score.kernel import as_table_set

    frame, meta = _agent_frame(log)
    table_set = as_table_set(tables) if isinstance(tables, Mapping) else load_tables(tables)
    return score_frame(frame, table_set, adjacency=lane_adjacency(meta))


def percentiles(scored: pl.DataFrame | pl.LazyFrame | PathLike) -> pl.DataFrame:
    """Paper Table III: per concept, ``concept, mean, p0, p5, p50, p95, p100, n`` of ``V`` over the
    in-grid pair states of a scored frame (or scored file). See :func:`loganalytics.report.percentile_table`."""
    from loganalytics.report import percentile_table

    frame, concepts = _scored_frame(scored)
    return percentile_table(frame, concepts)


def report(scored: pl.DataFrame | PathLike, out: PathLike, tables: TableSet | PathLike | None = None, *,
           dashboard: PathLike | None = None, png: bool = False, reference: str = "wc-hj", notify=None) -> list[Path]:
    """Write the report directory ``out`` (percentiles.csv/.md, confusion.csv, log_confusion.csv,
    dashboard.html; replaced atomically) of a scored file or frame; returns the files written.

    For a scored file, ``tables`` (a directory, default the one it records, else the shipped
    ones) must be the tables it was scored with (checked by checksum). For a frame, ``tables``
    (a TableSet or a directory, default the shipped ones) are taken to be the ones it was
    scored with. ``dashboard``: a definition JSON (default the shipped one); ``png``: also each
    panel as a PNG, when kaleido and a Chromium are there (else ``notify`` gets the reason).
    """
    from loganalytics import report as report_mod
    from loganalytics.errors import InputError
    from loganalytics.score import pair_window, scored_metadata, scored_suffixes, suffix
    from loganalytics.score.kernel import as_table_set
    from loganalytics.viz import dashboard as dash

    if _is_path(scored):
        if isinstance(tables, Mapping):
            raise TypeError("report of a scored file takes the tables' directory (it checks them by checksum)")
        return report_mod.write_report(scored, out, tables_dir=tables, dashboard=dashboard, png=png,
                                       reference=reference, notify=notify)
    frame, _ = _scored_frame(scored)
    table_set = as_table_set(tables) if isinstance(tables, Mapping) else load_tables(tables)
    by_suffix = {suffix(c): c for c in table_set}
    suffixes = scored_suffixes(frame.collect_schema().names())
    unknown = [s for s in suffixes if s not in by_suffix]
    if unknown:
        raise InputError(None, f"the scored frame has value_ column(s) for {', '.join(unknown)}, which the tables "
                               f"({', '.join(table_set)}) do not have")
    used = as_table_set({by_suffix[s]: table_set[by_suffix[s]] for s in suffixes})
    meta = scored_metadata(used, [], pair_window(used))
    return report_mod.write_frame_report(frame.lazy().collect(), meta, used, out,
                                         definition=dash.load_definition(dashboard), png=png, reference=reference,
                                         notify=notify)


def events(scored: pl.DataFrame | pl.LazyFrame | PathLike, tables: TableSet | PathLike | None = None
           ) -> pl.DataFrame:
    """The unsafe-episode table of a scored frame or scored file: one row per maximal run of frames in
    which one ordered pair is unsafe under a concept, worst first per concept, with the responsibility
    columns (:func:`loganalytics.events.events`; columns :data:`loganalytics.events.EVENT_COLUMNS`,
    docs/events.md). The same rows as the report's ``events.csv``.

    ``tables``: where the responsibility flags' HOCBF-HJ table comes from. For a scored file, a
    directory (default: the one it records, else the shipped ones), checked against the file by
    checksum; for a frame, a TableSet or a directory (default: the shipped tables).

    >>> import loganalytics as la, polars as pl
    >>> frame = pl.DataFrame({"log_id": "x", "agent_id": [1, 1, 2, 2], "frame": [0, 1, 0, 1], "t": [0.0, 0.1] * 2,
    ...                       "x": [0.0, 2.0, 9.0, 10.0], "y": 0.0, "heading": 0.0, "speed": [20.0, 20.0, 10.0, 10.0],
    ...                       "accel": 0.0, "steer": 0.0, "lane": 1, "length": 4.5, "width": 1.8})
    >>> ev = la.events(la.score(frame))   # ego 1 closes at 10 m/s on car 2: one two-frame Brake episode
    >>> ev.filter((pl.col("concept") == "brake") & (pl.col("ego_id") == 1)).select("frames", "duration").row(0)
    (2, 0.1)
    """
    from loganalytics import events as events_mod
    from loganalytics import report as report_mod

    if _is_path(scored):
        from loganalytics import tables as tables_mod
        from loganalytics.score import ScoredFile

        if isinstance(tables, Mapping):
            raise TypeError("events of a scored file takes the tables' directory (it checks them by checksum)")
        file = ScoredFile(scored)
        directory = report_mod.resolve_tables_dir(file.meta, tables)
        table_set = tables_mod.load_dir(directory)
        file.check_tables(table_set, directory)
        wanted = [c for c in ("log_id", "frame", "t", "ego_id", "other_id", "ego_lane", "other_lane", "lane_relation",
                              "ttc", "oversize") if c in file.columns]
        frame = file.read(wanted + [c for k in file.concepts for c in (f"value_{k.replace('-', '_')}",
                                                                          f"unsafe_{k.replace('-', '_')}")])
        return report_mod.file_events(file, frame, table_set)
    frame, concepts = _scored_frame(scored)
    table_set = tables if isinstance(tables, Mapping) else load_tables(tables)
    return events_mod.events(frame, concepts, tables=table_set)


def timeline(scored: PathLike, log: PathLike | None = None, *, save: PathLike | None = None, serve: bool = False,
             spawn: bool = False, log_id: str | None = None, concept: str = "wc-hj", format: str = "auto",
             max_world_rows: int = 3_000_000, bind: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 9090,
             notify=None) -> dict[str, Any]:
    """A rerun timeline of one log of a scored file (road view, score series per concept, the unsafe
    episodes of ``concept`` as events), written to ``save`` (a .rrd, atomically), served to a web viewer
    until interrupted (``serve``), or streamed to a spawned viewer (``spawn``); at most one of them.
    With none: ``save`` next to the scored file (``.rrd``) on a machine without a display, else ``spawn``.

    ``log``: the log itself, for vehicle sizes, positions and the lane layout (default: ego positions
    from the pair frame); ``log_id``: which log of the file (default: that of ``log``, else the first).
    Returns ``{"log_id", "frames", "boxes", "episodes", "stride", "mode", "out"}``
    (:func:`loganalytics.viz.timeline.write_timeline`).

    >>> import loganalytics as la, pathlib, tempfile
    >>> from loganalytics.score import write_scored
    >>> log = "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_scored([log], d / "s.parquet")
    >>> info = la.timeline(d / "s.parquet", log, save=d / "s.rrd", concept="brake")
    >>> info["episodes"] > 0, (d / "s.rrd").stat().st_size > 0
    (True, True)
    """
    import ipaddress

    from loganalytics.atomic import check_outputs
    from loganalytics.errors import InputError
    from loganalytics.viz import timeline as timeline_mod

    chosen = [m for m, on in (("save", save is not None), ("spawn", spawn), ("serve", serve)) if on]
    if len(chosen) > 1:
        raise InputError(None, f"choose one of save, spawn, serve (got {', '.join(chosen)})")
    scored = Path(scored)
    mode = chosen[0] if chosen else ("save" if _headless() else "spawn")
    if mode == "save" and save is None:
        save = scored.with_suffix(".rrd")
    save = None if save is None else Path(save)
    if save is not None and save.suffix != ".rrd":
        raise InputError(save, "the recording must be a .rrd file")
    try:
        ipaddress.ip_address(bind)
    except ValueError:
        raise InputError(None, f"bind needs an IP address (e.g. 127.0.0.1 or 0.0.0.0), got {bind!r}") from None
    check_outputs([save], [scored, log])
    result = timeline_mod.write_timeline(scored, log=log, log_id=log_id, concept=concept, format=format, mode=mode,
                                         out=save, max_world_rows=max_world_rows, bind=bind, grpc_port=grpc_port,
                                         web_port=web_port, notify=notify)
    return {**result, "mode": mode, "out": save}


def _headless() -> bool:
    """A Linux machine without a display (no viewer can open there)."""
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


# -- the boundary: logs and scored data in ------------------------------------------------------
def _is_path(x: Any) -> bool:
    return isinstance(x, (str, os.PathLike))


def _agent_frame(log: Any) -> tuple[pl.DataFrame, Mapping[str, Any] | None]:
    """``(validated polars agent frame, import metadata or None)`` of anything :func:`score` takes."""
    import polars as pl

    from loganalytics.io import ImportedLog, import_log
    from loganalytics.io.frame import validate_frame

    if _is_path(log):
        log = import_log(log)
    if isinstance(log, ImportedLog):
        return log.frame, log.meta
    pandas = sys.modules.get("pandas")  # a pandas frame can only exist if pandas was imported
    if pandas is not None and isinstance(log, pandas.DataFrame):
        log = pl.from_pandas(log)
    if isinstance(log, pl.LazyFrame):
        log = log.collect()
    if not isinstance(log, pl.DataFrame):
        raise TypeError(f"score takes a path, an ImportedLog or a polars or pandas frame, not {type(log).__name__}")
    return validate_frame(log, source="the agent frame"), None


def _scored_concepts(frame: pl.DataFrame | pl.LazyFrame) -> list[str]:
    """The concepts of a scored frame's ``value_<c>`` columns (the known concepts by name, others by suffix)."""
    from loganalytics.score import scored_suffixes, suffix
    from loganalytics.tables import KNOWN_CONCEPTS

    names = {suffix(c): c for c in KNOWN_CONCEPTS}
    return [names.get(s, s) for s in scored_suffixes(frame.collect_schema().names())]


def _scored_frame(scored: Any) -> tuple[pl.DataFrame | pl.LazyFrame, list[str]]:
    """``(rows, concepts)`` of a scored frame or scored file."""
    from loganalytics.score import ScoredFile

    if _is_path(scored):
        file = ScoredFile(scored)
        return file.read(), file.concepts
    return scored, _scored_concepts(scored)
