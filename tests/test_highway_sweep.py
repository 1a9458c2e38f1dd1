"""The highway HOCBF sweep: grid, selection rule, admitted fraction, and a two-point run end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from loganalytics import hocbf
from loganalytics.io import traffic_weaving as tw
from loganalytics.learn import cvae, highway, sweep

JLD_DIR = Path(__file__).resolve().parents[1] / "examples" / "data" / "traffic_weaving" / "HITL_samples"


def test_table1_grid_has_48_configs_with_b4_equal_b2():
    grid = sweep.table1_grid()
    assert len(grid) == 48 and {c["family"] for c in grid} == {"linear", "lc"}
    assert all(c["betas"][0] == 1.0 and c["betas"][3] == c["betas"][1] and c["lr"] == 1e-3 for c in grid)
    assert {c["betas"][4] for c in grid} == {0.1, 0.001} and {c["betas"][2] for c in grid} == {0.0, 0.1, 1.0}


def test_selection_rule_prefers_tight_over_steep():
    table = pl.DataFrame({"test_sat": [1.0, 0.95, 0.6], "admitted": [0.93, 0.70, 0.20]}).with_columns(
        (pl.col("test_sat") - pl.col("admitted")).alias("J"))
    assert sweep.select(table, 0.9) == (1, True)  # the tight, well-satisfied candidate; the third is not eligible
    assert sweep.select(table, 0.99) == (0, True)
    assert sweep.select(table.slice(1), 0.99) == (1, False)  # none eligible: largest J overall, flagged


def test_admitted_fraction_grows_with_steepness():
    samples = sweep.region_samples(4000, seed=1)
    fr = [sweep.admitted_fraction({"family": "linear", "alpha1": [p], "alpha2": [p]}, samples)
          for p in (0.3, 3.0, 300.0)]
    assert fr[0] < fr[1] < fr[2]
    inside_ellipse = np.mean((samples[:, 0] / 5.4) ** 2 + (samples[:, 1] / 2.4) ** 2 < 1)
    assert 1 - inside_ellipse - 0.01 < fr[2] < 1 - inside_ellipse + 0.01  # steep: about everything outside the ellipse


@pytest.fixture(scope="module")
def pair_data():
    frame, _ = tw.read_traffic_weaving(JLD_DIR)
    model = cvae.load(highway.default_model_dir())  # the shipped model
    pred, counts = highway.predict_frame(model, frame, samples=8)
    assert counts["no_history"] == 2 * 10 * 5 and pred.height == counts["predicted"]
    data = highway.pair_dataset(frame, pred)
    assert len(data) == frame.height // 2
    return data.select(np.isfinite(data.lo).all(1))


def test_pair_dataset_states(pair_data):
    d = pair_data
    assert d.states.shape[1] == 6 and (d.lo <= d.hi).all()
    assert np.all(np.abs(d.states[:, 2]) < 0.5) and np.all(d.states[:, 3] > 15)  # ego heading, speed
    box = d.contender("box")
    assert box[0] == "box" and np.allclose(box[1], [-0.05, -6.0])
    assert d.contender("gt") is d.u_b


def test_two_point_sweep(pair_data):
    test = np.isin(pair_data.log_id, ["fight_cut_behind"])
    train, held = pair_data.select(~test), pair_data.select(test)
    grid = sweep.table1_grid(b2=(0.0, 0.001), b3=(1.0,), b5=(0.001,), families=("linear",))
    out = sweep.run_sweep(train, held, grid, steps=60, region_n=2000, progress=False, chunk=30)
    t = out.table
    assert t.height == 3 and t["candidate"].to_list()[-1] == "steep-reference"
    assert t["selected"].sum() == 1 and t.row(out.selected, named=True)["selected"]
    assert [p["training"]["steps"] for p in out.params[:2]] == [60, 60]
    for col in ("test_sat", "admitted", "test_median_slack"):
        assert t[col].is_finite().all()
    steep = t.filter(pl.col("candidate") == "steep-reference").row(0, named=True)
    assert steep["test_sat"] >= max(t["test_sat"].to_list()[:2])  # steep satisfies everything ...
    assert steep["admitted"] > max(t["admitted"].to_list()[:2])  # ... because it admits almost everything
    hocbf.validate_params(out.params[out.selected])


@pytest.mark.slow
def test_two_point_sweep_cli(tmp_path, capsys):
    """``loganalytics learn sweep`` on a two-point grid: table, selection, outputs, steep reference loses."""
    from loganalytics.cli import main

    out = tmp_path / "sweep"
    npz = JLD_DIR.parent / "hitl_samples.npz"  # all 72 trials: the shipped CVAE's split holds 14 of them out
    code = main(["learn", "sweep", str(npz), "--out", str(out), "--steps", "200", "--lr", "0.05", "--b2", "0,0.001",
                 "--b3", "1",
                 "--b5", "0.001", "--families", "linear", "--region-samples", "2000", "--no-compare", "--no-progress"])
    assert code == 0
    assert "selected linear-" in capsys.readouterr().out
    t = pl.read_csv(out / "results.csv")
    assert t.height == 3 and t["candidate"].to_list()[-1] == "steep-reference"
    assert t["selected"].sum() == 1
    for col in ("test_sat", "admitted", "test_median_slack"):
        assert t[col].is_finite().all()
    steep = t.filter(pl.col("candidate") == "steep-reference").row(0, named=True)
    assert steep["test_sat"] >= max(t["test_sat"].to_list()[:2])  # steep satisfies everything ...
    assert steep["admitted"] > max(t["admitted"].to_list()[:2])  # ... because it admits almost everything
    params = hocbf.load_params(out / "selected_params.json")
    assert params["family"] == "linear" and params["training"]["steps"] == 200
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["n_test"] > 0 and len(summary["split"]["test"]) == 14 and summary["selected"]["selected"]
    assert "CVAE's split" in summary["split"]["source"]
