"""CVAE: window shapes, a loss that drops, checkpoints that refuse tampering, intervals inside the bounds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from loganalytics.errors import InputError
from loganalytics.io import traffic_weaving as tw
from loganalytics.learn import cvae
from loganalytics.spec import ConceptSpec

JLD_DIR = Path(__file__).resolve().parents[1] / "examples" / "data" / "traffic_weaving" / "HITL_samples"
CFG = cvae.CVAEConfig()


@pytest.fixture(scope="module")
def frame():
    return tw.read_traffic_weaving(JLD_DIR)[0]


@pytest.fixture(scope="module")
def trained(frame, tmp_path_factory):
    """A tiny run of ``loganalytics learn cvae`` on the five JLD trials (4 train, 1 held out)."""
    from loganalytics.cli import main

    out = tmp_path_factory.mktemp("cvae") / "model"
    code = main(["learn", "cvae", str(JLD_DIR), "--out", str(out), "--steps", "150", "--lr", "0.01",
                 "--batch-size", "128",
                 "--kl-warmup", "20", "--samples", "8", "--no-progress"])
    assert code == 0
    return cvae.build_windows(frame, CFG), cvae.load(out)


def test_window_shapes_and_roles(frame):
    w = cvae.build_windows(frame, CFG)
    T = frame.filter(frame["agent_id"] == 1).group_by("log_id").len()["len"].to_numpy()
    assert len(w) == 2 * int((T - CFG.history - CFG.horizon + 1).sum())  # each trial twice (both roles)
    assert w.hist.shape[1:] == (CFG.history, len(cvae.FEATURE_NAMES)) and w.fut.shape[1:] == (CFG.horizon, 2)
    assert set(w.agent_id.tolist()) == {1, 2} and w.frame.min() == CFG.history
    # the first future control is the contender's control at the window's frame; history ends one frame before
    row = frame.filter((frame["log_id"] == w.log_id[0]) & (frame["agent_id"] == w.agent_id[0]))
    t = int(w.frame[0])
    assert w.fut[0, 0, 0] == pytest.approx(row["steer"][t], rel=1e-6, abs=1e-9)
    assert w.fut[0, 0, 1] == pytest.approx(row["accel"][t], rel=1e-6)
    assert w.hist[0, -1, 3] == pytest.approx(row["accel"][t - 1], rel=1e-6)
    p = cvae.build_windows(frame, CFG, future=False)
    assert len(p) == 2 * int((T - CFG.history).sum()) and p.skipped["no_history"] == 2 * CFG.history * len(T)


def test_loss_drops_and_shapes(trained):
    windows, model = trained
    t = model.meta["training"]
    assert t["steps"] == 150 and t["loss_first_last"][1] < 0.7 * t["loss_first_last"][0]
    assert t["final"]["loss_last_100_steps"] < 0.7 * t["loss_first_last"][0]
    split = model.meta["split"]
    assert len(split["test"]) == 1 and len(split["train"]) == 4 and model.meta["held_out"]["n"] > 0
    mean, std, draws = cvae.predict_first(model.params, CFG, model.normalizer, windows.hist[:7], samples=8,
                                          return_draws=True)
    assert mean.shape == std.shape == (7, 2) and draws.shape == (8, 7, 2) and (std > 0).all()


def test_interval_is_clipped_to_contender_bounds():
    spec = ConceptSpec()
    lo, hi = cvae.interval(np.array([[0.0, 3.9], [0.04, -5.0]]), np.array([[0.001, 1.0], [0.1, 1.0]]), spec)
    assert np.allclose(lo, [[-0.003, 0.9], [-0.05, -6.0]]) and np.allclose(hi, [[0.003, 4.0], [0.05, -2.0]])
    m = cvae.interval_metrics(lo, hi, np.array([[0.0, 5.0], [0.0, -3.0]]), spec)
    assert m["coverage_steer"] == 1.0 and m["coverage_accel"] == 0.5 and m["coverage_in_bounds_accel"] == 1.0
    assert m["width_fraction_steer"] == pytest.approx((0.006 / 0.1 + 1.0) / 2)


def test_checkpoint_round_trip_and_refusals(trained, tmp_path):
    windows, model = trained
    res = cvae.TrainResult(model.params, model.normalizer, np.zeros(0), {})
    out = cvae.save(tmp_path / "m", res.params, CFG, res.normalizer, seed=0, split={"train": [], "test": []})
    model = cvae.load(out)
    a = cvae.predict_first(res.params, CFG, res.normalizer, windows.hist[:5], samples=8, seed=3)
    b = model.predict_windows(windows.select(np.arange(5)), samples=8, seed=3)
    np.testing.assert_array_equal(a[0], b[0])
    meta_path, blob_path = out / cvae.META_FILE, out / cvae.PARAMS_FILE

    blob = bytearray(blob_path.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    blob_path.write_bytes(bytes(blob))
    with pytest.raises(InputError, match="checksum"):
        cvae.load(out)

    out = cvae.save(tmp_path / "m", res.params, CFG, res.normalizer)
    meta = json.loads(meta_path.read_text())
    for key, value, match in (("format_version", 99, "version"), ("format", "other", "not a CVAE"),
                              ("config", dict(meta["config"], hidden=16), "checksum")):
        meta_path.write_text(json.dumps(dict(meta, **{key: value})))
        with pytest.raises(InputError, match=match):
            cvae.load(out)
    edited = dict(meta, config=dict(meta["config"], hidden=16))  # consistently re-stamped, but not the params' shape
    edited["checksum"] = cvae._meta_checksum(edited)
    meta_path.write_text(json.dumps(edited))
    with pytest.raises(InputError, match="do not fit"):
        cvae.load(out)
    (out / cvae.PARAMS_FILE).unlink()
    with pytest.raises(InputError, match="no such file"):
        cvae.load(out)


def test_split_is_seeded_and_by_trial():
    names = [f"t{i}" for i in range(10)] * 3
    a, b = cvae.split_logs(names, 0.2, 7), cvae.split_logs(names, 0.2, 7)
    assert a == b and len(a[1]) == 2 and not set(a[0]) & set(a[1])
    assert cvae.split_logs(names, 0.2, 8) != a


def test_short_log_is_refused(frame):
    import polars as pl

    short = frame.filter(pl.col("frame") < CFG.history)
    with pytest.raises(InputError, match="fewer than"):
        cvae.build_windows(short, CFG, source="short.csv")
