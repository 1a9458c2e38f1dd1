"""loganalytics.io.plausibility: the bounds are where the docs say, on every reader, and real data passes."""

from __future__ import annotations

import math
import warnings

import numpy as np
import polars as pl
import pytest

from io_fixtures import PEACH, ROOT, TIDY
from loganalytics import io
from loganalytics.errors import InputError
from loganalytics.io import plausibility as pb
from loganalytics.io.frame import MAX_ACCEL, validate_frame


def _track(n: int = 20, v: float = 10.0, dt: float = 0.1, **columns) -> pl.DataFrame:
    """One vehicle at constant speed along +x; ``columns`` override whole columns (arrays)."""
    k = np.arange(n)
    base = {"log_id": "L", "agent_id": 7, "frame": k, "t": k * dt, "x": v * dt * k, "y": np.zeros(n),
            "heading": np.zeros(n), "speed": np.full(n, v), "accel": np.zeros(n), "steer": np.zeros(n),
            "lane": np.full(n, 2), "length": np.full(n, 4.5), "width": np.full(n, 1.8)}
    return validate_frame(pl.DataFrame({**base, **columns}))


def _shifted(at: int, by: float, n: int = 20) -> np.ndarray:
    x = 10.0 * 0.1 * np.arange(n)
    x[at:] += by  # one step (at-1 -> at) is off by ``by``; the rest of the track follows
    return x


def test_a_constant_speed_track_passes():
    assert pb.check(_track(), {"L": "i-80"}).counts == dict.fromkeys(pb.KINDS, 0)


BOUND = pb.STEP_TOLERANCE + MAX_ACCEL * 0.1**2 / 4  # m, for a 0.1 s step without a turn


def test_step_bound_is_the_documented_one():
    """|d - v dt| > STEP_TOLERANCE + MAX_ACCEL dt^2 / 4 (+ turning, 0 here) is flagged, below is not."""
    inside = pb.check(_track(x=_shifted(10, BOUND - 0.01)))
    outside = pb.check(_track(x=_shifted(10, BOUND + 0.01)))
    assert inside.counts["implausible_steps"] == 0
    assert outside.counts["implausible_steps"] == 1
    assert outside.examples["implausible_steps"][0] == {
        "log_id": "L", "agent_id": 7, "from_frame": 9, "frame": 10, "step": pytest.approx(1.0 + BOUND + 0.01),
        "dt": pytest.approx(0.1), "mean_speed": 10.0}


def test_a_track_that_stands_still_at_speed_is_flagged():
    """Too short a step counts as much as too long: d = 0 while the speed says v dt."""
    for v, flagged in ((BOUND / 0.1 - 0.1, 0), (BOUND / 0.1 + 0.1, 19)):
        assert pb.check(_track(v=v, x=np.zeros(20))).counts["implausible_steps"] == flagged


def test_the_allowances_grow_with_the_interval_and_the_turn():
    # a gap of 11 frames (1.1 s): the acceleration allowance is MAX_ACCEL * 1.1**2 / 4 = 9.1 m
    k = np.r_[np.arange(10), np.arange(20, 30)]
    allowed = pb.STEP_TOLERANCE + MAX_ACCEL * 1.1**2 / 4
    for extra, flagged in ((allowed - 0.1, 0), (allowed + 0.1, 1)):
        gap = _track(frame=k, t=k * 0.1, x=k * 1.0 + np.where(k >= 20, extra, 0.0))
        assert pb.check(gap).counts["implausible_steps"] == flagged
    # the heading flips by pi and the centre jumps by one length (a reference point at the front
    # stays put): within length * |sin(dtheta / 2)|, so not flagged
    heading = np.where(np.arange(20) >= 10, math.pi, 0.0)
    flip = _track(x=_shifted(10, -6.0), heading=heading)  # d = 5 m where 1 m is expected
    assert pb.check(flip).counts["implausible_steps"] == 0
    assert pb.check(_track(x=_shifted(10, -6.0))).counts["implausible_steps"] == 1


