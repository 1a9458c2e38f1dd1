"""``loganalytics learn hocbf`` on pair logs in the agent-state frame format; the demo convention."""

import numpy as np
import polars as pl
import pytest

from loganalytics import hocbf, io
from loganalytics.cli import main
from loganalytics.learn import demos


def pair_frame(n=60, seed=0, logs=("a", "b")):
    """Two cars on a straight road: agent 1 behind, agent 2 ahead and drifting across."""
    rng = np.random.default_rng(seed)
    rows = []
    for log in logs:
        t = np.arange(n) * 0.1
        for agent, (x0, y0, v) in {1: (0.0, 0.0, 20.0), 2: (12.0, 3.0, 14.0)}.items():
            rows.append(pl.DataFrame({
                "log_id": log, "agent_id": agent, "frame": np.arange(n), "t": t,
                "x": x0 + v * t, "y": y0 - (0.02 * t if agent == 2 else 0.0) + 0 * t,
                "heading": np.full(n, -0.002 if agent == 2 else 0.0), "speed": np.full(n, v),
                "accel": rng.normal(0, 0.5, n), "steer": rng.normal(0, 0.005, n),
                "lane": pl.Series([None] * n, dtype=pl.Int64), "length": 4.5, "width": 1.8,
            }))
    return pl.concat(rows, how="vertical_relaxed").with_columns(pl.col("agent_id", "frame").cast(pl.Int64))


@pytest.fixture
def demo_file(tmp_path):
    return io.write_frame(pair_frame(), {"source": "test"}, tmp_path / "pairs.parquet")


def test_pair_demonstrations_follow_the_convention():
    frame = pair_frame(n=10, logs=("a",))
    d = demos.pair_demonstrations(frame, ego=1, window=None)
    ego, oth = frame.filter(pl.col("agent_id") == 1), frame.filter(pl.col("agent_id") == 2)
    np.testing.assert_allclose(d.states[:, 0], (oth["x"] - ego["x"]).to_numpy(), rtol=1e-6)
    np.testing.assert_allclose(d.states[:, 1], (oth["y"] - ego["y"]).to_numpy(), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d.states[:, 2:],
                               np.stack([ego["heading"], ego["speed"], oth["heading"], oth["speed"]], 1), rtol=1e-6)
    np.testing.assert_allclose(d.u_a, np.stack([ego["steer"], ego["accel"]], 1), rtol=1e-6)
    np.testing.assert_allclose(d.u_b, np.stack([oth["steer"], oth["accel"]], 1), rtol=1e-6)
    swapped = demos.pair_demonstrations(frame, ego=2, window=None)
    np.testing.assert_allclose(swapped.states[:, 0], -d.states[:, 0], rtol=1e-6)
    box = demos.pair_demonstrations(frame, ego=1, contender="box", window=None)
    assert box.u_b[0] == "box" and box.u_b[1].shape == (2,)
    near = demos.pair_demonstrations(pair_frame(n=60, logs=("a",)), ego=1, window=(20.0, 8.0))
    assert near.counts["outside_window"] > 0 and near.counts["samples"] + near.counts["outside_window"] == 60


def test_cli_learns_and_writes_a_loadable_params_file(demo_file, tmp_path):
    out = tmp_path / "params.json"
    rc = main(["learn", "hocbf", str(demo_file), "--family", "linear", "--steps", "100", "--seed", "3",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    p = hocbf.load_params(out)
    assert p["family"] == "linear" and p["training"]["seed"] == 3 and p["training"]["contender"] == "given"
    assert p["demo_counts"]["logs"] == 2 and p["fit_metrics"]["n"] == p["training"]["n_positive"]


def test_cli_interval_mode_reads_predictions(demo_file, tmp_path):
    frame = pair_frame()
    pred = frame.filter(pl.col("agent_id") == 2, pl.col("frame") >= 5).select(
        "log_id", "agent_id", "frame", mean_steer=pl.col("steer"), std_steer=pl.lit(0.001),
        mean_accel=pl.col("accel"), std_accel=pl.lit(0.2))
    pred_path = tmp_path / "pred.parquet"
    pred.write_parquet(pred_path)
    out = tmp_path / "p.json"
    rc = main(["learn", "hocbf", str(demo_file), "--family", "power", "--contender", "interval", "--predictions",
               str(pred_path), "--steps", "100", "--out", str(out), "--no-progress"])
    assert rc == 0
    p = hocbf.load_params(out)
    assert p["training"]["contender"] == "interval" and p["demo_counts"]["without_prediction"] >= 10


@pytest.mark.parametrize("args,match", [
    (["--family", "quartic"], "--family"),
    (["--family", "linear", "--contender", "interval"], "--predictions"),
    (["--family", "linear", "--contender", "psychic"], "--contender"),
    (["--family", "linear", "--ego", "7"], "no agent 7"),
    (["--family", "linear", "--window", "0.1,0.1"], "no demonstration samples"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(demo_file, tmp_path, capsys, args, match):
    out = tmp_path / "never.json"
    rc = main(["learn", "hocbf", str(demo_file), *args, "--steps", "10", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error:") and match in err[0]
    assert not out.exists()


def test_cli_needs_other_when_a_log_has_several_contenders(tmp_path, capsys):
    f = pair_frame(n=20, logs=("a",))
    third = f.filter(pl.col("agent_id") == 2).with_columns(agent_id=pl.lit(3, pl.Int64), y=pl.col("y") - 6.0)
    path = io.write_frame(pl.concat([f, third]), {}, tmp_path / "three.parquet")
    out = tmp_path / "p.json"
    assert main(["learn", "hocbf", str(path), "--family", "linear", "--out", str(out), "--steps", "5",
                 "--no-progress"]) == 2
    assert "--other" in capsys.readouterr().err
    d = demos.pair_demonstrations(io.read_log(path), ego=1, other=3, window=None)
    assert d.counts["samples"] == 20 and np.allclose(d.states[:, 1], f.filter(pl.col("agent_id") == 2)["y"] - 6.0)
