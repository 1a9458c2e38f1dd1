"""The hyperparameter sweep of paper Table I and the rule that picks the shipped HOCBF.

Grid (Table I): b1 = 1, b2 in {0, 0.001, 0.01, 0.1}, b3 in {0, 0.1, 1}, b4 = b2,
b5 in {0.1, 0.001}, alpha in {linear, lc}, Adam with lr 1e-3, 10,000 steps: 48 configurations.
Each family's configurations are learned at once with :func:`loganalytics.learn.hocbf.fit_many`
(vmapped). Every candidate is scored on HELD-OUT trials:

- ``sat``: the fraction of held-out human states whose HOCBF constraint holds with the
  contender at its worst case inside D_pred AND whose effective CBF ``psi_1 >= 0``;
- ``admitted``: the fraction of a reference region of joint states that the concept admits:
  ``psi_1 >= 0`` and the ego has a feasible reply against the worst-case contender in its box,
  ``max_{u_A in U_A} G u_A + min_{u_B in U_B} H u_B + c >= 0``. The region is the scorer's
  window and the paper's volumetric-comparison ranges: dx in [-20, 20] m, dy in [-8, 8] m,
  theta in [-0.4 pi, 0.4 pi], v in [15, 30] m/s, sampled uniformly (seeded).

Selection rule: the score is ``J = sat - admitted`` (how much more often a demonstrated state is
admitted than a random state of the region; a trivially steep alpha admits almost every state
outside the collision ellipse, so its J is near 0 however well it "fits"). Candidates with
``sat >= min_sat`` (default 0.9) are eligible; the eligible candidate with the largest J wins
(ties: larger sat). When none is eligible, the largest J overall wins and the result is flagged.
A reference candidate with a steep linear alpha (``p = 100``, not trained) is scored alongside.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TABLE1 = {"b2": (0.0, 0.001, 0.01, 0.1), "b3": (0.0, 0.1, 1.0), "b5": (0.1, 0.001), "families": ("linear", "lc")}
STEEP_REFERENCE = {"family": "linear", "alpha1": [100.0], "alpha2": [100.0]}
REGION = {"dx": (-20.0, 20.0), "dy": (-8.0, 8.0), "heading": (-0.4 * math.pi, 0.4 * math.pi), "speed": (15.0, 30.0)}


def table1_grid(b2: Sequence[float] = TABLE1["b2"], b3: Sequence[float] = TABLE1["b3"],
                b5: Sequence[float] = TABLE1["b5"],
                families: Sequence[str] = TABLE1["families"], lr: float = 1e-3) -> list[dict[str, Any]]:
    """Configurations ``{"family", "betas": (1, b2, b3, b2, b5), "lr"}`` of the Table I grid (b4 = b2)."""
    return [{"family": fam, "betas": (1.0, float(x2), float(x3), float(x2), float(x5)), "lr": float(lr)}
            for fam, x2, x3, x5 in itertools.product(families, b2, b3, b5)]


def region_samples(n: int = 20_000, seed: int = 0, region: Mapping[str, tuple[float, float]] = REGION) -> np.ndarray:
    """Uniform joint states (n, 6) in the reference region (seeded)."""
    rng = np.random.default_rng(seed)
    lo = np.array([region["dx"][0], region["dy"][0], region["heading"][0], region["speed"][0], region["heading"][0],
                   region["speed"][0]])
    hi = np.array([region["dx"][1], region["dy"][1], region["heading"][1], region["speed"][1], region["heading"][1],
                   region["speed"][1]])
    return (lo + (hi - lo) * rng.random((n, 6))).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _terms_fn(family: str, spec_items: tuple):
    import jax

    from loganalytics import hocbf as core
    from loganalytics.spec import ConceptSpec

    spec = ConceptSpec.from_dict(dict(spec_items))
    fam, system, barrier = core.alpha_family(family), core.pairwise_system(spec), core.pairwise_barrier(spec)

    def one(p, x):
        return core.constraint_terms(x, barrier, system,
                                     [functools.partial(fam.fn, p[0]), functools.partial(fam.fn, p[1])])

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _spec_key(spec) -> tuple:
    from loganalytics.spec import as_spec

    return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in sorted(as_spec(spec).to_dict().items()))


def admitted_fraction(params: Mapping[str, Any], samples: np.ndarray, spec=None) -> float:
    """Fraction of ``samples`` (n, 6) with ``psi_1 >= 0`` and a feasible ego reply to the worst box contender."""
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    p = np.asarray([params["alpha1"], params["alpha2"]], np.float32)
    G, H, c, psi = (np.asarray(a, np.float64) for a in _terms_fn(params["family"], _spec_key(spec))(p, samples))
    lo_a, hi_a = np.array([spec.steer_bounds_a, spec.accel_bounds_a], np.float64).T
    lo_b, hi_b = np.array([spec.steer_bounds_b, spec.accel_bounds_b], np.float64).T
    best_ego = np.maximum(G * lo_a, G * hi_a).sum(1)
    worst_b = np.minimum(H * lo_b, H * hi_b).sum(1)
    return float(np.mean((psi >= 0) & (best_ego + worst_b + c >= 0)))


@dataclasses.dataclass(frozen=True)
class SweepResult:
    table: Any  # polars DataFrame, one row per candidate (see run_sweep)
    params: list[dict[str, Any]]  # learned-parameter mapping per row (with training provenance)
    selected: int  # row index of the winner
    eligible_found: bool
    rule: str


RULE = ("eligible: held-out sat (constraint with the worst case in D_pred AND psi_1 >= 0) >= {min_sat}; "
        "winner: largest J = sat - admitted (admitted = fraction of the reference region the concept admits), "
        "ties by larger sat; if none is eligible the largest J overall wins (flagged)")


def select(table, min_sat: float) -> tuple[int, bool]:
    """Index of the winning row by the module's selection rule, and whether it was eligible."""
    sat, J = table["test_sat"].to_numpy(), table["J"].to_numpy()
    eligible = sat >= min_sat
    pool = np.flatnonzero(eligible) if eligible.any() else np.arange(len(sat))
    best = max(pool, key=lambda i: (J[i], sat[i]))
    return int(best), bool(eligible.any())


