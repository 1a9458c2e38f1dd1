"""MCAP export/import of frames and the generic table writer."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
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
    for s, c, m in msgs:  # every message validates against the one schema; log_time is t in ns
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
