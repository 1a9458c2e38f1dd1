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
- the schema gives every physical field its SI unit (:data:`~.frame.FRAME_UNITS`) as a ``unit``
  annotation and a ``description`` ("unit: m/s"); the reader never interprets the stored schema, so
  files written before the units were added read the same;
- a metadata record ``loganalytics`` with key ``meta``: the import metadata as JSON.
- chunks zstd-compressed, with message-data CRCs.

:func:`write_table` is the generic form: any polars frame, grouped by ``group_by`` columns into
one message per group (``{"<key>": ..., "<time_column>": ..., "<rows_key>": [row, ...]}``), with a
jsonschema generated from the dtypes. Non-finite floats are written as ``null``.
"""

from __future__ import annotations

import dataclasses
import io as _io
import json
import struct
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


def _json_type(dtype: pl.DataType, nullable: bool, unit: str | None = None) -> dict[str, Any]:
    """The jsonschema of one field; ``unit`` (SI) goes into a ``unit`` annotation and the description."""
    if dtype.is_integer():
        kind = "integer"
    elif dtype.is_float():
        kind = "number"
    elif dtype == pl.Boolean:
        kind = "boolean"
    else:
        kind = "string"
    out: dict[str, Any] = {"type": [kind, "null"] if nullable else kind}
    if unit:
        out |= {"unit": unit, "description": f"unit: {unit}"}
    return out


def table_schema(schema_name: str, schema: Mapping[str, pl.DataType], group_by: Sequence[str], time_column: str | None,
                 rows_key: str, nullable: Sequence[str] = (), units: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The jsonschema of one message of :func:`write_table`: every row field is present; floats
    and the ``nullable`` columns may be null; a column in ``units`` carries ``"unit"`` (an
    annotation, which validation ignores) and a ``description`` naming it."""
    outer = [*group_by, *([time_column] if time_column and time_column not in group_by else [])]
    row_cols = [c for c in schema if c not in outer]
    units = units or {}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": schema_name,
        "type": "object",
        "properties": {
            **{c: _json_type(schema[c], False, units.get(c)) for c in outer},
            rows_key: {"type": "array", "items": {
                "type": "object",
                "properties": {c: _json_type(schema[c], c in nullable or schema[c].is_float(), units.get(c))
                               for c in row_cols},
                "required": row_cols,
            }},
        },
        "required": [*outer, rows_key],
    }


def write_table(frame: pl.DataFrame, path: str | Path, topic: str, schema_name: str, *,
                group_by: Sequence[str] = ("log_id", "frame"), time_column: str | None = "t", rows_key: str = "rows",
                meta: Mapping[str, Any] | None = None, nullable: Sequence[str] | None = None,
                units: Mapping[str, str] | None = None) -> Path:
    """Write ``frame`` to an MCAP file (atomic): one JSON message per ``group_by`` group, in group
    order, ``log_time`` from ``time_column`` (seconds; 0 without one). Scored frames:
    ``write_table(scored, "scores.mcap", "/scores", "loganalytics.ScoredPairs")``. ``nullable``:
    the row columns the schema lets be null (default: those with a null in ``frame``; floats always).
    ``units``: column -> unit, recorded in the schema (e.g. ``{"dx": "m", "v_a": "m/s"}``)."""
    from mcap.writer import CompressionType, Writer

    missing = [c for c in (*group_by, *([time_column] if time_column else [])) if c not in frame.columns]
    if missing:
        raise ValueError(f"write_table: frame lacks {missing}")
    outer = [*group_by, *([time_column] if time_column and time_column not in group_by else [])]
    row_cols = [c for c in frame.columns if c not in outer]
    sanitized = frame.with_columns(
        pl.when(pl.col(c).is_finite()).then(pl.col(c)).otherwise(None).alias(c)
        for c, d in frame.schema.items() if d.is_float())
    grouped = (
        sanitized.with_columns(pl.struct(row_cols).struct.json_encode().alias("_row"))
        .group_by(group_by, maintain_order=True)
        .agg(*([pl.col(time_column).first()] if time_column and time_column not in group_by else []),
             pl.col("_row").str.join(",").alias("_rows"))
        .sort(list(group_by))
    )
    body = grouped.select(pl.concat_str(pl.struct(outer).struct.json_encode().str.strip_suffix("}"),
                                        pl.lit(f',"{rows_key}":['), pl.col("_rows"),
                                        pl.lit("]}"))).to_series().to_list()
    times = grouped[time_column].to_list() if time_column else [0.0] * grouped.height
    seqs = grouped["frame"].to_list() if "frame" in grouped.columns else list(range(grouped.height))
    if nullable is None:
        counts = frame.null_count().row(0, named=True)
        nullable = [c for c in row_cols if counts[c]]
    schema = table_schema(schema_name, frame.schema, group_by, time_column, rows_key, nullable, units)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="", library="loganalytics")
        sid = writer.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
        cid = writer.register_channel(topic, "json", sid)
        for data, t, seq in zip(body, times, seqs, strict=True):
            ns = max(0, round(float(t) * 1e9)) if t is not None else 0
            writer.add_message(cid, log_time=ns, publish_time=ns, data=data.encode(), sequence=int(seq) & 0xFFFFFFFF)
        if meta is not None:
            writer.add_metadata(META_RECORD, {"meta": fr.meta_json(meta)})
        writer.finish()
    return Path(path)


