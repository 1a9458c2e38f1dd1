"""``loganalytics learn hocbf`` as a function: HOCBF alpha parameters from demonstration logs.

Every input log (any format :mod:`loganalytics.io` reads) gives one sample per frame in which
the ego and the contender both appear (:func:`loganalytics.learn.demos.pair_demonstrations`);
the samples of all logs are fitted together (:func:`loganalytics.learn.hocbf.fit`), the fit is
evaluated on them, and the parameters are saved with that record
(:func:`loganalytics.hocbf.save_params`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from loganalytics.learn.hocbf import PAPER_BETAS


@dataclasses.dataclass(frozen=True)
class LearnedHOCBF:
    """What :func:`hocbf_from_logs` wrote to ``path``: the fit (:class:`loganalytics.learn.hocbf.FitResult`),
    its metrics on the samples (:func:`loganalytics.learn.hocbf.evaluate`) and the samples' counts."""

    path: Path
    result: Any
    metrics: dict[str, Any]
    counts: dict[str, Any]


def hocbf_from_logs(demos: Sequence[str | os.PathLike], out: str | os.PathLike, *, family: str, ego: int = 1,
                    other: int | None = None, contender: str = "given", predictions: str | os.PathLike | None = None,
                    sigmas: float = 3.0, window: tuple[float, float] | None = (20.0, 8.0), steps: int = 150_000,
                    lr: float = 1e-3, betas: Sequence[float] = PAPER_BETAS, tol: float = 1e-5,
                    batch_size: int | None = None, seed: int = 0, spec=None, format: str = "auto",
                    progress: bool = True) -> LearnedHOCBF:
    """Learn ``family``'s alpha parameters from the (``ego``, ``other``) pairs of ``demos`` and write them to ``out``.

    ``contender``: ``given`` (its logged control), ``box`` (the worst case over the spec's bounds)
    or ``interval`` (the worst case over ``predictions`` mean +- ``sigmas`` std). ``window``:
    keep samples with ``|dx| <= wx`` and ``|dy| <= wy`` m (None: every frame). ``spec``: a
    :class:`~loganalytics.spec.ConceptSpec` (default: the built-in one). The rest as
    :func:`loganalytics.learn.hocbf.fit`.
    """
    from loganalytics import hocbf, io
    from loganalytics.learn import demos as demo_mod
    from loganalytics.learn import hocbf as learn
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    parts = [demo_mod.pair_demonstrations(io.read_log(path, format=format), ego=ego, other=other, contender=contender,
                                          predictions=predictions, sigmas=sigmas, spec=spec, window=window,
                                          source=path)
             for path in demos]
    data = demo_mod.concat(parts)
    system, barrier = hocbf.pairwise_system(spec), hocbf.pairwise_barrier(spec)
    description = f"{len(demos)} file(s), ego {ego}, contender {other if other is not None else 'other'}, {data.counts}"
    result = learn.fit(data.states, data.u_a, barrier=barrier, system=system, family=family, u_b=data.u_b,
                       betas=tuple(betas), lr=lr, steps=steps, seed=seed, tol=tol, batch_size=batch_size,
                       description=description, progress=progress)
    metrics = learn.evaluate(result.params, data.states, data.u_a, barrier=barrier, system=system, u_b=data.u_b)
    path = hocbf.save_params(out, result.params, spec=spec.to_dict(), demos=[str(p) for p in demos],
                             demo_counts=data.counts, fit_metrics=metrics)
    return LearnedHOCBF(Path(path), result, metrics, data.counts)
