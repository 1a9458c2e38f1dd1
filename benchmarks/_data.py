"""Inputs of the benchmarks: seeded synthetic NGSIM raw-layout logs and the value tables to score with.

Logs come from the IO part's generator, :mod:`loganalytics.io.synthetic` (IDM car-following on a
6-lane, 1,650 ft section like I-80's study area, 10 Hz, about 140 vehicles per frame, slow-and-go
waves from 1 to 29 m/s), in the 18-column whitespace-separated feet layout of the original
``trajectories-*.txt`` files. Same seed, same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

from loganalytics.tables import KNOWN_CONCEPTS as CONCEPTS


def ngsim_raw(path: Path, n_rows: int, seed: int = 0) -> Path:
    """Write at least ``n_rows`` rows of seeded synthetic NGSIM raw data to ``path`` (io.synthetic.write)."""
    from loganalytics.io import synthetic

    return Path(synthetic.write(path, n_rows, seed))


def tables_dir(given: Path | None, tmp: Path) -> tuple[Path, str]:
    """The tables to score with and what they are: ``given``, else ``$LOGANALYTICS_TABLES``, else the shipped
    ``value_tables/`` when it holds all four concepts, else stand-ins built in ``tmp``.

    Stand-ins (only until the shipped tables exist) have the shipped grid (``reach.grid_preset("default")``)
    and, for every concept name, the Constant concept's closed-form values on it: a lookup costs the
    same whatever the values, so throughput figures carry over; the safety numbers do not.
    """
    import os

    import numpy as np

    from loganalytics import reach, tables
    from loganalytics.reach import closed_form
    from loganalytics.spec import ConceptSpec

    if given is None and os.environ.get("LOGANALYTICS_TABLES"):
        given = Path(os.environ["LOGANALYTICS_TABLES"])
    if given is not None:
        return Path(given), f"given: {given}"
    shipped = tables.default_dir()
    if set(CONCEPTS) <= {p.stem for p in shipped.glob("*.npz")}:
        from loganalytics import resources

        return shipped, f"shipped: {resources.portable(shipped)}"  # recorded in perf_results*.json
    lo, hi, shape = reach.grid_preset("default")
    axes = tuple(np.linspace(a, b, n) for a, b, n in zip(lo, hi, shape, strict=True))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)
    values = closed_form.constant_value(grid).reshape(shape).astype(np.float32)
    out = tmp / "stand_in_tables"
    for concept in CONCEPTS:
        tables.save(tables.ValueTable(concept, axes, values, ConceptSpec().to_dict(),
                                      metadata={"stand_in": "benchmark stand-in: Constant closed form on the "
                                                            "default grid"}), out)
    return out, f"stand-in: default grid {list(shape)}, Constant closed-form values under all four names"


def scored_meta(path: Path) -> dict:
    """The ``loganalytics`` metadata of a scored parquet file."""
    import pyarrow.parquet as pq

    return json.loads(pq.read_metadata(path).metadata[b"loganalytics"])
