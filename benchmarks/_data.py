"""Inputs of the benchmarks: seeded synthetic NGSIM raw-layout logs and the value tables to score with.

``ngsim_raw(path, n_rows, seed)`` writes the 18-column, whitespace-separated, feet layout of the
original ``trajectories-*.txt`` files (FHWA data dictionary in shared/data/ngsim/): vehicles enter
a 6-lane, 1,650 ft freeway section (the I-80 study area's length) at random headways and drive
through at 10 Hz with a smooth per-vehicle speed oscillation, so every frame holds about 100-150
vehicles and each vehicle a handful of contenders within the tables' dx/dy window (realistic
density for congested I-80: a few pair states per agent row). Same seed, same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl

FT = 0.3048
LANE_FT = 12.0
SECTION_FT = 1650.0
N_LANES = 6
CONCEPTS = ("wc-hj", "hocbf-hj", "brake", "constant")


def ngsim_raw(path: Path, n_rows: int, seed: int = 0) -> Path:
    """Write about ``n_rows`` rows (whole vehicles; at least ``n_rows``) of synthetic NGSIM raw data to ``path``."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("vid", "frame", "x", "y", "v", "a", "lane", "length", "width", "cls")}
    total, vid = 0, 0
    lane_clock = rng.uniform(0, 20, N_LANES)  # frame at which each lane's next vehicle enters
    lane_speed = rng.uniform(8.0, 20.0, N_LANES)  # m/s, congested to free-flowing
    while total < n_rows:
        lane = int(np.argmin(lane_clock))
        start = int(lane_clock[lane])
        v0 = max(3.0, lane_speed[lane] + rng.normal(0, 1.0))
        amp, period, phase = rng.uniform(0, min(2.0, 0.5 * v0)), rng.uniform(15, 60), rng.uniform(0, 2 * np.pi)
        # Position along the section from the speed v(t) = v0 + amp sin(w t + phase), closed form.
        w = 2 * np.pi / period
        n = int(np.ceil(SECTION_FT * FT / max(1.0, v0 - amp) * 10)) + 1
        t = np.arange(n) / 10.0
        s = v0 * t - amp / w * (np.cos(w * t + phase) - np.cos(phase))
        keep = s <= SECTION_FT * FT
        t, s = t[keep], s[keep]
        truck = rng.random() < 0.05
        length = rng.uniform(38, 45) if truck else rng.uniform(13, 17)
        width = rng.uniform(8.0, 8.5) if truck else rng.uniform(5.5, 7.0)
        m = t.size
        cols["vid"].append(np.full(m, vid + 1))
        cols["frame"].append(start + np.arange(m))
        cols["x"].append(np.full(m, (lane + 0.5) * LANE_FT) + rng.normal(0, 0.3, m))  # lateral jitter, ft
        cols["y"].append(s / FT)
        cols["v"].append((v0 + amp * np.sin(w * t + phase)) / FT)
        cols["a"].append(amp * w * np.cos(w * t + phase) / FT)
        cols["lane"].append(np.full(m, lane + 1))
        cols["length"].append(np.full(m, length))
        cols["width"].append(np.full(m, width))
        cols["cls"].append(np.full(m, 3 if truck else 2))
        total += m
        vid += 1
        lane_clock[lane] += 10 * rng.uniform(1.0, 2.2) * max(1.0, 12.0 / v0)  # entry headway, frames
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    frame = cat["frame"] + 1
    n_frames = pl.Series(cat["vid"]).value_counts(sort=False)
    totals = dict(zip(n_frames[:, 0].to_list(), n_frames[:, 1].to_list()))
    df = pl.DataFrame({
        "Vehicle_ID": cat["vid"], "Frame_ID": frame,
        "Total_Frames": np.vectorize(totals.__getitem__)(cat["vid"]) if cat["vid"].size else cat["vid"],
        "Global_Time": 1113433135300 + 100 * frame,
        "Local_X": np.round(cat["x"], 3), "Local_Y": np.round(cat["y"], 3),
        "Global_X": np.round(6042000.0 + cat["x"], 3), "Global_Y": np.round(2133000.0 + cat["y"], 3),
        "v_Length": np.round(cat["length"], 1), "v_Width": np.round(cat["width"], 1), "v_Class": cat["cls"],
        "v_Vel": np.round(cat["v"], 2), "v_Acc": np.round(cat["a"], 2), "Lane_ID": cat["lane"],
        "Preceding": np.zeros_like(cat["vid"]), "Following": np.zeros_like(cat["vid"]),
        "Space_Headway": np.zeros(cat["vid"].size), "Time_Headway": np.zeros(cat["vid"].size),
    }).sort(["Frame_ID", "Vehicle_ID"])
    path.parent.mkdir(parents=True, exist_ok=True)
    df.write_csv(path, separator=" ", include_header=False)
    return path


def tables_dir(given: Path | None, tmp: Path, *, quick: bool) -> Path:
    """The tables to score with: ``given``, else the shipped ``value_tables/`` when it has all four concepts."""
    from loganalytics import tables

    directory = Path(given) if given is not None else tables.default_dir()
    have = sorted(tables.load_dir(directory)) if directory.is_dir() else []
    if given is not None or set(CONCEPTS) <= set(have):
        return directory
    raise SystemExit(f"no value tables for all of {', '.join(CONCEPTS)} in {directory} (found {have}); build them "
                     "(value_tables/README.md) or pass --tables DIR")


def scored_meta(path: Path) -> dict:
    """The ``loganalytics`` metadata of a scored parquet file."""
    import pyarrow.parquet as pq

    return json.loads(pq.read_schema(path).metadata[b"loganalytics"])