def test_dimension_and_lane_checks():
    length = np.full(20, 4.5)
    length[12:] *= 1 + pb.DIMENSION_TOLERANCE - 0.01
    assert pb.check(_track(length=length)).counts["dimension_changes"] == 0
    length[15:] = 4.5 * (1 + pb.DIMENSION_TOLERANCE + 0.01)
    found = pb.check(_track(length=length))
    assert found.counts["dimension_changes"] == 1 and found.examples["dimension_changes"][0]["frame"] == 15

    lanes = np.full(20, 2)
    lanes[[3, 4]] = 8  # I-80 has lanes 1-7 and 9 (shoulder); US-101 has 8 (Cahuenga off-ramp)
    lanes[5] = 9
    assert pb.check(_track(lane=lanes), {"L": "i-80"}).counts["unknown_lanes"] == 2
    assert pb.check(_track(lane=lanes), {"L": "us-101"}).counts["unknown_lanes"] == 1
    for site in ("peachtree", None, "traffic-weaving (VTD simulator)"):  # layouts not held: unchecked
        assert pb.check(_track(lane=np.full(20, 99)), {"L": site}).counts["unknown_lanes"] == 0


def test_errors_name_vehicle_and_frame():
    x = 10.0 * 0.1 * np.arange(20)
    x[4] = pb.MAX_COORDINATE * 1.0001
    with pytest.raises(InputError, match=r"vehicle 7 of log 'L' at frame 4: .*not a road coordinate"):
        pb.check(_track(x=x))
    t = np.arange(20) * 0.1
    t[6] = t[5]
    with pytest.raises(InputError, match=r"vehicle 7 of log 'L': t goes from 0.5 s at frame 5 to 0.5 s at frame 6"):
        pb.check(_track(t=t))


def test_every_reader_is_checked_including_registered_ones_and_direct_traffic_weaving(tmp_path):
    jump = _track(x=_shifted(10, 1000.0))
    io.register_reader(io.Reader("test-jumps", lambda p, h: h.startswith(b"JUMPS"), lambda p, **o: io.ImportedLog(
        frame=jump, meta={"source": str(p)})), replace=True)
    try:
        marker = tmp_path / "x.jumps"
        marker.write_bytes(b"JUMPS\n")
        log = io.import_log(marker)
    finally:
        io.FORMATS._readers.pop("test-jumps")
    assert log.meta["warnings"]["implausible_steps"] == 1 and "vehicle 7 frame 9->10: 1001 m" in log.warnings[0]

    from loganalytics.io import traffic_weaving as tw

    lines = (ROOT / "examples" / "data" / "traffic_weaving" / "hitl_samples.csv").read_text().splitlines()[:30]
    cells = lines[10].split(",")
    cells[3] = str(float(cells[3]) + 500.0)  # x1 jumps 500 m for one step
    lines[10] = ",".join(cells)
    path = tmp_path / "tw.csv"
    path.write_text("\n".join(lines) + "\n")
    _, meta = tw.read_traffic_weaving(path)  # learn.highway reads this way, not through import_log
    assert meta["warnings"]["implausible_steps"] == 2


def test_reimporting_a_written_frame_gives_the_same_counts(tmp_path):
    log = io.import_log(PEACH)
    for suffix in (".parquet", ".mcap"):
        back = io.import_log(io.write_frame(log.frame, log.meta, tmp_path / f"f{suffix}"))
        assert {k: back.meta["warnings"][k] for k in pb.KINDS} == {k: log.meta["warnings"][k] for k in pb.KINDS}


@pytest.mark.parametrize("path", [TIDY, PEACH, ROOT / "examples" / "data" / "traffic_weaving" / "hitl_samples.csv",
                                  ROOT / "examples" / "data" / "traffic_weaving" / "hitl_samples.npz",
                                  ROOT / "examples" / "data" / "traffic_weaving" / "HITL_samples"],
                         ids=lambda p: p.name)
def test_the_shipped_real_data_raises_no_plausibility_warning(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = io.import_log(path)
    assert {k: log.meta["warnings"][k] for k in pb.KINDS} == dict.fromkeys(pb.KINDS, 0), log.warnings
