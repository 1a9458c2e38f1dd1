"""docs/figures/results/ is what ``examples/results.py`` writes from the shipped tables (Table II, Table III).

The results page quotes these files; this regenerates them from the shipped value tables and the
shipped I-80 excerpt and requires the same bytes, so a table rebuild that is not followed by a
rerun of the command fails here instead of leaving stale figures in the docs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "figures" / "results"
LOG = ROOT / "examples" / "data" / "ngsim" / "i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
FILES = ("table2_confusion.csv", "table3_percentiles.csv", "log_confusion.csv")


@pytest.mark.skipif(not (ROOT / "examples" / "results.py").exists(), reason="needs the repository checkout")
def test_the_shipped_result_tables_are_what_the_command_regenerates(tmp_path):
    out = tmp_path / "results"
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "results.py"), "--tables", str(ROOT / "value_tables"),
                          "--log", str(LOG), "--out", str(out), "--no-png"], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    for name in FILES:
        assert (out / name).read_text() == (SHIPPED / name).read_text(), f"{name} differs from docs/figures/results"
