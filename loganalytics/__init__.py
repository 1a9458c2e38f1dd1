"""loganalytics: data-driven AV safety concepts and batch scoring of driving logs.

Submodules (imported on use, so ``import loganalytics`` stays light):

- :mod:`loganalytics.spec`      the concept spec (physical bounds)
- :mod:`loganalytics.dynamics`  simple car and 6-D pairwise joint dynamics (JAX)
- :mod:`loganalytics.hocbf`     HOCBF psi chain, alpha families, pairwise constraint
- :mod:`loganalytics.reach`     HJ synthesis of the four safety concepts
- :mod:`loganalytics.tables`    value tables: on-disk format, fast lookup
- :mod:`loganalytics.io`        log importers (NGSIM, traffic-weaving, MCAP)
- :mod:`loganalytics.pairs`     pair extraction into joint states
- :mod:`loganalytics.learn`     HOCBF learning and the CVAE contender predictor
- :mod:`loganalytics.score`     batch scoring of logs against value tables
- :mod:`loganalytics.report`    percentile tables, confusion matrices, dashboards
- :mod:`loganalytics.viz`       plotly figures and rerun timelines
"""

import importlib

__version__ = "0.1.0"

_SUBMODULES = {
    "spec", "dynamics", "hocbf", "reach", "tables", "io", "pairs", "learn", "score", "report", "viz",
    "errors", "atomic",
}


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"loganalytics.{name}")
    raise AttributeError(f"module 'loganalytics' has no attribute {name!r}")
