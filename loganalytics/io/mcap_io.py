"""MCAP import/export of agent-state frames, and a generic table writer (e.g. for scored pairs).

Layout (readable by the ``mcap`` library and by Foxglove; JSON messages, one jsonschema each):

- topic ``/agents``, schema ``loganalytics.AgentFrame`` (encoding ``jsonschema``, messages ``json``):
  ONE message per (log, frame) holding every agent of that frame::

      {"log_id": "...", "frame": 510, "t": 0.0,
       "agents": [{"agent_id": 39, "x": 34.8, "y": -2.4, "heading": 0.0, "speed": 3.6, "accel": 1.1,
                   "steer": 0.0, "lane": 1, "length": 4.8, "width": 1.9}, ...]}

  One message per frame (rather than per agent) keeps the file small and lets a Foxglove panel
  show a whole scene per time step; a single agent is a message-path filter away
  (``/agents.agents[:]{agent_id==39}.speed`` in a Plot panel).
- ``log_time`` = ``publish_time`` = ``round(t * 1e9)`` ns (``t`` is seconds from the log's first
  frame, so several logs in one file share a time base starting at 0); ``sequence`` = frame.
- a metadata record ``loganalytics`` with key ``meta``: the import metadata as JSON.
- chunks zstd-compressed, with message-data CRCs.

:func:`write_table` is the generic form: any polars frame, grouped by ``group_by`` columns into
one message per group (``{"<key>": ..., "<time_column>": ..., "<rows_key>": [row, ...]}``), with a
jsonschema generated from the dtypes. Non-finite floats are written as ``null``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from loganalytics.atomic import atomic_path
from loganalytics.errors import InputError
from loganalytics.io import frame as fr

MCAP_MAGIC = b"\x89MCAP0\r\n"
AGENTS_TOPIC = "/agents"
AGENTS_SCHEMA = "loganalytics.AgentFrame"
META_RECORD = "loganalytics"
_AGENT_FIELDS = tuple(c for c in fr.FRAME_COLUMNS if c not in ("log_id", "frame", "t"))


def _json_type(dtype: pl.DataType, nullable: bool) -> dict[str, Any]:
    if dtype.is_integer():
        kind = "integer"
    elif dtype.is_float():
        kind = "number"
    elif dtype == pl.Boolean:
        kind = "boolean"
    else:
        kind = "string"
    return {"type": [kind, "null"] if nullable else kind}


def table_schema(schema_name: str, schema: Mapping[str, pl.DataType], group_by: Sequence[str], time_column: str | None,
                 rows_key: str, nullable: Sequence[str] = ()) -> dict[str, Any]:
    """The jsonschema of one message of :func:`write_table`: every row field is present; floats
    and the ``nullable`` columns may be null."""
    outer = [*group_by, *([time_column] if time_column and time_column not in group_by else [])]
    row_cols = [c for c in schema if c not in outer]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": schema_name,
        "type": "object",
        "properties": {
            **{c: _json_type(schema[c], False) for c in outer},
            rows_key: {"type": "array", "items": {
                "type": "object",
                "properties": {c: _json_type(schema[c], c in nullable or schema[c].is_float()) for c in row_cols},
                "required": row_cols,
            }},
        },
        "required": [*outer, rows_key],
    }


def write_table(frame: pl.DataFrame, path: str | Path, topic: str, schema_name: str, *,
                group_by: Sequence[str] = ("log_id", "frame"), time_column: str | None = "t", rows_key: str = "rows",
                meta: Mapping[str, Any] | None = None, nullable: Sequence[str] | None = None) -> Path:
    """Write ``frame`` to an MCAP file (atomic): one JSON message per ``group_by`` group, in group
    order, ``log_time`` from ``time_column`` (seconds; 0 without one). Scored frames:
    ``write_table(scored, "scores.mcap", "/scores", "loganalytics.ScoredPairs")``. ``nullable``:
    the row columns the schema lets be null (default: those with a null in ``frame``; floats always)."""
    from mcap.writer import CompressionType, Writer

    missing = [c for c in (*group_by, *([time_column] if time_column else [])) if c not in frame.columns]
    if missing:
        raise ValueError(f"write_table: frame lacks {missing}")
    outer = [*group_by, *([time_column] if time_column and time_column not in group_by else [])]
    row_cols = [c for c in frame.columns if c not in outer]
    sanitized = frame.with_columns(
        pl.when(pl.col(c).is_finite()).then(pl.col(c)).otherwise(None).alias(c) for c, d in frame.schema.items() if d.is_float())
    grouped = (
        sanitized.with_columns(pl.struct(row_cols).struct.json_encode().alias("_row"))
        .group_by(group_by, maintain_order=True)
        .agg(*([pl.col(time_column).first()] if time_column and time_column not in group_by else []),
             pl.col("_row").str.join(",").alias("_rows"))
        .sort(list(group_by))
    )
    body = grouped.select(pl.concat_str(pl.struct(outer).struct.json_encode().str.strip_suffix("}"),
                                        pl.lit(f',"{rows_key}":['), pl.col("_rows"), pl.lit("]}"))).to_series().to_list()
    times = grouped[time_column].to_list() if time_column else [0.0] * grouped.height
    seqs = grouped["frame"].to_list() if "frame" in grouped.columns else list(range(grouped.height))
    if nullable is None:
        counts = frame.null_count().row(0, named=True)
        nullable = [c for c in row_cols if counts[c]]
    schema = table_schema(schema_name, frame.schema, group_by, time_column, rows_key, nullable)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="", library="loganalytics")
        sid = writer.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
        cid = writer.register_channel(topic, "json", sid)
        for data, t, seq in zip(body, times, seqs):
            ns = max(0, round(float(t) * 1e9)) if t is not None else 0
            writer.add_message(cid, log_time=ns, publish_time=ns, data=data.encode(), sequence=int(seq) & 0xFFFFFFFF)
        if meta is not None:
            writer.add_metadata(META_RECORD, {"meta": fr.meta_json(meta)})
        writer.finish()
    return Path(path)


def write_frame_mcap(frame: pl.DataFrame, meta: Mapping[str, Any], path: str | Path) -> Path:
    """The agent-state frame as ``/agents`` messages (see the module docstring)."""
    frame = fr.validate_frame(frame)
    return write_table(frame, path, AGENTS_TOPIC, AGENTS_SCHEMA, rows_key="agents", meta=meta, nullable=sorted(fr.NULLABLE))


def read_table(path: str | Path, topic: str, rows_key: str = "rows") -> tuple[list[bytes], dict[str, Any], dict | None]:
    """Raw message payloads of ``topic`` (file order), the stored metadata, and the channel's schema."""
    from mcap.reader import make_reader

    path = Path(path)
    meta: dict[str, Any] = {}
    payloads: list[bytes] = []
    schema = None
    try:
        with path.open("rb") as fh:
            reader = make_reader(fh)
            for s, ch, msg in reader.iter_messages(topics=[topic], log_time_order=False):
                if ch.message_encoding != "json" or s is None or s.encoding != "jsonschema":
                    raise InputError(path, f"topic {topic} is not JSON with a jsonschema ({ch.message_encoding})")
                if schema is None:
                    schema = json.loads(s.data)
                payloads.append(msg.data)
            for rec in reader.iter_metadata():
                if rec.name == META_RECORD and "meta" in rec.metadata:
                    meta = json.loads(rec.metadata["meta"])
    except InputError:
        raise
    except Exception as exc:  # the mcap library raises many types on corrupt input (McapError, struct, zstd, ...)
        raise InputError(path, f"not a readable MCAP file: {type(exc).__name__}: {exc}") from None
    return payloads, meta, schema


