"""The original NGSIM trajectory files (``ngsim-raw``): US-101 / I-80 ``trajectories-*.txt``.

18 whitespace-separated numeric columns A-R, no header, one row per vehicle per 0.1 s frame
(FHWA "Vehicle Trajectory File Data Dictionary", copy in shared/data/ngsim/):

    Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length
    v_Width v_Class v_Vel v_Acc Lane_ID Preceding Following Space_Headway Time_Headway

Local_X (ft) is lateral, from the left edge, growing to the right; Local_Y (ft) is along travel;
both locate the FRONT centre. Speeds in ft/s, accelerations in ft/s^2.

Two parse paths, both lazy polars scans (projection pushdown, streaming engine), so a multi-GB
file is never held as text:

- *fast*: when the first lines use one separator character (a single space or a tab), a typed
  ``scan_csv``; this is what makes the import keep pace with a bare ``polars.read_csv``.
- *collapsed*: runs of blanks (the column-aligned original files): the file is read in
  line-aligned 32 MB chunks, blank runs collapsed to one space (``re``, in C), and each chunk
  parsed by the same typed reader.
- *general*: ``scan_lines`` and a token regex, slow but exact about lines and fields.

Any failure of the first two (a non-number, too many or too few fields) re-runs the general
path, which names the offending line and field. Only the columns the frame needs are type-checked
(Vehicle_ID, Frame_ID, Local_X, Local_Y, v_Length, v_Width, v_Vel, v_Acc, Lane_ID) plus the
field count of every line; the others are not read.
"""

from __future__ import annotations

import codecs
import re
from pathlib import Path

import polars as pl

from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file, check_text_lines
from loganalytics.io import _ngsim
from loganalytics.io import kinematics as kin

NAME = "ngsim-raw"
COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X", "Global_Y",
           "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceding", "Following",
           "Space_Headway", "Time_Headway")
