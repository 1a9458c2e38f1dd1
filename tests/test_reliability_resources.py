"""Resource limits on a full NGSIM period (slow; ``pytest -m slow``).

A seeded synthetic raw NGSIM file of ``LOGANALYTICS_PERIOD_ROWS`` rows (default 1,000,000, about a
15-minute FHWA period at ~140 vehicles per frame) is imported, scored with tiny tables and turned
into a rerun timeline, each step a subprocess whose peak RSS is measured (``wait4``). The bounds
are generous ceilings that catch "materializes everything" regressions, not performance targets.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fuzz import corpus

pytestmark = pytest.mark.slow

ROWS = int(os.environ.get("LOGANALYTICS_PERIOD_ROWS", "1000000"))
PEAK_RSS_LIMIT_GB = float(os.environ.get("LOGANALYTICS_PEAK_RSS_GB", "6"))


def _run(*argv: str) -> tuple[int, float, str]:
    """Run the CLI; ``(status, peak RSS in GB, stderr)``."""
    proc = subprocess.Popen([sys.executable, "-m", "loganalytics", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    import threading

    err: list[bytes] = []
    reader = threading.Thread(target=lambda: err.append(proc.stderr.read()), daemon=True)
    reader.start()
    proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak RSS, not the test process's
    proc.returncode = os.waitstatus_to_exitcode(status)
    reader.join(timeout=60)
    return proc.returncode, usage.ru_maxrss / 2**20, b"".join(err).decode(errors="replace")  # KiB -> GiB


def test_full_period_import_score_timeline_stay_bounded(tmp_path):
    from loganalytics.io import synthetic

    raw = synthetic.write(tmp_path / "trajectories-period.txt", ROWS, seed=0)
    tables = corpus.tables_dir(tmp_path)
    frame, scored, rrd = tmp_path / "period.parquet", tmp_path / "scored.parquet", tmp_path / "period.rrd"
    for argv in (("import", str(raw), "--out", str(frame)),
                 ("score", str(frame), "--tables", str(tables), "--out", str(scored)),
                 ("timeline", str(scored), "--log", str(frame), "--save", str(rrd))):
        code, peak, err = _run(*argv)
        print(f"{argv[0]}: peak RSS <= {peak:.2f} GiB")
        assert code == 0, err
        assert peak < PEAK_RSS_LIMIT_GB, f"{argv[0]} peaked at {peak:.2f} GiB"
    import rerun as rr

    n = sum(1 for _ in rr.chunk.RrdReader(str(rrd)).stream())
    assert n > 0