def write_frame_mcap(frame: pl.DataFrame, meta: Mapping[str, Any], path: str | Path) -> Path:
    """The agent-state frame as ``/agents`` messages (see the module docstring)."""
    frame = fr.validate_frame(frame)
    return write_table(frame, path, AGENTS_TOPIC, AGENTS_SCHEMA, rows_key="agents", meta=meta,
                       nullable=sorted(fr.NULLABLE), units=fr.FRAME_UNITS)


# --------------------------------------------------------------------------------------------
# reading: one checked pass over the records

#: Largest record, and largest decompressed chunk, read into memory (the writer's chunks are 1 MiB).
#: Beyond that, memory follows the rows the file holds: a compression ratio is no evidence of a bomb
#: (3,000 stopped vehicles for 20 frames: 7.1 MB of JSON in a 32 KB file, 217x).
MAX_RECORD_BYTES = 256 << 20
_COMPRESSIONS = ("", "zstd")  # lz4 frames carry no size bound to check before expanding


@dataclasses.dataclass
class McapContent:
    """What :func:`scan` read from one MCAP file: ``topic``'s message payloads in file order, the
    ``loganalytics`` metadata, the channel's schema (name, encoding, raw bytes: never interpreted
    here) and warning lines (a file written without CRCs)."""

    payloads: list[bytes]
    meta: dict[str, Any]
    schema_name: str | None
    schema_encoding: str | None
    schema_data: bytes | None
    warnings: list[str]


def scan(path: str | Path, topic: str) -> McapContent:
    """Read ``path``'s records once, in file order, verifying every CRC the file carries.

    The data section's CRC (``DataEnd``) and each chunk's CRC are checked; only records of the
    CRC-covered data section are used (the summary section after ``DataEnd`` is skipped), so a file
    with its CRCs that loads holds exactly what was written. A file without them loads with a
    warning line. Records and chunks declaring more than :data:`MAX_RECORD_BYTES` (or more bytes than
    the file has left), unknown record types and unknown compressions are refused before anything
    is allocated or expanded. Every failure is an InputError.
    """
    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, DataEnd, Message, Metadata, Schema
    from mcap.stream_reader import breakup_chunk, read_magic

    from loganalytics.inputs import check_input_file

    path = check_input_file(path)
    size = path.stat().st_size
    known = {int(op) for op in Opcode}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    payloads: list[bytes] = []
    meta: dict[str, Any] = {}
    chunks = chunks_without_crc = 0
    data_crc: int | None = None

    def take(record) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise InputError(path, f"a message on channel {record.channel_id}, which no Channel record declares")
            if channel.topic == topic:
                payloads.append(record.data)

    try:
        with path.open("rb") as fh:
            stream = ReadDataStream(fh, calculate_crc=True)
            read_magic(stream)
            while True:
                at, crc_before = stream.count, stream.checksum()
                opcode, length = stream.read1(), stream.read8()
                if opcode not in known:
                    raise InputError(path, f"unknown MCAP record type 0x{opcode:02x} at byte {at}")
                if length > min(MAX_RECORD_BYTES, size - stream.count):
                    reason = "past the end of the file" if length > size - stream.count else "over the limit"
                    raise InputError(path, f"record at byte {at} declares {length:,} bytes ({reason})")
                body = stream.read(length) if length else b""
                if data_crc is not None:  # the summary section: not CRC-covered, not used
                    if opcode == Opcode.FOOTER:
                        read_magic(stream)
                        break
                    continue
                rec = ReadDataStream(_io.BytesIO(body))
                if opcode == Opcode.DATA_END:
                    data_crc = DataEnd.read(rec).data_section_crc
                    if data_crc and data_crc != crc_before:
                        raise InputError(path, "data section CRC mismatch: the file is corrupted")
                elif opcode == Opcode.CHUNK:
                    chunk = Chunk.read(rec)
                    chunks += 1
                    chunks_without_crc += chunk.uncompressed_crc == 0
                    if chunk.compression not in _COMPRESSIONS:
                        raise InputError(path, f"chunk at byte {at}: unknown compression {chunk.compression!r}")
                    if chunk.uncompressed_size > MAX_RECORD_BYTES:
                        raise InputError(path,
                                         f"chunk at byte {at} declares {chunk.uncompressed_size:,} bytes expanded "
                                               f"(limit {MAX_RECORD_BYTES:,}): refused before expanding")
                    plain = dataclasses.replace(chunk, compression="", data=_expand(path, at, chunk))
                    for inner in breakup_chunk(plain, validate_crc=True):
                        take(inner)
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                    take((Schema if opcode == Opcode.SCHEMA else Channel).read(rec))
                elif opcode == Opcode.MESSAGE:
                    take(Message.read(rec, length))
                elif opcode == Opcode.METADATA:
                    record = Metadata.read(rec)
                    if record.name == META_RECORD and "meta" in record.metadata:
                        meta = _meta_object(path, record.metadata["meta"])
                elif opcode == Opcode.FOOTER:
                    raise InputError(path, "footer before the DataEnd record: not a complete MCAP file")
    except InputError:
        raise
    except (McapError, ValueError, EOFError, OSError, OverflowError, struct.error, KeyError,
            zstandard.ZstdError) as exc:
        # the mcap library's own errors (EndOfFile, ...), CRCValidationError (a ValueError), struct and zstd errors
        kind = "CRC mismatch" if "crc" in str(exc).lower() else type(exc).__name__
        raise InputError(path, f"not a readable MCAP file: {kind}: {' '.join(str(exc).split())[:200]}") from None
    warnings = []
    if not data_crc or chunks_without_crc:
        missing = [what for what, absent in (("data-section CRC", not data_crc),
                                              (f"CRCs of {chunks_without_crc} of {chunks} chunk(s)",
                                               chunks_without_crc)) if absent]
        warnings.append(f"{path}: MCAP written without {' and '.join(missing)}: corruption would go undetected")
    schema = next((schemas.get(c.schema_id) for c in channels.values() if c.topic == topic), None)
    encodings = {c.message_encoding for c in channels.values() if c.topic == topic}
    if payloads and (encodings != {"json"} or schema is None or schema.encoding != "jsonschema"):
        raise InputError(path, f"topic {topic} is not JSON with a jsonschema ({', '.join(sorted(encodings))})")
    return McapContent(payloads, meta, schema and schema.name, schema and schema.encoding, schema and schema.data,
                       warnings)