def run_sweep(train, test, grid: Sequence[Mapping[str, Any]], *, mode: str = "interval", steps: int = 10_000, spec=None,
              seed: int = 0, region_n: int = 20_000, min_sat: float = 0.9, tol: float = 0.0, chunk: int = 500,
              progress: bool = True, include_reference: bool = True, description: str | None = None) -> SweepResult:
    """Learn every configuration of ``grid`` on ``train`` (:class:`~loganalytics.learn.highway.PairData`)
    with the contender in ``mode``, score each on ``test`` and select (module docstring).

    Table columns: ``candidate, family, b1..b5, lr, steps, status, final_loss, alpha1, alpha2`` (JSON
    lists), ``train_sat``, ``test_sat_constraint``, ``test_sat_psi``, ``test_sat`` (both),
    ``test_median_slack``, ``test_median_psi``, ``admitted``, ``J``, ``eligible``, ``selected``.
    """
    import json

    import polars as pl

    from loganalytics import hocbf as core
    from loganalytics.learn import hocbf as learn
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    system, barrier = core.pairwise_system(spec), core.pairwise_barrier(spec)
    u_train, u_test = train.contender(mode, spec), test.contender(mode, spec)
    samples = region_samples(region_n, seed)
    families = list(dict.fromkeys(c["family"] for c in grid))
    fitted: list[tuple[Mapping[str, Any], Any]] = []
    for fam in families:
        cfgs = [c for c in grid if c["family"] == fam]
        results = learn.fit_many(train.states, train.u_a, barrier=barrier, system=system, family=fam, u_b=u_train,
                                 configs=[{"betas": c["betas"], "lr": c.get("lr", 1e-3), "seed": seed} for c in cfgs],
                                 steps=steps, tol=tol, chunk=min(chunk, steps), degree=2, progress=progress,
                                 description=description)
        fitted += list(zip(cfgs, results, strict=True))
    rows, params = [], []
    candidates = [(c, r.params, r) for c, r in fitted]
    if include_reference:
        candidates.append(({"family": "linear", "betas": (math.nan,) * 5, "lr": math.nan, "name": "steep-reference"},
                           dict(STEEP_REFERENCE), None))
    for i, (cfg, p, res) in enumerate(candidates):
        ev_test = learn.evaluate(p, test.states, test.u_a, barrier=barrier, system=system, u_b=u_test)
        ev_train = learn.evaluate(p, train.states, train.u_a, barrier=barrier, system=system, u_b=u_train)
        adm = admitted_fraction(p, samples, spec)
        b = cfg["betas"]
        rows.append({
            "candidate": cfg.get("name", f"{cfg['family']}-{i:02d}"), "family": cfg["family"],
            "b1": b[0], "b2": b[1], "b3": b[2], "b4": b[3], "b5": b[4], "lr": cfg["lr"],
            "steps": res.steps if res is not None else 0,
            "status": res.provenance["status"] if res is not None else "reference",
            "final_loss": res.final_loss if res is not None else math.nan,
            "alpha1": json.dumps([round(v, 6) for v in p["alpha1"]]),
            "alpha2": json.dumps([round(v, 6) for v in p["alpha2"]]),
            "train_sat": ev_train["frac_both"],
            "test_sat_constraint": ev_test["frac_constraint_satisfied"], "test_sat_psi": ev_test["frac_psi_nonneg"],
            "test_sat": ev_test["frac_both"], "test_median_slack": ev_test["median_slack"],
            "test_median_psi": ev_test["median_psi"], "admitted": adm, "J": ev_test["frac_both"] - adm,
        })
        params.append(p)
    table = pl.DataFrame(rows)
    best, found = select(table, min_sat)
    table = table.with_columns(
        (pl.col("test_sat") >= min_sat).alias("eligible"),
        (pl.int_range(pl.len()) == best).alias("selected"),
    )
    return SweepResult(table, params, best, found, RULE.format(min_sat=min_sat))


