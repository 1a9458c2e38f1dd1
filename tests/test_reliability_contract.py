"""The CLI contract for environment errors and hostile names: one ``error:`` line, status 2.

OS errors on output (a directory where a file goes, disk full, a read-only file system),
exhausted memory and too-deep nesting used to come out as "internal error", status 1; a file
name holding a newline or an escape sequence could forge a second ``error:`` line or colour the
terminal; InputError did not survive pickling (dask workers raise it).
"""

from __future__ import annotations

import errno
import pickle
from pathlib import Path

import pytest

from loganalytics.cli import main
from loganalytics.errors import InputError, printable

TIDY = Path(__file__).parents[1] / "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


def _run(capfd, argv) -> tuple[int, list[str]]:
    capfd.readouterr()
    code = main([str(a) for a in argv])
    _, err = capfd.readouterr()
    return code, err.strip().splitlines()


def test_input_error_pickles_with_its_location():
    exc = InputError("logs/a.csv", "bad field", line=3, column=7)
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is InputError and back.one_line() == exc.one_line() == "logs/a.csv:3:7: bad field"
    assert (back.path, back.line, back.column) == (Path("logs/a.csv"), 3, 7)


@pytest.mark.parametrize("name", ["a\nerror: forged.csv", "b\x1b[31mred.csv", "c\rerror: x.csv", "d\x00e.csv"])
def test_control_characters_in_names_are_escaped(name):
    line = InputError(name, f"cannot read {name}").one_line()
    assert line.isprintable() and "\n" not in line and "\x1b" not in line
    assert printable(name) in line


def test_missing_input_with_newline_in_its_name_is_one_line(capfd, tmp_path):
    code, lines = _run(capfd, ["import", tmp_path / "x\nerror: forged.csv", "--out", tmp_path / "o.parquet"])
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:") and "\\n" in lines[0], lines


def test_directory_where_the_output_file_goes_is_exit_2(capfd, tmp_path):
    out = tmp_path / "out.parquet"
    out.mkdir()
    code, lines = _run(capfd, ["import", TIDY, "--out", out])
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("error: ") and "internal error" not in lines[0] and "out.parquet" in lines[0], lines


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS])
def test_os_error_while_writing_is_exit_2_with_path_and_cause(capfd, tmp_path, monkeypatch, err):
    from loganalytics import io

    out = tmp_path / "o.parquet"

    def full_disk(frame, meta, path, *args, **kwargs):
        raise OSError(err, __import__("os").strerror(err), str(path))

    monkeypatch.setattr(io, "write_frame", full_disk)
    code, lines = _run(capfd, ["import", TIDY, "--out", out])
    assert code == 2 and len(lines) == 1, lines
    assert "o.parquet" in lines[0] and __import__("os").strerror(err) in lines[0], lines
    assert not out.exists()


def test_deeply_nested_json_is_exit_2_naming_the_file(capfd, tmp_path):
    deep = tmp_path / "params.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    code, lines = _run(capfd, ["tables", "build", "--concept", "hocbf-hj", "--grid", "5,5,3,3,3,3",
                               "--params", deep, "--out", tmp_path / "t"])
    assert code == 2 and len(lines) == 1, lines
    assert "params.json" in lines[0] and "nested too deeply" in lines[0], lines


def test_memory_error_is_exit_2(capfd, tmp_path, monkeypatch):
    from loganalytics import io

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(io, "import_log", exhausted)
    code, lines = _run(capfd, ["import", TIDY, "--out", tmp_path / "o.parquet"])
    assert code == 2 and len(lines) == 1 and "out of memory" in lines[0], lines


def test_check_outputs_refuses_an_output_that_is_or_holds_an_input(tmp_path):
    from loganalytics.atomic import check_outputs

    log = tmp_path / "logs" / "a.csv"
    log.parent.mkdir()
    log.write_text("x")
    (tmp_path / "hard.csv").hardlink_to(log)
    (tmp_path / "sym.csv").symlink_to(log)
    for out in (log, tmp_path / "logs", tmp_path, tmp_path / "hard.csv", tmp_path / "sym.csv",
                tmp_path / "logs" / ".." / "logs" / "a.csv"):
        with pytest.raises(InputError, match="overwrite the input"):
            check_outputs([out], [log])
    with pytest.raises(InputError, match="given twice"):
        check_outputs([tmp_path / "p.parquet", tmp_path / "q" / ".." / "p.parquet"])
    check_outputs([tmp_path / "scored.parquet", None, tmp_path / "report"], [log, None])  # distinct: fine


