"""The top-level Python API (``loganalytics.score`` etc.): one log, any form, the same scores as the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

import loganalytics as la
from fuzz import corpus
from loganalytics import score as score_mod
from loganalytics.cli import main
from loganalytics.errors import InputError

REPO = Path(__file__).resolve().parents[1]
TIDY = REPO / "examples" / "data" / "ngsim" / "i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


def test_a_path_an_imported_log_a_polars_and_a_pandas_frame_score_like_the_cli(tmp_path, capsys):
    pytest.importorskip("pandas")
    log = la.import_log(TIDY)
    shuffled = log.frame.sample(fraction=1.0, shuffle=True, seed=0)  # the boundary puts rows in order
    by_path = la.score(TIDY)
    assert by_path.height > 50_000 and by_path["unsafe_wc_hj"].any()
    for other in (la.score(log), la.score(shuffled), la.score(shuffled.to_pandas())):
        assert other.equals(by_path)
    assert main(["score", str(TIDY), "--out", str(tmp_path / "cli.parquet")]) == 0
    capsys.readouterr()
    cli, meta = score_mod.read_scored(tmp_path / "cli.parquet")
    assert meta["concepts"] == list(la.load_tables())
    assert cli.equals(by_path)


def test_tables_as_a_directory_a_table_set_or_a_mapping(tmp_path):
    frame = corpus.agent_frame()
    directory = corpus.tables_dir(tmp_path)
    tables = la.load_tables(directory)
    want = la.score(frame, directory)
    assert list(tables) == ["wc-hj", "brake"]  # the paper's order
    assert la.score(frame, tables).equals(want) and la.score(frame, dict(tables)).equals(want)
    assert want.select(pl.col("value_wc_hj").is_null() == ~pl.col("inside_wc_hj")).to_series().all()


def test_a_frame_outside_the_schema_is_one_input_error():
    frame = corpus.agent_frame()
    with pytest.raises(InputError, match="lacks column.*width"):
        la.score(frame.drop("width"))
    with pytest.raises(InputError, match="speed"):
        la.score(frame.with_columns(pl.col("speed") * -1))
    with pytest.raises(TypeError, match="polars or pandas"):
        la.score(frame.to_numpy())


def test_report_and_percentiles_of_a_frame_match_the_cli_of_its_file(tmp_path, capsys):
    log, directory = corpus.frame_parquet(tmp_path), corpus.tables_dir(tmp_path)
    scored_path = tmp_path / "s.parquet"
    assert main(["score", str(log), "--tables", str(directory), "--out", str(scored_path)]) == 0
    assert main(["report", str(scored_path), "--tables", str(directory), "--out", str(tmp_path / "cli")]) == 0
    capsys.readouterr()
    scored = la.score(log, directory)
    files = la.report(scored, tmp_path / "api", directory)
    assert [p.name for p in files] == [p.name for p in sorted((tmp_path / "cli").iterdir())]
    for name in ("percentiles.csv", "confusion.csv", "log_confusion.csv", "percentiles.md"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert la.percentiles(scored).equals(la.percentiles(scored_path))
    assert la.percentiles(scored)["concept"].to_list() == ["wc-hj", "brake"]
    with pytest.raises(InputError, match="do not have"):
        la.report(scored.with_columns(pl.lit(1.0).alias("value_other")), tmp_path / "bad", directory)


def test_importing_loganalytics_imports_no_heavy_dependency():
    code = ("import sys, loganalytics as la; heavy = {'polars', 'numpy', 'jax', 'numba', 'pyarrow'} & set(sys.modules);"
            " print(sorted(heavy)); assert callable(la.score) and callable(la.report)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr


def test_events_of_a_file_a_frame_and_the_report_agree(tmp_path, capsys):
    from loganalytics.events import EVENT_SCHEMA

    path = tmp_path / "s.parquet"
    assert main(["score", str(TIDY), "--out", str(path)]) == 0
    assert main(["report", str(path), "--out", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    by_file, by_frame = la.events(path), la.events(la.score(TIDY))
    assert by_file.height > 10 and by_file["lookback_states"].sum() > 0
    assert by_file.equals(by_frame)
    csv = pl.read_csv(tmp_path / "rep" / "events.csv", schema_overrides=EVENT_SCHEMA)
    assert csv.drop("t_start", "t_end", "duration", "min_value", "t_min", "min_ttc").equals(
        by_file.drop("t_start", "t_end", "duration", "min_value", "t_min", "min_ttc"))
    assert la.events is not None and callable(la.events) and la.events.events is not None  # module and function


def test_timeline_of_the_api_is_the_cli_s(tmp_path, capsys):
    pytest.importorskip("rerun")
    path = tmp_path / "s.parquet"
    assert main(["score", str(TIDY), "--out", str(path)]) == 0
    info = la.timeline(path, TIDY, save=tmp_path / "api.rrd", concept="brake")
    assert info["mode"] == "save" and info["episodes"] > 0
    assert main(["timeline", str(path), "--log", str(TIDY), "--save", str(tmp_path / "cli.rrd"), "--concept",
                 "brake"]) == 0
    assert (f"timeline of log {info['log_id']}: {info['frames']:,} frames, {info['boxes']:,} boxes, "
            f"{info['episodes']:,} unsafe episodes under brake") in capsys.readouterr().out
    assert (tmp_path / "api.rrd").stat().st_size > 10_000 and (tmp_path / "cli.rrd").stat().st_size > 10_000
    with pytest.raises(InputError, match="choose one"):
        la.timeline(path, save=tmp_path / "x.rrd", serve=True)
