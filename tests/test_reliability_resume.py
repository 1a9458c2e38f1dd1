"""``score --resume`` (loganalytics/score/resume.py) as a reliability property.

A fleet of three logs is scored; one log changes; ``--resume`` re-imports only the changed one,
copies the others, and its output equals a fresh run's rows. Other tables mean nothing is reused.
A resume run killed mid-way leaves the previous complete output, from which the next resume works.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import polars as pl
import pytest

from fuzz import corpus


@pytest.fixture()
def fleet(tmp_path):
    from loganalytics import io

    frame = corpus.agent_frame()
    logs = []
    for k in range(3):
        f = frame.with_columns(pl.lit(f"log{k}").alias("log_id"), pl.col("x") + 3.0 * k)
        logs.append(io.write_frame(f, {"source": "fleet"}, tmp_path / f"log{k}.parquet"))
    return logs, corpus.tables_dir(tmp_path)


def _imports(monkeypatch) -> list[str]:
    from loganalytics.score import run

    calls: list[str] = []
    real = run.prepare_log

    def counting(path, *args, **kwargs):
        calls.append(path.name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(run, "prepare_log", counting)
    return calls


def test_resume_rescoring_only_changed_logs_equals_a_fresh_run(tmp_path, fleet, monkeypatch, capsys):
    from loganalytics import io, score
    from loganalytics.cli import main

    logs, tables = fleet
    out = tmp_path / "fleet.parquet"
    assert main(["score", *map(str, logs), "--tables", str(tables), "--out", str(out)]) == 0
    changed = io.read_log(logs[1]).with_columns(pl.col("speed") * 0.5)
    io.write_frame(changed, {"source": "fleet, edited"}, logs[1])
    calls = _imports(monkeypatch)
    assert main(["score", *map(str, logs), "--tables", str(tables), "--out", str(out), "--resume"]) == 0
    assert calls == ["log1.parquet"]
    fresh = tmp_path / "fresh.parquet"
    assert main(["score", *map(str, logs), "--tables", str(tables), "--out", str(fresh)]) == 0
    resumed, meta = score.read_scored(out)
    want, want_meta = score.read_scored(fresh)
    assert resumed.equals(want)
    assert [r["sha256"] for r in meta["logs"]] == [r["sha256"] for r in want_meta["logs"]]
    capsys.readouterr()


def test_resume_with_other_tables_is_refused(tmp_path, fleet, monkeypatch, capsys):
    from loganalytics import tables as tables_mod
    from loganalytics.cli import main

    logs, tables = fleet
    out = tmp_path / "fleet.parquet"
    assert main(["score", *map(str, logs), "--tables", str(tables), "--out", str(out)]) == 0
    other = tmp_path / "other"
    other.mkdir()
    tables_mod.save(corpus.value_table("wc-hj", 0.1, 5), other)
    tables_mod.save(corpus.value_table("brake", 0.4, 1), other)
    before = out.read_bytes()
    capsys.readouterr()
    calls = _imports(monkeypatch)
    assert main(["score", *map(str, logs), "--tables", str(other), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert calls == [] and out.read_bytes() == before  # nothing imported, the file kept
    assert len(err) == 1 and err[0].startswith("error:") and "checksums differ" in err[0]


@pytest.mark.slow
def test_killed_resume_keeps_the_previous_output(tmp_path, fleet):
    from loganalytics import io, score
    from loganalytics.io import synthetic

    logs, tables = fleet
    out = tmp_path / "fleet.parquet"
    run = [sys.executable, "-m", "loganalytics", "score"]
    assert subprocess.run(run + [*map(str, logs), "--tables", str(tables), "--out", str(out)],
                          capture_output=True, timeout=300).returncode == 0
    before = out.read_bytes()
    big = synthetic.write(tmp_path / "trajectories-big.txt", 30_000, seed=1)
    proc = subprocess.Popen(run + [*map(str, logs), str(big), "--tables", str(tables), "--out", str(out), "--resume",
                                   "--chunk-frames", "20"], stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 240
    while time.monotonic() < end and proc.poll() is None and not any(
            p.stat().st_size > 0 for p in tmp_path.glob(".fleet.parquet.*")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert out.read_bytes() == before
    done = subprocess.run(run + [*map(str, logs), str(big), "--tables", str(tables), "--out", str(out), "--resume"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    frame, meta = score.read_scored(out)
    assert len(meta["logs"]) == 4 and io.read_log(big)["log_id"][0] in frame["log_id"].unique().to_list()
