"""Memory is bounded by the pair count, whatever one frame holds (issue 14).

One frame of 3,000 vehicles at the same position (a 12 KB parquet) makes 8,997,000 in-window
pairs; the scorer held them all at once (1.84 GiB peak RSS, measured before the fix). The planner
now bounds each frame's pairs from the x positions alone (``chunks.frame_pair_bounds``) and the
scorer cuts a dense frame's egos into parts of at most ``DEFAULT_MAX_PAIRS`` pair states, with one
``warning:`` line and ``dense_frames`` in the log's record. The score runs in a subprocess whose
own peak RSS is measured (``os.wait4``, from a small wrapper process).
"""

from __future__ import annotations

import os
from pathlib import Path

import polars as pl

from _rss import run_cli
from fuzz import corpus

N_VEHICLES = 3000
PEAK_RSS_LIMIT_GIB = float(os.environ.get("LOGANALYTICS_DENSE_RSS_GIB", "1.0"))


_run = run_cli


def _one_frame_at_one_spot(path: Path, n: int) -> Path:
    from loganalytics import io

    frame = pl.DataFrame({"log_id": "jam", "agent_id": list(range(1, n + 1)), "frame": 0, "t": 0.0, "x": 100.0,
                          "y": 0.0, "heading": 0.0, "speed": 10.0, "accel": 0.0, "steer": 0.0, "lane": 1,
                          "length": 4.5, "width": 1.8})
    return io.write_frame(frame, {"source": "tests/test_reliability_memory"}, path)


def test_one_frame_of_3000_vehicles_at_one_spot_scores_in_bounded_memory(tmp_path):
    from loganalytics import score
    from loganalytics.score.chunks import DEFAULT_MAX_PAIRS

    log = _one_frame_at_one_spot(tmp_path / "jam.parquet", N_VEHICLES)
    assert log.stat().st_size < 20_000
    out = tmp_path / "scored.parquet"
    code, peak, err = _run("score", str(log), "--tables", str(corpus.tables_dir(tmp_path)), "--out", str(out),
                           "--no-progress")
    print(f"score of one {N_VEHICLES}-vehicle frame: peak RSS {peak:.2f} GiB")
    assert code == 0, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warning: {log}: 1 frame(s) may hold more than "), lines
    assert "8,997,000" in lines[0]
    assert peak < PEAK_RSS_LIMIT_GIB, f"peaked at {peak:.2f} GiB"
    scored = score.ScoredFile(out)
    pairs = N_VEHICLES * (N_VEHICLES - 1)
    assert scored.meta["pair_states"] == pairs  # every ordered pair, none dropped
    assert scored.meta["logs"][0]["dense_frames"] == {
        "count": 1, "max_pairs": DEFAULT_MAX_PAIRS, "examples": [{"log_id": "jam", "frame": 0, "pair_bound": pairs}]}
    assert scored.num_row_groups == -(-pairs // (DEFAULT_MAX_PAIRS // (N_VEHICLES - 1) * (N_VEHICLES - 1)))
    n_rows = 0
    for group in scored.row_groups(["ego_id", "other_id"]):
        n_rows += group.height
        assert group.height <= DEFAULT_MAX_PAIRS
    assert n_rows == pairs