def compare_modes(train, test, config: Mapping[str, Any], *, steps: int, spec=None, seed: int = 0, tol: float = 0.0,
                  chunk: int = 500, progress: bool = True, modes: Sequence[str] = ("interval", "gt", "box")):
    """Re-learn one configuration with each contender mode; evaluate each on ``test`` in every mode.

    Returns a polars DataFrame: ``trained_with, evaluated_with, sat_constraint, sat_psi, sat, median_slack``
    plus the learned ``alpha1, alpha2``.
    """
    import json

    import polars as pl

    from loganalytics import hocbf as core
    from loganalytics.learn import hocbf as learn
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    system, barrier = core.pairwise_system(spec), core.pairwise_barrier(spec)
    rows = []
    for trained in modes:
        res = learn.fit(train.states, train.u_a, barrier=barrier, system=system, family=config["family"],
                        u_b=train.contender(trained, spec), betas=config["betas"], lr=config.get("lr", 1e-3),
                        steps=steps, seed=seed, tol=tol, chunk=min(chunk, steps), degree=2, progress=progress)
        for evaluated in modes:
            ev = learn.evaluate(res.params, test.states, test.u_a, barrier=barrier, system=system,
                                u_b=test.contender(evaluated, spec))
            rows.append({"trained_with": trained, "evaluated_with": evaluated,
                         "sat_constraint": ev["frac_constraint_satisfied"], "sat_psi": ev["frac_psi_nonneg"],
                         "sat": ev["frac_both"], "median_slack": ev["median_slack"],
                         "alpha1": json.dumps([round(v, 6) for v in res.params["alpha1"]]),
                         "alpha2": json.dumps([round(v, 6) for v in res.params["alpha2"]])})
    return pl.DataFrame(rows)


# -- the `learn sweep` pipeline: demos -> CVAE intervals -> split -> sweep -> files ------------
@dataclasses.dataclass(frozen=True)
class SweepData:
    """The held-out split of the sweep's demonstrations (human ego, robot contender, with D_pred)."""

    train: Any  # highway.PairData
    test: Any
    test_ids: list[str]
    split_source: str  # how the held-out trials were chosen
    dropped: int  # states without a prediction (no full history)
    metas: list[dict[str, Any]]  # the inputs' import metadata


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """What :func:`learn_sweep` wrote: the sweep, the mode comparison (or None), the sweep.json summary."""

    result: SweepResult
    comparison: Any | None
    summary: dict[str, Any]

    @property
    def winner(self) -> dict[str, Any]:
        return self.result.table.row(self.result.selected, named=True)


def held_out_trials(logs: Sequence[str], cvae_split: Mapping[str, Sequence[str]] | None, seed: int,
                    model_label: str) -> tuple[list[str], str]:
    """The held-out trials among ``logs`` and where the split came from.

    The CVAE's own split when it covers every log and leaves both a training and a held-out
    trial among them (so no trial the CVAE trained on is scored as held out); otherwise a seeded
    80/20 split by trial.
    """
    from loganalytics.learn import cvae

    split = cvae_split or {}
    train, test, logs = set(split.get("train", [])), set(split.get("test", [])), set(logs)
    if logs <= train | test and test & logs and train & logs:
        return sorted(test & logs), f"the CVAE's split ({model_label})"
    return cvae.split_logs(sorted(logs), 0.2, seed)[1], f"seeded 80/20 split by trial (seed {seed})"


def sweep_data(demos: Sequence[str | os.PathLike], net, model_label: str, seed: int = 0, notify=None) -> SweepData:
    """Read the demonstrations, predict D_pred with ``net`` (a loaded CVAE), keep the states that
    have a prediction and split them by trial (:func:`held_out_trials`); ``notify`` gets the
    importers' warning lines."""
    from loganalytics.errors import InputError
    from loganalytics.learn import highway

    frame, metas = highway.read_demos(demos, min_steps=net.config.history + 1, notify=notify)
    pred, _ = highway.predict_frame(net, frame, seed=seed)
    data = highway.pair_dataset(frame, pred)
    has_pred = np.isfinite(data.lo).all(1)
    data = data.select(has_pred)
    test_ids, source = held_out_trials(sorted(set(data.log_id)), net.meta.get("split"), seed, model_label)
    is_test = np.isin(data.log_id, test_ids)
    train, test = data.select(~is_test), data.select(is_test)
    if len(train) == 0 or len(test) == 0:
        raise InputError(None, "the sweep needs at least one training and one held-out trial")
    return SweepData(train, test, test_ids, source, int((~has_pred).sum()), metas)


