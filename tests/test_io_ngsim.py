"""NGSIM readers on the real excerpts and on raw fixtures made from them."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from io_fixtures import FRAME_DTYPES, PEACH, TIDY, raw_subset, tidy_subset
from loganalytics import io
from loganalytics.io import ngsim_raw
from loganalytics.io._ngsim import FT


@pytest.fixture(scope="module")
def tidy_log():
    return io.import_log(TIDY)


def test_tidy_excerpt_frame_contract(tidy_log):
    f, meta = tidy_log.frame, tidy_log.meta
    assert dict(f.schema) == FRAME_DTYPES
    assert meta["format"] == "ngsim-tidy"
    assert f.select(pl.struct("log_id", "agent_id", "frame").is_unique().all()).item()
    assert f.equals(f.sort("log_id", "agent_id", "frame"))
    # README checks: 64 followers, speeds 2.41-21.91 m/s, lanes 1..3, frames 510..2590
    followers = pl.read_csv(TIDY)
    assert set(followers["vehicle_id"].unique()) <= set(f["agent_id"].unique())
    assert f["speed"].min() >= 2.41 - 1e-9 and f["speed"].max() <= 21.91 + 1e-9
    assert set(f["lane"].unique()) == {1, 2, 3}
    assert (f["frame"].min(), f["frame"].max()) == (510, 2590)
    assert f["t"].min() == 0.0 and math.isclose(f["t"].max(), 208.0)
    assert meta["smoothing"]["filter"] == "savitzky-golay" and meta["smoothing"]["window_samples"] == 15
    assert meta["units"]["x"] == "m" and meta["logs"][f["log_id"][0]]["site"] == "i-80"


def test_tidy_road_frame_and_centre(tidy_log):
    """y = -local_x and x = local_y moved back by length/2 along the heading (front -> centre)."""
    src = pl.read_csv(TIDY).rename({"vehicle_id": "agent_id", "frame_id": "frame"})
    j = tidy_log.frame.join(src, on=["agent_id", "frame"])
    assert j.height == src.height
    half = 0.5 * j["length"]
    np.testing.assert_allclose(j["x"], j["local_y"] - half * j["heading"].cos(), atol=1e-9)
    np.testing.assert_allclose(j["y"], -j["local_x"] - half * j["heading"].sin(), atol=1e-9)
    assert (j["y"] < 0).all()  # Local_X >= 0 from the left edge: the road lies to the right (y < 0)
    # straight car-following, no lane changes: headings and steering are small
    assert tidy_log.frame["heading"].abs().quantile(0.99) < 0.1 and tidy_log.frame["heading"].abs().max() < 0.4
    assert tidy_log.frame["steer"].abs().quantile(0.9) < 0.05


def test_tidy_leaders_option(tmp_path):
    small = tidy_subset(tmp_path)
    with_leaders = io.import_log(small)
    without = io.import_log(small, leaders=False)
    assert without.frame.height == pl.read_csv(small).height
    assert with_leaders.frame.height == without.frame.height + with_leaders.meta["leader_rows"] > without.frame.height
    assert with_leaders.meta["notes"] and "leader" in with_leaders.meta["notes"][0]


def test_dtg_excerpt_quirks():
    log = io.import_log(PEACH)
    f = log.frame
    assert log.meta["format"] == "ngsim-dtg" and log.meta["locations"] == ["peachtree"]
    assert f.height == 1000 and f.select(pl.struct("log_id", "agent_id").n_unique()).item() >= 77
    assert all(s["site"] == "peachtree" for s in log.meta["logs"].values())
    assert set(f["lane"].unique()) == {1, 2, 11}
    # row 1 of the file: vehicle 352, frame 3380, Local_Y 0 ft, v_length 15 ft, v_Vel 33.96 ft/s
    r = f.filter((pl.col("agent_id") == 352) & (pl.col("frame") == 3380)).row(0, named=True)
    assert math.isclose(r["length"], 15 * FT) and math.isclose(r["speed"], 33.96 * FT)
    # single-frame vehicles are kept, counted and reported once
    n_single = log.meta["warnings"]["single_frame_vehicles"]
    assert n_single > 0 and sum("single frame" in w for w in log.warnings) == 1


def test_dtg_locations_and_periods(tmp_path):
    """Two sites and two periods in one export become separate logs; ids may repeat across them."""
    lines = PEACH.read_bytes().splitlines(keepends=True)
    header, body = lines[0], lines[1:201]
    def relabel(line: bytes, loc: bytes, shift: int) -> bytes:
        parts = line.rstrip(b"\r\n").split(b",")
        # Global_Time (field 4, or 5 when Total_Frames "1,156" splits on the comma) -> epoch ms in 2005
        i = 4 if parts[2].startswith(b'"') else 3
        parts[i] = str(1113433200000 + shift + int(parts[i]) - 1163000000).encode()
        parts[-1] = loc
        return b",".join(parts) + b"\r\n"
    body2 = [relabel(ln, b"i-80", 0) for ln in body] + [relabel(ln, b"i-80", 3_600_000) for ln in body] + body
    path = tmp_path / "mixed.csv"
    path.write_bytes(header + b"".join(body2))
    log = io.import_log(path)
    assert sorted(log.meta["locations"]) == ["i-80", "peachtree"]
    logs = log.meta["logs"]
    i80 = sorted(k for k in logs if k.startswith("i-80"))
    peach = sorted(k for k in logs if k.startswith("peachtree"))
    assert peach == [f"peachtree_p{i + 1}" for i in range(len(peach))]  # Global_Time not epoch ms: numbered
    assert len(i80) == 2 * len(peach) and all(logs[k]["site"] == "i-80" for k in i80)
    # local PDT times HHMM-HHMM; the shifted copy is one hour later
    starts = [int(k.split("_")[1][:2]) for k in i80]
    assert starts[: len(peach)] == [16] * len(peach) and starts[len(peach):] == [17] * len(peach)
    assert log.frame.height == 600 and sum(v["rows"] for v in logs.values()) == 600


@pytest.mark.parametrize("aligned", [False, True])
def test_raw_roundtrip(tmp_path, aligned):
    """tidy -> frame -> raw 18 columns (feet, front centre) -> frame again (to the 0.01 ft of the text)."""
    small = tidy_subset(tmp_path, frames=80)
    first = io.import_log(small).frame
    raw = ngsim_raw.write_raw(ngsim_raw.frame_to_raw(first), tmp_path / "trajectories-0400-0415.txt", aligned=aligned)
    assert len(raw.read_text().splitlines()[0].split()) == 18
    back = io.import_log(raw, site="i-80")
    assert back.meta["format"] == "ngsim-raw"
    assert back.meta["parse_path"] == ("collapsed" if aligned else "fast")
    a, b = first.drop("log_id"), back.frame.drop("log_id")
    assert a.select("agent_id", "frame").equals(b.select("agent_id", "frame"))
    for col, tol in {"x": 2e-3, "y": 2e-3, "speed": 2e-3, "accel": 2e-3, "length": 2e-3, "heading": 1e-3,
                     "steer": 1e-3}.items():
        assert (a[col] - b[col]).abs().max() < tol, col
    assert back.meta["logs"]["trajectories-0400-0415"]["lanes"]["7"] == "on-ramp at Powell Street"


def test_raw_units_and_sign(tmp_path):
    """One hand-written raw line: feet -> metres, Local_X sign flip, front -> centre."""
    rows = "\n".join(f"7 {100 + k} 3 {1113433200000 + 100 * k} 12.0 {50.0 + 4.0 * k} 1 2 16.0 6.0 2 40.0 1.0 2 0 0 0 0"
                     for k in range(3))
    p = tmp_path / "one.txt"
    p.write_text(rows + "\n")
    f = io.read_log(p)
    assert f["heading"].abs().max() < 1e-9  # straight along the road
    np.testing.assert_allclose(f["x"], (np.array([50.0, 54.0, 58.0]) - 8.0) * FT)
    np.testing.assert_allclose(f["y"], -12.0 * FT)
    np.testing.assert_allclose(f["speed"], 40.0 * FT)
    np.testing.assert_allclose(f["t"], [0.0, 0.1, 0.2])


def test_detection_is_by_content(tmp_path):
    small = tidy_subset(tmp_path)
    raw = raw_subset(tmp_path)
    for src, fmt in ((small, "ngsim-tidy"), (raw, "ngsim-raw"), (PEACH, "ngsim-dtg")):
        disguised = tmp_path / f"log_{fmt}.dat"  # a name that says nothing
        disguised.write_bytes(src.read_bytes())
        assert io.detect_format(disguised) == fmt
    frame = tmp_path / "frame.bin"
    io.write_frame(io.read_log(small), {}, tmp_path / "frame.parquet")
    frame.write_bytes((tmp_path / "frame.parquet").read_bytes())
    assert io.detect_format(frame) == "frame"


def test_registry_accepts_readers_at_import(tmp_path):
    calls = []

    def sniff(path, head):
        return head.startswith(b"#toy-log")

    def read(path, **opts):
        calls.append(opts)
        return io.import_log(tidy_subset(tmp_path), "ngsim-tidy")

    reader = io.Reader("toy-test-format", sniff, read, "test only")
    try:
        io.register_reader(reader)
        io.register_reader(reader)  # same object again: no-op
        with pytest.raises(ValueError):
            io.register_reader(io.Reader("toy-test-format", sniff, read))
        p = tmp_path / "x.toy"
        p.write_text("#toy-log\n")
        assert "toy-test-format" in io.FORMATS and io.detect_format(p) == "toy-test-format"
        assert io.import_log(p, extra=1).meta["format"] == "toy-test-format" and calls == [{"extra": 1}]
    finally:
        io.FORMATS._readers.pop("toy-test-format", None)
