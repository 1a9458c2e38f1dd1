"""The tidy metric NGSIM I-80 car-following layout (``ngsim-tidy``).

A comma-separated file with a header naming at least ``pair_id, vehicle_id, frame_id, local_x,
local_y, v_length, v_width, v_vel, v_acc, lane_id`` (metres, m/s, m/s^2, 10 Hz), one row per
follower vehicle per frame, with the leader's values in ``preceding_*`` columns. This is the
layout of the EMD-reconstructed I-80 excerpt in ``examples/data/`` (see its PROVENANCE).

Options:

- ``leaders=True``: also emit the leaders (``preceding`` ids) in frames where they are not
  followers themselves, from ``preceding_local_y/length/width/vel/acc``. Their lateral position is
  not in the file: they get the follower's ``local_x`` (same lane by construction), which the
  metadata says. ``leaders=False`` keeps only the followers' own rows. A header without every
  ``preceding_*`` column cannot give the leaders: the followers are imported, and the leaders that
  are never followers are named in a warning (``meta["leaders_not_imported"]``, counted under
  ``meta["warnings"]["leaders_not_imported"]``).
- ``site`` (default ``"i-80"``), ``log_id`` (default: the file stem), ``smoothing``.
"""

from __future__ import annotations

from pathlib import Path

import polars as pl

from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file, check_text_lines
from loganalytics.io import _ngsim
from loganalytics.io import kinematics as kin

NAME = "ngsim-tidy"
REQUIRED = ("pair_id", "vehicle_id", "frame_id", "local_x", "local_y", "v_length", "v_width", "v_vel", "v_acc",
            "lane_id")
LEADER = ("preceding", "preceding_local_y", "preceding_length", "preceding_width", "preceding_vel", "preceding_acc")
_INT = {"vehicle_id", "frame_id", "lane_id", "preceding"}


def _header(head: bytes) -> list[str]:
    first = head.split(b"\n", 1)[0].decode("utf-8-sig", errors="replace").strip("\r\n ")
    return [c.strip().strip('"').lower() for c in first.split(",")]


def sniff(path: Path, head: bytes) -> bool:
    cols = _header(head)
    return set(REQUIRED) <= set(cols) and "location" not in cols


