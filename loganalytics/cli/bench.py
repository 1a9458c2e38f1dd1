"""``loganalytics bench``: run the benchmark scripts of ``benchmarks/``, each in its own subprocess.

Every script follows the protocol of ``benchmarks/README.md``: ``bench_<name>.py [--quick]
[--json PATH]`` writes one JSON object whose ``comparisons`` carry a ``ratio`` against a baseline
measured in the same run. This module runs them, prints one table row per comparison and writes
all results (with the machine and the load average around each run) atomically to ``--out``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import typer

# name -> (script in benchmarks/, extra arguments). Order is the run order: cheap ones first.
BENCHMARKS: dict[str, tuple[str, tuple[str, ...]]] = {
    "lookup": ("bench_lookup.py", ()),
    "import": ("bench_import.py", ()),
    "synthesis": ("bench_synthesis.py", ()),
    "scoring": ("bench_scoring.py", ("--part", "throughput")),
    "dask": ("bench_scoring.py", ("--part", "dask")),
    "memory": ("bench_memory.py", ()),
}

_PACKAGES = ("numpy", "scipy", "polars", "numba", "jax", "jaxlib", "hj-reachability", "dask", "distributed")


def default_dir() -> Path:
    """The repository's ``benchmarks/`` folder (a source checkout's; not shipped in wheels)."""
    from loganalytics import resources

    return resources.path("benchmarks")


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
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = json.loads(line)
            except ValueError:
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
                             "stdout_tail": _tail(exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or "")}
        wall = time.perf_counter() - start
        record |= {"returncode": proc.returncode, "wall_s": wall,
                   "loadavg_before": load_before, "loadavg_after": os.getloadavg()}
        result = None
        if out_json.is_file():
            try:
                result = json.loads(out_json.read_text(encoding="utf-8"))
            except ValueError:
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


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return "" if x is None else str(x)
    if isinstance(x, (int, float)):
        return f"{x:.3g}" if abs(x) < 1000 else f"{x:,.0f}"
    return str(x)


def render(records: list[dict]):
    """A rich table: one row per comparison, or one per benchmark that produced none."""
    from rich.table import Table

    table = Table(title="loganalytics bench (ratios against baselines measured in the same run)")
    for col, kw in (("benchmark", {}), ("comparison", {}), ("ours s", {"justify": "right"}),
                    ("baseline s", {"justify": "right"}), ("ratio / figure", {"justify": "right"}),
                    ("target", {"justify": "right"}), ("met", {}), ("wall s", {"justify": "right"})):
        table.add_column(col, **kw)
    for rec in records:
        rows = comparisons(rec) if rec["status"] == "ok" else []
        if not rows:
            msg = rec.get("message") or (rec.get("stderr_tail") or "").strip().splitlines()[-1:] or [""]
            table.add_row(rec["name"], f"[red]{rec['status']}[/red] {msg if isinstance(msg, str) else msg[0]}"[:100],
                          "", "", "", "", "", _fmt(rec.get("wall_s")))
            continue
        for i, row in enumerate(rows):
            ok = meets(row)
            target = "" if row.get("target") is None else f"{row.get('target_op', '>=')} {_fmt(row['target'])}"
            table.add_row(rec["name"] if i == 0 else "", str(row.get("name", "")), _fmt(row.get("ours_s")),
                          _fmt(row.get("baseline_s")), _fmt(row.get("ratio")) + (f" {row['unit']}" if row.get("unit") else ""),
                          target, {True: "[green]yes[/green]", False: "[red]no[/red]", None: ""}[ok],
                          _fmt(rec.get("wall_s")) if i == 0 else "")
    return table


def run_all(names: list[str], bench_dir: Path, *, quick: bool, timeout_s: float, console=None) -> dict:
    """Run ``names`` in order; return the report (machine, records) that ``--out`` stores."""
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    records = []
    for i, name in enumerate(names, 1):
        if console is not None:
            with console.status(f"[{i}/{len(names)}] {name} ({BENCHMARKS[name][0]}{' --quick' if quick else ''})"):
                records.append(run_benchmark(name, bench_dir, quick=quick, timeout_s=timeout_s))
            rec = records[-1]
            console.print(f"[{i}/{len(names)}] {name}: {rec['status']}" + (f" ({rec['wall_s']:.1f} s)" if "wall_s" in rec else ""))
        else:
            records.append(run_benchmark(name, bench_dir, quick=quick, timeout_s=timeout_s))
    return {"format": "loganalytics-bench", "format_version": 1, "started_utc": started, "quick": quick,
            "machine": machine_info(), "benchmarks": records}


def register(app: typer.Typer) -> None:
    @app.command("bench")
    def bench_command(
        quick: bool = typer.Option(False, "--quick", help="Small sizes: a smoke run, not a measurement."),
        only: list[str] = typer.Option(None, "--only", help=f"Run only these (repeatable): {', '.join(BENCHMARKS)}."),
        out: Path = typer.Option(None, "--out", help="Write every result (and the machine) to this JSON file."),
        bench_dir: Path = typer.Option(None, "--dir", help="The benchmarks folder (default: the repository's)."),
        timeout: float = typer.Option(None, "--timeout", help="Seconds allowed per benchmark (default 300 quick, 3600 full)."),
    ) -> None:
        """Run the benchmarks (each in a subprocess) and print ratios against same-run baselines."""
        from rich.console import Console

        from loganalytics.atomic import atomic_write_text
        from loganalytics.errors import InputError

        names = list(BENCHMARKS)
        if only:
            wanted = [n.strip() for item in only for n in item.split(",") if n.strip()]
            unknown = [n for n in wanted if n not in BENCHMARKS]
            if unknown:
                raise InputError(None, f"unknown benchmark {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
            names = [n for n in BENCHMARKS if n in wanted]
        bench_dir = (bench_dir or default_dir()).resolve()
        if not bench_dir.is_dir():
            raise InputError(bench_dir, "benchmarks folder not found (run from a source checkout or pass --dir)")
        console = Console(stderr=True)
        report = run_all(names, bench_dir, quick=quick, timeout_s=timeout or (300.0 if quick else 3600.0), console=console)
        stdout = Console()
        if not stdout.is_terminal:
            stdout = Console(width=160)
        stdout.print(render(report["benchmarks"]))
        if out is not None:
            atomic_write_text(out, json.dumps(report, indent=2, sort_keys=True) + "\n")
            console.print(f"wrote {out}")
        bad = [r["name"] for r in report["benchmarks"] if r["status"] != "ok"]
        if bad:
            console.print(f"[red]not measured:[/red] {', '.join(bad)}")
            raise typer.Exit(1)
