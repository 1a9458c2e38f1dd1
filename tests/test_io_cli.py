"""``loganalytics import``: the output contract and the bad-input contract (exit 2, one line)."""

from __future__ import annotations

import polars as pl
import pytest

from io_fixtures import PEACH, raw_subset, tidy_subset
from loganalytics.cli import main
from loganalytics.io.frame import parquet_meta


def run(capsys, *argv):
    code = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


def test_import_tidy_to_parquet(tmp_path, capsys):
    out = tmp_path / "tidy.parquet"
    code, stdout, err = run(capsys, "import", tidy_subset(tmp_path), "--out", out)
    assert code == 0 and err == ""
    assert "format ngsim-tidy (detected" in stdout and "rows" in stdout and "agents" in stdout
    f = pl.read_parquet(out)
    meta = parquet_meta(out)
    assert meta["format"] == "ngsim-tidy" and meta["rows"] == f.height and meta["smoothing"]["window_samples"] == 15
    # the written frame is itself an importable format
    code, stdout, _ = run(capsys, "import", out, "--out", tmp_path / "again.parquet")
    assert code == 0 and "format frame" in stdout
    assert pl.read_parquet(tmp_path / "again.parquet").equals(f)


def test_import_warns_once_per_kind(tmp_path, capsys):
    code, _, err = run(capsys, "import", PEACH, "--out", tmp_path / "p.parquet")
    lines = err.strip().splitlines()
    assert code == 0 and len(lines) == 1 and lines[0].startswith("warning:") and "single frame" in lines[0]
    assert parquet_meta(tmp_path / "p.parquet")["warnings"]["single_frame_vehicles"] > 0


def test_duplicate_rows_counted(tmp_path, capsys):
    raw = raw_subset(tmp_path)
    lines = raw.read_text().splitlines(keepends=True)
    dup = tmp_path / "dup.txt"
    dup.write_text("".join(lines[:10] + lines[3:6] + lines[10:]))
    code, _, err = run(capsys, "import", dup, "--out", tmp_path / "d.parquet")
    assert code == 0 and err.count("warning:") == 1 and "3 exact duplicate row(s)" in err
    assert parquet_meta(tmp_path / "d.parquet")["warnings"]["duplicate_rows"] == 3


def _bad_files(tmp_path):
    raw = raw_subset(tmp_path)
    good = raw.read_text().splitlines()
    tidy = tidy_subset(tmp_path).read_text().splitlines()

    def write(name, lines):
        p = tmp_path / name
        p.write_text("\n".join(lines) + "\n")
        return p

    fields = good[4].split()
    conflict = " ".join(fields[:5] + [str(float(fields[5]) + 3.0)] + fields[6:])
    neg = " ".join(fields[:11] + ["-5.0"] + fields[12:])
    fast = " ".join(fields[:11] + ["900.0"] + fields[12:])
    word = " ".join(fields[:5] + ["abc"] + fields[6:])
    nan = " ".join(fields[:4] + ["nan"] + fields[5:])
    t5 = tidy[5].split(",")
    tidy_bad = ",".join(t5[:10] + ["fast"] + t5[11:])  # v_vel, field 11
    peach = PEACH.read_text(encoding="utf-8-sig").splitlines()
    return {
        "dtg-long.csv": (write("dtg-long.csv", peach[:7] + [peach[7] + ",extra"] + peach[8:]), 8, None),
        "dtg-short.csv": (write("dtg-short.csv", peach[:7] + [peach[7].rsplit(",", 3)[0]] + peach[8:]), 8, None),
        "tidy-long.csv": (write("tidy-long.csv", tidy[:9] + [tidy[9] + ",1"] + tidy[10:]), 10, None),
        "unknown.txt": (write("unknown.txt", ["hello", "1 2 3"]), 1, None),
        "empty.txt": (write("empty.txt", []), None, None),
        "short-line.txt": (write("short-line.txt", good[:7] + [" ".join(fields[:12])] + good[7:]), 8, None),
        "long-line.txt": (write("long-line.txt", good[:7] + [good[7] + " 1.0"] + good[7:]), 8, None),
        "non-numeric.txt": (write("non-numeric.txt", good[:20] + [word] + good[20:]), 21, 6),
        "nan-field.txt": (write("nan-field.txt", good[:20] + [nan] + good[21:]), 21, 5),
        "negative-speed.txt": (write("negative-speed.txt", good[:20] + [neg] + good[21:]), 21, 12),
        "absurd-speed.txt": (write("absurd-speed.txt", good[:20] + [fast] + good[21:]), 21, 12),
        "conflict.txt": (write("conflict.txt", good + [conflict]), len(good) + 1, None),
        "header-only.csv": (write("header-only.csv", tidy[:1]), 2, None),
        "tidy-garbage.csv": (write("tidy-garbage.csv", tidy[:5] + [tidy_bad] + tidy[6:]), 6, 11),
    }


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    return _bad_files(tmp_path_factory.mktemp("bad"))


@pytest.mark.parametrize("name",
                         ["unknown.txt", "empty.txt", "short-line.txt", "long-line.txt", "non-numeric.txt",
                          "nan-field.txt",
                                  "negative-speed.txt", "absurd-speed.txt", "conflict.txt", "header-only.csv",
                                  "tidy-garbage.csv", "dtg-long.csv", "dtg-short.csv", "tidy-long.csv"])
def test_bad_input_contract(bad_files, tmp_path, capsys, name):
    path, line, col = bad_files[name]
    out = tmp_path / "o.parquet"
    code, _, err = run(capsys, "import", path, "--out", out)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}"), err
    assert "Traceback" not in err
    if line is not None:
        want = f"{path}:{line}" + (f":{col}:" if col else ":")
        assert lines[0].startswith(f"error: {want}"), lines[0]
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".o.parquet")]


def test_unknown_format_option_and_suffix(tmp_path, capsys):
    src = tidy_subset(tmp_path)
    code, _, err = run(capsys, "import", src, "--format", "nope", "--out", tmp_path / "o.parquet")
    assert code == 2 and err.startswith("error:") and "nope" in err
    code, _, err = run(capsys, "import", src, "--out", tmp_path / "o.csv")
    assert code == 2 and err.startswith("error:") and not (tmp_path / "o.csv").exists()
    code, _, err = run(capsys, "import", tmp_path / "missing.txt", "--out", tmp_path / "o.parquet")
    assert code == 2 and "no such file" in err
    (tmp_path / "somedir").mkdir()
    for fmt in ("auto", "ngsim-raw", "ngsim-tidy", "mcap"):
        code, _, err = run(capsys, "import", tmp_path / "somedir", "--format", fmt, "--out", tmp_path / "o.parquet")
        assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1, (fmt, err)
