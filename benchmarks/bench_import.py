"""Import: NGSIM raw-layout parse vs a bare ``polars.read_csv`` of the same file, same run.

Data: ``loganalytics.io.synthetic.write`` (seeded IDM car-following traffic, 6 lanes, 10 Hz, feet)
with ``--rows`` rows (default 1,000,000; ``--quick`` 50,000), written with single spaces so the
bare reader can parse it too: ``polars.read_csv(path, has_header=False, separator=" ")`` (types
inferred, no checks). After one warm-up import (numba kernel), timed best of ``--repeat`` (3)
rounds, the three alternating within each round (so load from other processes hits them alike):

- ``read_csv``: the bare baseline;
- ``parse``: our typed lazy scan of the file to the SI front-centre table (``ngsim_raw._fast``);
- ``import``: the whole ``io.import_log`` (parse, null/plausibility checks, duplicate/conflict
  detection, Savitzky-Golay kinematics, front->centre, frame validation, metadata);
- ``import (aligned)``: the whole import of the same rows written column-aligned (runs of blanks,
  like the FHWA files; the general parse path), for information (the bare reader cannot parse it).

``ratio`` = read_csv time / our time (>= 0.5 means at least half the bare reader's speed).

    python benchmarks/bench_import.py             # the recorded figure
    python benchmarks/bench_import.py --quick     # smoke run
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import polars as pl

from _common import comparison, emit, parser
from loganalytics import io
from loganalytics.io import ngsim_raw, synthetic


def best_interleaved(fns: dict, repeat: int) -> dict:
    """Best time of each function over ``repeat`` rounds, the functions alternating within a
    round so that load from other processes hits all of them alike."""
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in times.items()}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=None, help="rows of synthetic data (default 1,000,000; --quick 50,000)")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    n_rows = args.rows or (50_000 if args.quick else 1_000_000)
    with tempfile.TemporaryDirectory() as tmp:
        path = synthetic.write(Path(tmp) / "trajectories-synthetic.txt", n_rows, args.seed)
        aligned = synthetic.write(Path(tmp) / "trajectories-aligned.txt", n_rows, args.seed, aligned=True)
        size_mb = path.stat().st_size / 1e6
        log = io.import_log(path)  # warm-up: compiles (or loads) the numba kinematics kernel
        t = best_interleaved({"bare": lambda: pl.read_csv(path, has_header=False, separator=" "),
                              "parse": lambda: ngsim_raw._fast(path, " ", "bench"),
                              "full": lambda: io.import_log(path)}, args.repeat)
        bare, parse, full = t["bare"], t["parse"], t["full"]
        full_aligned = best_interleaved({"aligned": lambda: io.import_log(aligned)}, 1)["aligned"]
    rows = log.frame.height
    print(f"synthetic NGSIM raw file: {rows} rows, {size_mb:.1f} MB, seed {args.seed}")
    print(f"  bare polars.read_csv      {bare:7.3f} s")
    print(f"  our parse (typed scan)    {parse:7.3f} s   ratio {bare / parse:5.2f}")
    print(f"  our full import           {full:7.3f} s   ratio {bare / full:5.2f}   ({rows / full / 1e6:.2f} M rows/s)")
    print(f"  full import, aligned file {full_aligned:7.3f} s   ratio {bare / full_aligned:5.2f}")
    emit({
        "benchmark": "import",
        "quick": bool(args.quick),
        "params": {"rows": rows, "seed": args.seed, "file_mb": round(size_mb, 2), "repeat": args.repeat},
        "comparisons": [
            comparison("import_log (raw layout) vs bare polars.read_csv", bare / full, 0.5, ours_s=full,
                       baseline_s=bare,
                       unit="x bare speed"),
            comparison("raw parse only vs bare polars.read_csv", bare / parse, 0.5, ours_s=parse, baseline_s=bare,
                       unit="x bare speed"),
        ],
        "metrics": {"aligned_import_s": full_aligned, "aligned_ratio": bare / full_aligned,
                    "rows_per_s": rows / full, "smoothing": log.meta["smoothing"]},
    }, args.json)


if __name__ == "__main__":
    main()
