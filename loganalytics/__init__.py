"""loganalytics: data-driven AV safety concepts and batch scoring of driving logs.

The Python API, at the top level (examples in :mod:`loganalytics.api`):

- ``import_log(path, format="auto") -> ImportedLog``  a log as a polars frame (``.frame``) and ``.meta``
- ``load_tables(directory=None) -> TableSet``         the value tables (default: the shipped ones)
- ``score(log, tables=None) -> polars.DataFrame``     every ordered pair of every frame, scored
- ``percentiles(scored) -> polars.DataFrame``         paper Table III
- ``events(scored) -> polars.DataFrame``              one row per unsafe episode per concept
- ``report(scored, out) -> list[Path]``               the report directory (tables and dashboard)
- ``timeline(scored, log, save=None, serve=False)``   a rerun timeline of a scored log
- ``synthesize(concept, ...) -> ValueTable``          solve a concept into a value table

Submodules (all imported on first use, so ``import loganalytics`` stays light):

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
- :mod:`loganalytics.resources` where the shipped data is found

``score``, ``report`` and ``events`` are each both: the module, and (called) the API function.
"""

import importlib

__version__ = "0.1.0"

#: The API functions: name -> ``"module:function"`` that defines it.
API = {
    "import_log": "loganalytics.io:import_log",
    "load_tables": "loganalytics.api:load_tables",
    "score": "loganalytics.api:score",
    "percentiles": "loganalytics.api:percentiles",
    "events": "loganalytics.api:events",
    "report": "loganalytics.api:report",
    "timeline": "loganalytics.api:timeline",
    "synthesize": "loganalytics.reach:synthesize",
}

_SUBMODULES = {
    "spec", "dynamics", "hocbf", "reach", "tables", "io", "pairs", "learn", "score", "report", "viz",
    "errors", "atomic", "resources", "api", "events",
}

__all__ = [*API, "API", "__version__"]


def __getattr__(name: str):
    if name in _SUBMODULES:  # score and report: the modules, which are callable as their API function
        return importlib.import_module(f"loganalytics.{name}")
    if name in API:
        module, function = API[name].split(":")
        return getattr(importlib.import_module(module), function)
    raise AttributeError(f"module 'loganalytics' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *API, *_SUBMODULES})
