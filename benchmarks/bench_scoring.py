"""End-to-end scoring throughput, and the local dask cluster with 2 workers against 1.

``--part throughput``: one seeded synthetic NGSIM raw-layout log of >= 1,000,000 agent rows
(benchmarks/_data.py), scored with all four concepts by ``loganalytics score`` in a fresh
subprocess (wall time from process start to the renamed parquet, and the child's peak RSS), then
the same log with one concept, then the stages in-process to show where the time goes: import,
chunk planning, the numba pair join, the pair columns, one fused lookup of all concepts (and, as
its baseline, one ValueTable.lookup pass per concept on the same states), and parquet encoding of the
chunks (on one thread; the CLI encodes on every core).

``--baseline-src DIR`` (a checkout of this repository, e.g. the main branch; default
``$LOGANALYTICS_BENCH_BASELINE_SRC``, which ``loganalytics bench --only scoring`` passes through the
environment): the same all-concept CLI run with that checkout's code first on ``PYTHONPATH``,
interleaved with ours (baseline, ours, baseline, ours; the faster of each counts), so that on a
shared machine the ratio of the two is measured under the same load. Brake and Constant are exact
closed forms in this checkout's scorer (the in-process stage "concepts" times them with the
table lookups of the other concepts and the per-pair measures).

``--part dask``: 4 logs scored through :func:`loganalytics.score.distributed.score_distributed` on a
local cluster of 1, then 2, single-threaded worker processes (cluster start-up is timed apart),
and the outputs checked byte for byte against a local ``write_scored`` of the same logs.

    python benchmarks/bench_scoring.py [--part throughput|dask|all] [--quick] [--rows N] [--json FILE]
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from pathlib import Path

import _common
import _data

TARGET_RATE = 2_000_000  # pair states / s per concept on the 2-core machine (issue 8)
TARGET_DASK = 1.5


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cli_run(raw: Path, out: Path, tables_dir: Path, concepts: list[str] | None = None,
             source: Path | None = None) -> dict:
    """One ``loganalytics score`` run in a fresh process; ``source``: a checkout whose code runs instead."""
    argv = ["score", raw, "--tables", tables_dir, "--out", out]
    if concepts:
        argv += ["--concepts", ",".join(concepts)]
    load = os.getloadavg()[0]
    env = None if source is None else {"PYTHONPATH": str(Path(source).resolve())}
    cmd = _common.loganalytics_cmd(*argv)
    if source is not None:  # -P: no working directory first on sys.path, so PYTHONPATH's checkout is the one imported
        cmd.insert(1, "-P")
    run = _common.peak_rss_child(cmd, env=env)
    return run | {"cpu_s": run["user_s"] + run["sys_s"], "loadavg_1min": load, "meta": _data.scored_meta(out)}


def throughput(args, tmp: Path, tables_dir: Path) -> tuple[list[dict], dict]:
    import numpy as np

    from loganalytics import io, pairs, score
    from loganalytics.score import kernel

    rows = args.rows or (60_000 if args.quick else 1_000_000)
    raw = _data.ngsim_raw(tmp / "ngsim_raw.txt", rows, seed=args.seed)
    out = tmp / "scored.parquet"
    # Warm the numba on-disk cache once so the timed run measures scoring, not compilation.
    warm = _data.ngsim_raw(tmp / "warm.txt", 2_000, seed=args.seed + 99)
    _common.peak_rss_child(_common.loganalytics_cmd("score", warm, "--tables", tables_dir, "--out",
                                                    tmp / "warm.parquet"))
    cli = _cli_run(raw, out, tables_dir)
    meta = cli["meta"]
    n_pairs, n_rows, concepts = meta["pair_states"], meta["logs"][0]["agent_rows"], meta["concepts"]
    e2e_rate = n_pairs / cli["wall_s"]
    print(f"loganalytics score: {n_rows:,} agent rows -> {n_pairs:,} pair states x {len(concepts)} concepts in "
          f"{cli['wall_s']:.2f} s wall, {cli['cpu_s']:.2f} s CPU (load {cli['loadavg_1min']:.1f}): "
          f"{e2e_rate / 1e6:.2f} M pair states/s = {e2e_rate * len(concepts) / 1e6:.2f} M concept evaluations/s; "
          f"peak RSS {cli['peak_rss_mib']:.0f} MiB")
    against = None
    if args.baseline_src is not None:  # interleaved with ours, so both see the same load
        _cli_run(warm, tmp / "warm_base.parquet", tables_dir, source=args.baseline_src)  # its own numba cache
        base = [_cli_run(raw, tmp / "base.parquet", tables_dir, source=args.baseline_src)]
        again = _cli_run(raw, out, tables_dir)
        base.append(_cli_run(raw, tmp / "base.parquet", tables_dir, source=args.baseline_src))
        ours_s = min(cli["wall_s"], again["wall_s"])
        base_s = min(b["wall_s"] for b in base)
        against = _common.comparison(
            f"end-to-end CLI, all {len(concepts)} concepts: wall time of {args.baseline_src} / this checkout, "
            "same log, interleaved runs", base_s / ours_s, 1.0, ">=", ours_s=ours_s, baseline_s=base_s, unit="x",
            ours_rate=n_pairs / ours_s, baseline_rate=n_pairs / base_s,
            ours_cpu_s=min(cli["cpu_s"], again["cpu_s"]), baseline_cpu_s=min(b["cpu_s"] for b in base),
            cpu_ratio=min(b["cpu_s"] for b in base) / min(cli["cpu_s"], again["cpu_s"]),
            loadavg_1min=[b["loadavg_1min"] for b in base] + [cli["loadavg_1min"], again["loadavg_1min"]],
            baseline_output_bytes=(tmp / "base.parquet").stat().st_size, output_bytes=out.stat().st_size)
        print(f"baseline {args.baseline_src}: {base_s:.2f} s ({n_pairs / base_s / 1e6:.2f} M pair states/s), "
              f"this checkout {ours_s:.2f} s ({n_pairs / ours_s / 1e6:.2f} M pair states/s): "
              f"ratio {base_s / ours_s:.3f} (CPU s: {min(b['cpu_s'] for b in base):.2f} / "
              f"{min(cli['cpu_s'], again['cpu_s']):.2f})")
    one = _cli_run(raw, tmp / "scored_one.parquet", tables_dir, concepts[:1])
    one_rate = n_pairs / one["wall_s"]
    print(f"loganalytics score --concepts {concepts[0]}: {one['wall_s']:.2f} s wall, {one['cpu_s']:.2f} s CPU: "
          f"{one_rate / 1e6:.2f} M pair states/s")

    # In-process stage split on the same file (wall and CPU seconds of each stage).
    stages = {}
    with _common.Stopwatch() as sw:
        frame = io.import_log(raw).frame
    stages["import"] = sw.record()
    _, tables = score.select_tables(tables_dir, concepts)
    window = score.pair_window(tables)
    with _common.Stopwatch() as sw:
        ordered = score.order_for_chunks(frame)
        plan = score.plan_chunks(ordered)
    stages["order + plan"] = sw.record()
    with _common.Stopwatch() as sw:
        blocks = [(b, score.chunk_rows(ordered, c)) for c in plan
                  for b in pairs.pair_blocks(score.chunk_rows(ordered, c), window=window)]
    agent_rows = [r for _, r in blocks]
    blocks = [b for b, _ in blocks]
    stages["pair join (numba)"] = sw.record()
    with _common.Stopwatch() as sw:
        frames = [b.frame() for b in blocks]
    stages["pair columns"] = sw.record()
    tables.lookup(blocks[0].states[:, :1000])  # compile / warm
    with _common.Stopwatch() as sw:
        looked = [tables.lookup(b.states) for b in blocks]
    stages[f"fused lookup ({len(concepts)} concepts)"] = sw.record()
    lookup_s, lookup_cpu = sw.wall_s, sw.cpu_s
    row_states = [np.ascontiguousarray(b.states.T) for b in blocks]  # (N, 6): ValueTable.lookup's layout
    with _common.Stopwatch() as sw:
        for table in tables.values():
            for states in row_states:
                table.lookup(states)
    stages[f"baseline: {len(concepts)} separate ValueTable.lookup passes"] = sw.record()
    separate_s = sw.wall_s
    del row_states
    with _common.Stopwatch() as sw:
        scored = [f.with_columns(kernel.pair_columns(f, b.states, tables, kernel.PairAgents.of(b, r)))
                  for f, b, r in zip(frames, blocks, agent_rows, strict=True)]
    stages["concepts (lookup + closed forms) + measures + score columns"] = sw.record()
    with _common.Stopwatch() as sw:
        encoded = sum(len(score.encode_chunk(c)) for c in scored)
    stages["parquet encoding (1 thread)"] = sw.record()
    inside = np.concatenate([i[0] for _, i in looked])
    unsafe = {c: float(np.mean(np.concatenate([v[k] for v, _ in looked])[inside] < 0)) for k, c in enumerate(concepts)}
    print(f"  fused lookup, {len(concepts)} concepts: {lookup_s * 1e3:.0f} ms wall, {lookup_cpu * 1e3:.0f} ms CPU: "
          f"{n_pairs / lookup_s / 1e6:.1f} M pair states/s; {len(concepts)} separate lookups {separate_s * 1e3:.0f} ms")
    print("  stages (wall / CPU s): " + ", ".join(f"{k} {v['wall_s']:.2f}/{v['cpu_s']:.2f}" for k, v in stages.items()))

    detail = dict(pair_states=n_pairs, agent_rows=n_rows, cpu_s=cli["cpu_s"], loadavg_1min=cli["loadavg_1min"],
                  peak_rss_mib=cli["peak_rss_mib"])
    rows_out = [
        _common.comparison(f"end-to-end CLI, all {len(concepts)} concepts: pair states/s "
                           "(each scored under every concept)",
                           e2e_rate, TARGET_RATE, ">=", ours_s=cli["wall_s"], unit="/s", **detail),
        _common.comparison(f"end-to-end CLI, all {len(concepts)} concepts: concept evaluations/s "
                           "(pair states x concepts)",
                           e2e_rate * len(concepts), TARGET_RATE, ">=", ours_s=cli["wall_s"], unit="/s", **detail),
        _common.comparison(f"end-to-end CLI, one concept ({concepts[0]}): pair states/s", one_rate, TARGET_RATE, ">=",
                           ours_s=one["wall_s"], unit="/s", cpu_s=one["cpu_s"], peak_rss_mib=one["peak_rss_mib"]),
        _common.comparison(f"fused lookup only, {len(concepts)} concepts: pair states/s", n_pairs / lookup_s,
                           TARGET_RATE,
                           ">=", ours_s=lookup_s, baseline_s=separate_s, unit="/s", cpu_s=lookup_cpu,
                           speedup_vs_separate_lookups=separate_s / lookup_s),
    ] + ([against] if against is not None else [])
    metrics = {"agent_rows": n_rows, "pair_states": n_pairs, "pairs_per_agent_row": n_pairs / max(1, n_rows),
               "concepts": concepts, "cli_wall_s": cli["wall_s"], "cli_cpu_s": cli["cpu_s"],
               "cli_loadavg_1min": cli["loadavg_1min"], "cli_peak_rss_mib": cli["peak_rss_mib"],
               "one_concept_wall_s": one["wall_s"], "one_concept_cpu_s": one["cpu_s"],
               "input_bytes": raw.stat().st_size, "output_bytes": out.stat().st_size, "encoded_bytes": encoded,
               "stages": stages, "unsafe_fraction": unsafe, "inside_fraction": float(inside.mean()),
               "tables": {c: list(t.shape) for c, t in tables.items()}}
    return rows_out, metrics


def _cpu_seconds() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def dask_comparison(args, tmp: Path, tables_dir: Path) -> tuple[list[dict], dict]:
    from loganalytics import score
    from loganalytics.score import distributed

    n_logs = args.logs
    rows = args.rows_per_log or (15_000 if args.quick else 250_000)
    logs = [_data.ngsim_raw(tmp / f"log{i}.txt", rows, seed=args.seed + 100 + i) for i in range(n_logs)]
    t0 = time.perf_counter()
    local_meta = score.write_scored(logs, tmp / "local.parquet", tables_dir=tables_dir)
    local_s = time.perf_counter() - t0
    timings, identical = {}, {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with distributed.connect(f"local:{n}") as client:
            start_s = time.perf_counter() - t0
            out = tmp / f"dask{n}.parquet"
            t1 = time.perf_counter()
            distributed.warm_up(client, score.select_tables(tables_dir)[1], tables_dir)
            warm_s = time.perf_counter() - t1
            cpu0, load = sum(client.run(_cpu_seconds).values()), os.getloadavg()[0]
            t1 = time.perf_counter()
            distributed.score_distributed(logs, tables_dir, None, client, out=out)
            timings[n] = {"score_s": time.perf_counter() - t1, "cluster_start_s": start_s, "warm_up_s": warm_s,
                          "workers_cpu_s": sum(client.run(_cpu_seconds).values()) - cpu0, "loadavg_1min_at_start": load}
        identical[n] = _sha(out) == _sha(tmp / "local.parquet")
        print(f"dask local:{n}: {timings[n]['score_s']:.2f} s (cluster start {start_s:.2f} s, "
              f"warm-up {timings[n]['warm_up_s']:.2f} s), "
              f"byte-identical to local: {identical[n]}")
    print(f"local in-process write_scored: {local_s:.2f} s")
    ratio = timings[1]["score_s"] / timings[2]["score_s"]
    rows_out = [_common.comparison(f"dask: 2 workers vs 1 on {n_logs} logs ({rows:,} rows each)", ratio,
                                   TARGET_DASK, ">=",
                                   ours_s=timings[2]["score_s"], baseline_s=timings[1]["score_s"], unit="x faster",
                                   byte_identical_to_local=all(identical.values()))]
    metrics = {"n_logs": n_logs, "rows_per_log": rows, "pair_states": local_meta["pair_states"], "timings": timings,
               "local_write_scored_s": local_s, "byte_identical_to_local": identical,
               "worker_env": distributed.WORKER_ENV}
    return rows_out, metrics


def main() -> None:
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--part", choices=("throughput", "dask", "all"), default="all")
    p.add_argument("--rows", type=int, default=None, help="agent rows of the throughput log (default 1,000,000)")
    p.add_argument("--logs", type=int, default=4, help="logs in the dask comparison (default 4)")
    p.add_argument("--rows-per-log", type=int, default=None, help="rows per dask log (default 250,000)")
    p.add_argument("--tables", type=Path, default=None, help="value tables directory (default: the shipped ones)")
    p.add_argument("--baseline-src", type=Path, default=os.environ.get("LOGANALYTICS_BENCH_BASELINE_SRC") or None,
                   help="a checkout whose CLI is timed against this one on the same log (interleaved runs) "
                        "[default: $LOGANALYTICS_BENCH_BASELINE_SRC, so `loganalytics bench --only scoring` passes it]")
    args = p.parse_args()
    comparisons, metrics = [], {}
    with tempfile.TemporaryDirectory(prefix="bench-scoring-") as tmp:
        tmp = Path(tmp)
        tables_dir, tables_kind = _data.tables_dir(args.tables, tmp)
        if args.part in ("throughput", "all"):
            rows, metrics["throughput"] = throughput(args, tmp, tables_dir)
            comparisons += rows
        if args.part in ("dask", "all"):
            rows, metrics["dask"] = dask_comparison(args, tmp, tables_dir)
            comparisons += rows
    result = {"benchmark": "scoring" if args.part != "dask" else "dask", "quick": args.quick,
              "params": {"part": args.part, "rows": args.rows, "logs": args.logs, "rows_per_log": args.rows_per_log,
                         "seed": args.seed, "tables": tables_kind, "cpu_count": os.cpu_count()},
              "comparisons": comparisons, "metrics": metrics}
    print(json.dumps(metrics, indent=1, default=str)[:4000])
    _common.emit(result, args.json)


if __name__ == "__main__":
    main()
