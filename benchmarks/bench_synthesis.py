"""Synthesis: HOCBF-HJ vs WC-HJ solve time on the same grid and horizon, plus compile time.

    python benchmarks/bench_synthesis.py [--quick] [--json PATH]

Both concepts run ``reach.solve_tube`` (WENO3 + RK3, global Lax-Friedrichs, the shipped domain)
on one grid. The solve time compared is every time step after the first; the first step's
excess over a steady step is reported as compile time. HOCBF-HJ uses the shipped parameter
file's family with the provisional linear alpha (p = 2) so that the constraint binds; the
ratio does not depend on the parameter values (the enumeration is branch-free). Also timed: the
Hamiltonian alone on 200,000 random (state, gradient) pairs, HOCBF-HJ with its state-only
terms precomputed (what the solver runs) and the reference enumeration that recomputes them.
No timing is asserted.
"""

from __future__ import annotations

import time

import numpy as np

from _common import comparison, emit, parser

PARAMS = {"family": "linear", "alpha1": [2.0], "alpha2": [2.0]}


def _hamiltonian_ns(n: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    from loganalytics import reach
    from loganalytics.spec import ConceptSpec

    spec = ConceptSpec()
    lo, hi, _ = reach.grid_preset("default")
    rng = np.random.default_rng(seed)
    s = jnp.asarray(rng.uniform(lo, hi, (n, 6)), jnp.float32)
    p = jnp.asarray(rng.normal(size=(n, 6)), jnp.float32)
    wc, hg = reach.make_game("wc-hj", spec), reach.make_game("hocbf-hj", spec, PARAMS)
    aug = jnp.concatenate([s, jax.jit(jax.vmap(hg.state_terms))(s)], -1)
    runs = {
        "wc-hj": (jax.jit(jax.vmap(lambda x, q: wc.hamiltonian(x, 0.0, 0.0, q))), s),
        "hocbf-hj": (jax.jit(jax.vmap(lambda x, q: hg.hamiltonian(x, 0.0, 0.0, q))), aug),
        "hocbf-hj (recomputing state terms)": (jax.jit(jax.vmap(lambda x, q: hg.solve_game(x, q)[0])), s),
    }
    out = {}
    for name, (fn, x) in runs.items():
        fn(x, p).block_until_ready()
        best = np.inf
        for _ in range(5):
            start = time.perf_counter()
            fn(x, p).block_until_ready()
            best = min(best, time.perf_counter() - start)
        out[name] = best / n * 1e9
    return out


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    import jax

    from loganalytics import reach
    from loganalytics.spec import ConceptSpec

    shape = (9, 7, 3, 5, 3, 5) if args.quick else (21, 9, 5, 7, 5, 7)
    horizon = 0.3 if args.quick else 1.0
    spec = ConceptSpec()
    lo, hi, _ = reach.grid_preset("default")
    info = {}
    for concept in ("wc-hj", "hocbf-hj"):
        game = reach.make_game(concept, spec, PARAMS if concept == "hocbf-hj" else None)
        _, info[concept] = reach.solve_tube(game, lo, hi, shape, horizon, "high")
        i = info[concept]
        print(f"{concept:9s}: solve {i['steady_s']:.2f} s over {i['n_steps'] - 1} steps, first step "
              f"{i['step_median_s'] + i['compile_s']:.2f} s (compile ~{i['compile_s']:.2f} s)")
    ratio = info["hocbf-hj"]["steady_s"] / info["wc-hj"]["steady_s"]
    ham = _hamiltonian_ns(20_000 if args.quick else 200_000, args.seed)
    ham_ratio = ham["hocbf-hj"] / ham["wc-hj"]
    print(f"HOCBF-HJ / WC-HJ solve time: {ratio:.2f} (target <= 1.5); Hamiltonian alone: "
          + ", ".join(f"{k} {v:.0f} ns" for k, v in ham.items()))
    emit(
        {
            "benchmark": "synthesis",
            "quick": args.quick,
            "params": {"grid": list(shape), "horizon_s": horizon, "accuracy": "high", "hocbf_params": PARAMS,
                       "seed": args.seed, "device": str(jax.devices()[0])},
            "comparisons": [
                comparison("HOCBF-HJ vs WC-HJ solve time", ratio, 1.5, "<=", ours_s=info["hocbf-hj"]["steady_s"],
                           baseline_s=info["wc-hj"]["steady_s"], unit="x the WC-HJ time",
                           compile_s={k: v["compile_s"] for k, v in info.items()}),
                comparison("HOCBF-HJ vs WC-HJ Hamiltonian", ham_ratio, 1.5, "<=", unit="x the WC-HJ time",
                           ns_per_state=ham),
            ],
            "metrics": {k: {m: v[m] for m in ("steady_s", "compile_s", "n_steps", "step_median_s")}
                        for k, v in info.items()},
        },
        args.json,
    )


if __name__ == "__main__":
    main()
