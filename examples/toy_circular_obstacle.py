"""The paper's circular-obstacle study (§VI-A, Fig. 3): learn HOCBF alphas from planner demonstrations.

    python examples/toy_circular_obstacle.py --quick --out toy_out   # < 2 min on 2 cores
    python examples/toy_circular_obstacle.py --out toy_full          # paper settings (lr 1e-3, up to 150k steps)

Writes into --out (default ./toy_circular_obstacle_out): ``params_<family>.json`` (one
learned-parameter file per alpha family, loganalytics.hocbf.save_params format),
``params_gt.json``, ``summary.json`` (recovery metrics per family: effective-CBF IoU and
re-planned path distance vs the ground truth), ``fig3.html`` (plotly, paper Fig. 3) and
``demos.parquet`` (the demonstrations in the agent-state frame layout).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small demo set, lr 1e-2, at most 6000 steps")
    ap.add_argument("--out", type=Path, default=Path.cwd() / "toy_circular_obstacle_out", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="step budget per family (default: mode's)")
    ap.add_argument("--families", default="power,linear,cubic,lc", help="comma-separated alpha families")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    from loganalytics import hocbf, io
    from loganalytics.atomic import atomic_write_text
    from loganalytics.learn import planner, toy

    changes = {"seed": args.seed, "families": tuple(f for f in args.families.split(",") if f)}
    for f in changes["families"]:
        hocbf.alpha_family(f)  # unknown family -> clear error before any work
    if args.steps is not None:
        changes["steps"] = args.steps
    config = toy.StudyConfig.quick(**changes) if args.quick else toy.StudyConfig.full(**changes)
    result = toy.run_study(config, progress=not args.no_progress, log=lambda m: print(m, flush=True))

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    summ = result["summary"]
    for family, params in result["params"].items():
        hocbf.save_params(out / f"params_{family}.json", params, study=summ["study"])
    hocbf.save_params(out / "params_gt.json", planner.GROUND_TRUTH, study=summ["study"], note="ground truth")
    atomic_write_text(out / "summary.json", json.dumps(summ, indent=2) + "\n")
    toy_fig = toy.figure(result)
    atomic_write_text(out / "fig3.html", toy_fig.to_html(include_plotlyjs=True, full_html=True))
    frame, meta = toy.demo_frame(planner.Planner(config.scenario, planner.GROUND_TRUTH).rollout(
        planner.initial_conditions(config.scenario, config.n_demo_rollouts, config.seed)), config.scenario, config.seed)
    io.write_frame(frame, meta, out / "demos.parquet")

    print(f"{'family':8s} {'IoU':>6s} {'IoU slice':>9s} {'path dist [m]':>13s} {'steps':>7s}  alpha1 / alpha2")
    for family, m in summ["families"].items():
        a1 = ", ".join(f"{v:.3g}" for v in m["alpha1"])
        a2 = ", ".join(f"{v:.3g}" for v in m["alpha2"])
        print(f"{family:8s} {m['iou']:6.3f} {m['iou_slice']:9.3f} {m['path_distance_m']:13.3f} {m['steps']:7d}  "
              f"[{a1}] / [{a2}]")
    print(f"wrote {out} ({summ['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
