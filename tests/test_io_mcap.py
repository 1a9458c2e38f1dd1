"""MCAP export/import of frames and the generic table writer."""

from __future__ import annotations

import json

import jsonschema
import polars as pl
import pytest
from mcap.reader import make_reader

from io_fixtures import tidy_subset
from loganalytics import io
from loganalytics.errors import InputError
from loganalytics.io import mcap_io


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    return io.import_log(tidy_subset(tmp_path_factory.mktemp("mcap"), frames=40))


def test_frame_roundtrip_and_layout(small_log, tmp_path):
    out = io.write_frame(small_log.frame, small_log.meta, tmp_path / "log.mcap")
    assert io.detect_format(out) == "mcap"
    back = io.import_log(out)
    assert back.frame.equals(small_log.frame)
    assert back.meta["imported_from"] == small_log.meta["source"] and back.meta["format"] == "mcap"
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        msgs = list(reader.iter_messages())
        summary = reader.get_summary()
    assert {(s.name, s.encoding, c.topic, c.message_encoding) for s, c, _ in msgs} == {
        ("loganalytics.AgentFrame", "jsonschema", "/agents", "json")}
    assert len(msgs) == small_log.frame.select(pl.struct("log_id", "frame").n_unique()).item()
    schema = json.loads(msgs[0][0].data)
    for _, _, m in msgs:  # every message validates against the one schema; log_time is t in ns
        doc = json.loads(m.data)
        jsonschema.validate(doc, schema)
        assert m.log_time == round(doc["t"] * 1e9) and m.sequence == doc["frame"]
        assert len(doc["agents"]) == small_log.frame.filter(pl.col("frame") == doc["frame"]).height
    assert summary.statistics.metadata_count == 1


def test_write_table_generic(tmp_path):
    scored = pl.DataFrame({"log_id": ["a", "a", "b"], "frame": [1, 1, 2], "t": [0.0, 0.0, 0.1], "ego_id": [1, 2, 1],
                           "value_wc_hj": [0.5, float("nan"), None], "unsafe_wc_hj": [False, None, True]},
                          schema_overrides={"value_wc_hj": pl.Float32})
    out = mcap_io.write_table(scored, tmp_path / "s.mcap", "/scores", "loganalytics.ScoredPairs", meta={"k": 1})
    payloads, meta, schema = mcap_io.read_table(out, "/scores")
    docs = [json.loads(p) for p in payloads]
    assert meta == {"k": 1} and schema["title"] == "loganalytics.ScoredPairs"
    assert [d["frame"] for d in docs] == [1, 2] and [len(d["rows"]) for d in docs] == [2, 1]
    assert docs[0]["rows"][1]["value_wc_hj"] is None  # NaN -> null
    for d in docs:
        jsonschema.validate(d, schema)