def read(path: str | Path, *, leaders: bool = True, site: str = "i-80", log_id: str | None = None,
         smoothing: kin.Smoothing | None = None, **_ignored) -> _ngsim.ImportedLog:
    path = check_input_file(path)
    check_text_lines(path)
    smoothing = smoothing or kin.Smoothing()
    lf, cols = _ngsim.scan_csv_strings(path)
    missing = [c for c in REQUIRED if c not in cols]
    if missing:
        raise InputError(path, f"tidy NGSIM header lacks {', '.join(missing)}", line=1)
    try:  # only the columns used are materialized (every line is still parsed and field-counted)
        raw = lf.select("line", *(c for c in cols if c in REQUIRED or c in LEADER), "_short").collect()
    except pl.exceptions.PolarsError as exc:
        raise _ngsim.parse_error(path, exc, len(cols)) from None
    _ngsim.check_field_counts(path, raw, len(cols))
    raw = raw.drop("_short")
    if raw.height == 0:
        raise InputError(path, "header only, no data rows", line=2)
    positions = {c: i + 1 for i, c in enumerate(cols)}
    lacking = [c for c in LEADER if c not in cols]
    if leaders and "preceding" in lacking and len(lacking) < len(LEADER):
        # leader values without leader ids: the leaders could be neither imported nor named
        raise InputError(path, f"tidy NGSIM header has {', '.join(c for c in LEADER if c in cols)} but no 'preceding' "
                               "column (the leader ids)", line=1)
    use_leaders = leaders and not lacking
    numeric = [c for c in REQUIRED[1:] + (LEADER if use_leaders else ("preceding",)) if c in raw.columns]
    vals = _ngsim.cast_checked(path, raw, {c: (pl.Int64() if c in _INT else pl.Float64()) for c in numeric}, positions)
    log_id = log_id or path.stem

    names = {"agent_id": "vehicle_id", "frame": "frame_id", "x_front": "local_y", "y_front": "local_x",
             "length": "v_length", "width": "v_width", "speed": "v_vel", "accel": "v_acc", "lane": "lane_id"}
    pos = {k: positions[v] for k, v in names.items()}
    followers = vals.select(
        "line", pl.lit(log_id).alias("log_id"), pl.col("vehicle_id").alias("agent_id"),
        pl.col("frame_id").alias("frame"),
        pl.col("local_y").alias("x_front"), (-pl.col("local_x")).alias("y_front"), pl.col("v_length").alias("length"),
        pl.col("v_width").alias("width"), pl.col("v_vel").alias("speed"), pl.col("v_acc").alias("accel"),
        pl.col("lane_id").alias("lane"),
    )
    notes = []
    n_leader_rows = 0
    core = followers
    if use_leaders:
        lead = vals.filter(pl.col("preceding") > 0).select(
            "line", pl.lit(log_id).alias("log_id"), pl.col("preceding").alias("agent_id"),
            pl.col("frame_id").alias("frame"),
            pl.col("preceding_local_y").alias("x_front"), (-pl.col("local_x")).alias("y_front"),
            pl.col("preceding_length").alias("length"), pl.col("preceding_width").alias("width"),
            pl.col("preceding_vel").alias("speed"), pl.col("preceding_acc").alias("accel"),
            pl.col("lane_id").alias("lane"),
        )
        # a leader row only where that vehicle is not a follower in that frame; one row per (leader, frame)
        lead = lead.join(followers.select("agent_id", "frame"), on=["agent_id", "frame"], how="anti")
        lead = lead.sort("agent_id", "frame", "line").unique(["agent_id", "frame"], keep="first", maintain_order=True)
        n_leader_rows = lead.height
        core = pl.concat([followers, lead])
        notes.append(f"{n_leader_rows} rows of {lead['agent_id'].n_unique()} leader vehicles added from the "
                     "preceding_* columns where the leader is not itself a follower; their lateral position is the "
                     "follower's local_x")
    dropped = [] if use_leaders else _leaders_left_out(vals, followers)
    if not leaders:
        notes.append(f"leaders=False: {len(dropped)} leader vehicle(s) that are never followers left out")
    extra = {"leader_rows": n_leader_rows, "leaders": use_leaders, "leaders_not_imported": dropped}
    out = _ngsim.finish(path, core, fmt=NAME, site_of={log_id: site}, smoothing=smoothing, names=names, positions=pos,
                        extra_meta=extra, notes=notes)
    if leaders and lacking:  # asked for leaders the file cannot give: never drop them silently
        out.meta["warnings"]["leaders_not_imported"] = len(dropped)
        if dropped:
            out.warnings.append(f"{path}: the header lacks {', '.join(lacking)}, so the {len(dropped)} leader "
                                f"vehicle(s) that are never followers are not imported: {_id_list(dropped)}")
        elif "preceding" not in cols:  # no leader column at all: the file names no other vehicle
            out.warnings.append(f"{path}: the header has no preceding_* columns: followers only, no leader vehicles")
    return out


def _leaders_left_out(vals: pl.DataFrame, followers: pl.DataFrame) -> list[int]:
    """Vehicle ids named in ``preceding`` that have no follower row of their own (sorted)."""
    if "preceding" not in vals.columns:
        return []
    named = vals.filter(pl.col("preceding") > 0).select(pl.col("preceding").alias("agent_id")).unique()
    return sorted(named.join(followers.select("agent_id").unique(), on="agent_id", how="anti")["agent_id"].to_list())


def _id_list(ids: list[int], limit: int = 50) -> str:
    shown = ", ".join(map(str, ids[:limit]))
    return shown + (f" and {len(ids) - limit} more (all in meta['leaders_not_imported'])" if len(ids) > limit else "")
