"""Table lookup: ``ValueTable.value()`` (fused numba kernel) vs ``scipy.interpolate.RegularGridInterpolator``.

Same table, same states, measured in the same run:

- table: seeded random float32 values on the 21 x 9 x 7 x 15 x 7 x 15 grid (2,083,725 points, 8.3 MB;
  ``--shape`` picks another, e.g. 31,15,9,17,9,17 = 10.9M points)
  spanning dx [-20, 20] m, dy [-8, 8] m, headings [-0.4 pi, 0.4 pi], speeds [0, 30] m/s; random values
  are the worst case for the cache (a real table is smoother, the arithmetic is the same);
- states: 1,000,000 uniform in-grid float64 states (seeded);
- ours: the best of 3 warm calls (the numba kernel is compiled, and cached on disk, before timing);
  baseline: ``RegularGridInterpolator(axes, values, method="linear")`` built once, one call.

Prints both wall times, the ratio and the max absolute difference, plus the CPU time of each (all
threads) and the machine's load average: on a shared machine the wall ratio moves with the load,
the CPU-time ratio much less. Never asserts a timing.

    python benchmarks/bench_lookup.py            # the recorded figure (about 10 s on 2 cores)
    python benchmarks/bench_lookup.py --quick    # smoke run
"""

from __future__ import annotations

import math
import os
import time

import numba
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from _common import comparison, emit, parser
from loganalytics.tables import ValueTable

GRID = (21, 9, 7, 15, 7, 15)
QUICK_GRID = (9, 5, 5, 5, 5, 5)
LO = (-20.0, -8.0, -0.4 * math.pi, 0.0, -0.4 * math.pi, 0.0)
HI = (20.0, 8.0, 0.4 * math.pi, 30.0, 0.4 * math.pi, 30.0)


def make_table(shape, rng) -> ValueTable:
    axes = tuple(np.linspace(lo, hi, n) for lo, hi, n in zip(LO, HI, shape, strict=True))
    values = rng.normal(scale=10.0, size=shape).astype(np.float32)
    return ValueTable("wc-hj", axes, values, {}, metadata={"benchmark": "synthetic random values"})


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=None, help="number of states [1,000,000; --quick 100,000]")
    p.add_argument("--shape", default=None, help="grid as 6 comma-separated point counts [21,9,7,15,7,15]")
    args = p.parse_args()
    shape = QUICK_GRID if args.quick else GRID
    if args.shape:
        shape = tuple(int(x) for x in args.shape.split(","))
        if len(shape) != 6 or min(shape) < 2:
            p.error("--shape needs 6 comma-separated counts >= 2")
    n = args.n or (100_000 if args.quick else 1_000_000)
    rng = np.random.default_rng(args.seed)
    table = make_table(shape, rng)
    states = rng.uniform(table.lo, table.hi, size=(n, 6))

    table.value(states[:10])  # compile (or load the on-disk numba cache) outside the timing
    times, cpu = [], []
    for _ in range(3):
        c0, t0 = time.process_time(), time.perf_counter()
        ours = table.value(states)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    ours_s = min(times)

    rgi = RegularGridInterpolator(table.axes, table.values, method="linear")
    c0, t0 = time.process_time(), time.perf_counter()
    base = rgi(states)
    base_s = time.perf_counter() - t0
    base_cpu = time.process_time() - c0
    load = os.getloadavg()[0]

    diff = float(np.max(np.abs(ours.astype(np.float64) - base)))
    ratio = base_s / ours_s
    print(f"grid {'x'.join(map(str, shape))} ({table.values.size:,} points), {n:,} in-grid states, seed {args.seed}")
    print(f"ours  ValueTable.value():          {ours_s * 1e3:9.1f} ms  (best of 3)")
    print(f"scipy RegularGridInterpolator:     {base_s * 1e3:9.1f} ms")
    print(f"ratio {ratio:.1f}x faster, max abs difference {diff:.3g}")
    print(f"CPU time (all threads): ours {min(cpu) * 1e3:.1f} ms, scipy {base_cpu * 1e3:.1f} ms "
          f"({base_cpu / min(cpu):.1f}x less work); {numba.get_num_threads()} numba threads, load average {load:.1f}")
    emit({
        "benchmark": "lookup",
        "quick": bool(args.quick),
        "params": {"n_states": n, "seed": args.seed, "grid": list(shape)},
        "comparisons": [comparison("value() vs RegularGridInterpolator", ratio, 20, ">=", ours_s=ours_s,
                                   baseline_s=base_s, unit="x faster", max_abs_diff=diff)],
        "metrics": {"ours_runs_s": times, "states_per_s": n / ours_s, "ours_cpu_s": min(cpu),
                    "baseline_cpu_s": base_cpu,
                    "numba_threads": numba.get_num_threads(), "load_average_1min": load},
    }, args.json)


if __name__ == "__main__":
    main()
