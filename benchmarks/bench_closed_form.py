"""Exact Brake and Constant (``reach.closed_form``) against what they replace, on the same pair states in one run.

- states: the pair states of one seeded synthetic NGSIM log (benchmarks/_data.py; 1,000,000 agent rows give
  about 9.8M pair states in the tables' dx-dy window, ``--quick`` 60,000 rows), as the scorer sees them: the
  (6, M) float64 blocks of the pair join, in key order;
- ours: :func:`closed_form_columns` on every block (Brake and Constant in one parallel pass, the blocks read
  in place), best of 3 warm calls;
- baseline "sampling": the implementation this replaced (Brake: 257 time samples plus 40 golden-section
  steps in numpy; Constant was already analytic), on the first ``--sample`` states, rate per state;
- baseline "lookup": ``TableSet.lookup`` of the four tables (the shipped ``value_tables/``, or stand-ins on
  the shipped grid) on every block, as ``score`` does today, and of the two HJ tables alone: what remains of
  the fused lookup once Brake and Constant are computed instead, so ``2-table lookup + closed forms`` is the
  scoring kernel's cost after the change.

Also reported: the largest difference to the sampling implementation, and how far the tables' interpolated
Brake/Constant values are from the exact ones (meaningful only with the shipped tables). Prints CPU seconds
(all threads) beside wall times and the load average: on a shared machine the CPU figures move less.
Never asserts a timing.

    python benchmarks/bench_closed_form.py            # the recorded figures (about 2 min on 2 cores)
    python benchmarks/bench_closed_form.py --quick    # smoke run
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

import _common
import _data
from loganalytics import io, pairs, score
from loganalytics.reach import closed_form
from loganalytics.reach.closed_form import closed_form_columns
from loganalytics.score.kernel import as_table_set
from loganalytics.spec import ConceptSpec, as_spec

HJ_CONCEPTS = ("wc-hj", "hocbf-hj")


# -- the implementation this benchmark's "sampling" baseline measures (closed_form.py before the exact Brake) --
def _braking_distance(v0, t, decel, v_min):
    tau = np.maximum(v0 - v_min, 0.0) / decel
    tt = np.minimum(t, tau)
    return v0 * tt - 0.5 * decel * tt**2 + np.minimum(v0, v_min) * np.maximum(t - tau, 0.0)


def _brake_l(cols, t, spec: ConceptSpec):
    dx, dy, th_a, v_a, th_b, v_b = cols
    a, b = spec.ellipse
    d, v_min = spec.brake_decel, spec.speed_range[0]
    s_a, s_b = _braking_distance(v_a, t, d, v_min), _braking_distance(v_b, t, d, v_min)
    x = dx + s_b * np.cos(th_b) - s_a * np.cos(th_a)
    y = dy + s_b * np.sin(th_b) - s_a * np.sin(th_a)
    return (x / a) ** 2 + (y / b) ** 2 - 1.0


def sampled_brake_value(s: np.ndarray, spec: ConceptSpec, n_times: int = 257, chunk: int = 16384) -> np.ndarray:
    d, v_min, T = spec.brake_decel, spec.speed_range[0], spec.horizon
    grid = np.linspace(0.0, T, n_times)
    h = T / (n_times - 1)
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    out = np.empty(len(s))
    for i in range(0, len(s), chunk):
        cols = tuple(col[:, None] for col in s[i : i + chunk].T)
        n = len(cols[0])
        stops = np.clip(np.concatenate([(cols[3] - v_min) / d, (cols[5] - v_min) / d], axis=1), 0.0, T)
        t = np.concatenate([np.broadcast_to(grid, (n, n_times)), stops], axis=1)
        l = _brake_l(cols, t, spec)
        k = np.argmin(l, axis=1)
        best = l[np.arange(n), k]
        centre = t[np.arange(n), k][:, None]
        lo, hi = np.maximum(centre - h, 0.0), np.minimum(centre + h, T)
        x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        f1, f2 = _brake_l(cols, x1, spec), _brake_l(cols, x2, spec)
        for _ in range(40):
            left = f1 < f2
            hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
            x2, f2, x1, f1 = np.where(left, x1, lo + ratio * (hi - lo)), np.where(left, f1, np.nan), \
                np.where(left, hi - ratio * (hi - lo), x2), np.where(left, np.nan, f2)
            f1 = np.where(left, _brake_l(cols, x1, spec), f1)
            f2 = np.where(left, f2, _brake_l(cols, x2, spec))
        out[i : i + chunk] = np.minimum(best, np.minimum(f1, f2)[:, 0])
    return out


def sampled_constant_value(s: np.ndarray, spec: ConceptSpec) -> np.ndarray:
    a, b = spec.ellipse
    dx, dy, th_a, v_a, th_b, v_b = s.T
    rx = v_b * np.cos(th_b) - v_a * np.cos(th_a)
    ry = v_b * np.sin(th_b) - v_a * np.sin(th_a)
    quad = (rx / a) ** 2 + (ry / b) ** 2
    lin = dx * rx / a**2 + dy * ry / b**2
    t = np.clip(np.where(quad > 0, -lin / np.where(quad > 0, quad, 1.0), 0.0), 0.0, spec.horizon)
    return ((dx + rx * t) / a) ** 2 + ((dy + ry * t) / b) ** 2 - 1.0


@numba.njit
def cubic_solves_per_state(states, a, b, decel, v_min, horizon) -> float:
    """How many of the two quartic pieces per state need the cubic (the rest are settled without roots)."""
    count = 0
    for k in range(states.shape[0]):
        dx, dy, th_a, v_a, th_b, v_b = states[k]
        _, _, s1, _, s2 = closed_form._brake_pieces(dx, dy, np.cos(th_a), np.sin(th_a), v_a, np.cos(th_b),
                                                    np.sin(th_b), v_b, 1.0 / a, 1.0 / b, decel, v_min, horizon)
        count += int(s1) + int(s2)
    return count / max(1, states.shape[0])


# -- timing ----------------------------------------------------------------------------------------------------
def best_of(fn, runs: int = 3) -> tuple[float, float, object]:
    """(best wall s, CPU s of that run, last result) of ``runs`` calls."""
    best = (np.inf, np.inf, None)
    for _ in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best[0]:
            best = (wall, cpu, out)
    return best


def pair_state_blocks(raw: Path, window) -> list[np.ndarray]:
    """The (6, M) joint-state blocks of the scorer's chunks of ``raw`` (views into the pair join's output)."""
    frame = io.import_log(raw).frame
    ordered = score.order_for_chunks(frame)
    return [b.states for c in score.plan_chunks(ordered) for b in pairs.pair_blocks(score.chunk_rows(ordered, c),
                                                                                    window=window)]


def main() -> None:
    p = _common.parser(__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=None, help="agent rows of the synthetic log [1,000,000; --quick 60,000]")
    p.add_argument("--sample", type=int, default=None, help="states timed with the sampling baseline [200,000; "
                                                            "--quick 20,000]")
    p.add_argument("--tables", type=Path, default=None, help="value tables directory (default: the shipped ones)")
    args = p.parse_args()
    rows = args.rows or (60_000 if args.quick else 1_000_000)
    n_sample = args.sample or (20_000 if args.quick else 200_000)
    with tempfile.TemporaryDirectory(prefix="bench-closed-form-") as tmp:
        tmp = Path(tmp)
        tables_dir, tables_kind = _data.tables_dir(args.tables, tmp)
        _, tables = score.select_tables(tables_dir, list(_data.CONCEPTS))
        blocks = pair_state_blocks(_data.ngsim_raw(tmp / "ngsim_raw.txt", rows, seed=args.seed),
                                   score.pair_window(tables))
        result = measure(args, rows, n_sample, tables, tables_kind, blocks)
    _common.emit(result, args.json)


def measure(args, rows: int, n_sample: int, tables, tables_kind: str, blocks: list[np.ndarray]) -> dict:
    spec = as_spec(tables["brake"].spec)
    if as_spec(tables["constant"].spec) != spec:
        raise SystemExit("error: the brake and constant tables were built with different concept specs")
    n = sum(b.shape[1] for b in blocks)
    four = as_table_set(tables)
    two = as_table_set({c: tables[c] for c in HJ_CONCEPTS})

    closed_form_columns(blocks[0][:, :100], spec)  # compile, or load numba's on-disk cache
    four.lookup(blocks[0][:, :100])
    two.lookup(blocks[0][:, :100])
    ours_s, ours_cpu, exact = best_of(lambda: [closed_form_columns(b, spec) for b in blocks])
    look4_s, look4_cpu, looked = best_of(lambda: [four.lookup(b) for b in blocks])
    look2_s, look2_cpu, _ = best_of(lambda: [two.lookup(b) for b in blocks])

    states = np.concatenate([b.T for b in blocks])[:n_sample]
    c0, t0 = time.process_time(), time.perf_counter()
    old_brake, old_constant = sampled_brake_value(states, spec), sampled_constant_value(states, spec)
    old_s, old_cpu = time.perf_counter() - t0, time.process_time() - c0
    load = os.getloadavg()[0]
    solves = cubic_solves_per_state(states, *closed_form.kernel_params(spec))

    brake = np.concatenate([e[0] for e in exact])
    constant = np.concatenate([e[1] for e in exact])
    diff_old = {"brake": float(np.max(np.abs(brake[:n_sample] - old_brake))),
                "constant": float(np.max(np.abs(constant[:n_sample] - old_constant)))}
    # exact is never above the sampled minimum (the samples are points of the trajectory)
    sampled_above = float(np.max(old_brake - brake[:n_sample]))
    table_err = {}
    for k, concept in enumerate(four):
        if concept in ("brake", "constant"):
            v = np.concatenate([lv[k] for lv, _ in looked]).astype(np.float64)
            err = np.abs(v - (brake if concept == "brake" else constant))[np.isfinite(v)]
            table_err[concept] = {"mean": float(err.mean()), "max": float(err.max()), "inside": int(err.size)}

    rate = n / ours_s
    old_per_state, ours_per_state = old_s / n_sample, ours_s / n
    after = look2_s + ours_s
    print(f"{n:,} pair states from {rows:,} synthetic NGSIM rows (seed {args.seed}), {len(blocks)} blocks; "
          f"tables {tables_kind}")
    print(f"closed forms (Brake + Constant):   {ours_s * 1e3:8.1f} ms wall, {ours_cpu * 1e3:8.1f} ms CPU  "
          f"{rate / 1e6:6.1f} M states/s")
    print(f"4-table fused lookup:              {look4_s * 1e3:8.1f} ms wall, {look4_cpu * 1e3:8.1f} ms CPU  "
          f"{n / look4_s / 1e6:6.1f} M states/s  ({look4_s / ours_s:.1f}x the closed forms' time)")
    print(f"2-table lookup (wc-hj, hocbf-hj):  {look2_s * 1e3:8.1f} ms wall, {look2_cpu * 1e3:8.1f} ms CPU; "
          f"+ closed forms = {after * 1e3:.1f} ms ({look4_s / after:.2f}x faster than the 4-table lookup); "
          f"the closed forms' CPU time is {ours_cpu / (look4_cpu - look2_cpu):.2f}x that of the two tables "
          "they replace")
    print(f"sampling baseline on {n_sample:,} states: {old_s:.2f} s wall, {old_cpu:.2f} s CPU: "
          f"{old_per_state / ours_per_state:,.0f}x slower per state; max |diff| brake {diff_old['brake']:.2e}, "
          f"constant {diff_old['constant']:.2e} (sampling above exact by up to {sampled_above:.2e})")
    for concept, e in table_err.items():
        print(f"table {concept} vs exact at {e['inside']:,} in-grid states: mean |diff| {e['mean']:.3f}, "
              f"max {e['max']:.3f}")
    print(f"cubic solves per state (first {n_sample:,} states): {solves:.3f}")
    print(f"{numba.get_num_threads()} numba threads, load average {load:.1f}")
    return {
        "benchmark": "closed_form",
        "quick": bool(args.quick),
        "params": {"rows": rows, "pair_states": n, "sample": n_sample, "seed": args.seed, "tables": tables_kind},
        "comparisons": [
            _common.comparison("closed forms vs sampling Brake + analytic Constant, per state",
                               old_per_state / ours_per_state, 100, ">=", ours_s=ours_per_state,
                               baseline_s=old_per_state, unit="x faster", max_abs_diff=diff_old),
            _common.comparison("closed forms vs the 4-concept fused table lookup, same states", look4_s / ours_s, 2,
                               ">=", ours_s=ours_s, baseline_s=look4_s, unit="x faster",
                               cpu_ratio=look4_cpu / ours_cpu),
            _common.comparison("2-table lookup + closed forms vs 4-table lookup (the scoring kernel after / before)",
                               look4_s / after, 1, ">=", ours_s=after, baseline_s=look4_s, unit="x faster",
                               cpu_ratio=look4_cpu / (look2_cpu + ours_cpu),
                               closed_forms_vs_replaced_tables_cpu=ours_cpu / (look4_cpu - look2_cpu)),
        ],
        "metrics": {"states_per_s": rate, "ours_cpu_s": ours_cpu, "lookup4_s": look4_s, "lookup4_cpu_s": look4_cpu,
                    "lookup2_s": look2_s, "lookup2_cpu_s": look2_cpu, "sampling_s": old_s, "sampling_cpu_s": old_cpu,
                    "sampling_above_exact_max": sampled_above, "table_vs_exact": table_err,
                    "cubic_solves_per_state": solves,
                    "numba_threads": numba.get_num_threads(), "load_average_1min": load},
    }


if __name__ == "__main__":
    main()
