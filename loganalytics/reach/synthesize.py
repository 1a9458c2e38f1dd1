"""Synthesis: solve the backward reachable tube of one concept into a :class:`ValueTable`.

``V(s, 0) = l(s)`` and ``dV/dt + min(0, H(s, grad V)) = 0`` for ``t`` from 0 to ``-T``
(docs/design.md §6), with ``hj_reachability``'s upwind schemes and TVD Runge-Kutta integrators, on a
grid in the relative-speed chart (:mod:`loganalytics.reach.games`) with our local-local
Lax-Friedrichs dissipation (:func:`loganalytics.reach.games.local_local_lf`, a gradient-aware
bound); the table holds ``V(s, -T)``. The solve runs as a loop of
``hj.step`` calls over a uniform output-time grid so that the caller sees a progress bar
per step with an ETA; the step is compiled once per (concept, spec, params, grid shape).
JAX places the arrays on its default device: a GPU when it sees one, else the CPU.
"""

from __future__ import annotations

import contextlib
import math
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.reach import grids
from loganalytics.spec import ConceptSpec, as_spec

CONCEPTS = ("wc-hj", "hocbf-hj", "brake", "constant")
ACCURACIES = ("low", "medium", "high", "very_high")
STEP_SECONDS = 0.05  # output-time spacing of the progress loop (the solver sub-steps by CFL)


def default_params_path() -> Path:
    """The learned-parameter JSON the shipped HOCBF-HJ table is built from."""
    from loganalytics.tables import default_dir

    return default_dir() / "hocbf_params.json"


def resolve_params(params: Mapping[str, Any] | str | Path | None) -> dict[str, Any]:
    """A learned-parameter mapping from a mapping, a JSON path, or None (the shipped file)."""
    from loganalytics import hocbf

    if params is None:
        params = default_params_path()
    if isinstance(params, (str, Path)):
        return hocbf.load_params(params)
    return hocbf.validate_params(params, degree=2)


def make_game(concept: str, spec: ConceptSpec, params: Mapping[str, Any] | None = None, chart: str = grids.CHART,
              fallback: str = "wc"):
    """The ``hj.Dynamics`` of a concept in ``chart``: WorstCaseGame, HocbfGame (``fallback``: its rule where
    ``U~_B`` is empty, "wc" or "least-violation") or FixedControlGame."""
    from loganalytics.reach.fixed import FixedControlGame
    from loganalytics.reach.games import WorstCaseGame
    from loganalytics.reach.hocbf_game import AlphaParams, HocbfGame

    if concept == "wc-hj":
        return WorstCaseGame(spec=spec, chart=chart)
    if concept == "hocbf-hj":
        if params is None:
            raise ValueError("concept 'hocbf-hj' needs learned HOCBF parameters")
        return HocbfGame(spec=spec, chart=chart, params=AlphaParams.from_mapping(params), fallback_rule=fallback)
    if concept in ("brake", "constant"):
        return FixedControlGame(spec=spec, chart=chart, brake=concept == "brake")
    raise ValueError(f"unknown concept {concept!r}; choose one of {CONCEPTS}")


DISSIPATIONS = ("local-local", "global")


def solver_settings(accuracy: str, dissipation: str = "local-local"):
    """hj settings: ``dissipation`` "local-local" (ours, per-node gradient boxes) or "global" (hj's GLF)."""
    import hj_reachability as hj

    from loganalytics.reach.games import local_local_lf

    if accuracy not in ACCURACIES:
        raise ValueError(f"unknown accuracy {accuracy!r}; choose one of {ACCURACIES}")
    if dissipation not in DISSIPATIONS:
        raise ValueError(f"unknown dissipation {dissipation!r}; choose one of {DISSIPATIONS}")
    scheme = local_local_lf if dissipation == "local-local" else hj.artificial_dissipation.global_lax_friedrichs
    return hj.SolverSettings.with_accuracy(accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube,
                                           artificial_dissipation_scheme=scheme)


def initial_values(grid, spec: ConceptSpec):
    """``l(s) = (dx/a)^2 + (dy/b)^2 - 1`` on the grid (float32)."""
    a, b = spec.ellipse
    s = grid.states
    return (s[..., 0] / a) ** 2 + (s[..., 1] / b) ** 2 - 1.0


