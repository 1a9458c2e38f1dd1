"""The zero-steering oracle for the solver's numerics options (docs/reach.md, issue 13).

    PYTHONPATH=. python benchmarks/reach_numerics.py --chart relative --dissipation local-local \
        --shape 31,13,3,10,3,7 [--verify PATH/TO/verify.py]

Solves WC-HJ with both steering bounds ~0 on ``shape`` (heading axes 3 nodes: 0 is a node) and
compares the heading-0 nodes with interior speeds against the exact 1-D bang-bang game. The
exact game is ``loganalytics.reach.verify.exact_1d_value`` when that module exists (or the file
given by ``--verify``), else the small closed form below (same play: contender behind, both
accelerate; ahead, both brake; speeds saturate at ``spec.speed_range``; min of l over [0, T]).
Prints one JSON line. With ``--steer`` the spec's steering is kept and the heading-edge minimum
of V is reported instead (heading axes then as given).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time

import numpy as np


def exact_1d(dx, dy, v_a, v_b, spec, n=4001):
    """min over t in [0, T] of l under bang-bang play, by dense time sampling plus exact saturation."""
    t = np.linspace(0.0, spec.horizon, n)[None, :]
    behind = (dx < 0)[:, None]
    a_a = np.where(behind, spec.accel_bounds_a[1], spec.accel_bounds_a[0])
    a_b = np.where(behind, spec.accel_bounds_b[1], spec.accel_bounds_b[0])
    lo, hi = spec.speed_range

    def pos(v0, a):
        ts = np.where(a > 0, (hi - v0[:, None]) / a, (lo - v0[:, None]) / a)
        tc = np.minimum(t, np.maximum(ts, 0.0))
        return v0[:, None] * tc + 0.5 * a * tc ** 2 + (v0[:, None] + a * tc) * (t - tc)

    gap = dx[:, None] + pos(v_b, a_b) - pos(v_a, a_a)
    cross = np.any(gap[:, 1:] * gap[:, :-1] <= 0, axis=1)
    m = np.where(cross, 0.0, np.abs(gap).min(1))
    a, b = spec.ellipse
    return (m / a) ** 2 + (dy / b) ** 2 - 1.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chart", default="relative")
    ap.add_argument("--dissipation", default="local-local")
    ap.add_argument("--heading-bc", default="constant")
    ap.add_argument("--shape", default="31,13,3,10,3,7")
    ap.add_argument("--concept", default="wc-hj")
    ap.add_argument("--steer", action="store_true")
    ap.add_argument("--verify", default=None)
    args = ap.parse_args()
    from loganalytics import reach
    from loganalytics.spec import ConceptSpec

    spec = ConceptSpec()
    shape = tuple(int(n) for n in args.shape.split(","))
    run_spec = spec if args.steer else spec.replace(steer_bounds_a=(-1e-9, 1e-9), steer_bounds_b=(-1e-9, 1e-9))
    params = None
    if args.concept == "hocbf-hj":
        params = reach.synthesize_module.resolve_params(None)
    start = time.perf_counter()
    table = reach.synthesize(args.concept, run_spec, grid=shape, params=params, progress=False,
                             chart=args.chart, dissipation=args.dissipation, heading_bc=args.heading_bc)
    seconds = time.perf_counter() - start
    s = table.node_states()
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
        print(json.dumps(out))
        return
    idx = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    keep = (np.abs(s[:, 2]) < 1e-9) & (np.abs(s[:, 4]) < 1e-9)
    for d in (3, 5):
        i = idx[d].reshape(-1)
        keep &= (i > 0) & (i < shape[d] - 1)
    lo, hi = spec.speed_range
    keep &= (s[:, 3] > lo) & (s[:, 3] < hi) & (s[:, 5] > lo) & (s[:, 5] < hi)
    ss, got = s[keep], v[keep]
    exact_fn = None
    path = args.verify
    if path is None:
        try:
            from loganalytics.reach import verify as vmod  # the oracles' module, once merged
            def exact_fn(*c):
                return vmod.exact_1d_value(*c, spec)
            out["reference"] = "loganalytics.reach.verify.exact_1d_value"
        except ImportError:
            pass
    else:
        mod_spec = importlib.util.spec_from_file_location("verify_scratch", path)
        vmod = importlib.util.module_from_spec(mod_spec)
        sys.modules["verify_scratch"] = vmod
        mod_spec.loader.exec_module(vmod)
        def exact_fn(*c):
            return vmod.exact_1d_value(*c, spec)
        out["reference"] = f"exact_1d_value from {path}"
    if exact_fn is None:
        def exact_fn(*c):
            return exact_1d(*c, spec)
        out["reference"] = "benchmarks/reach_numerics.exact_1d"
    exact = exact_fn(ss[:, 0], ss[:, 1], ss[:, 3], ss[:, 5])
    err = got - exact
    unsafe = exact < 0
    inner = (ss[:, 0] > -20 + 1e-9) & (ss[:, 0] < 20 - 1e-9)
    out.update(nodes=int(keep.sum()), mean_abs_error=float(np.abs(err).mean()), max_abs_error=float(np.abs(err).max()),
               optimistic_share=float(np.sum(unsafe & (got >= 0)) / max(1, unsafe.sum())),
               pessimistic_share=float(np.sum(~unsafe & (got < 0)) / max(1, (~unsafe).sum())),
               mean_abs_error_off_dx_edge=float(np.abs(err[inner]).mean()),
               optimistic_share_off_dx_edge=float(np.sum(unsafe & inner & (got >= 0)) / max(1, (unsafe & inner).sum())))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
