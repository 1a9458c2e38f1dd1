"""WC-HJ's steering game against the heading spacing (docs/reach.md, "Heading spacing").

    PYTHONPATH=. python benchmarks/heading_spacing.py [--heading 0.6 0.3] [--nodes 9] [--dy-nodes 13]

For each heading box +-H (``--nodes`` nodes per heading axis) solves WC-HJ on the shipped dx, dy and
dv spacing (``--dy-nodes`` changes the dy one) with v_A 0-35 m/s and dv -5..15 m/s (31 x 13 x n x 8 x n
x 5 nodes; about 8 min each on 2 cores), then prints one JSON line per box: the pursuit oracle (quick),
the values at the issue's two example states, play collisions from the 8,000 seeded highway states
(v_A 8-25 m/s, dv -3..13 m/s) the table calls safe, and the smallest value. Deterministic (seed 0).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from loganalytics import reach
from loganalytics.reach import verify
from loganalytics.tables import ValueTable

EXAMPLES = np.array([[-12, 0, 0, 20, 0, 25], [-10, 0, 0, 18, 0, 25]], np.float64)


def build(heading: float, nodes: int, dy_nodes: int = 13) -> ValueTable:
    """WC-HJ on the reduced box: the shipped spacing but for the heading axes (and ``dy_nodes``)."""
    lo = (-20.0, -8.0, -heading, 0.0, -heading, -5.0)
    hi = (20.0, 8.0, heading, 35.0, heading, 15.0)
    return reach.synthesize("wc-hj", grid=(31, dy_nodes, nodes, 8, nodes, 5), box=(lo, hi), progress=False)


def play_share(table: ValueTable) -> tuple[float, float, int]:
    s = verify.sample_highway_states(8000, table, seed=0)
    dv = s[:, 5] - s[:, 3]
    s = s[(s[:, 3] >= 8) & (s[:, 3] <= 25) & (dv >= -3) & (dv <= 13)]
    s = s[table.value(s) >= verify.SAFE_LEVEL]
    hit = np.logical_or.reduce([verify.simulate_play(table, s, c, 0.02)[0] for c in verify.CONTENDERS])
    return float(hit.mean()), float(hit[s[:, 0] < 0].mean()), int(s.shape[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heading", type=float, nargs="+", default=[0.6, 0.3], help="heading half-widths, rad")
    ap.add_argument("--nodes", type=int, default=9, help="nodes per heading axis (odd: 0 is a node)")
    ap.add_argument("--dy-nodes", type=int, default=13, help="nodes on the dy axis (-8 .. 8 m)")
    args = ap.parse_args()
    for heading in args.heading:
        start = time.perf_counter()
        table = build(heading, args.nodes, args.dy_nodes)
        pursuit = verify.pursuit_oracle(table, quick=True)
        share, behind, starts = play_share(table)
        print(json.dumps({
            "heading_box": heading, "heading_nodes": args.nodes, "spacing": 2 * heading / (args.nodes - 1),
            "dy_nodes": args.dy_nodes,
            "pursuit_mean_excess": round(pursuit["mean_excess"], 3),
            "pursuit_max_excess": round(pursuit["max_excess"], 3),
            "pursuit_optimistic_share": round(pursuit["optimistic_share"], 4),
            "examples": [round(float(v), 3) for v in table.value(EXAMPLES)],
            "play_collision_share": round(share, 4), "play_b_behind": round(behind, 4), "safe_starts": starts,
            "min_value": round(float(table.values.min()), 2), "seconds": round(time.perf_counter() - start),
        }), flush=True)


if __name__ == "__main__":
    main()