def read_frame_mcap(path: str | Path, **_options) -> "ImportedLog":
    """Import an MCAP file written by :func:`write_frame_mcap` (topic ``/agents``)."""
    import jsonschema

    from loganalytics.io._ngsim import ImportedLog

    path = Path(path)
    payloads, meta, schema = read_table(path, AGENTS_TOPIC, "agents")
    if not payloads:
        raise InputError(path, f"no {AGENTS_TOPIC} messages (schema {AGENTS_SCHEMA}) in this MCAP file")
    if schema is None or schema.get("title") != AGENTS_SCHEMA:
        raise InputError(path, f"topic {AGENTS_TOPIC} does not use the {AGENTS_SCHEMA} schema")
    try:
        first = json.loads(payloads[0])
        jsonschema.validate(first, schema)
    except (ValueError, jsonschema.ValidationError, jsonschema.SchemaError) as exc:
        raise InputError(path, f"message 1 on {AGENTS_TOPIC} does not match {AGENTS_SCHEMA}: "
                               f"{getattr(exc, 'message', exc)}") from None
    try:
        msgs = pl.read_ndjson(b"\n".join(payloads), schema={
            "log_id": pl.String, "frame": pl.Int64, "t": pl.Float64,
            "agents": pl.List(pl.Struct({c: fr.FRAME_SCHEMA[c] for c in _AGENT_FIELDS}))})
    except pl.exceptions.PolarsError as exc:
        raise InputError(path, f"bad JSON message on {AGENTS_TOPIC}: {str(exc).splitlines()[0]}") from None
    frame = msgs.explode("agents").drop_nulls("agents").unnest("agents").select(fr.FRAME_COLUMNS)
    frame = fr.validate_frame(frame, path)
    out = {**meta, "imported_from": meta.get("source"), "source": str(path), "mcap_topic": AGENTS_TOPIC,
           **fr.frame_summary(frame)}
    out.pop("format_version", None)
    return ImportedLog(frame=frame, meta=out)