def solve_tube(
    game,
    lo,
    hi,
    shape: Sequence[int],
    horizon: float,
    accuracy: str = "high",
    on_step: Callable[[int, int], None] | None = None,
    dissipation: str = "local-local",
    heading_bc: str = "constant",
) -> tuple[np.ndarray, dict[str, Any]]:
    """``V(s, -horizon)`` of ``game`` on a grid in ``game.chart``; returns ``(values float32, timing info)``.

    ``on_step(done, total)`` is called after each output step (for progress bars).
    ``dissipation`` and ``heading_bc`` (:func:`solver_settings`, :func:`grids.hj_grid`) exist for comparisons.
    """
    import hj_reachability as hj
    import jax

    grid = grids.hj_grid(lo, hi, shape, heading_bc)
    values = initial_values(grid, game.spec)
    if hasattr(game, "state_terms"):
        # Gradient-independent Hamiltonian terms, once per node, ride along as extra state columns.
        terms = jax.jit(jax.vmap(lambda s: game.state_terms(game.to_physical(s))))(grid.states.reshape(-1, 6))
        grid = grid.replace(states=jax.numpy.concatenate([grid.states, terms.reshape(grid.shape + (-1,))], -1))
    settings = solver_settings(accuracy, dissipation)
    n_steps = max(1, math.ceil(horizon / STEP_SECONDS - 1e-9))
    times = np.linspace(0.0, -horizon, n_steps + 1)
    step_s = []
    for k in range(n_steps):
        start = time.perf_counter()
        values = hj.step(settings, game, grid, float(times[k]), values, float(times[k + 1]), progress_bar=False)
        values.block_until_ready()
        step_s.append(time.perf_counter() - start)
        if on_step is not None:
            on_step(k + 1, n_steps)
    out = np.asarray(values, np.float32)
    steady = float(np.median(step_s[1:])) if n_steps > 1 else step_s[0]
    info = {
        "accuracy": accuracy,
        "n_steps": n_steps,
        "step_seconds": STEP_SECONDS,
        "cfl_number": float(settings.CFL_number),
        "solve_s": float(sum(step_s)),
        "compile_s": max(0.0, step_s[0] - steady),
        "step_median_s": steady,
        "steady_s": float(sum(step_s[1:])),  # every step after the first (which also compiles)
        "device": str(jax.devices()[0]),
        "chart": game.chart,
        "dissipation": {"local-local": "local-local Lax-Friedrichs, gradient-aware bound" if game.GRADIENT_AWARE
                        else "local-local Lax-Friedrichs, full-box bound",
                        "global": "global Lax-Friedrichs (hj_reachability)"}[dissipation],
        "heading_boundary": {"linear": "linear extrapolation", "away": "extrapolate away from zero",
                             "all-linear": "linear extrapolation (every axis)",
                             "constant": "constant extrapolation (zero normal derivative)"}[heading_bc],
    }
    return out, info


def fallback_count(game, lo, hi, shape) -> int:
    """Grid states where HOCBF-HJ's contender set ``U~_B(s)`` is empty (WC fallback)."""
    import jax

    grid = grids.hj_grid(lo, hi, shape)
    states = grid.states.reshape(-1, 6)
    return int(jax.jit(jax.vmap(lambda s: game.fallback(game.to_physical(s))))(states).sum())


def node_states(axes, chart: str = grids.CHART) -> np.ndarray:
    """Physical states (M, 6) float64 of a grid's nodes in C order (``axes`` in ``chart``)."""
    from loganalytics.tables.table import from_chart

    return from_chart(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 6), chart)


def closed_form_check(concept: str, axes, values: np.ndarray, spec: ConceptSpec,
                      chart: str = grids.CHART) -> dict[str, float]:
    """Solver accuracy of a fixed-control table against its closed form, over all grid points."""
    from loganalytics.reach.closed_form import closed_form_value

    mesh = node_states(axes, chart)
    exact = closed_form_value(concept, mesh, spec)
    err = np.abs(values.reshape(-1).astype(np.float64) - exact)
    far = np.abs(exact) > 0.25
    agree = np.sign(values.reshape(-1)[far]) == np.sign(exact[far])
    return {
        "mean_abs_error": float(err.mean()),
        "max_abs_error": float(err.max()),
        "sign_agreement_abs_gt_0.25": float(agree.mean()) if far.any() else 1.0,
        "unsafe_fraction_solver": float(np.mean(values < 0)),
        "unsafe_fraction_closed_form": float(np.mean(exact < 0)),
    }


