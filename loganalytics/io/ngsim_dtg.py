"""The data.transportation.gov NGSIM CSV export (``ngsim-dtg``).

One comma-separated file for all four sites, header row, 25 columns: the 18 of the original files
(spelled ``v_length``, ``v_Width`` ...), then ``O_Zone, D_Zone, Int_ID, Section_ID, Direction,
Movement`` after ``Lane_ID``, and ``Location`` last (us-101, i-80, lankershim, peachtree). Units
as in the original files (feet, ft/s, ft/s^2, 10 Hz). Quirks handled (see the dataset README):

- a UTF-8 byte-order mark before the first header name; CRLF line ends;
- numbers quoted with a thousands separator (``"1,156"``): commas inside values are removed;
- rows in no particular order: sorted by (log, vehicle, frame);
- several Locations, and several recording periods per Location, in one file. Frame and vehicle
  ids restart in each period, so a log is one (Location, period). Within a period
  ``Global_Time - 100 * Frame_ID`` (ms) is constant: that offset identifies the period (offsets
  within 1 s are one period), whether or not Global_Time is a true epoch. log_id =
  ``<location>_<HHMM>-<HHMM>`` in local time where Global_Time is epoch milliseconds (California
  sites, PDT = UTC-7 on all NGSIM collection days), else ``<location>_p<k>``
  (Peachtree's Global_Time is not epoch ms; only its differences are used).

A header with the 18 original names and no ``Location`` column is read the same way, as one
location named by the ``site`` option (or unknown).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import polars as pl

from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file, check_text_lines
from loganalytics.io import _ngsim
from loganalytics.io import kinematics as kin

NAME = "ngsim-dtg"
_USED = {"vehicle_id": pl.Int64(), "frame_id": pl.Int64(), "global_time": pl.Int64(), "local_x": pl.Float64(),
         "local_y": pl.Float64(), "v_length": pl.Float64(), "v_width": pl.Float64(), "v_vel": pl.Float64(),
         "v_acc": pl.Float64(), "lane_id": pl.Int64()}
_REQUIRED = tuple(_USED)
NAMES = {"agent_id": "Vehicle_ID", "frame": "Frame_ID", "x_front": "Local_Y", "y_front": "Local_X",
         "length": "v_Length",
         "width": "v_Width", "speed": "v_Vel", "accel": "v_Acc", "lane": "Lane_ID"}
_PACIFIC = _dt.timezone(_dt.timedelta(hours=-7), "PDT")
_EPOCH_MS = (1.0e12, 2.0e12)  # 2001..2033 in ms
PERIOD_OFFSET_TOL = 1000  # Global_Time units (ms): offsets closer than 1 s are one period


def _header(head: bytes) -> list[str]:
    first = head.split(b"\n", 1)[0].decode("utf-8-sig", errors="replace").strip("\r\n ")
    return [c.strip().strip('"').lower() for c in first.split(",")]


def sniff(path: Path, head: bytes) -> bool:
    cols = _header(head)
    return set(_REQUIRED) <= set(cols) and "pair_id" not in cols


def _period_labels(keys: pl.DataFrame, dt: float) -> pl.DataFrame:
    """Unique (location, global_time, frame_id) -> log_id.

    Within one recording period Global_Time = t0 + frame_id * step (step = dt in ms), so the
    offset t0 identifies the period; offsets within 1 s of each other are one period."""
    step = round(dt * 1000)
    t = keys.with_columns((pl.col("global_time") - step * pl.col("frame_id")).alias("_t0"))
    offs = t.select("location", "_t0").unique().sort("location", "_t0").with_columns(
        ((pl.col("_t0") - pl.col("_t0").shift(1).over("location")).fill_null(0) > PERIOD_OFFSET_TOL)
        .cum_sum().over("location").alias("_p"))
    t = t.join(offs, on=["location", "_t0"])
    spans = (t.group_by("location", "_p").agg(pl.col("global_time").min().alias("_a"),
                                              pl.col("global_time").max().alias("_b"))
             .sort("location", "_p"))
    labels = []
    for loc, p, a, b in spans.select("location", "_p", "_a", "_b").iter_rows():
        if _EPOCH_MS[0] <= a <= _EPOCH_MS[1]:
            ta, tb = (_dt.datetime.fromtimestamp(v / 1000.0, _PACIFIC).strftime("%H%M") for v in (a, b))
            labels.append(f"{loc}_{ta}-{tb}")
        else:
            labels.append(f"{loc}_p{p + 1}")
    spans = spans.with_columns(pl.Series("log_id", labels, dtype=pl.String))
    return t.join(spans, on=["location", "_p"]).select("location", "global_time", "frame_id", "log_id")


def read(path: str | Path, *, site: str | None = None, dt: float = _ngsim.NGSIM_DT,
         smoothing: kin.Smoothing | None = None,
         locations: list[str] | None = None, **_ignored) -> _ngsim.ImportedLog:
    """Read the export; one log per (Location, period). ``locations`` keeps only those sites."""
    from loganalytics.io.sites import canonical_site

    path = check_input_file(path)
    check_text_lines(path)
    smoothing = smoothing or kin.Smoothing()
    lf, cols = _ngsim.scan_csv_strings(path)
    missing = [c for c in _REQUIRED if c not in cols]
    if missing:
        raise InputError(path, f"NGSIM CSV header lacks {', '.join(missing)}", line=1)
    positions = {c: i + 1 for i, c in enumerate(cols)}
    has_loc = "location" in cols
    location = (pl.col("location").str.strip_chars().str.to_lowercase().fill_null("") if has_loc
                else pl.lit(site or "unknown"))
    try:
        table = _ngsim.cast_checked(path, lf.with_columns(location.alias("location")), _USED, positions,
                                    clean_thousands=True, keep=("location", "_short"))
    except pl.exceptions.PolarsError as exc:
        raise _ngsim.parse_error(path, exc, len(cols)) from None
    _ngsim.check_field_counts(path, table, len(cols))
    table = table.drop("_short")
    table = table.filter(~pl.all_horizontal(pl.exclude("line", "location").is_null()))
    if table.height == 0:
        raise InputError(path, "header only, no data rows", line=2)
    _ngsim.require(path, table.rename({"location": "_loc"}), ("global_time",),
                   {"global_time": positions["global_time"]},
                   {"global_time": "Global_Time"})
    if has_loc:
        empty = table.filter(pl.col("location") == "")
        if empty.height:
            raise InputError(path, "field 'Location' is missing", line=int(empty["line"][0]),
                             column=positions["location"])
    if locations:
        keep = {canonical_site(x) or x for x in locations}
        table = table.filter(pl.col("location").is_in(list(keep)))
        if table.height == 0:
            raise InputError(path, f"no rows for location(s) {', '.join(sorted(keep))}")
    periods = _period_labels(table.select("location", "global_time", "frame_id").unique(), dt)
    table = table.join(periods, on=["location", "global_time", "frame_id"], how="left")
    ft = _ngsim.FT
    core = table.select(
        "line", "log_id", pl.col("vehicle_id").alias("agent_id"), pl.col("frame_id").alias("frame"),
        (pl.col("local_y") * ft).alias("x_front"), (-pl.col("local_x") * ft).alias("y_front"),
        (pl.col("v_length") * ft).alias("length"), (pl.col("v_width") * ft).alias("width"),
        (pl.col("v_vel") * ft).alias("speed"), (pl.col("v_acc") * ft).alias("accel"), pl.col("lane_id").alias("lane"),
    )
    site_of = {}
    for log_id, location in table.select("log_id", "location").unique().iter_rows():
        try:
            site_of[log_id] = canonical_site(location)
        except ValueError:
            site_of[log_id] = None
    notes = ["one log per (Location, recording period); a period is one value of Global_Time - Frame_ID * dt (ms)"]
    if any(s == "peachtree" for s in site_of.values()):
        notes.append("Peachtree Global_Time is not epoch ms in this export: used only to split periods")
    pos = {k: positions[v.lower()] for k, v in NAMES.items()}
    return _ngsim.finish(path, core, fmt=NAME, site_of=site_of, smoothing=smoothing, names=NAMES, positions=pos, dt=dt,
                         notes=notes, extra_meta={"locations": sorted(set(table["location"].unique().to_list()))})
