"""Peak memory of ``loganalytics score`` at two input sizes, each in a fresh subprocess.

Three runs on seeded synthetic NGSIM raw-layout data (benchmarks/README.md), all four concepts:

* ``small``: one log of N rows;
* ``large``: one log of 3N rows (3x the agent rows and about 3x the pair states);
* ``fleet``: three logs of N rows each, scored in one command (3x the pair states, logs of the small size).

Peak RSS is the child's own high-water mark (``VmHWM``, see ``_common.peak_rss_child``), after
one small warm-up run that fills numba's on-disk caches. The scorer streams chunks of frames
to the parquet file, so the pair states never live in memory at once; what remains is one log's
imported agent frame. ``fleet / small`` therefore shows whether memory is bounded in the total
input, ``large / small`` how it scales with the size of ONE log.

    python benchmarks/bench_memory.py [--quick] [--rows N] [--json FILE]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import _common
import _data


def main() -> None:
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=None, help="rows of the small log (default 1,000,000; quick 40,000)")
    p.add_argument("--tables", type=Path, default=None, help="value tables directory (default: the shipped ones)")
    args = p.parse_args()
    rows = args.rows or (40_000 if args.quick else 1_000_000)
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        tmp = Path(tmp)
        tables_dir, tables_kind = _data.tables_dir(args.tables, tmp)
        small = _data.ngsim_raw(tmp / "small.txt", rows, seed=args.seed)
        large = _data.ngsim_raw(tmp / "large.txt", 3 * rows, seed=args.seed + 1)
        fleet = [_data.ngsim_raw(tmp / f"fleet{i}.txt", rows, seed=args.seed + 10 + i) for i in range(3)]
        # The floor: an interpreter with the scoring stack imported and nothing read.
        floor = _common.peak_rss_child([sys.executable, "-c", "import loganalytics.cli, loganalytics.score, "
                                        "loganalytics.io, loganalytics.pairs, loganalytics.tables, pyarrow.parquet"])
        # One small run first, so numba's on-disk caches are filled and no run pays for compilation.
        warm = _data.ngsim_raw(tmp / "warm.txt", 2_000, seed=args.seed + 99)
        _common.peak_rss_child(_common.loganalytics_cmd("score", warm, "--tables", tables_dir, "--out",
                                                        tmp / "w.parquet"))
        runs = {}
        for name, inputs in (("small", [small]), ("large", [large]), ("fleet", fleet)):
            out = tmp / f"{name}.parquet"
            res = _common.peak_rss_child(_common.loganalytics_cmd("score", *inputs, "--tables", tables_dir,
                                                                  "--out", out))
            meta = _data.scored_meta(out)
            runs[name] = {"inputs": len(inputs), "agent_rows": sum(r["agent_rows"] for r in meta["logs"]),
                          "pair_states": meta["pair_states"], "peak_rss_mib": round(res["peak_rss_mib"], 1),
                          "wall_s": round(res["wall_s"], 3), "input_bytes": sum(Path(i).stat().st_size for i in inputs),
                          "output_bytes": out.stat().st_size}
            out.unlink()
            print(f"{name:6s} {runs[name]['agent_rows']:>10,} agent rows {runs[name]['pair_states']:>12,} pair states "
                  f"peak RSS {runs[name]['peak_rss_mib']:8.1f} MiB  ({runs[name]['wall_s']:.1f} s)")
    s, big, fl = runs["small"], runs["large"], runs["fleet"]
    net = {k: v["peak_rss_mib"] - floor["peak_rss_mib"] for k, v in runs.items()}
    result = {
        "benchmark": "memory",
        "quick": args.quick,
        "params": {"rows": rows, "seed": args.seed, "tables": tables_kind, "concepts": "all in --tables"},
        "comparisons": [
            _common.comparison("peak RSS, 3 logs of N rows / 1 log of N (fleet: bounded in the total input?)",
                               fl["peak_rss_mib"] / s["peak_rss_mib"], 1.25, "<=", unit="x",
                               pair_states_ratio=fl["pair_states"] / max(1, s["pair_states"])),
            _common.comparison("peak RSS, 1 log of 3N rows / 1 log of N (one log: grows with its agent frame)",
                               big["peak_rss_mib"] / s["peak_rss_mib"], 1.25, "<=", unit="x",
                               pair_states_ratio=big["pair_states"] / max(1, s["pair_states"])),
        ],
        "metrics": {"runs": runs, "import_floor_peak_rss_mib": round(floor["peak_rss_mib"], 1),
                    "net_of_floor_mib": {k: round(v, 1) for k, v in net.items()},
                    "mib_per_million_agent_rows_one_log": round(
                        (big["peak_rss_mib"] - s["peak_rss_mib"])
                        / max(1e-9, (big["agent_rows"] - s["agent_rows"]) / 1e6), 1)},
    }
    print(json.dumps(result["metrics"], indent=1))
    _common.emit(result, args.json)


if __name__ == "__main__":
    main()
