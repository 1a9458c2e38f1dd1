"""Provisional HOCBF parameters for the shipped HOCBF-HJ table, from the traffic-weaving data.

Until the learned parameters of the HIGHWAY issue land, ``value_tables/hocbf_params.json`` holds a
linear ``alpha_1 = alpha_2 = p x``, with ``p`` the smallest value of a sweep for which at least
95 % of the human car's states (ego A = car2, contender B = car1, the robot, whose control is
taken as observed) inside the table window satisfy the HOCBF constraint
``G u_A + H u_B + c >= 0``. Headings, speeds, accelerations and ``tan(delta)`` come from the
simulator's velocities and accelerations (``a = v . acc / |v|``, yaw rate
``(xd ydd - yd xdd) / v^2``, ``w = L * yaw rate / v``), controls clipped to the spec's bounds.

    python examples/provisional_hocbf_params.py --out value_tables/hocbf_params.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from loganalytics import hocbf
from loganalytics.spec import ConceptSpec

SWEEP = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
TARGET = 0.95


def _car(arr, n, wheelbase):
    x, y, xd, yd, xdd, ydd = arr[:n].T.astype(np.float64)
    v = np.hypot(xd, yd)
    return x, y, np.arctan2(yd, xd), v, wheelbase * (xd * ydd - yd * xdd) / v**3, (xd * xdd + yd * ydd) / v


def human_samples(npz: Path, spec: ConceptSpec):
    """Joint states (N, 6) with the human as ego, and the controls (N, 2) of both cars, in the window."""
    data = np.load(npz, allow_pickle=False)
    s, ua, ub = [], [], []
    for i, n in enumerate(data["traj_lengths"]):
        rob, hum = _car(data["car1"][i], n, spec.wheelbase), _car(data["car2"][i], n, spec.wheelbase)
        s.append(np.stack([rob[0] - hum[0], rob[1] - hum[1], hum[2], hum[3], rob[2], rob[3]], -1))
        ua.append(np.stack(hum[4:], -1))
        ub.append(np.stack(rob[4:], -1))
    s, ua, ub = np.concatenate(s), np.concatenate(ua), np.concatenate(ub)
    inside = (np.abs(s[:, 0]) <= 20) & (np.abs(s[:, 1]) <= 8)
    clip_a = ([spec.steer_bounds_a[0], spec.accel_bounds_a[0]], [spec.steer_bounds_a[1], spec.accel_bounds_a[1]])
    clip_b = ([spec.steer_bounds_b[0], spec.accel_bounds_b[0]], [spec.steer_bounds_b[1], spec.accel_bounds_b[1]])
    return s[inside], np.clip(ua[inside], *clip_a), np.clip(ub[inside], *clip_b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("examples/data/traffic_weaving/hitl_samples.npz"))
    ap.add_argument("--out", type=Path, default=Path("value_tables/hocbf_params.json"))
    args = ap.parse_args()
    spec = ConceptSpec()
    states, u_a, u_b = human_samples(args.data, spec)
    rows = []
    for p in SWEEP:
        params = {"family": "linear", "alpha1": [p], "alpha2": [p]}
        G, H, c = hocbf.pairwise_constraint(states, params, spec)
        sat = float(np.mean((G * u_a).sum(1) + (H * u_b).sum(1) + c >= 0))
        psi = float(np.mean(hocbf.effective_cbf(states, params, spec) >= 0))
        rows.append((p, sat, psi))
        print(f"p = {p:5.2f}: constraint satisfied at {100 * sat:5.1f} %, psi_1 >= 0 at {100 * psi:5.1f} %")
    p, sat, psi = next(r for r in rows if r[1] >= TARGET)
    hocbf.save_params(
        args.out, {"family": "linear", "alpha1": [p], "alpha2": [p]},
        provenance=("PROVISIONAL (not learned): smallest p of the sweep "
                    f"{list(SWEEP)} with >= {TARGET:.0%} of the traffic-weaving human car's states satisfying "
                    "the HOCBF constraint (ego = human car2, contender = robot car1 with its observed control), "
                    "examples/provisional_hocbf_params.py; to be replaced by the HIGHWAY issue's learned parameters"),
        data=str(args.data), n_samples=int(len(states)), constraint_satisfied=sat, psi1_nonnegative=psi,
    )
    print(f"wrote {args.out}: linear alpha p = {p} ({100 * sat:.1f} % satisfied, {100 * psi:.1f} % psi_1 >= 0)")


if __name__ == "__main__":
    main()
