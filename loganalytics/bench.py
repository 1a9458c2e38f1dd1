"""The benchmark runner: each ``benchmarks/bench_<name>.py`` in its own subprocess, per the protocol.

Every script follows the protocol of ``benchmarks/README.md``: ``bench_<name>.py [--quick]
[--json PATH]`` writes one JSON object whose ``comparisons`` carry a ``ratio`` against a baseline
measured in the same run. :func:`run_all` runs the chosen scripts and returns the report that
``loganalytics bench --out`` stores: the machine, and per script its status, wall time, the load
average around it and its JSON object. ``loganalytics bench`` prints it (:mod:`loganalytics.cli.bench`).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path

# name -> (script in benchmarks/, extra arguments). Order is the run order: cheap ones first.
BENCHMARKS: dict[str, tuple[str, tuple[str, ...]]] = {
    "lookup": ("bench_lookup.py", ()),
    "import": ("bench_import.py", ()),
    "synthesis": ("bench_synthesis.py", ()),
    "scoring": ("bench_scoring.py", ("--part", "throughput")),
    "dask": ("bench_scoring.py", ("--part", "dask")),
    "memory": ("bench_memory.py", ()),
    "closed_form": ("bench_closed_form.py", ()),
}

_PACKAGES = ("numpy", "scipy", "polars", "numba", "jax", "jaxlib", "hj-reachability", "dask", "distributed")


def machine_info() -> dict:
    """CPU count, platform, Python and the versions of the packages the hot paths use."""
    versions = {}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "packages": versions,
    }


def _last_json_line(text: str) -> dict | None:
    from loganalytics import jsonfile
    from loganalytics.errors import InputError

    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = jsonfile.loads(None, line)
            except InputError:  # not JSON (or nested too deeply to read): not the result line
                continue
            if isinstance(obj, dict):
                return obj
    return None


def _tail(text: str, n: int = 2000) -> str:
    return text[-n:] if text else ""


def run_benchmark(name: str, bench_dir: Path, *, quick: bool, timeout_s: float) -> dict:
    """Run one benchmark script in a fresh interpreter; return its record (never raises for a failed script).

    The record holds ``status`` ("ok" | "failed" | "timeout" | "missing" | "no-result"), the
    return code, wall time in s, the load average before and after, and the script's JSON object.
    """
    script, extra = BENCHMARKS[name]
    path = bench_dir / script
    record: dict = {"name": name, "script": script, "args": list(extra), "quick": quick}
    if not path.is_file():
        return record | {"status": "missing", "message": f"{script} not found"}
    with tempfile.TemporaryDirectory(prefix=f"bench-{name}-") as tmp:
        out_json = Path(tmp) / "result.json"
        base = [sys.executable, str(path), *extra, *(["--quick"] if quick else [])]
        load_before = os.getloadavg()
        start = time.perf_counter()
        try:
            proc = subprocess.run([*base, "--json", str(out_json)], capture_output=True, text=True,
                                  timeout=timeout_s, cwd=bench_dir.parent)
            if proc.returncode == 2 and "unrecognized arguments: --json" in proc.stderr:
                proc = subprocess.run(base, capture_output=True, text=True, timeout=timeout_s, cwd=bench_dir.parent)
        except subprocess.TimeoutExpired as exc:
            return record | {"status": "timeout", "wall_s": time.perf_counter() - start,
                             "message": f"no result within {timeout_s:.0f} s",
                             "stdout_tail": _tail(exc.stdout.decode() if isinstance(exc.stdout, bytes)
                                                  else exc.stdout or "")}
        wall = time.perf_counter() - start
        record |= {"returncode": proc.returncode, "wall_s": wall,
                   "loadavg_before": load_before, "loadavg_after": os.getloadavg()}
        result = None
        if out_json.is_file():
            from loganalytics import jsonfile
            from loganalytics.errors import InputError

            try:
                result = jsonfile.loads(out_json, out_json.read_bytes())
            except InputError:  # unreadable (or nested too deeply): fall back to the last JSON line of stdout
                result = None
        if result is None:
            result = _last_json_line(proc.stdout)
    if proc.returncode != 0:
        return record | {"status": "failed", "result": result, "stdout_tail": _tail(proc.stdout),
                         "stderr_tail": _tail(proc.stderr)}
    if result is None:
        return record | {"status": "no-result", "stdout_tail": _tail(proc.stdout), "stderr_tail": _tail(proc.stderr)}
    return record | {"status": "ok", "result": result}


def comparisons(record: dict) -> list[dict]:
    """The comparison rows of one benchmark record: its ``comparisons`` list, else every dict with a ``ratio``."""
    result = record.get("result")
    if not isinstance(result, dict):
        return []
    rows = result.get("comparisons")
    if isinstance(rows, list):
        return [r for r in rows if isinstance(r, dict)]
    found: list[dict] = []

    def walk(obj, path: str) -> None:
        if isinstance(obj, dict):
            if "ratio" in obj:
                found.append({"name": obj.get("name", path or record["name"])} | obj)
            for key, val in obj.items():
                walk(val, f"{path}.{key}" if path else str(key))
        elif isinstance(obj, list):
            for i, val in enumerate(obj):
                walk(val, f"{path}[{i}]")

    walk(result, "")
    return found


def meets(row: dict) -> bool | None:
    """Whether a comparison meets its target (None when it states none)."""
    ratio, target = row.get("ratio"), row.get("target")
    if not isinstance(ratio, (int, float)) or not isinstance(target, (int, float)):
        return None
    return ratio <= target if row.get("target_op", ">=") == "<=" else ratio >= target


def select(only: Sequence[str] | None) -> list[str]:
    """The benchmarks to run, in run order: all, or those in ``only`` (items may list several, comma-separated)."""
    from loganalytics.errors import InputError

    if not only:
        return list(BENCHMARKS)
    wanted = [n.strip() for item in only for n in item.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in BENCHMARKS]
    if unknown:
        raise InputError(None, f"unknown benchmark {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    return [n for n in BENCHMARKS if n in wanted]


def default_dir() -> Path:
    """The source checkout's ``benchmarks/`` folder (not installed with the package)."""
    from loganalytics import resources

    return resources.path("benchmarks")


def run_all(names: Sequence[str], bench_dir: Path | None = None, *, quick: bool, timeout_s: float,
            progress: Callable[[str, dict], None] | None = None) -> dict:
    """Run ``names`` from ``bench_dir`` (default :func:`default_dir`) in order; the report ``--out`` stores.

    ``progress(event, info)``: ``"start"`` (index, n, name, script) before each script and
    ``"done"`` (index, n, record) after it.
    """
    from loganalytics.errors import InputError

    bench_dir = Path(bench_dir or default_dir()).resolve()
    if not bench_dir.is_dir():
        raise InputError(bench_dir, "benchmarks folder not found (run from a source checkout or pass --dir)")
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    records = []
    for i, name in enumerate(names, 1):
        if progress:
            progress("start", {"index": i, "n": len(names), "name": name, "script": BENCHMARKS[name][0]})
        records.append(run_benchmark(name, bench_dir, quick=quick, timeout_s=timeout_s))
        if progress:
            progress("done", {"index": i, "n": len(names), "record": records[-1]})
    return {"format": "loganalytics-bench", "format_version": 1, "started_utc": started, "quick": quick,
            "machine": machine_info(), "benchmarks": records}
