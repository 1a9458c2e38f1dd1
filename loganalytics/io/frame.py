"""The normalized agent-state frame (docs/design.md §8) and its parquet form ("frame" format).

One row per agent per frame, SI units, road frame (x along travel, y to the left, heading
from +x). Columns and dtypes are :data:`FRAME_SCHEMA`; rows are sorted by
``(log_id, agent_id, frame)`` and that key is unique. :func:`validate_frame` enforces all of
this and raises :class:`~loganalytics.errors.InputError` naming the first offending row.

A frame written with :func:`write_parquet` carries its import metadata as JSON under the
parquet key ``b"loganalytics"``; such a file is itself an importable format, ``"frame"``, so a
log is parsed once and scored many times. Integrity: parquet page CRCs (verified on read) and, under
key ``b"loganalytics_sha256"``, :func:`content_digest` of the metadata bytes and the frame columns
as stored. A file that loads is the file that was written (format version 2; a version-1 file or a
frame parquet from another tool has no digest and loads with a warning).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics.atomic import atomic_path
from loganalytics.errors import InputError, check_format_version

FRAME_SCHEMA: dict[str, pl.DataType] = {
    "log_id": pl.String(),
    "agent_id": pl.Int64(),
    "frame": pl.Int64(),
    "t": pl.Float64(),  # s from the log's first frame
    "x": pl.Float64(),  # m, vehicle centre, along travel
    "y": pl.Float64(),  # m, vehicle centre, to the left
    "heading": pl.Float64(),  # rad from +x
    "speed": pl.Float64(),  # m/s
    "accel": pl.Float64(),  # m/s^2
    "steer": pl.Float64(),  # tan(delta), dimensionless
    "lane": pl.Int64(),  # nullable
    "length": pl.Float64(),  # m
    "width": pl.Float64(),  # m
}
FRAME_COLUMNS = tuple(FRAME_SCHEMA)
#: The unit of every physical column (importers record it as ``meta["units"]``; the MCAP schema carries it).
FRAME_UNITS: dict[str, str] = {"x": "m", "y": "m", "t": "s", "heading": "rad", "speed": "m/s", "accel": "m/s^2",
                               "steer": "tan(delta)", "length": "m", "width": "m"}
KEY = ("log_id", "agent_id", "frame")
NULLABLE = frozenset({"lane"})
FLOAT_COLUMNS = tuple(c for c, d in FRAME_SCHEMA.items() if d == pl.Float64())

#: Physical plausibility limits (SI). A speed above MAX_SPEED (250 km/h) is an input error.
MAX_SPEED = 70.0
MAX_ACCEL = 30.0
MAX_DIMENSION = 40.0

PARQUET_META_KEY = "loganalytics"
PARQUET_DIGEST_KEY = "loganalytics_sha256"
#: 2: the content digest (required from this version on); 1: metadata only.
FRAME_FORMAT_VERSION = 2


def _first_row(frame: pl.DataFrame, mask: pl.Expr) -> int | None:
    hit = frame.select(mask.fill_null(True).arg_true().first()).item() if frame.height else None
    return None if hit is None else int(hit)


def _is_sorted(frame: pl.DataFrame) -> bool:
    """Whether rows are in (log_id, agent_id, frame) order (one pass, cheaper than a sort)."""
    prev = {k: pl.col(k).shift(1) for k in KEY}
    ok = ((pl.col("log_id") > prev["log_id"])
          | ((pl.col("log_id") == prev["log_id"]) & ((pl.col("agent_id") > prev["agent_id"])
             | ((pl.col("agent_id") == prev["agent_id"]) & (pl.col("frame") >= prev["frame"])))))
    return bool(frame.select(ok.fill_null(True).all()).item())


def validate_frame(frame: pl.DataFrame, source: str | Path | None = None, *, values: bool = True) -> pl.DataFrame:
    """Check ``frame`` against the agent-state contract and return it cast, ordered and sorted.

    Raises InputError (naming ``source`` and the 1-based row) for a missing column, a value that
    cannot be cast, a null outside ``lane``, a non-finite number, a negative or absurd speed
    (> MAX_SPEED m/s), |accel| > MAX_ACCEL, a non-positive or absurd length/width, or a repeated
    ``(log_id, agent_id, frame)``. An empty frame is an error too. ``values=False`` skips the
    per-value checks (for frames built by a reader that checked its input row by row already);
    columns, types, order and key uniqueness are always checked.
    """
    missing = [c for c in FRAME_COLUMNS if c not in frame.columns]
    if missing:
        raise InputError(source, f"agent-state frame lacks column(s) {', '.join(missing)}")
    if frame.height == 0:
        raise InputError(source, "no agent rows")
    try:
        cast = frame.select(pl.col(c).cast(d, strict=True) for c, d in FRAME_SCHEMA.items())
    except (pl.exceptions.InvalidOperationError, pl.exceptions.ComputeError) as exc:
        raise InputError(source, f"agent-state frame has a column of the wrong type: {exc}") from None
    checks: list[tuple[pl.Expr, str]] = []
    for c in FRAME_COLUMNS if values else ():
        if c not in NULLABLE:
            checks.append((pl.col(c).is_null(), f"column {c!r} is null"))
    for c in FLOAT_COLUMNS if values else ():
        checks.append((~pl.col(c).is_finite(), f"column {c!r} is not finite"))
    checks += [] if not values else [
        ((pl.col("speed") < 0) | (pl.col("speed") > MAX_SPEED), f"speed is outside [0, {MAX_SPEED}] m/s"),
        (pl.col("accel").abs() > MAX_ACCEL, f"accel is outside +-{MAX_ACCEL} m/s^2"),
        ((pl.col("length") <= 0) | (pl.col("length") > MAX_DIMENSION), f"length is outside (0, {MAX_DIMENSION}] m"),
        ((pl.col("width") <= 0) | (pl.col("width") > MAX_DIMENSION), f"width is outside (0, {MAX_DIMENSION}] m"),
    ]
    # one pass: the first offending row of every check
    first = cast.select(m.fill_null(False).arg_true().first().alias(str(i))
                        for i, (m, _) in enumerate(checks)).row(0) if checks else ()
    for (_, what), row in zip(checks, first, strict=True):
        if row is not None:
            shown = ("agent_id", "frame", "speed", "accel", "length", "width")
            values = {k: v for k, v in cast.row(int(row), named=True).items() if k in shown}
            raise InputError(source, f"row {int(row) + 1}: {what} ({values})")
    if not _is_sorted(cast):
        cast = cast.sort(KEY, maintain_order=True)
    same = (pl.col("log_id") == pl.col("log_id").shift(1)) & (pl.col("agent_id") == pl.col("agent_id").shift(1)) & (
        pl.col("frame") == pl.col("frame").shift(1)
    )
    row = _first_row(cast, same.fill_null(False))
    if row is not None:
        r = cast.row(row, named=True)
        raise InputError(source, f"agent {r['agent_id']} of log {r['log_id']!r} appears twice in frame {r['frame']}")
    return cast


def frame_summary(frame: pl.DataFrame) -> dict[str, Any]:
    """Counts for messages and metadata: rows, agents (per log), logs, frames (per log)."""
    per_log = frame.group_by("log_id").agg(pl.col("agent_id").n_unique().alias("a"),
                                           pl.col("frame").n_unique().alias("f"))
    return {"rows": frame.height, "n_logs": per_log.height, "agents": int(per_log["a"].sum()),
            "frames": int(per_log["f"].sum())}


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def meta_json(meta: Mapping[str, Any]) -> str:
    """Canonical JSON for import metadata (sorted keys, paths as strings)."""
    return json.dumps(dict(meta), sort_keys=True, default=_json_default)


def _column_bytes(series: pl.Series) -> tuple[str, list[bytes]]:
    """A column as (type tag, canonical little-endian parts): the null mask, then the values with
    nulls as 0; strings as their UTF-8 byte lengths, then their concatenation."""
    nulls = series.is_null().to_numpy().astype("u1").tobytes()
    if series.dtype == pl.String():
        return "utf8", [nulls, series.str.len_bytes().fill_null(0).to_numpy().astype("<u4").tobytes(),
                        series.fill_null("").str.join("").item().encode("utf-8")]
    values = series.fill_null(0).to_numpy()
    values = values.astype(values.dtype.newbyteorder("<"))
    return values.dtype.str, [nulls, values.tobytes()]


def content_digest(frame: pl.DataFrame, meta_bytes: bytes) -> str:
    """``sha256:<hex>`` over the stored metadata JSON and the :data:`FRAME_COLUMNS` present in
    ``frame``, in row order as stored (name, type tag, null mask, values of each column)."""
    digest = hashlib.sha256(meta_bytes)
    for name in (c for c in FRAME_COLUMNS if c in frame.columns):
        tag, parts = _column_bytes(frame[name])
        digest.update(f"\0{name}\0{tag}\0".encode())
        for part in parts:
            digest.update(len(part).to_bytes(8, "little"))
            digest.update(part)
    return "sha256:" + digest.hexdigest()


def write_parquet(frame: pl.DataFrame, meta: Mapping[str, Any], out_path: str | Path) -> Path:
    """Write the frame to ``out_path`` (atomic) with ``meta`` as JSON under key ``loganalytics``,
    page CRCs and the :func:`content_digest` under key ``loganalytics_sha256``."""
    import pyarrow.parquet as pq

    table = frame.to_arrow()
    payload = {"format": "frame", **dict(meta), "format_version": FRAME_FORMAT_VERSION}
    meta_bytes = meta_json(payload).encode()
    stored = {PARQUET_META_KEY.encode(): meta_bytes,
              PARQUET_DIGEST_KEY.encode(): content_digest(frame, meta_bytes).encode()}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **stored})
    with atomic_path(out_path) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_page_checksum=True)
    return Path(out_path)


def _stored_metadata(path: Path) -> tuple[bytes | None, bytes | None]:
    """The raw ``loganalytics`` metadata bytes and digest of a parquet file (None where absent)."""
    import pyarrow.parquet as pq

    stored = pq.read_schema(path).metadata or {}
    return stored.get(PARQUET_META_KEY.encode()), stored.get(PARQUET_DIGEST_KEY.encode())


def _decode_meta(path: Path, raw: bytes | None) -> dict[str, Any]:
    if raw is None:
        return {}
    try:
        meta = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise InputError(path, f"frame metadata is not valid JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise InputError(path, f"frame metadata is a JSON {type(meta).__name__}, expected an object")
    return meta


def parquet_meta(path: str | Path) -> dict[str, Any] | None:
    """The ``loganalytics`` JSON metadata of a parquet file, or None when it has none."""
    raw, _ = _stored_metadata(Path(path))
    return None if raw is None else _decode_meta(Path(path), raw)


def is_parquet(head: bytes) -> bool:
    return head[:4] == b"PAR1"


def read_parquet_frame(path: str | Path) -> tuple[pl.DataFrame, dict[str, Any], list[str]]:
    """Read a previously imported frame: the validated frame, its stored metadata, and warning lines
    (a file without a content digest). A digest that does not match is an InputError."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from loganalytics.inputs import check_input_file

    path = check_input_file(path)
    try:
        raw_meta, digest = _stored_metadata(path)
        # pyarrow, not pl.read_parquet: polars panics on some corrupt pages, and its panic hook
        # writes a multi-line backtrace to stderr even when the exception is caught. For the same
        # reason polars gets no schema or field metadata (from_arrow panics on invalid UTF-8 there;
        # the metadata was read above)
        table = pq.read_table(path, page_checksum_verification=True)
        plain = pa.schema([pa.field(f.name, f.type, f.nullable) for f in table.schema])
        stored = pl.from_arrow(pa.Table.from_arrays(table.columns, schema=plain))
    except (OSError, pa.ArrowException, pl.exceptions.PolarsError, ValueError) as exc:
        raise InputError(path, f"unreadable parquet: {' '.join(str(exc).split())}") from None
    meta = _decode_meta(path, raw_meta)
    version = meta.get("format_version", 1)
    check_format_version(path, version, FRAME_FORMAT_VERSION, "frame", "upgrade loganalytics to read it")
    warnings = []
    if digest is not None:
        if digest.decode("ascii", "replace") != content_digest(stored, raw_meta or b""):
            raise InputError(path, "content digest mismatch: the frame or its metadata changed after it was written")
    elif version >= 2:
        raise InputError(path, f"frame format version {version} requires a content digest ({PARQUET_DIGEST_KEY}); "
                               "it is missing")
    else:
        warnings.append(f"{path}: frame parquet without a content digest (format version 1 or another tool): "
                        "a corrupted value would go undetected; re-import the source log to add one")
    return validate_frame(stored, path), meta, warnings