def test_not_our_mcap_is_refused(tmp_path):
    other = mcap_io.write_table(pl.DataFrame({"log_id": ["a"], "frame": [0], "t": [0.0], "v": [1.0]}),
                                tmp_path / "o.mcap", "/other", "x.Other")
    with pytest.raises(InputError, match="no /agents messages"):
        io.import_log(other)
    data = (tmp_path / "o.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError):
        io.import_log(tmp_path / "cut.mcap")


# -- reading is checked against this module's own layout, and bounded ----------------------------
def _rewritten(src, dst, edit):
    """``src``'s /agents messages with each message's JSON passed through ``edit(doc) -> doc``."""
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as fh:
        messages = [(s, m) for s, _, m in make_reader(fh).iter_messages(topics=["/agents"])]
    with open(dst, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="", library="test")
        sid = writer.register_schema(messages[0][0].name, "jsonschema", messages[0][0].data)
        cid = writer.register_channel("/agents", "json", sid)
        for _, m in messages:
            writer.add_message(cid, log_time=m.log_time, publish_time=m.publish_time, sequence=m.sequence,
                               data=json.dumps(edit(json.loads(m.data))).encode())
        writer.finish()
    return dst


def _agents(edit_agent):
    return lambda doc: {**doc, "agents": [edit_agent(dict(a)) for a in doc["agents"]]}


@pytest.mark.parametrize("edit,match", [
    (_agents(lambda a: {**a, "extra": 1}), "agent fields"),
    (_agents(lambda a: {**a, "speed": "fast"}), "speed is String"),
    (_agents(lambda a: {**a, "agent_id": 1.5}), "agent_id is Float64"),
    (lambda doc: {**doc, "agents": [None, *doc["agents"]]}, "an agent is null"),
    (lambda doc: {**doc, "agents": None}, "agents"),
    (lambda doc: {k: v for k, v in doc.items() if k != "t"}, "fields"),
    (_agents(lambda a: {k: v for k, v in a.items() if k != "speed"}), "agent fields"),
])
def test_messages_are_checked_against_the_agent_frame_layout(small_log, tmp_path, edit, match):
    src = io.write_frame(small_log.frame, small_log.meta, tmp_path / "log.mcap")
    with pytest.raises(InputError, match=match):
        io.import_log(_rewritten(src, tmp_path / "edited.mcap", edit))


def test_a_lane_key_missing_from_some_agents_reads_as_an_unknown_lane(small_log, tmp_path):
    """The one documented leniency: a key that some agents lack reads as null (the layout is checked on
    the union of the keys), and lane is the only field the frame contract lets be null."""
    src = io.write_frame(small_log.frame, small_log.meta, tmp_path / "log.mcap")

    def drop_first_lane(doc):
        first, *rest = doc["agents"]
        return {**doc, "agents": [{k: v for k, v in first.items() if k != "lane"}, *rest]}

    log = io.import_log(_rewritten(src, tmp_path / "nolane.mcap", drop_first_lane))
    n_messages = small_log.frame.select(pl.struct("log_id", "frame").n_unique()).item()
    assert log.frame["lane"].null_count() == n_messages
    assert log.frame.drop("lane").equals(small_log.frame.drop("lane"))


def _hand_made(path, chunk_data: bytes, declared: int, compression: str = "zstd"):
    """magic, Header, one Chunk (``declared`` uncompressed bytes, no CRC), DataEnd, Footer, magic."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk, DataEnd, Footer, Header

    builder = RecordBuilder()
    for record in (Header(profile="", library="test"),
                   Chunk(message_start_time=0, message_end_time=0, uncompressed_size=declared, uncompressed_crc=0,
                         compression=compression, data=chunk_data),
                   DataEnd(data_section_crc=0), Footer(summary_start=0, summary_offset_start=0, summary_crc=0)):
        record.write(builder)
    magic = mcap_io.MCAP_MAGIC
    path.write_bytes(magic + builder.end() + magic)
    return path


def test_chunks_are_expanded_only_to_their_declared_size(tmp_path, monkeypatch):
    """A zstd frame declaring its own content size is not trusted (zstandard.decompress would allocate
    it); a chunk declaring more than MAX_RECORD_BYTES, or an unknown compression, is refused first."""
    import zstandard

    bomb = zstandard.ZstdCompressor().compress(b"\0" * (8 << 20))  # 8 MiB of records in ~300 bytes
    with pytest.raises(InputError, match="expands past its declared 1,000 bytes"):
        io.import_log(_hand_made(tmp_path / "lies.mcap", bomb, declared=1000))
    monkeypatch.setattr(mcap_io, "MAX_RECORD_BYTES", 1 << 20)
    with pytest.raises(InputError, match="declares 8,388,608 bytes expanded"):
        io.import_log(_hand_made(tmp_path / "big.mcap", bomb, declared=8 << 20))
    with pytest.raises(InputError, match="unknown compression"):
        io.import_log(_hand_made(tmp_path / "odd.mcap", b"", declared=0, compression="brotli"))


def test_records_are_refused_before_they_are_allocated(small_log, tmp_path):
    src = io.write_frame(small_log.frame, small_log.meta, tmp_path / "log.mcap")
    data = bytearray(src.read_bytes())
    at = len(mcap_io.MCAP_MAGIC)  # the Header record: opcode, then its 8-byte length
    data[at + 1:at + 9] = (1 << 40).to_bytes(8, "little")
    (tmp_path / "long.mcap").write_bytes(bytes(data))
    with pytest.raises(InputError, match="past the end of the file"):
        io.import_log(tmp_path / "long.mcap")
    data[at] = 0x00
    (tmp_path / "zero.mcap").write_bytes(bytes(data))
    with pytest.raises(InputError, match="unknown MCAP record type 0x00"):
        io.import_log(tmp_path / "zero.mcap")


def test_a_field_length_beyond_its_record_is_input_error(tmp_path):
    """Found by the default fuzz run: a chunk whose inner data length (8 bytes) overflowed an index
    made BytesIO.read raise OverflowError out of the reader."""
    import struct

    from mcap.data_stream import RecordBuilder
    from mcap.opcode import Opcode
    from mcap.records import DataEnd, Footer, Header

    body = struct.pack("<QQQI", 0, 0, 0, 0) + struct.pack("<I", 0) + struct.pack("<Q", 1 << 63)  # data_length 2^63
    builder = RecordBuilder()
    Header(profile="", library="test").write(builder)
    builder.start_record(Opcode.CHUNK)
    builder.write(body)
    builder.finish_record()
    for record in (DataEnd(data_section_crc=0), Footer(summary_start=0, summary_offset_start=0, summary_crc=0)):
        record.write(builder)
    path = tmp_path / "overflow.mcap"
    path.write_bytes(mcap_io.MCAP_MAGIC + builder.end() + mcap_io.MCAP_MAGIC)
    with pytest.raises(InputError, match="not a readable MCAP file"):
        io.import_log(path)


def test_schema_carries_units_and_files_without_them_still_read(small_log, tmp_path):
    """Every physical field of the /agents schema names its SI unit; an older file whose schema has
    none (as written before the units were added) imports to the same frame."""
    from loganalytics.io import frame as fr

    out = io.write_frame(small_log.frame, small_log.meta, tmp_path / "new.mcap")
    with open(out, "rb") as fh:
        schema = json.loads(next(make_reader(fh).iter_messages())[0].data)
    agent = schema["properties"]["agents"]["items"]["properties"]
    got = {c: p["unit"] for c, p in {**schema["properties"], **agent}.items() if "unit" in p}
    assert got == {"t": "s", "x": "m", "y": "m", "heading": "rad", "speed": "m/s", "accel": "m/s^2",
                   "steer": "tan(delta)", "length": "m", "width": "m"}
    assert agent["speed"]["description"] == "unit: m/s" and "unit" not in agent["agent_id"]
    assert small_log.meta["units"] == fr.FRAME_UNITS  # the importers record the same units
    old = mcap_io.write_table(fr.validate_frame(small_log.frame), tmp_path / "old.mcap", mcap_io.AGENTS_TOPIC,
                              mcap_io.AGENTS_SCHEMA, rows_key="agents", meta=small_log.meta,
                              nullable=sorted(fr.NULLABLE))
    with open(old, "rb") as fh:
        assert "unit" not in json.dumps(json.loads(next(make_reader(fh).iter_messages())[0].data))
    assert io.import_log(old).frame.equals(io.import_log(out).frame)
