"""`loganalytics score | report | timeline` end to end, and the bad-input contract (status 2, one line, no output)."""

from __future__ import annotations

import json

import polars as pl
import pytest

from _score_fixtures import agent_frame, frame_file, tables_dir
from loganalytics import score
from loganalytics.cli import main


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    return root, tables_dir(root / "tables"), frame_file(root / "log.parquet", agent_frame(seed=21))


def _err_lines(capsys):
    """stderr's lines, blank ones included (a blank line before the error used to be filtered out here)."""
    return capsys.readouterr().err.splitlines()


def test_score_report_timeline_end_to_end(setup, tmp_path, capsys):
    root, tdir, log = setup
    out, ego = tmp_path / "s.parquet", tmp_path / "e.parquet"
    assert main(["score", str(log), "--tables", str(tdir), "--concepts", "wc-hj,brake", "--chunk-frames", "5",
                 "--out", str(out), "--per-ego", str(ego)]) == 0
    assert "pair states" in capsys.readouterr().out
    frame, meta = score.read_scored(out)
    assert meta["concepts"] == ["wc-hj", "brake"] and "value_constant" not in frame.columns
    assert pl.read_parquet(ego).equals(score.ego_safety(frame))
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0  # tables dir found from the metadata
    assert (tmp_path / "rep" / "percentiles.csv").read_text().startswith("concept,mean,p0,p5,p50,p95,p100,n\n")
    assert main(["timeline", str(out), "--log", str(log), "--save", str(tmp_path / "t.rrd")]) == 0
    assert (tmp_path / "t.rrd").stat().st_size > 0


def test_scoring_twice_gives_identical_files(setup, tmp_path):
    root, tdir, log = setup
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    assert main(["score", str(log), "--tables", str(tdir), "--out", str(a)]) == 0
    assert main(["score", str(log), "--tables", str(tdir), "--chunk-frames", "3", "--out", str(b)]) == 0
    fa, ma = score.read_scored(a)
    fb, mb = score.read_scored(b)
    assert fa.equals(fb) and ma == mb
    assert main(["score", str(log), "--tables", str(tdir), "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def _bad_logs(tmp_path):
    bad = tmp_path / "bad_input.txt"
    bad.write_text("hello\n1 2 3\n")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    return {"garbage": bad, "empty": empty, "missing": tmp_path / "nope.csv"}


@pytest.mark.parametrize("case", ["garbage", "empty", "missing"])
def test_score_bad_log_contract(setup, tmp_path, capsys, case):
    root, tdir, _ = setup
    log = _bad_logs(tmp_path)[case]
    out = tmp_path / "o.parquet"
    assert main(["score", str(log), "--tables", str(tdir), "--out", str(out)]) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("error:") and log.name in lines[0], lines
    assert not out.exists() and not list(tmp_path.glob(".o.parquet*"))


def test_score_bad_tables_dir_contract(setup, tmp_path, capsys):
    root, _, log = setup
    out = tmp_path / "o.parquet"
    for tables in (tmp_path / "no_such_dir", tmp_path):  # missing; exists but holds no table
        assert main(["score", str(log), "--tables", str(tables), "--out", str(out)]) == 2
        lines = _err_lines(capsys)
        assert len(lines) == 1 and lines[0].startswith("error:"), lines
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "wc-hj.npz").write_bytes(b"PK\x03\x04 not really a zip")
    assert main(["score", str(log), "--tables", str(corrupt), "--out", str(out)]) == 2
    assert "wc-hj.npz" in _err_lines(capsys)[0]
    assert main(["score", str(log), "--tables", str(setup[1]), "--concepts", "zeta", "--out", str(out)]) == 2
    assert "zeta" in _err_lines(capsys)[0]
    assert not out.exists()


@pytest.mark.parametrize("command", ["report", "timeline"])
def test_report_and_timeline_bad_scored_file_contract(setup, tmp_path, capsys, command):
    cases = {"missing": tmp_path / "missing.parquet", "text": tmp_path / "text.parquet",
             "other": tmp_path / "other.parquet", "future": tmp_path / "future.parquet"}
    cases["text"].write_text("not parquet")
    pl.DataFrame({"x": [1]}).write_parquet(cases["other"])
    import pyarrow as pa
    import pyarrow.parquet as pq
    pq.write_table(pa.table({"x": [1]}).replace_schema_metadata(
        {score.METADATA_KEY: json.dumps({"format": score.SCORED_FORMAT, "format_version": 99}).encode()}),
        cases["future"])
    for name, path in cases.items():
        target = tmp_path / ("rep" if command == "report" else "t.rrd")
        args = [command, str(path), "--out" if command == "report" else "--save", str(target)]
        assert main(args) == 2, name
        lines = _err_lines(capsys)
        assert len(lines) == 1 and lines[0].startswith("error:") and path.name in lines[0], (name, lines)
        assert not target.exists()


def test_output_must_be_parquet(setup, tmp_path, capsys):
    root, tdir, log = setup
    assert main(["score", str(log), "--tables", str(tdir), "--out", str(tmp_path / "s.csv")]) == 2
    assert _err_lines(capsys)[0].startswith("error:")


def test_default_concepts_are_every_table_of_the_default_directory(setup, tmp_path, monkeypatch, capsys):
    root, tdir, log = setup
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(tdir))
    out = tmp_path / "s.parquet"
    assert main(["score", str(log), "--out", str(out)]) == 0
    meta = score.read_scored_metadata(out)
    assert meta["concepts"] == ["wc-hj", "hocbf-hj", "brake", "constant"]
    assert meta["tables_dir"] == str(tdir.resolve())


@pytest.mark.parametrize("change", ["concepts", "tables", "window", "method"])
def test_resume_against_a_file_scored_differently_is_refused(setup, tmp_path, capsys, change):
    """Exit 2, one error: line naming why, the existing file untouched; the same command resumes fine."""
    from _score_fixtures import l_table
    from loganalytics import tables as tables_mod

    root, tdir, log = setup
    out = tmp_path / "s.parquet"
    base = ["score", str(log), "--out", str(out), "--concepts", "wc-hj,brake"]
    assert main([*base, "--tables", str(tdir)]) == 0
    assert main([*base, "--tables", str(tdir), "--resume"]) == 0  # the same command: reused
    if change == "method":  # a file whose Brake was interpolated in its table (as before the closed forms)
        scored = score.ScoredFile(out)
        meta = {**scored.meta, "tables": {c: {**r, "method": "table"} for c, r in scored.meta["tables"].items()}}
        score.save_scored(scored.read(), meta, out)
    before = out.read_bytes()
    capsys.readouterr()
    argv = {"concepts": ["score", str(log), "--out", str(out), "--concepts", "wc-hj", "--tables", str(tdir)],
            "tables": [*base, "--tables", str(tables_mod.save(l_table("wc-hj", 0.7), tmp_path / "t").parent)],
            "window": [*base, "--tables", str(tdir)],
            "method": [*base, "--tables", str(tdir)]}[change]
    if change == "tables":
        tables_mod.save(l_table("brake", 0.1), tmp_path / "t")
    if change == "window":
        meta = score.ScoredFile(out).meta
        score.save_scored(score.ScoredFile(out).read(), {**meta, "window": {"dx": [-5.0, 5.0], "dy": [-1.0, 1.0]}},
                          out)
        before = out.read_bytes()
    assert main([*argv, "--resume"]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and err[0].startswith("error:") and "cannot resume" in err[0], err
    want = {"concepts": "concepts", "tables": "checksums differ", "window": "pair window", "method": "brake scored"}
    assert want[change] in err[0] and out.read_bytes() == before
