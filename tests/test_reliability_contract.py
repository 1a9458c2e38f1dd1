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
