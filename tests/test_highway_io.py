"""Traffic-weaving importer: layouts agree, closed-form controls are exact, bad input is one error line."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import polars as pl
import pytest

from loganalytics import io
from loganalytics.errors import InputError
from loganalytics.io import traffic_weaving as tw
from loganalytics.io.frame import FRAME_COLUMNS, validate_frame

DATA = Path(__file__).resolve().parents[1] / "examples" / "data" / "traffic_weaving"
CSV, NPZ, JLD_DIR = DATA / "hitl_samples.csv", DATA / "hitl_samples.npz", DATA / "HITL_samples"


@pytest.fixture(scope="module")
def frames():
    return {layout: tw.read_traffic_weaving(path)[0] for layout, path in (("csv", CSV), ("npz", NPZ), ("jld", JLD_DIR))}


def test_layouts_agree(frames):
    csv, npz, jld = frames["csv"], frames["npz"], frames["jld"]
    assert csv["log_id"].n_unique() == npz["log_id"].n_unique() == 72
    assert csv.select("log_id", "agent_id", "frame").equals(npz.select("log_id", "agent_id", "frame"))
    # CSV holds the float32 values printed with 6 significant digits
    for col, tol in (("x", 1e-3), ("y", 1e-5), ("speed", 1e-4), ("heading", 1e-5), ("accel", 1e-3), ("steer", 1e-5)):
        np.testing.assert_allclose(csv[col].to_numpy(), npz[col].to_numpy(), atol=tol, rtol=1e-5, err_msg=col)
    # the JLD files are byte copies of the same trials: exact agreement with the NPZ rows
    sub = npz.filter(pl.col("log_id").is_in(jld["log_id"].unique().to_list()))
    assert jld["log_id"].n_unique() == 5
    assert sub.equals(jld)


def test_registry_detects_each_layout():
    for path, name in ((CSV, "traffic-weaving-csv"), (NPZ, "traffic-weaving-npz"),
                       (JLD_DIR / "fight_cut_behind.jld", "traffic-weaving-jld")):
        log = io.import_log(path)
        assert log.meta["format"] == name
        assert log.frame.columns == list(FRAME_COLUMNS)
        validate_frame(log.frame, path)


def test_frame_conventions(frames):
    f = frames["npz"]
    assert (f["speed"] > 15).all() and f["heading"].abs().max() < 0.5  # travel along +x
    start = f.filter(pl.col("frame") == 0)
    assert set(start["lane"].to_list()) <= {1, 2}
    # centre = reference point + 1.3655 m along the heading
    raw = np.load(NPZ, allow_pickle=False)
    first = f.filter((pl.col("log_id") == str(raw["trial_names"][0])) & (pl.col("agent_id") == 1)).row(0, named=True)
    x0 = float(raw["car1"][0, 0, 0])
    assert first["x"] == pytest.approx(x0 + tw.REF_TO_CENTRE * np.cos(first["heading"]), abs=1e-9)
    assert first["length"] == tw.CAR_LENGTH and first["width"] == tw.CAR_WIDTH
    assert tw.lane_of([-1.83, -6.09, -4.0, -0.5, -9.0]).tolist() == [1, 2, 2, 0, 0]


def test_constant_turn_controls_are_exact():
    L, R, v, a = 2.7, 80.0, 25.0, 0.0
    t = np.linspace(0, 3, 31)
    w = v / R
    # a left turn from heading 0: x = R sin(wt), y = R (1 - cos(wt))
    xd, yd = v * np.cos(w * t), v * np.sin(w * t)
    xdd, ydd = -v * w * np.sin(w * t), v * w * np.cos(w * t)
    ctl = tw.infer_controls(xd, yd, xdd, ydd, L)
    np.testing.assert_allclose(ctl["heading"], w * t, atol=1e-12)
    np.testing.assert_allclose(ctl["speed"], v, atol=1e-12)
    np.testing.assert_allclose(ctl["accel"], a, atol=1e-12)
    np.testing.assert_allclose(ctl["yaw_rate"], w, atol=1e-12)
    np.testing.assert_allclose(ctl["steer"], L / R, atol=1e-12)  # tan(delta) = L / R
    # straight line with constant deceleration along heading 0.3
    h, acc = 0.3, -2.0
    c = tw.infer_controls(20 * np.cos(h), 20 * np.sin(h), acc * np.cos(h), acc * np.sin(h), L)
    assert float(c["accel"]) == pytest.approx(acc) and abs(float(c["steer"])) < 1e-15


def test_low_speed_rows_are_filled_and_counted():
    states = np.zeros((4, 6))
    states[:, 2] = [10.0, 0.1, 0.0, 10.0]  # xd
    states[:, 3] = [1.0, 0.0, 0.0, 1.0]
    states[:, 0] = np.cumsum(states[:, 2]) * 0.1
    trial = tw.Trial("slow", states, states.copy(), Path("mem"))
    frame, counts = tw.trials_to_frame([trial], 2.7)
    assert counts["low_speed_rows"] == 4  # two rows per car
    assert frame["heading"].is_finite().all() and frame["steer"].is_finite().all()
    assert frame.filter(pl.col("frame") == 1)["heading"][0] == pytest.approx(np.arctan2(1.0, 10.0))


# --------------------------------------------------------------------------- bad input via the CLI contract


def _run(capsys, *argv):
    from loganalytics.cli import main

    code = main(list(argv))
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def _write_jld(path: Path, **datasets):
    with h5py.File(path, "w", userblock_size=512) as h5:
        for name, data in datasets.items():
            h5[name] = data
    with open(path, "r+b") as fh:
        fh.write(b"Julia data file (HDF5), version 0.1.1")
    return path


def _good(T=20):
    t = np.arange(T) * 0.1
    s = np.zeros((6, T, 1), np.float32)
    s[0, :, 0], s[1, :, 0], s[2, :, 0] = -140 + 28 * t, -1.83, 28.0
    return s


@pytest.mark.parametrize("case", ["no_car2", "shape", "nan", "short"])
def test_bad_jld_is_one_error_line(tmp_path, capsys, case):
    good = _good()
    if case == "no_car2":
        path = _write_jld(tmp_path / "bad.jld", car1=good)
        want = "car2"
    elif case == "shape":
        path = _write_jld(tmp_path / "bad.jld", car1=good[:5], car2=good[:5])
        want = "shape"
    elif case == "nan":
        bad = good.copy()
        bad[3, 7, 0] = np.nan
        path = _write_jld(tmp_path / "bad.jld", car1=good, car2=bad)
        want = "not finite at step 7"
    else:
        path = _write_jld(tmp_path / "bad.jld", car1=good[:, :6], car2=good[:, :6])
        want = "fewer than"
    out = tmp_path / "pred.parquet"
    code, err = _run(capsys, "predict", str(path), "--out", str(out))
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("error: ") and "bad.jld" in err[0] and want in err[0], err[0]
    assert not out.exists()


def test_bad_csv_names_line_and_column(tmp_path, capsys):
    lines = CSV.read_text().splitlines()[:30]
    cells = lines[12].split(",")
    cells[5] = "nan"
    lines[12] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    code, err = _run(capsys, "predict", str(path), "--out", str(tmp_path / "p.parquet"))
    assert code == 2 and len(err) == 1
    assert "bad.csv:13:6:" in err[0] and "xd1" in err[0], err[0]  # field 6 = xd1


def test_bad_npz_without_lengths(tmp_path, capsys):
    path = tmp_path / "bad.npz"
    np.savez(path, car1=np.zeros((1, 5, 6)), car2=np.zeros((1, 5, 6)))
    with pytest.raises(InputError, match="traj_lengths"):
        tw.read_traffic_weaving(path)