# -- exactly one line (issue 14) ---------------------------------------------------------------
def _raw(capfd, argv) -> tuple[int, str, str]:
    """``main(argv)``: status, stdout and stderr exactly as written (file-descriptor level, nothing stripped)."""
    capfd.readouterr()
    code = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv", [
    ["score", "/nonexistent.csv", "--out", "x.parquet"],  # the progress bar is on by default
    ["report", "/nonexistent.parquet", "--out", "rep"],
    ["timeline", "/nonexistent.parquet", "--save", "t.rrd"],
    ["import", "/nonexistent.csv", "--out", "x.parquet"],
])
def test_a_failing_command_writes_exactly_its_error_line(capfd, tmp_path, monkeypatch, argv):
    """Regression: `score` wrote a blank line before its error (rich's Progress.stop prints one on a console
    that is not a terminal). stderr is now exactly one line, byte for byte."""
    monkeypatch.chdir(tmp_path)
    code, out, err = _raw(capfd, argv)
    assert code == 2 and out == "" and err.startswith("error: /nonexistent.") and err.count("\n") == 1, repr(err)
    assert list(tmp_path.iterdir()) == []


# -- outputs against inputs (issue 14) ---------------------------------------------------------
@pytest.fixture(scope="module")
def frame_log(tmp_path_factory):
    from _score_fixtures import agent_frame, frame_file, tables_dir

    root = tmp_path_factory.mktemp("outputs")
    return frame_file(root / "log.parquet", agent_frame(seed=3)), tables_dir(root / "tables")


def _unchanged(path: Path, before: bytes) -> bool:
    return path.read_bytes() == before


@pytest.mark.parametrize("case", ["out is the log", "per-ego is the log", "per-ego is out", "out is the tables dir"])
def test_score_refuses_outputs_that_are_inputs_or_each_other(capfd, tmp_path, frame_log, case):
    """Regression: `score X --out X` replaced the input with its scores; `--per-ego P --out P` lost one output."""
    import shutil

    log = Path(shutil.copy(frame_log[0], tmp_path / "log.parquet"))
    tables = frame_log[1]
    before = log.read_bytes()
    out, per_ego = {"out is the log": (log, None), "per-ego is the log": (tmp_path / "s.parquet", log),
                    "per-ego is out": (tmp_path / "s.parquet", tmp_path / "s.parquet"),
                    "out is the tables dir": (tables, None)}[case]
    argv = ["score", log, "--tables", tables, "--out", out] + (["--per-ego", per_ego] if per_ego else [])
    code, _, err = _raw(capfd, argv)
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    assert ("overwrite the input" in err or "given twice" in err or "must be a .parquet" in err), err
    assert _unchanged(log, before) and sorted(p.name for p in tmp_path.iterdir()) == ["log.parquet"]


def test_report_import_timeline_and_confusion_refuse_their_input_as_output(capfd, tmp_path, frame_log):
    from loganalytics import score

    log, tables = frame_log
    scored = tmp_path / "scored.parquet"
    score.write_scored([log], scored, tables_dir=tables)
    frame = tmp_path / "frame.parquet"
    frame.write_bytes(log.read_bytes())
    tidy = tmp_path / "tidy.csv"
    tidy.write_bytes(TIDY.read_bytes())
    (tmp_path / "tidy.parquet").symlink_to(tidy)  # a link with the right suffix to an input
    (tmp_path / "scored.rrd").symlink_to(scored)
    snapshot = {p: p.read_bytes() for p in (scored, frame, tidy)}
    for argv in (["report", scored, "--out", tmp_path],  # the report directory would hold (and replace) the input
                 ["report", scored, "--tables", tables, "--out", tables],
                 ["import", frame, "--out", frame],
                 ["import", tidy, "--out", tmp_path / "tidy.parquet"],
                 ["timeline", scored, "--save", tmp_path / "scored.rrd"],
                 ["timeline", scored, "--log", frame, "--save", tmp_path / "scored.rrd"],
                 ["confusion", "--tables", tables, "--out", tables / "wc-hj.npz"]):
        code, _, err = _raw(capfd, argv)
        assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), (argv, err)
        assert "overwrite the input" in err, (argv, err)
    assert all(p.read_bytes() == data for p, data in snapshot.items())
    assert (tables / "wc-hj.npz").stat().st_size > 0


# -- a file name holding a newline never adds a line (issue 14) --------------------------------
def _commands(root: Path, name) -> list[list]:
    """Every command that prints a path, with inputs and outputs named by ``name(stem, suffix)``, in run order."""
    import shutil

    from fuzz import corpus

    root.mkdir()
    tables = corpus.tables_dir(root / name("tables", ""))
    tidy = Path(shutil.copy(TIDY, root / name("in", ".csv")))
    table = Path(shutil.copy(tables / "brake.npz", root / name("table", ".npz")))
    spec = root / name("spec", ".json")
    spec.write_text(__import__("json").dumps(__import__("loganalytics.spec", fromlist=["x"]).ConceptSpec().to_dict()))
    tw = Path(shutil.copy(Path(__file__).parents[1] / "examples/data/traffic_weaving/hitl_samples.csv",
                          root / name("tw", ".csv")))
    frame, scored = root / name("frame", ".parquet"), root / name("scored", ".parquet")
    return [
        ["import", tidy, "--out", frame],
        ["score", frame, "--tables", tables, "--out", scored, "--per-ego", root / name("ego", ".parquet")],
        ["report", scored, "--out", root / name("report", "")],
        ["timeline", scored, "--log", frame, "--save", root / name("timeline", ".rrd")],
        ["tables", "info", table],
        ["confusion", "--tables", tables, "--out", root / name("confusion", ".csv")],
        ["spec", spec],
        ["tables", "build", "--concept", "brake", "--method", "closed-form", "--grid", "5,5,3,3,3,3", "--out",
         root / name("built", ""), "--no-progress"],
        ["learn", "hocbf", tw, "--family", "linear", "--steps", "5", "--out", root / name("params", ".json"),
         "--no-progress"],
        ["predict", tw, "--samples", "2", "--out", root / name("pred", ".parquet")],
    ]


