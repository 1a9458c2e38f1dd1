"""Resource limits: hostile inputs are refused quickly with bounded memory; a full NGSIM period stays bounded.

Default run: 2 GiB sparse files behind the first bytes of every layout (a header line, a magic
number) and inputs that are not regular files (a FIFO, a character device, a directory) go through
the importer in a subprocess whose resident memory is watched (``/proc``; killed above
:data:`HOSTILE_RSS_LIMIT`) and which reports its own peak RSS (``VmHWM``).

Slow (``pytest -m slow``): a seeded synthetic raw NGSIM file of ``LOGANALYTICS_PERIOD_ROWS`` rows
(default 1,000,000, about a 15-minute FHWA period at ~140 vehicles per frame) is imported, scored
with tiny tables and turned into a rerun timeline, each step a subprocess whose peak RSS is measured
(``wait4``). The bounds are generous ceilings that catch "materializes everything" regressions, not
performance targets.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from _rss import run_cli
from fuzz import corpus

ROWS = int(os.environ.get("LOGANALYTICS_PERIOD_ROWS", "1000000"))
PEAK_RSS_LIMIT_GB = float(os.environ.get("LOGANALYTICS_PEAK_RSS_GB", "6"))


_run = run_cli  # peak RSS in GiB


@pytest.mark.slow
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


# -- hostile inputs (default run) -----------------------------------------------------------------
HOSTILE_RSS_LIMIT = 2 << 30  # bytes
SPARSE_BYTES = 2 << 30


def _rss(pid: int) -> int:
    """Resident set size of a running process in bytes (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            return next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmRSS:"))
    except (OSError, StopIteration):
        return 0


def _run_watched(code: str, cwd: Path, timeout: float = 180.0) -> tuple[int, int, str, str]:
    """Run ``python -c code``, killing it when its RSS passes HOSTILE_RSS_LIMIT or it outlives
    ``timeout``; ``(exit status, largest RSS seen while polling, stdout + stderr, why killed or "")``."""
    import time

    import loganalytics

    root = str(Path(loganalytics.__file__).resolve().parents[1])  # the package under test
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    out = cwd / "child.out"
    with open(out, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=fh, stderr=subprocess.STDOUT, cwd=cwd, env=env)
    killed, deadline, seen = "", time.monotonic() + timeout, 0
    while True:
        pid, status, _ = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        seen = max(seen, _rss(proc.pid))
        if not killed and seen > HOSTILE_RSS_LIMIT:
            killed = f"RSS above {HOSTILE_RSS_LIMIT / 2**30:.0f} GiB"
        elif not killed and time.monotonic() > deadline:
            killed = f"still running after {timeout:.0f} s"
        if killed:
            proc.kill()
            pid, status, _ = os.wait4(proc.pid, 0)
            break
        time.sleep(0.02)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, seen, out.read_text(errors="replace"), killed


#: Printed last by a watched child: its own peak RSS. (wait4's ru_maxrss also counts the moment after
#: fork when the child still shares the parent's pages: a pytest parent of 2.5 GB makes it 2.5 GB.)
_PEAK_RSS = """
print("VmHWM", next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmHWM:")))
"""


_IMPORT_EACH = """
import contextlib, io, json, sys
from loganalytics.cli import main
for path in sys.argv[1:] if len(sys.argv) > 1 else {paths!r}:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["import", path, "--out", path + ".out.parquet"])
    print(json.dumps({{"path": path, "code": code, "err": err.getvalue()}}), flush=True)
""" + _PEAK_RSS


def _peak(out: str) -> int:
    return int(next(line.split()[1] for line in out.splitlines() if line.startswith("VmHWM ")))


def _heads() -> dict[str, bytes]:
    """The first bytes of every layout: what the sniffers see, followed by nothing real."""
    tidy_header = corpus.TIDY.read_bytes().split(b"\n", 1)[0] + b"\n"
    dtg_header = corpus.PEACH.read_bytes().split(b"\n", 1)[0] + b"\n"
    tw_header = corpus.TW_CSV.read_bytes().split(b"\n", 1)[0] + b"\n"
    jld = (corpus.ROOT / "examples" / "data" / "traffic_weaving" / "HITL_samples" / "fight_cut_behind.jld").read_bytes()
    return {"tidy.csv": tidy_header, "dtg.csv": dtg_header, "tw.csv": tw_header,
            "raw.txt": b" ".join([b"1"] * 18) + b"\n", "agents.mcap": b"\x89MCAP0\r\n", "trial.jld": jld[:1024],
            "trials.npz": b"PK\x03\x04" + b"\0" * 26 + b"car1.npy", "frame.parquet": b"PAR1"}


def test_sparse_2gib_inputs_are_refused_quickly_in_bounded_memory(tmp_path):
    """Issue 14: a 2 GiB sparse file (``truncate -s 2G x.csv`` after a header line) drove the import to
    16 GB RSS with no result after 80 s. Every layout's first bytes followed by 2 GiB of holes: one
    ``error:`` line each, exit 2, and the whole run's peak RSS under 2 GiB."""
    import json

    paths = []
    for name, head in _heads().items():
        path = tmp_path / name
        path.write_bytes(head)
        os.truncate(path, SPARSE_BYTES)
        assert path.stat().st_blocks * 512 < 1 << 20  # sparse: holes, not 2 GiB of disk
        paths.append(str(path))
    code, _, out, killed = _run_watched(_IMPORT_EACH.format(paths=paths), tmp_path)
    assert not killed and code == 0, (killed, out[-3000:])
    peak = _peak(out)
    results = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["path"] for r in results] == paths
    for r in results:
        lines = r["err"].strip().splitlines()
        assert r["code"] == 2 and len(lines) == 1 and lines[0].startswith("error: "), r
    assert peak < HOSTILE_RSS_LIMIT, f"peak RSS {peak / 2**30:.2f} GiB"


