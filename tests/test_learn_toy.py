"""The circular-obstacle study (paper VI-A): recovery of the GT behaviour per alpha family.

The default test runs a configuration smaller than ``--quick`` (6 rollouts, 2000 steps); the
true quick mode of the example runs under ``-m slow``.
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from loganalytics import hocbf, io
from loganalytics.learn import planner as plan
from loganalytics.learn import toy

ROOT = Path(__file__).resolve().parents[1]


def test_sublevel_iou_on_hand_made_sets():
    a = np.array([-1.0, -1.0, 1.0, 1.0, -1.0])
    b = np.array([-1.0, 1.0, -1.0, 1.0, -1.0])
    assert toy.sublevel_iou(a, b) == pytest.approx(2 / 4)
    assert toy.sublevel_iou(a, a) == 1.0
    assert toy.sublevel_iou(a, b, where=np.array([True, False, False, True, True])) == 1.0
    assert toy.sublevel_iou(np.ones(3), np.ones(3)) == 1.0


def test_iou_of_the_ground_truth_with_itself_and_with_a_different_alpha():
    sc = plan.Scenario()
    grid = toy._mesh(toy.grid_axes(sc, (15, 15, 6, 4)))
    gt, b = (np.asarray(v) for v in toy.effective_cbf_fn(sc, plan.GROUND_TRUTH)(grid))
    other, _ = toy.effective_cbf_fn(sc, {"family": "linear", "alpha1": [3.0], "alpha2": [3.0]})(grid)
    assert toy.sublevel_iou(gt, gt, b >= 0) == 1.0
    assert toy.sublevel_iou(np.asarray(other), gt, b >= 0) < 0.8


@pytest.fixture(scope="module")
def small_study():
    config = toy.StudyConfig.quick(n_demo_rollouts=6, n_replan=3, steps=2000, grid_shape=(21, 21, 8, 6),
                                   slice_shape=(41, 41), scenario=dataclasses.replace(plan.Scenario(), horizon=8.0))
    return toy.run_study(config, progress=False)


def test_small_study_recovers_gt_behaviour_except_cubic(small_study):
    fam = small_study["summary"]["families"]
    assert set(fam) == {"power", "linear", "cubic", "lc"}
    for name in ("linear", "lc"):
        assert fam[name]["iou"] > 0.85, (name, fam[name]["iou"])
        assert fam[name]["path_distance_m"] < 1.0, (name, fam[name]["path_distance_m"])
    # cubic is the family that cannot: its effective CBF set and its trajectories are far off
    for name in ("power", "linear", "lc"):
        assert fam["cubic"]["iou"] < fam[name]["iou"]
        assert fam["cubic"]["path_distance_m"] > fam[name]["path_distance_m"]
    assert fam["cubic"]["iou"] < 0.5
    s = small_study["summary"]
    assert s["relative_degree"] == 2 and s["demonstrations"]["infeasible"] == 0
    assert s["ground_truth_fit"]["frac_constraint_satisfied"] > 0.999


def test_small_study_outputs_figure_params_and_demo_frame(small_study, tmp_path):
    fig = toy.figure(small_study)
    names = {t.name for t in fig.data}
    assert {"GT", "obstacle", "goal"} <= names
    for family, params in small_study["params"].items():
        back = hocbf.load_params(hocbf.save_params(tmp_path / f"{family}.json", params))
        assert back["training"]["family"] == family and back["training"]["seed"] == 0
    sc = plan.Scenario()
    ro = plan.Planner(sc, plan.GROUND_TRUTH).rollout(plan.initial_conditions(sc, 2, seed=0))
    frame, meta = toy.demo_frame(ro, sc, seed=0)
    path = io.write_frame(frame, meta, tmp_path / "demos.parquet")
    back = io.read_log(path)
    assert back.height == frame.height and set(back["agent_id"].unique()) == {0, 1}
    states, controls, _ = plan.demonstrations(ro)
    car = back.filter(back["agent_id"] == 1)
    np.testing.assert_allclose(car.select("x", "y", "heading", "speed").to_numpy(), states, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(car.select("steer", "accel").to_numpy(), controls, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_quick_mode_of_the_example(tmp_path):
    out = tmp_path / "toy"
    subprocess.run([sys.executable, str(ROOT / "examples" / "toy_circular_obstacle.py"), "--quick", "--out", str(out),
                    "--no-progress"], check=True, timeout=900)
    for name in ("params_power.json", "params_linear.json", "params_cubic.json", "params_lc.json", "params_gt.json",
                 "summary.json", "fig3.html", "demos.parquet"):
        assert (out / name).is_file(), name
    fam = json.loads((out / "summary.json").read_text())["families"]
    for name in ("power", "linear"):
        assert fam[name]["iou"] > 0.85 and fam[name]["path_distance_m"] < 1.0, (name, fam[name])
    assert fam["cubic"]["iou"] < 0.5
