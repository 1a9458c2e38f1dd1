"""The benchmark runner: protocol handling, table, JSON report, failure reporting (no timings asserted)."""

import json
import textwrap

import pytest

from loganalytics import bench
from loganalytics.cli import main

GOOD = textwrap.dedent('''
    import argparse, json
    p = argparse.ArgumentParser(); p.add_argument("--quick", action="store_true"); p.add_argument("--json")
    a = p.parse_args()
    obj = {"benchmark": "lookup", "quick": a.quick, "comparisons": [
        {"name": "ours vs baseline", "ours_s": 0.5, "baseline_s": 2.0, "ratio": 4.0, "target": 20, "target_op": ">="}]}
    open(a.json, "w").write(json.dumps(obj))
''')
STDOUT_ONLY = textwrap.dedent('''
    import argparse, json
    p = argparse.ArgumentParser(); p.add_argument("--quick", action="store_true")
    p.parse_args()
    print("human summary")
    print(json.dumps({"solve": {"ratio": 1.2, "target": 1.5, "target_op": "<="}}))
''')


def test_runner_reads_json_file_and_stdout_fallback(tmp_path):
    (tmp_path / "bench_lookup.py").write_text(GOOD)
    (tmp_path / "bench_synthesis.py").write_text(STDOUT_ONLY)
    (tmp_path / "bench_import.py").write_text("raise SystemExit('boom')\n")
    report = bench.run_all(["lookup", "synthesis", "import", "memory"], tmp_path, quick=True, timeout_s=60)
    by = {r["name"]: r for r in report["benchmarks"]}
    assert by["lookup"]["status"] == "ok" and by["lookup"]["result"]["quick"] is True
    assert [bench.meets(r) for r in bench.comparisons(by["lookup"])] == [False]
    (row,) = bench.comparisons(by["synthesis"])
    assert row["name"] == "solve" and bench.meets(row) is True
    assert by["import"]["status"] == "failed" and "boom" in by["import"]["stderr_tail"]
    assert by["memory"]["status"] == "missing"
    assert report["machine"]["cpu_count"] >= 1


def test_cli_writes_report_and_fails_when_a_benchmark_is_missing(tmp_path, capsys):
    (tmp_path / "bench_lookup.py").write_text(GOOD)
    out = tmp_path / "r.json"
    assert main(["bench", "--quick", "--only", "lookup", "--dir", str(tmp_path), "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert [r["name"] for r in report["benchmarks"]] == ["lookup"] and report["quick"] is True
    assert "ours vs baseline" in capsys.readouterr().out
    assert main(["bench", "--quick", "--only", "memory", "--dir", str(tmp_path)]) == 1


@pytest.mark.parametrize("argv", [["bench", "--only", "nope"], ["bench", "--dir", "/nonexistent/bench"]])
def test_cli_bad_arguments_are_one_line_errors(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


@pytest.mark.slow
def test_repository_benchmarks_quick_smoke(tmp_path, monkeypatch):
    """The real scripts of benchmarks/ in --quick mode, on tiny tables: every one reports comparisons."""
    from loganalytics import tables
    from test_perf_distributed import _tiny_table

    for concept, shift in (("brake", 0.5), ("constant", 1.5)):
        tables.save(_tiny_table(concept, shift), tmp_path / "tables")
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(tmp_path / "tables"))
    report = bench.run_all(["scoring", "dask", "memory"], bench.default_dir(), quick=True, timeout_s=900)
    for rec in report["benchmarks"]:
        assert rec["status"] == "ok", (rec["name"], rec.get("stderr_tail"))
        rows = bench.comparisons(rec)
        assert rows and all(isinstance(r["ratio"], float) for r in rows)
    dask = next(r for r in report["benchmarks"] if r["name"] == "dask")
    assert bench.comparisons(dask)[0]["detail"]["byte_identical_to_local"] is True