_INTS = {"Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "v_Class", "Lane_ID", "Preceding", "Following"}
SCHEMA = {c: (pl.Int64() if c in _INTS else pl.Float64()) for c in COLUMNS}
USED = ("Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "v_Length", "v_Width", "v_Vel", "v_Acc", "Lane_ID")
POSITION = {c: i + 1 for i, c in enumerate(COLUMNS)}
NAMES = {"agent_id": "Vehicle_ID", "frame": "Frame_ID", "x_front": "Local_Y", "y_front": "Local_X",
         "length": "v_Length",
         "width": "v_Width", "speed": "v_Vel", "accel": "v_Acc", "lane": "Lane_ID"}

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_LINE = re.compile(rf"^[ \t]*{_NUM}(?:[ \t]+{_NUM}){{17}}[ \t]*\r?$")
_TOKEN = r"[^ \t\r]+"


def _sample_lines(head: bytes, n: int = 20) -> list[str]:
    text = head.decode("ascii", errors="replace")
    lines = text.split("\n")
    if len(head) >= 65536:
        lines = lines[:-1]  # possibly cut
    return [ln for ln in lines if ln.strip()][:n]


def sniff(path: Path, head: bytes) -> bool:
    lines = _sample_lines(head)
    good = sum(bool(_LINE.match(ln)) for ln in lines)
    return good >= 1 and 2 * good >= len(lines)


def _separator(head: bytes) -> str | None:
    """A single separator character if every sampled line uses exactly one between fields."""
    lines = [ln.rstrip("\r") for ln in _sample_lines(head)]
    for sep in (" ", "\t"):
        if lines and all(len(ln.split(sep)) == 18 and all(ln.split(sep)) for ln in lines):
            return sep
    return None


def _core(lf: pl.LazyFrame, log_id: str, extra: tuple[str, ...] = ()) -> pl.LazyFrame:
    ft = _ngsim.FT
    return lf.select(
        "line", *extra,
        pl.lit(log_id).alias("log_id"),
        pl.col("Vehicle_ID").alias("agent_id"),
        pl.col("Frame_ID").alias("frame"),
        (pl.col("Local_Y") * ft).alias("x_front"),
        (-pl.col("Local_X") * ft).alias("y_front"),
        (pl.col("v_Length") * ft).alias("length"),
        (pl.col("v_Width") * ft).alias("width"),
        (pl.col("v_Vel") * ft).alias("speed"),
        (pl.col("v_Acc") * ft).alias("accel"),
        pl.col("Lane_ID").alias("lane"),
    )


def _short_flag() -> pl.Expr:
    return pl.any_horizontal(pl.col(c).is_null() for c in (*USED, "Time_Headway")).alias("_short")


def _typed(lf: pl.LazyFrame, log_id: str, streaming: bool) -> pl.DataFrame | None:
    """One pass: the core table plus a flag for lines with missing fields; None on any failure."""
    lf = lf.filter(~pl.all_horizontal(pl.col(c).is_null() for c in COLUMNS))  # blank lines
    try:
        out = _core(lf.with_columns(_short_flag()), log_id, extra=("_short",)).collect(
            engine="streaming" if streaming else "auto")
    except pl.exceptions.PolarsError:
        return None
    if out.height and out["_short"].any():
        return None
    return out.drop("_short")


def _fast(path: Path, sep: str, log_id: str) -> pl.DataFrame | None:
    """Typed scan; None when the file needs the general path (or a diagnosis)."""
    lf = pl.scan_csv(path, has_header=False, separator=sep, schema=SCHEMA, quote_char=None, row_index_name="line",
                     row_index_offset=1, raise_if_empty=False)
    return _typed(lf, log_id, streaming=True)


CHUNK_BYTES = 32 << 20


def _collapse(data: bytes) -> bytes:
    """Runs of spaces/tabs -> one space; none at a line's start or end (vectorized numpy)."""
    import numpy as np

    a = np.frombuffer(data, dtype=np.uint8)
    n = len(a)
    if n == 0:
        return data
    blank = (a == 32) | (a == 9)
    prev_blank = np.empty(n, dtype=bool)
    prev_blank[0] = False
    prev_blank[1:] = blank[:-1]
    next_blank = np.empty(n, dtype=bool)
    next_blank[-1] = False
    next_blank[:-1] = blank[1:]
    starts = np.flatnonzero(blank & ~prev_blank)  # first blank of each run
    ends = np.flatnonzero(blank & ~next_blank)  # last blank of each run (same count, same order)
    before = np.where(starts > 0, a[np.maximum(starts - 1, 0)], 10)  # a virtual newline before the data
    after = np.where(ends + 1 < n, a[np.minimum(ends + 1, n - 1)], 10)
    inner = (before != 10) & (after != 10) & (after != 13)
    keep = ~blank
    keep[starts[inner]] = True
    out = a[keep].copy()
    out[out == 9] = 32
    return out.tobytes()


def _normalized_chunks(path: Path, chunk_bytes: int = CHUNK_BYTES):
    """Yield (first line number, bytes) of the file in line-aligned chunks with every run of blanks
    collapsed to one space and leading/trailing blanks removed (line count unchanged)."""
    line = 1
    rest = b""
    with path.open("rb") as fh:
        while True:
            block = fh.read(chunk_bytes)
            data = rest + block
            if not block:
                if data:
                    yield line, _collapse(data)
                return
            cut = data.rfind(b"\n") + 1
            if cut == 0:
                rest = data
                continue
            piece, rest = data[:cut], data[cut:]
            yield line, _collapse(piece)
            line += piece.count(b"\n")


def _collapsed(path: Path, log_id: str) -> pl.DataFrame | None:
    """Blank-run separated file (the column-aligned FHWA files): collapse blanks chunk by chunk
    in C (``re``), parse each chunk with the typed reader; None when a chunk needs a diagnosis."""
    import io as _io

    parts = []
    for first, data in _normalized_chunks(path):
        lf = pl.scan_csv(_io.BytesIO(data), has_header=False, separator=" ", schema=SCHEMA, quote_char=None,
                         row_index_name="line", row_index_offset=first, raise_if_empty=False)
        core = _typed(lf, log_id, streaming=False)
        if core is None:
            return None
        parts.append(core)
    return pl.concat(parts) if parts else None


def _locate_bad_utf8(path: Path) -> None:
    dec = codecs.getincrementaldecoder("utf-8")()
    line = 1
    with path.open("rb") as fh:
        while chunk := fh.read(1 << 20):
            try:
                dec.decode(chunk)
            except UnicodeDecodeError as exc:
                line += chunk[: exc.start].count(b"\n")
                raise InputError(path, "not UTF-8/ASCII text (binary data?)", line=line) from None
            line += chunk.count(b"\n")


def _general(path: Path, log_id: str) -> pl.DataFrame:
    """Any blank-run separated file; raises InputError at the first bad line/field."""
    tok = pl.scan_lines(path, name="text").with_row_index("line", offset=1).select(
        "line", pl.col("text").str.extract_all(_TOKEN).alias("tok"))
    tok = tok.filter(pl.col("tok").list.len() > 0)
    try:
        counts = (tok.filter(pl.col("tok").list.len() != 18)
                  .select("line", pl.col("tok").list.len().alias("n")).head(1).collect())
    except pl.exceptions.ComputeError as exc:
        if "utf" in str(exc).lower():
            _locate_bad_utf8(path)
        raise InputError(path, f"unreadable text: {str(exc).splitlines()[0]}") from None
    if counts.height:
        raise InputError(path, f"expected 18 whitespace-separated fields, found {counts['n'][0]}",
                         line=int(counts["line"][0]))
    strings = tok.select("line", *(pl.col("tok").list.get(POSITION[c] - 1).alias(c) for c in USED))
    typed = _ngsim.cast_checked(path, strings, {c: SCHEMA[c] for c in USED}, POSITION)
    if typed.height == 0:
        raise InputError(path, "no data rows")
    return _core(typed.lazy(), log_id).collect()


def read(path: str | Path, *, site: str | None = None, log_id: str | None = None, dt: float = _ngsim.NGSIM_DT,
         smoothing: kin.Smoothing | None = None, **_ignored) -> _ngsim.ImportedLog:
    """Read a raw NGSIM trajectory file (options: ``site`` for lane meanings, ``log_id`` (default:
    the file stem), ``dt`` (s per frame, 0.1), ``smoothing``)."""
    from loganalytics.io.sites import canonical_site

    path = check_input_file(path)
    check_text_lines(path)
    smoothing = smoothing or kin.Smoothing()
    site = canonical_site(site)
    log_id = log_id or path.stem
    with path.open("rb") as fh:
        head = fh.read(65536)
    if not head.strip():
        raise InputError(path, "empty file")
    sep = _separator(head)
    if sep:
        core, parse = _fast(path, sep, log_id), "fast"
    else:
        core, parse = _collapsed(path, log_id), "collapsed"
    if core is None:  # a bad line somewhere: the general path finds and names it
        core, parse = _general(path, log_id), "general"
    pos = {k: POSITION[v] for k, v in NAMES.items()}
    return _ngsim.finish(path, core, fmt=NAME, site_of={log_id: site}, smoothing=smoothing, names=NAMES,
                         positions=pos, dt=dt,
                         extra_meta={"parse_path": parse,
                                     "separator": {" ": "space", "\t": "tab", None: "blank runs"}[sep]})


# --------------------------------------------------------------------------------------------
# writing the raw layout (fixtures, synthetic benchmarks, export to NGSIM tools)

_FMT = {"Local_X": 3, "Local_Y": 3, "Global_X": 3, "Global_Y": 3, "v_Length": 2, "v_Width": 2, "v_Vel": 2, "v_Acc": 2,
        "Space_Headway": 2, "Time_Headway": 2}


def frame_to_raw(frame: pl.DataFrame, *, epoch_ms: int = 1113433200000, decimals: int | None = None) -> pl.DataFrame:
    """The 18 raw columns (feet, front centre) of an agent-state frame: the inverse of :func:`read`.

    Front centre = centre + length/2 along the heading; Local_Y = x / ft, Local_X = -y / ft.
    Preceding/Following are the nearest same-lane vehicle ahead/behind (0 = none); Global_X/Y are
    Local_X/Y shifted by a constant (no real geodesy); Global_Time = epoch_ms + 100 * frame.
    ``decimals`` rounds the float columns (None: the NGSIM file's own precision is not imposed).
    """
    ft = _ngsim.FT
    f = frame.sort("log_id", "agent_id", "frame").with_columns(
        ((pl.col("x") + 0.5 * pl.col("length") * pl.col("heading").cos()) / ft).alias("Local_Y"),
        (-(pl.col("y") + 0.5 * pl.col("length") * pl.col("heading").sin()) / ft).alias("Local_X"),
    )
    order = f.sort("log_id", "frame", "lane", "Local_Y").with_columns(
        pl.col("agent_id").shift(-1).over("log_id", "frame", "lane").fill_null(0).alias("Preceding"),
        pl.col("agent_id").shift(1).over("log_id", "frame", "lane").fill_null(0).alias("Following"),
        (pl.col("Local_Y").shift(-1).over("log_id", "frame", "lane") - pl.col("Local_Y"))
        .fill_null(0.0).alias("Space_Headway"),
    )
    order = order.with_columns(
        pl.when(pl.col("speed") > 0).then(pl.col("Space_Headway") / (pl.col("speed") / ft)).otherwise(9999.99)
        .alias("Time_Headway"))
    out = order.sort("log_id", "agent_id", "frame").select(
        pl.col("agent_id").alias("Vehicle_ID"), pl.col("frame").alias("Frame_ID"),
        pl.len().over("log_id", "agent_id").cast(pl.Int64).alias("Total_Frames"),
        (epoch_ms + 100 * pl.col("frame")).alias("Global_Time"),
        "Local_X", "Local_Y",
        (pl.col("Local_X") + 6042000.0).alias("Global_X"), (pl.col("Local_Y") + 2133000.0).alias("Global_Y"),
        (pl.col("length") / ft).alias("v_Length"), (pl.col("width") / ft).alias("v_Width"),
        pl.when(pl.col("length") > 8.0).then(3).otherwise(2).cast(pl.Int64).alias("v_Class"),
        (pl.col("speed") / ft).alias("v_Vel"), (pl.col("accel") / ft).alias("v_Acc"),
        pl.col("lane").fill_null(0).alias("Lane_ID"), "Preceding", "Following",
        (pl.col("Space_Headway")).alias("Space_Headway"),
        "Time_Headway",
    )
    if decimals is not None:
        out = out.with_columns(pl.col(c).round(decimals) for c in _FMT)
    return out.select(COLUMNS)


def write_raw(table: pl.DataFrame, path: str | Path, *, aligned: bool = False, sort_by_time: bool = True) -> Path:
    """Write the 18 raw columns as an NGSIM ``trajectories-*.txt`` file (atomic).

    ``aligned=False``: single spaces (what a bare ``polars.read_csv(separator=" ")`` can read);
    ``aligned=True``: right-aligned fixed-width columns with runs of spaces, like the original files.
    Rows are sorted by (Frame_ID, Vehicle_ID) ("sorted by time", as the FHWA files) unless told not to.
    """
    from loganalytics.atomic import atomic_path

    if sort_by_time:
        table = table.sort("Frame_ID", "Vehicle_ID")
    text = pl.concat_str(
        [(pl.col(c).round(_FMT[c]) if c in _FMT else pl.col(c)).cast(pl.String) for c in COLUMNS], separator=" ")
    if aligned:
        text = pl.concat_str(
            [(pl.col(c).round(_FMT[c]) if c in _FMT else pl.col(c)).cast(pl.String)
             .str.pad_start(14 if c == "Global_Time" else 10) for c in COLUMNS], separator="  ")
    lines = table.select(text.alias("line"))
    with atomic_path(path) as tmp:
        lines.write_csv(tmp, include_header=False, quote_style="never")
    return Path(path)
