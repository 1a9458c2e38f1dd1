"""Seeded synthetic NGSIM traffic in the raw 18-column layout (feet, 10 Hz, front centre).

A freeway section like the I-80 study area: ``n_lanes`` 12-ft lanes (lane 1 leftmost), 1,650 ft
long. Vehicles enter each lane when the gap behind the previous entrant exceeds a random
time headway, and follow their leader with the Intelligent Driver Model (IDM, Treiber et al. 2000):

    a = a_max [1 - (v/v0)^4 - (s*/s)^2],   s* = s0 + v T + v dv / (2 sqrt(a_max b))

with per-driver desired speed ``v0`` (faster lanes to the left), time gap ``T``, jam gap ``s0``;
a downstream slow zone whose speed limit oscillates between 1 and 21 m/s (period 90 s) makes
slow-and-go waves, so the data spans congested (~1 m/s) to free-flowing (~29 m/s) traffic, about
140 vehicles per frame (it does not contain fully stopped vehicles). Lateral positions wander around the
lane centre (a slow random walk, +-1 ft). About 5 % of vehicles are trucks. Integration is
semi-implicit Euler at 0.1 s, vectorized over the vehicles on the road (the only loop is over
time steps). The same ``seed`` gives the same rows, byte for byte.

``generate(n_rows, seed)`` returns the 18 raw columns as a polars frame (sorted by time, like the
FHWA files); ``write(path, n_rows, seed)`` writes the ``trajectories-*.txt`` file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

FT = 0.3048
DT = 0.1
LANE_FT = 12.0
SECTION_FT = 1650.0


def generate(n_rows: int, seed: int = 0, *, n_lanes: int = 6, epoch_ms: int = 1113433200000) -> pl.DataFrame:
    """At least ``n_rows`` rows (the frame in which the count is reached is completed)."""
    rng = np.random.default_rng(seed)
    length_m = SECTION_FT * FT
    # per-vehicle parameters, drawn when a vehicle enters
    xs = np.empty(0)  # front position along the road, m
    vs = np.empty(0)
    lane = np.empty(0, dtype=np.int64)
    vid = np.empty(0, dtype=np.int64)
    v0s, ts, s0s, lens, wids, lat = (np.empty(0) for _ in range(6))
    next_id = 1
    lane_v0 = np.linspace(29.0, 22.0, n_lanes)  # m/s desired speed, left lane fastest
    entry_gap = rng.uniform(1.2, 2.5, n_lanes)  # s, time headway of the next entrant per lane
    a_max, b_comf = 1.5, 2.0
    keys = ("vid", "frame", "x", "lat", "v", "a", "lane", "len", "wid", "prec", "foll", "gap")
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    rows = 0
    frame = 1
    while rows < n_rows:
        # --- entries: one per lane when the last vehicle of that lane is far enough from the entry edge
        for ln in range(1, n_lanes + 1):
            in_lane = lane == ln
            last_x = xs[in_lane].min() if in_lane.any() else np.inf
            last_v = vs[in_lane][np.argmin(xs[in_lane])] if in_lane.any() else lane_v0[ln - 1]
            if last_x >= max(8.0, entry_gap[ln - 1] * last_v + 6.0):
                truck = rng.random() < 0.05
                xs = np.append(xs, 0.0)
                vs = np.append(vs, min(last_v, lane_v0[ln - 1]) * rng.uniform(0.9, 1.0))
                lane = np.append(lane, ln)
                vid = np.append(vid, next_id)
                v0s = np.append(v0s, lane_v0[ln - 1] * rng.uniform(0.85, 1.1) * (0.8 if truck else 1.0))
                ts = np.append(ts, rng.uniform(1.0, 1.8))
                s0s = np.append(s0s, rng.uniform(1.5, 3.0))
                lens = np.append(lens, rng.uniform(38, 50) if truck else rng.uniform(13, 17.5))
                wids = np.append(wids, rng.uniform(8.0, 8.5) if truck else rng.uniform(5.5, 7.0))
                lat = np.append(lat, 0.0)
                next_id += 1
                entry_gap[ln - 1] = rng.uniform(1.2, 2.5)
        # --- leaders: sort by (lane, x); the next vehicle in the same lane is the leader
        order = np.lexsort((xs, lane))
        nxt = np.full(len(xs), -1)
        same = lane[order][1:] == lane[order][:-1]
        nxt[order[:-1][same]] = order[1:][same]
        prv = np.full(len(xs), -1)
        prv[order[1:][same]] = order[:-1][same]
        has = nxt >= 0
        gap = np.where(has, xs[nxt] - FT * lens[nxt] * has - xs, np.inf)  # bumper to bumper, m
        dv = np.where(has, vs - vs[nxt], 0.0)
        # slow zone in the last third: its limit oscillates (period 90 s) between 1 and 21 m/s
        limit = 11.0 + 10.0 * np.sin(2 * np.pi * frame * DT / 90.0)
        v0 = np.where(xs > 2 * length_m / 3, np.minimum(v0s, limit), v0s)
        s_star = s0s + vs * ts + vs * dv / (2 * np.sqrt(a_max * b_comf))
        acc = a_max * (1 - (vs / v0) ** 4 - (np.maximum(s_star, 0) / np.maximum(gap, 0.1)) ** 2)
        acc = np.clip(acc + rng.normal(0, 0.05, len(xs)), -8.0, a_max)
        vs = np.maximum(vs + acc * DT, 0.0)
        acc = np.where(vs == 0.0, 0.0, acc)
        xs = xs + vs * DT
        lat = np.clip(lat + rng.normal(0, 0.05, len(xs)), -1.0, 1.0)
        # --- record this frame, then drop the vehicles that left the section
        out["vid"].append(vid)
        out["frame"].append(np.full(len(xs), frame))
        out["x"].append(xs / FT)
        out["lat"].append(((lane - 0.5) * LANE_FT) + lat)
        out["v"].append(vs / FT)
        out["a"].append(acc / FT)
        out["lane"].append(lane)
        out["len"].append(lens)
        out["wid"].append(wids)
        out["prec"].append(np.where(has, vid[np.maximum(nxt, 0)], 0))
        out["foll"].append(np.where(prv >= 0, vid[np.maximum(prv, 0)], 0))
        out["gap"].append(np.where(has, (xs[np.maximum(nxt, 0)] - xs) / FT, 0.0))
        rows += len(xs)
        frame += 1
        keep = xs <= length_m
        xs, vs, lane, vid, v0s, ts, s0s, lens, wids, lat = (
            arr[keep] for arr in (xs, vs, lane, vid, v0s, ts, s0s, lens, wids, lat))
    cat = {k: np.concatenate(v) for k, v in out.items()}
    df = pl.DataFrame({
        "Vehicle_ID": cat["vid"], "Frame_ID": cat["frame"],
        "Global_Time": epoch_ms + 100 * cat["frame"],
        "Local_X": cat["lat"], "Local_Y": cat["x"],
        "Global_X": 6042000.0 + cat["lat"], "Global_Y": 2133000.0 + cat["x"],
        "v_Length": cat["len"], "v_Width": cat["wid"], "v_Class": np.where(cat["len"] > 30, 3, 2),
        "v_Vel": cat["v"], "v_Acc": cat["a"], "Lane_ID": cat["lane"], "Preceding": cat["prec"],
        "Following": cat["foll"],
        "Space_Headway": cat["gap"],
    })
    df = df.with_columns(
        pl.len().over("Vehicle_ID").cast(pl.Int64).alias("Total_Frames"),
        pl.when(pl.col("v_Vel") > 0).then(pl.col("Space_Headway") / pl.col("v_Vel")).otherwise(9999.99)
        .alias("Time_Headway"),
    )
    from loganalytics.io.ngsim_raw import COLUMNS

    return df.select(COLUMNS).sort("Frame_ID", "Vehicle_ID")


def write(path: str | Path, n_rows: int, seed: int = 0, *, aligned: bool = False, n_lanes: int = 6) -> Path:
    """Write :func:`generate`'s rows as a raw NGSIM ``.txt`` (single spaces, or fixed-width if ``aligned``)."""
    from loganalytics.io.ngsim_raw import write_raw

    return write_raw(generate(n_rows, seed, n_lanes=n_lanes), path, aligned=aligned)
