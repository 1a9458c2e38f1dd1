"""Shared plumbing of the benchmark scripts: the ``--quick/--json`` protocol, timing, peak RSS of a child.

See benchmarks/README.md for the protocol. Nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

from loganalytics.atomic import atomic_write_text

REPO = Path(__file__).resolve().parents[1]


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="small sizes: a smoke run, not a measurement")
    p.add_argument("--json", type=Path, default=None, help="write the result object to this file")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic data")
    return p


def emit(result: dict, json_path: Path | None) -> None:
    """Write the result object (atomically) where asked, and always as the last stdout line."""
    text = json.dumps(result, sort_keys=True, allow_nan=False)
    if json_path is not None:
        atomic_write_text(json_path, text + "\n")
    print(text)


def comparison(name: str, ratio: float, target: float, target_op: str = ">=", *, ours_s=None, baseline_s=None,
               unit: str | None = None, **detail) -> dict:
    """One row of the protocol's ``comparisons`` list."""
    row = {"name": name, "ratio": float(ratio), "target": target, "target_op": target_op,
           "meets": bool(ratio >= target if target_op == ">=" else ratio <= target)}
    if ours_s is not None:
        row["ours_s"] = float(ours_s)
    if baseline_s is not None:
        row["baseline_s"] = float(baseline_s)
    if unit:
        row["unit"] = unit
    if detail:
        row["detail"] = detail
    return row


def _vm_hwm_kib(pid: int) -> int:
    """The process's own peak resident set (``VmHWM`` in /proc/PID/status, KiB); 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status", "rb") as fh:
            for line in fh:
                if line.startswith(b"VmHWM:"):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return 0


def peak_rss_child(cmd: list[str], *, env: dict | None = None, timeout_s: float = 3600.0) -> dict:
    """Run ``cmd``; return its wall time (s), its own peak RSS (MiB), CPU times (s) and output.

    Peak RSS is the child's ``VmHWM``, polled every 10 ms while it runs (a high-water mark, so
    only growth in its last 10 ms could be missed). Not ``ru_maxrss``: on Linux a child's
    ``ru_maxrss`` starts from the parent's high-water mark at fork/exec, so a benchmark that
    generated its data in memory would see its own peak instead of the child's. CPU times come
    from ``os.wait4`` on that one child. Raises on failure or timeout.
    """
    full_env = None if env is None else os.environ | env
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=full_env, text=True)
    # Read the pipes on threads so a chatty child cannot block, then reap it with wait4.
    chunks: dict[str, str] = {}

    def drain(name, stream):
        chunks[name] = stream.read()

    threads = [threading.Thread(target=drain, args=(n, s)) for n, s in (("out", proc.stdout), ("err", proc.stderr))]
    for t in threads:
        t.start()
    deadline = start + timeout_s
    peak_kib = 0
    while True:
        peak_kib = max(peak_kib, _vm_hwm_kib(proc.pid))
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() > deadline:
            proc.kill()
            os.wait4(proc.pid, 0)
            raise TimeoutError(f"{cmd[0]} ran past {timeout_s} s")
        time.sleep(0.01)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    for t in threads:
        t.join()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} exited {proc.returncode}:\n{chunks.get('err', '')[-3000:]}")
    return {"wall_s": wall, "peak_rss_mib": peak_kib / 1024.0, "user_s": usage.ru_utime,
            "sys_s": usage.ru_stime, "stdout": chunks.get("out", ""), "stderr": chunks.get("err", "")}


def loganalytics_cmd(*args: str) -> list[str]:
    """``python -m loganalytics ARGS`` with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "loganalytics", *map(str, args)]


def self_peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Stopwatch:
    """Wall and CPU seconds (this process, all threads: user + sys) of a ``with`` block.

    On a shared machine wall time depends on the other jobs; CPU time much less so. Both are
    recorded, with the load average at the start, so the figures can be read honestly.
    """

    def __enter__(self):
        self.load = os.getloadavg()[0]
        self._wall = time.perf_counter()
        ru = resource.getrusage(resource.RUSAGE_SELF)
        self._cpu = ru.ru_utime + ru.ru_stime
        return self

    def __exit__(self, *exc):
        ru = resource.getrusage(resource.RUSAGE_SELF)
        self.wall_s = time.perf_counter() - self._wall
        self.cpu_s = ru.ru_utime + ru.ru_stime - self._cpu
        return False

    def record(self) -> dict:
        return {"wall_s": self.wall_s, "cpu_s": self.cpu_s, "loadavg_1min_at_start": self.load}