@contextlib.contextmanager
def _progress(label: str, enabled: bool = True):
    """Yield an ``on_step(done, total)`` callback: a rich bar with ETA on a terminal, one
    plain ``label: step k/n, elapsed, ETA`` line per step on stderr otherwise (log files)."""
    if not enabled:
        yield None
        return
    from rich.console import Console

    console = Console(stderr=True)
    if not console.is_terminal:
        start = time.perf_counter()

        def log_step(done: int, total: int) -> None:
            elapsed = time.perf_counter() - start
            eta = elapsed / done * (total - done)
            print(f"{label}: time step {done}/{total}, elapsed {elapsed:.0f} s, ETA {eta:.0f} s", file=sys.stderr,
                  flush=True)

        yield log_step
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(), TextColumn("time steps"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(label, total=None)
        yield lambda done, total: bar.update(task, completed=done, total=total)


def synthesize(
    concept: str,
    spec: ConceptSpec | Mapping[str, Any] | None = None,
    grid: str | Sequence[int] = "default",
    params: Mapping[str, Any] | str | Path | None = None,
    accuracy: str = "high",
    progress: bool = True,
    horizon: float | None = None,
    check_closed_form: bool = True,
    method: str = "hj",
    chart: str = grids.CHART,
    dissipation: str = "local-local",
    heading_bc: str = "constant",
    build_command: str | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
    fallback: str = "wc",
):
    """Solve one concept into a :class:`loganalytics.tables.ValueTable`.

    ``grid``: a preset name (:data:`grids.PRESETS`), ``"n1,...,n6"`` or 6 node counts (on the
    default preset's domain). ``box``: ``(lo (6,), hi (6,))`` bounds of the grid in ``chart``'s
    coordinates (m, m, rad, m/s, rad, m/s), used instead of the default domain with ``grid``'s node
    counts (the hook the oracles of :mod:`loganalytics.reach.verify` solve on a table's own box with).
    ``params``: the learned HOCBF parameters for ``"hocbf-hj"`` (a
    mapping or a JSON path; None reads ``value_tables/hocbf_params.json``); ignored otherwise.
    ``horizon`` overrides ``spec.horizon`` (s). Brake and Constant tables record their error
    against the closed form in ``metadata["closed_form_check"]``. ``method="closed-form"``
    (Brake and Constant only) evaluates the exact open-loop value at the grid nodes instead
    of solving the PDE (seconds instead of minutes). ``chart`` ("relative": the last axis is
    ``dv = v_b - v_a``, or "physical"), ``dissipation`` and ``heading_bc`` exist for comparisons:
    a "physical" grid without ``box`` uses :data:`grids.PHYSICAL_DOMAIN` with the preset's node counts.
    ``build_command``: the command line that made the table, recorded as ``metadata["build_command"]``.
    ``fallback`` (hocbf-hj): "wc" (the paper's) or "least-violation" where ``U~_B`` is empty, recorded as
    ``metadata["fallback"]``.
    """
    from loganalytics import __version__
    from loganalytics.tables import ValueTable

    spec = as_spec(spec)
    if horizon is not None:
        spec = spec.replace(horizon=float(horizon))
    if concept not in CONCEPTS:
        raise ValueError(f"unknown concept {concept!r}; choose one of {CONCEPTS}")
    if method not in ("hj", "closed-form"):
        raise ValueError(f"unknown method {method!r}; choose 'hj' or 'closed-form'")
    if method == "closed-form" and concept not in ("brake", "constant"):
        raise ValueError(f"concept {concept!r} has no closed form; only 'brake' and 'constant' do")
    lo, hi, shape, label = grids.parse_grid(grid)
    if chart not in ("relative", "physical"):
        raise ValueError(f"unknown chart {chart!r}; choose 'relative' or 'physical'")
    if box is not None:
        lo, hi = check_box(box)
        label = ",".join(map(str, shape))  # the node counts only: a preset's name would claim its domain
    elif chart == "physical":
        lo, hi = (np.array(b, np.float64) for b in grids.PHYSICAL_DOMAIN)
    if method == "closed-form":
        return _closed_form_table(concept, spec, lo, hi, shape, label, chart, build_command)
    table_params = resolve_params(params) if concept == "hocbf-hj" else None
    game = make_game(concept, spec, table_params, chart, fallback)

    wall = time.perf_counter()
    with _progress(concept, enabled=progress) as on_step:
        values, info = solve_tube(game, lo, hi, shape, spec.horizon, accuracy, on_step=on_step,
                                  dissipation=dissipation, heading_bc=heading_bc)
    axes = grids.axes_of(lo, hi, shape)
    metadata: dict[str, Any] = {
        "method": "hj",
        "solver": "hj_reachability " + _hj_version(),
        "scheme": {"low": "first order + RK1", "medium": "ENO2 + RK2", "high": "WENO3 + RK3",
                   "very_high": "WENO5 + RK3"}[accuracy],
        "hamiltonian_postprocessor": "backwards_reachable_tube (min(0, H))",
        **info,
        "grid_preset": label,
        "grid": {"lo": lo.tolist(), "hi": hi.tolist(), "shape": list(shape)},
        "tool_version": __version__,
        "host": platform.node(),
    }
    if concept == "hocbf-hj":
        n_fb = fallback_count(game, lo, hi, shape)
        metadata["fallback_states"] = n_fb
        metadata["fallback_fraction"] = n_fb / int(np.prod(shape))
        metadata["fallback"] = {"wc": "wc (WC-HJ Hamiltonian where U~_B is empty)",
                                "least-violation": "least-violation (constraint relaxed by max(0, -max(G u_A + H u_B"
                                                   " + c)) where U~_B is empty)"}[fallback]
    if concept in ("brake", "constant") and check_closed_form:
        metadata["closed_form_check"] = closed_form_check(concept, axes, values, spec, chart)
    metadata["wall_time_s"] = time.perf_counter() - wall
    if build_command is not None:
        metadata["build_command"] = build_command
    return ValueTable(concept=concept, axes=axes, values=values, spec=spec.to_dict(), params=table_params,
                      metadata=metadata, chart=chart)


def check_box(box) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (6,), hi (6,))`` float64 of a grid box ``(lo, hi)``; ValueError unless finite with lo < hi per axis."""
    try:
        lo, hi = (np.asarray(b, np.float64) for b in box)
    except (TypeError, ValueError):
        raise ValueError(f"grid box must be a (lo, hi) pair of 6 numbers each, got {box!r}") from None
    if lo.shape != (6,) or hi.shape != (6,):
        raise ValueError(f"grid box needs 6 lower and 6 upper bounds, got shapes {lo.shape} and {hi.shape}")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all()):
        raise ValueError(f"grid box needs finite bounds with lo < hi on every axis, got {lo.tolist()} .. {hi.tolist()}")
    return lo, hi


def _closed_form_table(concept, spec, lo, hi, shape, label, chart, build_command=None):
    from loganalytics import __version__
    from loganalytics.reach.closed_form import closed_form_value
    from loganalytics.tables import ValueTable

    wall = time.perf_counter()
    axes = grids.axes_of(lo, hi, shape)
    values = closed_form_value(concept, node_states(axes, chart), spec).astype(np.float32).reshape(shape)
    metadata = {
        "method": "closed-form",
        "solver": "exact min of l over [0, T], per motion piece in closed form (reach.closed_form)",
        "grid_preset": label,
        "grid": {"lo": lo.tolist(), "hi": hi.tolist(), "shape": list(shape)},
        "chart": chart,
        "tool_version": __version__,
        "host": platform.node(),
        "wall_time_s": time.perf_counter() - wall,
        **({"build_command": build_command} if build_command is not None else {}),
    }
    return ValueTable(concept=concept, axes=axes, values=values, spec=spec.to_dict(), params=None, metadata=metadata,
                      chart=chart)


def _hj_version() -> str:
    import hj_reachability as hj

    return hj.__version__
