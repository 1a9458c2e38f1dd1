"""Learning from demonstrations.

- :mod:`loganalytics.learn.hocbf`    HOCBF alpha parameters from demonstrations (paper eq. "hocbf learning")
- :mod:`loganalytics.learn.planner`  the HOCBF-CLF QP planner of Xiao & Belta (makes toy demonstrations)
- :mod:`loganalytics.learn.qp`       exact active-set solution of tiny convex QPs (the planner's)
- :mod:`loganalytics.learn.toy`      the circular-obstacle study (paper §VI-A, Fig. 3)
- :mod:`loganalytics.learn.demos`    pairwise demonstrations from agent-state frames (``learn hocbf``)

Submodules are imported on use so ``import loganalytics.learn`` stays light (no JAX).
"""

import importlib

_SUBMODULES = {"hocbf", "planner", "qp", "toy", "demos"}


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
