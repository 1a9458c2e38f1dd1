"""Hand-made inputs for the SCORE tests: tiny value tables and synthetic agent frames (seeded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from loganalytics.spec import ConceptSpec
from loganalytics.tables import ValueTable, save

LO = np.array([-20.0, -8.0, -0.5, 0.0, -0.5, 0.0])
HI = np.array([20.0, 8.0, 0.5, 30.0, 0.5, 30.0])
SHAPE = (21, 11, 3, 4, 3, 4)
CONCEPTS = ("wc-hj", "hocbf-hj", "brake", "constant")
SHIFTS = {"wc-hj": 0.0, "hocbf-hj": 0.2, "brake": 0.5, "constant": 0.3}


def l_table(concept: str = "wc-hj", shift: float = 0.0, shape=SHAPE, seed: int | None = None) -> ValueTable:
    """V = l(s) + shift on a small uniform grid (l: the 5.4 x 2.4 m ellipse), plus optional seeded noise."""
    axes = tuple(np.linspace(lo, hi, n) for lo, hi, n in zip(LO, HI, shape, strict=True))
    dx, dy = np.meshgrid(axes[0], axes[1], indexing="ij")
    values = np.broadcast_to(((dx / 5.4) ** 2 + (dy / 2.4) ** 2 - 1 + shift)[:, :, None, None, None, None], shape)
    values = np.array(values, dtype=np.float32)
    if seed is not None:
        values += np.random.default_rng(seed).normal(0, 0.3, shape).astype(np.float32)
    return ValueTable(concept, axes, values, ConceptSpec().to_dict(), metadata={"made_by": "tests/_score_fixtures"})


def all_tables() -> dict[str, ValueTable]:
    return {c: l_table(c, SHIFTS[c], seed=i) for i, c in enumerate(CONCEPTS)}


def tables_dir(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for table in all_tables().values():
        save(table, root)
    return root


def agent_frame(n_agents: int = 10, n_frames: int = 40, seed: int = 0, log_id: str = "syn") -> pl.DataFrame:
    """Vehicles on three lanes (3.7 m apart), constant speeds 5-25 m/s, small lateral noise; 10 Hz."""
    rng = np.random.default_rng(seed)
    lane = rng.integers(1, 4, n_agents)
    x0, v = rng.uniform(0, 50, n_agents), rng.uniform(5, 25, n_agents)
    a, f = (m.ravel() for m in np.meshgrid(np.arange(n_agents), np.arange(n_frames), indexing="ij"))
    return pl.DataFrame({
        "log_id": log_id, "agent_id": (a + 1).astype(np.int64), "frame": (f + 100).astype(np.int64), "t": f * 0.1,
        "x": x0[a] + v[a] * f * 0.1, "y": -3.7 * (lane[a] - 1) + rng.normal(0, 0.3, a.size),
        "heading": rng.normal(0, 0.03, a.size), "speed": v[a], "accel": 0.0, "steer": 0.0,
        "lane": lane[a].astype(np.int64), "length": 4.5, "width": 1.8,
    }).sort("log_id", "agent_id", "frame")


def frame_file(path: Path, frame: pl.DataFrame) -> Path:
    """Write ``frame`` as an imported-frame parquet (the "frame" log format)."""
    from loganalytics import io

    io.write_frame(frame, {"source": "tests/_score_fixtures", "format": "synthetic"}, path)
    return path
