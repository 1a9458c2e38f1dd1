"""Killed runs leave the previous complete output or none, never a partial one.

A long ``score`` (a synthetic NGSIM log of ~40k rows) and a long ``tables build`` run in a
subprocess and are killed with SIGINT or SIGKILL at a few points: early (start-up, import), and
mid-write (once the temporary output beside the target holds data). Afterwards the output is
byte-identical to the previous complete one (or absent when there was none). SIGINT and SIGTERM
print one ``error:`` line, exit 130 / 143 and leave no temporary file; after SIGKILL a stale
``.<name>.loganalytics-<pid>-*.tmp`` may remain (nothing can clean up after SIGKILL): it is never
read, and the next write into that directory removes it.
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fuzz import corpus

ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "120"}


def _cli(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "loganalytics", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)


def _digest(path: Path) -> str | None:
    if not path.exists():
        return None
    if path.is_dir():
        return hashlib.sha256(b"".join(p.name.encode() + p.read_bytes()
                                       for p in sorted(path.iterdir()) if p.is_file())).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _temps(directory: Path, name: str) -> list[Path]:
    return [p for p in directory.iterdir() if p.name.startswith(f".{name}.")]


def _wait_for(cond, proc: subprocess.Popen, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        if cond():
            return True
        time.sleep(0.02)
    return False


_PROGRESS_LINE = re.compile(r"^[\w-]+: time step \d+/\d+, elapsed \d+ s, ETA \d+ s$")


def _kill_and_check(proc, sig, out: Path, before: str | None, when, temps_ok: bool = False) -> None:
    """Send ``sig`` once ``when()`` holds; then the output must be ``before`` (the previous digest)."""
    reached = _wait_for(when, proc, timeout=240)
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    if not reached and proc.returncode == 0:
        pytest.skip("the run finished before the kill point (machine too fast for this test's input)")
    after = _digest(out)
    assert after == before, f"after {sig.name} the output is neither the previous one nor absent"
    if sig in (signal.SIGINT, signal.SIGTERM):
        word = "interrupted" if sig == signal.SIGINT else "terminated"
        assert proc.returncode == 128 + sig, (proc.returncode, err)
        # off a terminal, ``tables build`` logs one plain progress line per time step (for log files);
        # besides those, the run ends with exactly one ``error:`` line
        lines = [ln for ln in err.strip().splitlines() if not _PROGRESS_LINE.match(ln)]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert err.strip().splitlines()[-1] == lines[0], err
        assert lines[0].startswith("error:") and word in lines[0], err
        assert temps_ok or not _temps(out.parent, out.name), f"{sig.name} left a temporary file"
    else:
        assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="module")
def big_log(tmp_path_factory):
    """A seeded synthetic raw NGSIM file big enough to take several seconds to score."""
    from loganalytics.io import synthetic

    root = tmp_path_factory.mktemp("big")
    path = root / "trajectories-synthetic.txt"
    synthetic.write(path, 40_000, seed=3)
    return path, corpus.tables_dir(root)


def _mid_write(out: Path):
    """True once the temporary output beside ``out`` holds data (the writer is mid-way)."""
    return lambda: any(p.stat().st_size > 0 for p in _temps(out.parent, out.name) if p.is_file())


# the default run keeps one kill point per command and signal kind; `pytest -m slow` runs the rest
SLOW = pytest.mark.slow


@pytest.mark.parametrize("sig,previous", [
    pytest.param(signal.SIGINT, False, id="SIGINT-no-previous", marks=SLOW),
    pytest.param(signal.SIGKILL, False, id="SIGKILL-no-previous", marks=SLOW),
    pytest.param(signal.SIGINT, True, id="SIGINT-previous", marks=SLOW),
    pytest.param(signal.SIGKILL, True, id="SIGKILL-previous"),
])
def test_killed_score_leaves_previous_or_nothing(tmp_path, big_log, sig, previous):
    log, tables = big_log
    out = tmp_path / "scored.parquet"
    if previous:
        small = corpus.frame_parquet(tmp_path)
        done = _cli("score", str(small), "--tables", str(tables), "--out", str(out))
        assert done.wait(timeout=300) == 0, done.stderr.read()
    before = _digest(out)
    start = time.monotonic()
    proc = _cli("score", str(log), "--tables", str(tables), "--out", str(out), "--chunk-frames", "20")
    # early: during start-up/import (about a second in); then mid-write on the next parametrization
    when = (lambda: time.monotonic() - start > 1.0) if not previous else _mid_write(out)
    _kill_and_check(proc, sig, out, before, when)
    if sig == signal.SIGKILL:  # a stale temporary may remain; the next run ignores it and succeeds
        again = _cli("score", str(corpus.frame_parquet(tmp_path)), "--tables", str(tables), "--out", str(out))
        assert again.wait(timeout=300) == 0, again.stderr.read()
        from loganalytics import score

        score.read_scored(out)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_mid_write_of_score(tmp_path, big_log, sig):
    """SIGINT/SIGTERM inside the chunk loop (numba lookups, polars pair joins, rich progress) exit 130/143
    with one line and no temporary (SIGTERM used to kill score with no message, leaving ``*.tmp``)."""
    log, tables = big_log
    out = tmp_path / "scored.parquet"
    proc = _cli("score", str(log), "--tables", str(tables), "--out", str(out), "--chunk-frames", "20")
    _kill_and_check(proc, sig, out, None, _mid_write(out))


def test_sigterm_during_startup_is_one_line(tmp_path, big_log):
    """SIGTERM while the command line is still importing: one line, status 143."""
    log, tables = big_log
    out = tmp_path / "scored.parquet"
    start = time.monotonic()
    proc = _cli("score", str(log), "--tables", str(tables), "--out", str(out))
    _kill_and_check(proc, signal.SIGTERM, out, None, lambda: time.monotonic() - start > 0.3)


def test_stale_temporaries_of_dead_processes_are_removed_by_the_next_write(tmp_path):
    """After SIGKILL a temporary remains; the next atomic write into that directory removes it, and
    never one whose process still runs (a concurrent writer)."""
    from loganalytics.atomic import atomic_write_bytes

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stale_file = tmp_path / f".out.parquet.loganalytics-{dead.pid}-abc.parquet.tmp"
        stale_dir = tmp_path / f".report.loganalytics-{dead.pid}-def.tmp"
        live_file = tmp_path / f".out.parquet.loganalytics-{alive.pid}-ghi.parquet.tmp"
        unrelated = tmp_path / ".out.parquet.something.tmp"
        stale_file.write_bytes(b"partial")
        stale_dir.mkdir()
        (stale_dir / "x.csv").write_text("partial")
        live_file.write_bytes(b"in progress")
        unrelated.write_bytes(b"not ours")
        atomic_write_bytes(tmp_path / "other.txt", b"done")
        assert not stale_file.exists() and not stale_dir.exists()
        assert live_file.exists() and unrelated.exists()
        assert (tmp_path / "other.txt").read_bytes() == b"done"
    finally:
        alive.kill()
        alive.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGKILL, marks=SLOW)], ids=["SIGINT", "SIGKILL"])
def test_killed_tables_build_leaves_previous_or_nothing(tmp_path, sig):
    """Kill ``tables build`` during the HJ solve (JAX): the directory keeps the previous table or none."""
    out = tmp_path / "tables"
    out.mkdir()
    from loganalytics import tables

    tables.save(corpus.value_table("brake"), out)  # a previous complete table of the same concept
    start = time.monotonic()
    proc = _cli("tables", "build", "--concept", "brake", "--grid", "15,9,5,7,5,7", "--out", str(out))
    # SIGINT inside a JAX compile may be ended by loganalytics.interrupt's backstop, which cannot
    # unwind: like SIGKILL, it may leave a stale temporary beside the table (never loaded)
    _kill_and_check(proc, sig, out / "brake.npz", _digest(out / "brake.npz"), lambda: time.monotonic() - start > 6.0,
                    temps_ok=True)
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == {"brake.npz"}
    assert tables.load_dir(out).keys() == {"brake"}  # stale temporaries are not tables
    tables.load(out / "brake.npz")
