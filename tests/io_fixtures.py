"""Shared paths and builders for the tests/test_io_*.py modules (not a test module itself)."""

from __future__ import annotations

from pathlib import Path

import polars as pl

ROOT = Path(__file__).resolve().parents[1]
TIDY = ROOT / "examples" / "data" / "ngsim" / "i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
PEACH = ROOT / "tests" / "data" / "ngsim" / "peachtree_dtg_export_first1000rows.csv"

FRAME_DTYPES = {"log_id": pl.String, "agent_id": pl.Int64, "frame": pl.Int64, "t": pl.Float64, "x": pl.Float64,
                "y": pl.Float64, "heading": pl.Float64, "speed": pl.Float64, "accel": pl.Float64, "steer": pl.Float64,
                "lane": pl.Int64, "length": pl.Float64, "width": pl.Float64}


def tidy_subset(tmp: Path, frames: int = 60, name: str = "tidy_small.csv") -> Path:
    """The first ``frames`` frames of the real tidy excerpt (small and fast to parse)."""
    text = TIDY.read_text().splitlines(keepends=True)
    header, body = text[0], text[1:]
    first = int(body[0].split(",")[4])
    keep = [ln for ln in body if int(ln.split(",")[4]) < first + frames]
    out = tmp / name
    out.write_text(header + "".join(keep))
    return out


def raw_subset(tmp: Path, frames: int = 60, aligned: bool = False, name: str = "trajectories-small.txt") -> Path:
    """A raw 18-column fixture made from the real tidy excerpt (feet, front centre)."""
    from loganalytics import io
    from loganalytics.io.ngsim_raw import frame_to_raw, write_raw

    frame = io.import_log(tidy_subset(tmp, frames)).frame
    return write_raw(frame_to_raw(frame), tmp / name, aligned=aligned)