def test_inputs_that_are_not_regular_files_are_refused_at_every_entry_point(tmp_path):
    """Issue 14: a FIFO as input hung the import. A FIFO, a character device and a directory that no
    reader owns are refused, before anything opens them, by io.import_log, io.detect_format, every
    reader's entry point and npz.open_npz (value tables), in a watched subprocess: a hang fails it."""
    import json

    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    plain_dir = tmp_path / "a_directory"
    plain_dir.mkdir()
    calls = ["io.import_log", "io.detect_format", "ngsim_tidy.read", "ngsim_dtg.read", "ngsim_raw.read",
             "mcap_io.read_frame_mcap", "frame.read_parquet_frame", "traffic_weaving.read_jld",
             "traffic_weaving.read_npz", "traffic_weaving.read_csv", "traffic_weaving.read_trials",
             "traffic_weaving.read_traffic_weaving", "npz.open_npz"]
    code = f"""
import json
from loganalytics import io, npz
from loganalytics.errors import InputError
from loganalytics.io import frame, mcap_io, ngsim_dtg, ngsim_raw, ngsim_tidy, traffic_weaving
extra = {{"npz.open_npz": (1 << 20, "a test archive")}}  # used by value tables and traffic-weaving NPZ
for path in {[str(fifo), "/dev/zero", str(plain_dir)]!r}:
    for call in {calls!r}:
        module, name = call.split(".")
        try:
            getattr(eval(module), name)(path, *extra.get(call, ()))
            outcome = "loaded"
        except InputError as exc:
            outcome = exc.message
        print(json.dumps({{"path": path, "call": call, "outcome": outcome}}), flush=True)
"""
    status, _, out, killed = _run_watched(code, tmp_path, timeout=120)
    assert not killed and status == 0, (killed, out[-3000:])
    results = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert len(results) == 3 * len(calls), out[-3000:]
    for r in results:
        if r["path"] == str(plain_dir):
            assert "directory" in r["outcome"], r
        else:
            assert ("FIFO" if r["path"] == str(fifo) else "character device") in r["outcome"], r
