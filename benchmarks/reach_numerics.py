"""The zero-steering oracle for the solver's numerics options (docs/reach.md, issue 13).

    PYTHONPATH=. python benchmarks/reach_numerics.py --chart relative --dissipation local-local \
        --shape 31,13,3,10,3,7

Solves WC-HJ with both steering bounds zero on ``shape`` (heading axes 3 nodes: 0 is a node) and
compares the heading-0 nodes with interior speeds against the exact 1-D bang-bang game
(``loganalytics.reach.verify.compare_zero_steering``, the oracle of ``tables verify``). Prints one
JSON line. With ``--steer`` the spec's steering is kept and the heading-edge minimum of V is
reported instead (heading axes then as given).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chart", default="relative")
    ap.add_argument("--dissipation", default="local-local")
    ap.add_argument("--heading-bc", default="constant")
    ap.add_argument("--shape", default="31,13,3,10,3,7")
    ap.add_argument("--concept", default="wc-hj")
    ap.add_argument("--steer", action="store_true")
    args = ap.parse_args()
    from loganalytics import reach
    from loganalytics.reach import verify
    from loganalytics.spec import ConceptSpec

    spec = ConceptSpec()
    shape = tuple(int(n) for n in args.shape.split(","))
    run_spec = spec if args.steer else verify._zero_steer(spec)
    params = reach.synthesize_module.resolve_params(None) if args.concept == "hocbf-hj" else None
    start = time.perf_counter()
    table = reach.synthesize(args.concept, run_spec, grid=shape, params=params, progress=False,
                             chart=args.chart, dissipation=args.dissipation, heading_bc=args.heading_bc)
    seconds = time.perf_counter() - start
    v = table.values.reshape(-1).astype(np.float64)
    out = {"chart": args.chart, "dissipation": args.dissipation, "heading_bc": args.heading_bc,
           "shape": list(shape), "concept": args.concept, "seconds": round(seconds, 1),
           "solve_s": round(table.metadata["solve_s"], 1), "min_V": float(v.min())}
    if args.steer:
        idx = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
        edge = np.zeros(v.size, bool)
        for d in (2, 4):
            i = idx[d].reshape(-1)
            edge |= (i == 0) | (i == shape[d] - 1)
        out.update(min_V_heading_edge=float(v[edge].min()), min_V_interior=float(v[~edge].min()),
                   share_below_minus1=float(np.mean(v < -1.0 - 1e-3)))
    else:
        out.update(verify.compare_zero_steering(table, spec, "game"), reference="verify.exact_1d_value")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
