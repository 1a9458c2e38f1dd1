"""``loganalytics predict``: what it records about its inputs (the model and the source, by content)."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq

from loganalytics import io
from loganalytics.cli import main
from loganalytics.digest import content_sha256

REPO = Path(__file__).resolve().parents[1]
TW = REPO / "examples" / "data" / "traffic_weaving" / "hitl_samples.csv"


def _meta(path: Path) -> dict:
    return json.loads(pq.read_schema(path).metadata[b"loganalytics"])


def test_predict_records_the_model_and_the_source_by_content(tmp_path, capsys):
    frame = io.write_frame(io.read_log(TW).filter(io.read_log(TW)["log_id"].is_in(["hitl-2017-09-18_13.53.38"])),
                           {"source": "test"}, tmp_path / "one.parquet")
    for log in (TW, frame):  # a traffic-weaving CSV and an imported frame: both get a content hash
        out = tmp_path / f"{log.stem}.pred.parquet"
        assert main(["predict", str(log), "--out", str(out), "--samples", "4"]) == 0
        meta = _meta(out)
        assert meta["source_sha256"] == content_sha256(log), meta["source_sha256"]
        assert meta["model"] == "models/cvae"  # repo-relative, not this machine's path
        assert meta["counts"]["predicted"] == pq.read_metadata(out).num_rows > 0 and meta["samples"] == 4
    assert "predictions for 1 logs" in capsys.readouterr().out


def test_predict_prints_the_importers_warnings(tmp_path, capsys):
    """A traffic-weaving log with a 500 m jump: the plausibility warning reaches stderr (it was dropped)."""
    lines = TW.read_text().splitlines()[:40]
    cells = lines[10].split(",")
    cells[3] = str(float(cells[3]) + 500.0)  # x1 jumps 500 m for one step
    lines[10] = ",".join(cells)
    log = tmp_path / "tw.csv"
    log.write_text("\n".join(lines) + "\n")
    assert main(["predict", str(log), "--out", str(tmp_path / "p.parquet"), "--samples", "4"]) == 0
    err = capsys.readouterr().err
    assert any(ln.startswith("warning:") and "vehicle" in ln for ln in err.splitlines()), err