def _expand(path: Path, at: int, chunk) -> bytes:
    """A chunk's records, decompressed to at most its declared size (a zstd frame's own content-size
    field is not trusted: ``zstandard.decompress`` would allocate whatever it says)."""
    if chunk.compression == "":
        data = chunk.data
    else:
        import zstandard

        want = chunk.uncompressed_size
        with zstandard.ZstdDecompressor().stream_reader(_io.BytesIO(chunk.data), read_across_frames=True) as reader:
            parts, got = [], 0
            while got <= want and (part := reader.read(min(want + 1 - got, 1 << 20))):
                parts.append(part)
                got += len(part)
        data = b"".join(parts)
    if len(data) != chunk.uncompressed_size:
        got = "past" if len(data) > chunk.uncompressed_size else f"to {len(data):,} bytes, short of"
        raise InputError(path, f"chunk at byte {at} expands {got} its declared {chunk.uncompressed_size:,} bytes")
    return data


def _meta_object(path: Path, text: str) -> dict[str, Any]:
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise InputError(path, f"MCAP metadata {META_RECORD!r} is not valid JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise InputError(path, f"MCAP metadata {META_RECORD!r} is a JSON {type(meta).__name__}, expected an object")
    return meta


def read_table(path: str | Path, topic: str, rows_key: str = "rows") -> tuple[list[bytes], dict[str, Any], dict | None]:
    """Raw message payloads of ``topic`` (file order), the stored metadata, and the channel's schema
    (parsed JSON, for the caller to look at: nothing here validates against it). CRCs are verified
    (:func:`scan`); a file without them gives an :class:`~loganalytics.errors.InputWarning`."""
    import warnings as _warnings

    from loganalytics.errors import InputWarning

    content = scan(path, topic)
    for line in content.warnings:
        _warnings.warn(line, InputWarning, stacklevel=2)
    schema = None
    if content.schema_data is not None:
        try:
            schema = json.loads(content.schema_data)
        except (ValueError, RecursionError) as exc:
            raise InputError(path, f"schema of {topic} is not valid JSON ({type(exc).__name__})") from None
    return content.payloads, content.meta, schema


# --------------------------------------------------------------------------------------------
# the /agents layout, checked against this module's own definition (never the file's schema)

_NUMERIC = {c for c in _AGENT_FIELDS if fr.FRAME_SCHEMA[c] == pl.Float64()}
_INTEGER = {c for c in _AGENT_FIELDS if fr.FRAME_SCHEMA[c].is_integer()}


def _layout_error(dtype: pl.DataType, want: str) -> bool:
    if dtype == pl.Null():
        return False  # every value null: the frame contract decides (only lane may be null)
    if want == "integer":
        return not dtype.is_integer()
    return not (dtype.is_numeric() if want == "number" else dtype == pl.String())


def _agent_messages(path: Path, payloads: list[bytes]) -> pl.DataFrame:
    """The /agents payloads as one frame, each checked against the AgentFrame layout (keys exactly
    ``log_id, frame, t, agents`` and, per agent, exactly the frame's agent columns; integer,
    number and string types as :data:`~.frame.FRAME_SCHEMA` says; no null message field or agent).
    The layout is this module's: the jsonschema stored in the file is never interpreted. A missing
    ``lane`` key reads as a null lane (the only nullable field); any other missing field is a null
    that the frame contract refuses."""
    try:
        msgs = pl.read_ndjson(_io.BytesIO(b"\n".join(payloads)), infer_schema_length=None)
    except (pl.exceptions.PolarsError, ValueError) as exc:
        first = str(exc).splitlines()[0][:160]
        raise InputError(path, f"a message on {AGENTS_TOPIC} is not one JSON object: {first}") from None
    where = f"messages on {AGENTS_TOPIC} do not match {AGENTS_SCHEMA}"
    if msgs.height != len(payloads):
        raise InputError(path, f"{where}: {len(payloads)} messages hold {msgs.height} JSON objects")
    outer = {"log_id": "string", "frame": "integer", "t": "number"}
    if set(msgs.columns) != {*outer, "agents"}:
        raise InputError(path, f"{where}: fields {sorted(msgs.columns)}, expected {sorted({*outer, 'agents'})}")
    agents = msgs.schema["agents"]
    if not (isinstance(agents, pl.List) and isinstance(agents.inner, pl.Struct)):
        raise InputError(path, f"{where}: 'agents' is {agents}, expected a list of objects")
    fields = {f.name: f.dtype for f in agents.inner.fields}
    if set(fields) != set(_AGENT_FIELDS):
        raise InputError(path, f"{where}: agent fields {sorted(fields)}, expected {sorted(_AGENT_FIELDS)}")
    wrong = [f"{c} is {msgs.schema[c]}" for c, want in outer.items() if _layout_error(msgs.schema[c], want)]
    wrong += [f"agent {c} is {d}" for c, d in fields.items()
              if _layout_error(d, "integer" if c in _INTEGER else "number" if c in _NUMERIC else "string")]
    if wrong:
        raise InputError(path, f"{where}: {'; '.join(wrong)}")
    nulls = msgs.select(*(pl.col(c).is_null().any() for c in (*outer, "agents")),
                        pl.col("agents").list.eval(pl.element().is_null()).list.any().any().alias("null_agent")).row(0)
    if any(nulls):
        k = nulls.index(True)
        what = f"field {[*outer, 'agents'][k]!r} is null or missing" if k < len(outer) + 1 else "an agent is null"
        raise InputError(path, f"{where}: {what}")
    try:
        frame = msgs.explode("agents").drop_nulls("agents").unnest("agents")
        return frame.select(pl.col(c).cast(fr.FRAME_SCHEMA[c], strict=True) for c in fr.FRAME_COLUMNS)
    except (pl.exceptions.PolarsError, ValueError) as exc:
        raise InputError(path, f"{where}: {str(exc).splitlines()[0][:160]}") from None


def read_frame_mcap(path: str | Path, **_options):
    """Import an MCAP file written by :func:`write_frame_mcap` (topic ``/agents``) as an ImportedLog."""
    from loganalytics.io._ngsim import ImportedLog

    path = Path(path)
    content = scan(path, AGENTS_TOPIC)
    if not content.payloads:
        raise InputError(path, f"no {AGENTS_TOPIC} messages (schema {AGENTS_SCHEMA}) in this MCAP file")
    if content.schema_name != AGENTS_SCHEMA:
        raise InputError(path,
                         f"topic {AGENTS_TOPIC} does not use the {AGENTS_SCHEMA} schema ({content.schema_name!r})")
    frame = fr.validate_frame(_agent_messages(path, content.payloads), path)
    meta = content.meta
    out = {**meta, "imported_from": meta.get("source"), "source": str(path), "mcap_topic": AGENTS_TOPIC,
           **fr.frame_summary(frame)}
    out.pop("format_version", None)
    return ImportedLog(frame=frame, meta=out, warnings=list(content.warnings))