def test_a_file_name_with_a_newline_adds_no_line_to_any_command(capfd, tmp_path):
    """Each command is run twice, with plain names and with names holding a newline (and a forged
    ``error:`` after it): stdout and stderr must have the same number of lines, and no line may start
    with the forged text. Regression: `import` printed "PATH: N rows" with the newline raw."""
    plain = _commands(tmp_path / "plain", lambda stem, suffix: f"{stem}{suffix}")
    odd = _commands(tmp_path / "odd", lambda stem, suffix: f"{stem}\nerror: forged {stem}{suffix}")
    for a, b in zip(plain, odd, strict=True):
        runs = [_raw(capfd, argv) for argv in (a, b)]
        assert [r[0] for r in runs] == [0, 0], (a[0], runs)
        (_, out_a, err_a), (_, out_b, err_b) = runs
        assert (out_b.count("\n"), err_b.count("\n")) == (out_a.count("\n"), err_a.count("\n")), (a[:2], out_b, err_b)
        lines = (out_b + err_b).splitlines()
        assert not any(line.lstrip().startswith("error: forged") for line in lines), (a[:2], lines)
        assert "\\n" in out_b + err_b or a[0] == "spec", (a[:2], out_b, err_b)  # the name is shown, escaped


# -- JSON from files (issue 14) ----------------------------------------------------------------
DEEP = "[" * 100_000 + "]" * 100_000


def test_deeply_nested_scored_metadata_is_one_error_line_naming_the_file(capfd, tmp_path, frame_log):
    """The scored file's metadata JSON, 100,000 levels deep: one `error:` line with the path, status 2."""
    import pyarrow.parquet as pq

    from loganalytics import score
    from loganalytics.score.columns import METADATA_KEY

    log, tables = frame_log
    good = tmp_path / "good.parquet"
    score.write_scored([log], good, tables_dir=tables)
    deep = tmp_path / "deep.parquet"
    table = pq.read_table(good)
    pq.write_table(table.replace_schema_metadata({METADATA_KEY: DEEP.encode()}), deep)
    code, out, err = _raw(capfd, ["report", deep, "--out", tmp_path / "rep"])
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"error: {deep}: scored file metadata is not valid JSON") and "nested too deeply" in err


def test_a_benchmark_result_nested_too_deeply_is_a_result_missing_not_a_crash(tmp_path):
    from loganalytics import bench

    scripts = tmp_path / "benchmarks"
    scripts.mkdir()
    name, (script, _) = next(iter(bench.BENCHMARKS.items()))
    (scripts / script).write_text("import sys\npath = sys.argv[sys.argv.index('--json') + 1]\n"
                                  f"open(path, 'w').write({DEEP!r})\nprint({DEEP!r})\n")
    record = bench.run_benchmark(name, scripts, quick=True, timeout_s=60)
    assert record["status"] == "no-result", record.get("status")


def test_score_prints_the_importers_warnings_and_records_them(capfd, tmp_path):
    """A log with a 1,000 m jump imports with a warning naming the vehicle; scoring it printed nothing."""
    import polars as pl

    from loganalytics import io, score

    n = 30
    frame = pl.DataFrame({
        "log_id": "jump", "agent_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
        "t": [0.1 * k for k in range(n)] * 2,
        "x": [2.0 * k + (1000.0 if k >= 15 else 0.0) for k in range(n)] + [2.0 * k + 12.0 for k in range(n)],
        "y": 0.0, "heading": 0.0, "speed": 20.0, "accel": 0.0, "steer": 0.0, "lane": 1, "length": 4.5, "width": 1.8})
    log = io.write_frame(frame, {"source": "tests/test_reliability_contract"}, tmp_path / "jump.parquet")
    out = tmp_path / "scored.parquet"
    code, lines = _run(capfd, ["score", log, "--out", out])
    assert code == 0, lines
    warnings = [ln for ln in lines if ln.startswith("warning:")]
    assert warnings and any("vehicle" in ln or "1 " in ln for ln in warnings), lines
    record = score.read_scored_metadata(out)["logs"][0]
    assert record["import_warnings"] and all(w in " ".join(warnings) for w in record["import_warnings"])
