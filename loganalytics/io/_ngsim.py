"""What the three NGSIM layouts share: checked table parsing and the conversion to the frame.

Each layout reader parses its file into a *core* table, one row per source line, in SI units and
the road frame of docs/design.md §2 but still at the FRONT centre of the vehicle:

    line (source line, 1-based), log_id, agent_id, frame, x_front, y_front, length, width,
    speed, accel, lane

:func:`finish` then checks it (nulls, plausibility, duplicate and conflicting rows), estimates
heading and steering from smoothed positions (:mod:`.kinematics`), moves the position back by
half the vehicle length along the heading to the vehicle centre, and returns the validated
agent-state frame with its metadata.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from loganalytics.errors import InputError
from loganalytics.io import frame as fr
from loganalytics.io import kinematics as kin

FT = 0.3048  # m per international foot (NGSIM's US survey foot differs by 2 ppm)
NGSIM_DT = 0.1  # s, 10 Hz

CORE_VALUES = ("x_front", "y_front", "length", "width", "speed", "accel", "lane")


@dataclasses.dataclass
class ImportedLog:
    """A normalized agent-state frame and what is known about it."""

    frame: pl.DataFrame
    meta: dict[str, Any]
    warnings: list[str] = dataclasses.field(default_factory=list)


# --------------------------------------------------------------------------------------------
# parsing with line/column diagnostics


def cast_checked(path: Path, raw: pl.LazyFrame | pl.DataFrame, dtypes: Mapping[str, pl.DataType],
                 positions: Mapping[str, int], clean_thousands: bool = False, keep: Sequence[str] = ()) -> pl.DataFrame:
    """Cast the string columns of ``raw`` (which has a ``line`` column) to ``dtypes``; collect.

    Lazy and streaming: the strings are only looked at again for the first bad line, which
    raises InputError at its line and (1-based) field: a value that is not a number, or a
    non-finite float. ``clean_thousands`` removes ``,`` inside values ("1,156" -> 1156) first.
    Empty strings become null (the caller decides whether a column may be missing). ``keep``
    columns are passed through unchanged.
    """
    raw = raw.lazy()
    casts, bad = [], []
    for name, dtype in dtypes.items():
        text = pl.col(name).str.strip_chars()
        if clean_thousands:
            text = text.str.replace_all(",", "", literal=True)
        value = text.cast(dtype, strict=False)
        casts.append(value.alias(name))
        flag = value.is_null() & (text.fill_null("") != "")
        if dtype.is_float():
            flag = flag | ~value.is_finite().fill_null(True)
        bad.append(flag)
    out = raw.select("line", *keep, *casts, pl.any_horizontal(bad).alias("_bad")).collect(engine="streaming")
    if out.height and out["_bad"].any():
        line = int(out.filter(pl.col("_bad"))["line"][0])
        row = raw.filter(pl.col("line") == line).select(*dtypes).collect()
        typed = out.filter(pl.col("line") == line)
        for name, dtype in dtypes.items():
            text = row[name][0]
            val = typed[name][0]
            if text is not None and text.strip() != "" and (val is None or (dtype.is_float() and not np.isfinite(val))):
                kind = "an integer" if dtype.is_integer() else "a finite number"
                raise InputError(path, f"field {name!r} is not {kind}: {text[:40]!r}", line=line,
                                 column=positions.get(name))
        raise InputError(path, "unparseable values", line=line)
    return out.drop("_bad")


def scan_csv_strings(path: Path) -> tuple[pl.LazyFrame, list[str]]:
    """A comma-separated file with a header, every field as a string, names lower-cased.

    The header is read here (UTF-8, BOM allowed) and given to polars as the schema, so a line with
    more fields than the header is a parse error and a line with fewer leaves the last column
    null: :func:`check_field_counts` turns both into an InputError at that line (an empty last
    field reads the same as a missing one and is refused too). Columns: ``line`` (1-based file
    line), the header's names, ``_short``.
    """
    with path.open("rb") as fh:
        first = fh.readline()
    try:
        header = first.decode("utf-8-sig").rstrip("\r\n")
    except UnicodeDecodeError:
        raise InputError(path, "header is not UTF-8 text", line=1) from None
    names = [c.strip().strip('"').strip().lower() for c in header.split(",")]
    if not header.strip() or not all(names):
        raise InputError(path, "empty or incomplete CSV header", line=1)
    dupes = sorted({c for c in names if names.count(c) > 1})
    if dupes:
        raise InputError(path, f"CSV header repeats column(s) {', '.join(dupes)}", line=1)
    lf = pl.scan_csv(path, has_header=False, skip_rows=1, schema={c: pl.String() for c in names}, quote_char='"',
                     row_index_name="line", row_index_offset=2, raise_if_empty=False)
    blank = pl.all_horizontal(pl.col(c).is_null() for c in names)
    lf = lf.filter(~blank).with_columns(pl.col(names[-1]).is_null().alias("_short"))
    return lf, names


def check_field_counts(path: Path, table: pl.DataFrame, n_fields: int) -> None:
    """After :func:`scan_csv_strings`: the first line with fewer fields than the header is an error."""
    if "_short" in table.columns and table.height and table["_short"].any():
        line = int(table.filter(pl.col("_short"))["line"][0])
        raise InputError(path, f"expected {n_fields} comma-separated fields, found fewer (or an empty last field)",
                         line=line)


def parse_error(path: Path, exc: Exception, n_fields: int) -> InputError:
    """An InputError for a polars parse failure of :func:`scan_csv_strings`' frame (too many fields:
    at the first such line)."""
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if "more fields" in msg:
        lines = pl.scan_lines(path, name="text").with_row_index("line", offset=1).filter(pl.col("line") >= 2)
        counts = lines.select("line", (pl.col("text").str.replace_all(r'"[^"]*"', "")
                                       .str.count_matches(",", literal=True) + 1).alias("n"))
        try:
            hit = counts.filter(pl.col("n") > n_fields).head(1).collect()
        except pl.exceptions.PolarsError:
            hit = None
        if hit is not None and hit.height:
            return InputError(path, f"expected {n_fields} comma-separated fields, found {hit['n'][0]}",
                              line=int(hit["line"][0]))
        return InputError(path, f"a line has more than the header's {n_fields} fields")
    if "utf" in msg.lower():
        return InputError(path, "not UTF-8 text")
    return InputError(path, f"not a readable CSV: {msg}")


def require(path: Path, table: pl.DataFrame, columns: Sequence[str], positions: Mapping[str, int],
            names: Mapping[str, str] | None = None) -> None:
    """Every listed column is present (non-null) on every line."""
    names = names or {}
    _first_failure(path, table,
                   [(pl.col(c).is_null(), c, lambda r, c=c: f"field {names.get(c, c)!r} is missing") for c in columns],
                   positions)


def _first_failure(path: Path, table: pl.DataFrame, checks, positions: Mapping[str, int]) -> None:
    """Evaluate every (mask, column, message(row)) in one pass; raise at the first failing check."""
    if not checks or table.height == 0:
        return
    first = table.select(m.fill_null(False).arg_true().first().alias(str(i))
                         for i, (m, _, _) in enumerate(checks)).row(0)
    for (_, col, message), row in zip(checks, first, strict=True):
        if row is not None:
            r = table.row(int(row), named=True)
            raise InputError(path, message(r), line=int(r["line"]), column=positions.get(col))


def check_plausible(path: Path, core: pl.DataFrame, names: Mapping[str, str], positions: Mapping[str, int]) -> None:
    """Negative or absurd speeds, accelerations, sizes and coordinates are errors (SI limits from
    frame.py and plausibility.py)."""
    from loganalytics.io.plausibility import MAX_COORDINATE

    far = f"beyond +-{MAX_COORDINATE:.0e} m, not a road coordinate"
    specs = (
        ("x_front", pl.col("x_front").abs() > MAX_COORDINATE, far),
        ("y_front", pl.col("y_front").abs() > MAX_COORDINATE, far),
        ("speed", (pl.col("speed") < 0) | (pl.col("speed") > fr.MAX_SPEED), f"outside [0, {fr.MAX_SPEED}] m/s"),
        ("accel", pl.col("accel").abs() > fr.MAX_ACCEL, f"outside +-{fr.MAX_ACCEL} m/s^2"),
        ("length", (pl.col("length") <= 0) | (pl.col("length") > fr.MAX_DIMENSION),
         f"outside (0, {fr.MAX_DIMENSION}] m"),
        ("width", (pl.col("width") <= 0) | (pl.col("width") > fr.MAX_DIMENSION), f"outside (0, {fr.MAX_DIMENSION}] m"),
        ("frame", pl.col("frame") < 0, "negative"),
    )
    finite = [(~pl.col(c).is_finite(), c, lambda r, c=c: f"field {names.get(c, c)!r} is not finite: {r[c]}")
              for c in ("x_front", "y_front", "length", "width", "speed", "accel")]
    checks = finite + [(mask, col,
                        lambda r, col=col, what=what: f"{names.get(col, col)} = {r[col]:.6g} ({col} in SI) is {what}")
                       for col, mask, what in specs]
    _first_failure(path, core, checks, positions)


# --------------------------------------------------------------------------------------------
# duplicates, conflicts, single-frame vehicles


def _sort_core(core: pl.DataFrame) -> pl.DataFrame:
    bounds = core.select(pl.min_horizontal(pl.col("agent_id").min(), pl.col("frame").min()).alias("lo"),
                         pl.max_horizontal(pl.col("agent_id").max(), pl.col("frame").max()).alias("hi")).row(0)
    one_log = core.height == 0 or core.select((pl.col("log_id") == pl.col("log_id").first()).all()).item()
    if one_log and bounds[0] is not None and bounds[0] >= 0 and bounds[1] < 2**31:
        # one log, ids that fit 31 bits: one packed int64 key (rows with equal keys are compared
        # afterwards whatever their order, so the sort need not be stable)
        return core.sort(pl.col("agent_id") * (1 << 32) + pl.col("frame"))
    return core.sort("log_id", "agent_id", "frame", "line")


def dedupe(path: Path, core: pl.DataFrame, value_columns: Sequence[str]) -> tuple[pl.DataFrame, int]:
    """Sort by (log_id, agent_id, frame, line); drop exact duplicate rows (counted); a second row
    for one (vehicle, frame) that differs in any value is an error naming both lines."""
    if not fr._is_sorted(core):  # readers that sort inside their scan plan skip this
        core = _sort_core(core)
    key_same = pl.all_horizontal(pl.col(k) == pl.col(k).shift(1)
                                 for k in ("agent_id", "frame", "log_id")).fill_null(False)
    dup = core.select(key_same).to_series()
    n_dup = int(dup.sum())
    if n_dup == 0:  # the common case: no value comparison at all
        return core, 0
    rows = dup.arg_true()
    later = core[rows]
    earlier = core[rows - 1]
    same = pl.DataFrame([later[c].eq_missing(earlier[c]).alias(c)
                         for c in value_columns]).select(pl.all_horizontal(pl.all())).to_series()
    if not same.all():
        k = int(same.not_().arg_true()[0])
        r, q = later.row(k, named=True), earlier.row(k, named=True)
        first, second = sorted((int(r["line"]), int(q["line"])))
        raise InputError(path, f"conflicting rows for vehicle {r['agent_id']} in frame {r['frame']} "
                               f"(also on line {first})", line=second)
    return core.filter(~dup), n_dup


# --------------------------------------------------------------------------------------------
# core -> frame


def finish(path: Path, core: pl.DataFrame, *, fmt: str, site_of: Mapping[str, str | None], smoothing: kin.Smoothing,
           names: Mapping[str, str], positions: Mapping[str, int], dt: float = NGSIM_DT,
           extra_meta: Mapping[str, Any] | None = None, notes: Sequence[str] = ()) -> ImportedLog:
    """Check the core table and turn it into the agent-state frame (see module docstring)."""
    from loganalytics.io import sites

    if core.height == 0:
        raise InputError(path, "no data rows")
    require(path, core, ("agent_id", "frame", "x_front", "y_front", "length", "width", "speed", "accel"),
            positions, names)
    check_plausible(path, core, names, positions)
    core, n_dup = dedupe(path, core, [c for c in core.columns if c not in ("line",)])

    new_vehicle = (pl.col("agent_id") != pl.col("agent_id").shift(1)) | (pl.col("log_id") != pl.col("log_id").shift(1))
    group = core.select(new_vehicle.fill_null(True).cum_sum()).to_series().to_numpy()
    k = kin.estimate(group, core["frame"].to_numpy(), core["x_front"].to_numpy(), core["y_front"].to_numpy(), dt,
                     smoothing)
    half = 0.5 * core["length"].to_numpy()
    n_single_vehicles = int(np.count_nonzero(np.bincount(group) == 1))  # group: 1.. per vehicle
    one_log = core.select((pl.col("log_id") == pl.col("log_id").first()).all()).item()

    frame = core.select(
        "log_id", "agent_id", "frame",
        ((pl.col("frame") - (pl.col("frame").min() if one_log else pl.col("frame").min().over("log_id"))) * dt)
        .alias("t"),
        pl.Series("x", core["x_front"].to_numpy() - half * np.cos(k.heading)),
        pl.Series("y", core["y_front"].to_numpy() - half * np.sin(k.heading)),
        pl.Series("heading", k.heading),
        "speed", "accel",
        pl.Series("steer", k.steer),
        pl.col("lane").cast(pl.Int64),
        "length", "width",
    )
    # the input was checked row by row above and the estimates are finite by construction
    frame = fr.validate_frame(frame, path, values=False)

    warnings: list[str] = []
    if n_dup:
        warnings.append(f"{path}: {n_dup} exact duplicate row(s) dropped (kept the first of each)")
    if n_single_vehicles:
        warnings.append(f"{path}: {n_single_vehicles} vehicle(s) appear in a single frame: kept, heading 0 "
                        "(road direction) and steer 0 since neither can be estimated")
    logs = {}
    per_log = frame.group_by("log_id").agg(pl.len().alias("rows"), pl.col("agent_id").n_unique().alias("agents"),
                                           pl.col("frame").n_unique().alias("frames"),
                                           pl.col("frame").min().alias("first_frame"),
                                           pl.col("frame").max().alias("last_frame")).sort("log_id")
    for row in per_log.iter_rows(named=True):
        site = site_of.get(row["log_id"])
        logs[row["log_id"]] = {**{k: v for k, v in row.items() if k != "log_id"}, "site": site,
                               "lanes": sites.lane_meanings(site)}
    meta = {
        "source": str(path),
        "format": fmt,
        "units": dict(fr.FRAME_UNITS),
        "source_units": ("ft, ft/s, ft/s^2 (converted with 0.3048 m/ft)" if fmt != "ngsim-tidy"
                         else "SI (m, m/s, m/s^2)"),
        "frame_rate_hz": round(1.0 / dt, 9),
        "road_frame": "x = Local_Y (along travel), y = -Local_X (to the left); positions moved from the front "
                      "centre to the vehicle centre by length/2 along the heading",
        "heading_source": "Savitzky-Golay derivative of the front-centre positions",
        "speed_source": "the log's speed column",
        "accel_source": "the log's acceleration column",
        "steer_source": "tan(delta) = wheelbase * yaw_rate / speed from smoothed positions",
        "smoothing": smoothing.to_meta(dt),
        "warnings": {"duplicate_rows": n_dup, "single_frame_vehicles": n_single_vehicles},
        "frame_gaps": k.n_gaps,
        "steer_clipped": k.n_steer_clipped,
        "logs": logs,
        "notes": list(notes),
        "rows": frame.height, "n_logs": per_log.height, "agents": int(per_log["agents"].sum()),
        "frames": int(per_log["frames"].sum()),
        **dict(extra_meta or {}),
    }
    return ImportedLog(frame=frame, meta=meta, warnings=warnings)