def learn_sweep(demos: Sequence[str | os.PathLike], out: str | os.PathLike, grid: Sequence[Mapping[str, Any]], *,
                model: str | os.PathLike | None = None, mode: str = "interval", steps: int = 10_000,
                min_sat: float = 0.9, region_samples: int = 20_000, seed: int = 0, compare: bool = True,
                progress: bool = True, command: str | None = None, notify=None) -> SweepRun:
    """``loganalytics learn sweep``: Table I over ``grid`` (:func:`table1_grid`) on the traffic-weaving
    demonstrations, selected by the module's rule, written atomically to the folder ``out``:
    ``results.csv`` (one row per candidate), ``comparison.csv`` (the winner re-learned in each
    contender mode, with ``compare``), ``selected_params.json`` (with its training record and
    provenance) and ``sweep.json`` (everything recorded). ``model``: the CVAE folder for D_pred
    (default: the shipped one); ``notify`` gets the importers' warning lines and one line about the
    data before the long run;
    ``command`` is recorded as the provenance's command line.
    """
    from loganalytics import __version__, resources
    from loganalytics.learn import cvae, highway

    if mode not in highway.MODES:
        raise ValueError(f"mode must be one of {highway.MODES}, got {mode!r}")
    model_dir = Path(model) if model is not None else highway.default_model_dir()
    model_label = resources.portable(model_dir)
    net = cvae.load(model_dir)
    data = sweep_data(demos, net, model_label, seed, notify)
    if notify:
        notify(f"{len(grid)} configurations x {steps} steps; {len(data.train)} train / {len(data.test)} held-out human "
               f"states ({len(set(data.train.log_id))} / {len(data.test_ids)} trials, {data.split_source}); "
               f"{data.dropped} states without a {net.config.history}-frame history left out")
    desc = f"traffic-weaving human (agent {highway.HUMAN_ID}) vs robot (agent {highway.ROBOT_ID}), contender {mode}"
    result = run_sweep(data.train, data.test, grid, mode=mode, steps=steps, seed=seed, region_n=region_samples,
                       min_sat=min_sat, progress=progress, description=desc)
    win = result.table.row(result.selected, named=True)
    comparison = None
    if compare and win["candidate"] != "steep-reference":
        config = {"family": win["family"], "betas": tuple(win[k] for k in ("b1", "b2", "b3", "b4", "b5")),
                  "lr": win["lr"]}
        comparison = compare_modes(data.train, data.test, config, steps=steps, seed=seed, progress=progress)
    summary = {
        "tool_version": __version__, "rule": result.rule, "min_sat": min_sat, "eligible_found": result.eligible_found,
        "selected": win, "mode": mode, "steps": steps, "seed": seed, "region": REGION,
        "region_samples": region_samples, "split": {"source": data.split_source, "test": data.test_ids},
        "n_train": len(data.train), "n_test": len(data.test), "dropped_without_history": data.dropped,
        "cvae": {"model": model_label, "params_sha256": net.meta["params_sha256"]},
        "data": [{"source": m.get("source"), "format": m.get("format"), "content_sha256": m.get("content_sha256")}
                 for m in data.metas],
        "command": command,
    }
    run = SweepRun(result, comparison, summary)
    write_sweep(out, run)
    return run


def write_sweep(out: str | os.PathLike, run: SweepRun) -> Path:
    """The sweep's folder (see :func:`learn_sweep`), replaced atomically."""
    import json

    from loganalytics.atomic import atomic_dir
    from loganalytics.hocbf import save_params

    params = dict(run.result.params[run.result.selected])
    training = params.pop("training", None)
    provenance = {k: run.summary[k] for k in ("rule", "selected", "split", "cvae", "data", "command", "tool_version")}
    with atomic_dir(out) as tmp:
        run.result.table.write_csv(tmp / "results.csv")
        if run.comparison is not None:
            run.comparison.write_csv(tmp / "comparison.csv")
        save_params(tmp / "selected_params.json", params, training=training, provenance=provenance)
        (tmp / "sweep.json").write_text(json.dumps(run.summary, indent=2, sort_keys=True, default=str) + "\n")
    return Path(out)
