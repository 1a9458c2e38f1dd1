"""Report tables (percentile maths against numpy, log confusion counts) and the report directory."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest

from _score_fixtures import CONCEPTS, agent_frame, frame_file, tables_dir
from loganalytics import report, score
from loganalytics.errors import InputError
from loganalytics.viz import dashboard


def test_percentile_table_matches_numpy():
    rng = np.random.default_rng(0)
    a = rng.normal(3, 2, 1001).astype(np.float32)
    b = rng.gamma(2.0, 2.0, 400).astype(np.float32)
    frame = pl.DataFrame({
        "value_wc_hj": pl.Series(np.concatenate([a, [np.nan] * 0]), dtype=pl.Float32),
        "value_brake": pl.Series(list(b) + [None] * 601, dtype=pl.Float32),
    })
    table = report.percentile_table(frame, ["wc-hj", "brake"])
    assert table.columns == list(report.PERCENTILE_COLUMNS)
    for concept, values in (("wc-hj", a), ("brake", b)):
        row = table.filter(pl.col("concept") == concept).row(0, named=True)
        v = values.astype(np.float64)
        assert row["n"] == v.size
        assert row["mean"] == pytest.approx(v.mean(), rel=1e-12)
        for q in report.PERCENTILES:
            assert row[f"p{q}"] == pytest.approx(np.percentile(v, q), rel=1e-12, abs=1e-12)


def test_percentile_table_of_a_concept_without_in_grid_states():
    frame = pl.DataFrame({"value_x": pl.Series([None, None], dtype=pl.Float32)})
    row = report.percentile_table(frame, ["x"]).row(0, named=True)
    assert row["n"] == 0 and row["mean"] is None and row["p50"] is None


def test_log_confusion_counts():
    # 10 pair states: reference unsafe on the first 4; the other concept unsafe on 2 of those and 1 more;
    # the last state is outside the other concept's grid.
    ref_u = [True] * 4 + [False] * 6
    oth_u = [True, True, False, False, True, False, False, False, False, None]
    frame = pl.DataFrame({
        "unsafe_wc_hj": ref_u, "inside_wc_hj": [True] * 10,
        "unsafe_brake": oth_u, "inside_brake": [True] * 9 + [False],
    })
    c = report.log_confusion(frame, ["brake", "wc-hj"])
    assert c["concept"].to_list() == ["wc-hj", "brake"]
    assert c.columns[:5] == list(report.CONFUSION_COLUMNS)
    ref = c.row(0, named=True)
    assert (ref["ref_safe_safe"], ref["ref_unsafe_unsafe"], ref["ref_safe_unsafe"]) == (60.0, 40.0, 0.0)
    row = c.row(1, named=True)
    assert row["n_pairs"] == 9
    assert row["ref_unsafe_unsafe"] == pytest.approx(200 / 9)
    assert row["ref_unsafe_safe"] == pytest.approx(200 / 9)
    assert row["ref_safe_unsafe"] == pytest.approx(100 / 9)
    assert row["ref_safe_safe"] == pytest.approx(400 / 9)
    assert row["not_covered"] == pytest.approx(10.0)


def test_percentiles_markdown_rounds_and_labels():
    table = pl.DataFrame({"concept": ["wc-hj"], "mean": [4.304], "p0": [-0.376], "p5": [0.24], "p50": [4.04],
                          "p95": [9.36], "p100": [13.671], "n": [12345]})
    md = report.percentiles_markdown(table, {"wc-hj": "WC-HJ"})
    assert md.splitlines()[0] == "| concept | mean | p0 | p5 | p50 | p95 | p100 | n |"
    assert md.splitlines()[2] == "| WC-HJ | 4.30 | -0.38 | 0.24 | 4.04 | 9.36 | 13.67 | 12,345 |"


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    tdir = tables_dir(root / "tables")
    logs = [frame_file(root / "a.parquet", agent_frame(seed=11, log_id="a")),
            frame_file(root / "b.parquet", agent_frame(seed=12, log_id="b", n_agents=14))]
    out = root / "s.parquet"
    score.write_scored(logs, out, tables_dir=tdir)
    return out, tdir


def test_report_files_present_and_well_formed(scored, tmp_path):
    path, tdir = scored
    out = tmp_path / "rep"
    files = report.write_report(path, out, tables_dir=tdir)
    assert sorted(p.name for p in files) == sorted(report.REPORT_FILES)
    pct = pl.read_csv(out / "percentiles.csv")
    assert (out / "percentiles.csv").read_text().splitlines()[0] == "concept,mean,p0,p5,p50,p95,p100,n"
    assert pct["concept"].to_list() == [*CONCEPTS, "ttc", "thw", "drac"]  # the concepts, then the measures
    frame, _ = score.read_scored(path)
    assert pct["n"].to_list() == [frame[score.value_column(c)].drop_nulls().len() for c in CONCEPTS] + \
        [frame[m].drop_nulls().len() for m in ("ttc", "thw", "drac")]
    assert (pct["p0"] <= pct["p5"]).all() and (pct["p5"] <= pct["p50"]).all() and (pct["p95"] <= pct["p100"]).all()
    md = (out / "percentiles.md").read_text().splitlines()
    assert len(md) == 2 + len(CONCEPTS) + 3 and md[2].startswith("| WC-HJ |") and md[-3].startswith("| TTC (s) |")
    for name in ("confusion.csv", "log_confusion.csv"):
        c = pl.read_csv(out / name)
        assert c.columns[:5] == list(report.CONFUSION_COLUMNS) and c["concept"][0] == "wc-hj"
        total = c.select(pl.sum_horizontal(report.CONFUSION_COLUMNS[1:])).to_series()
        assert np.allclose(total.to_numpy(), 100.0)
    html = (out / "dashboard.html").read_text()
    assert "<script src=" not in html and 'src="http' not in html  # offline: plotly.js inline
    assert len(html) > 3_000_000
    assert "Plotly.newPlot" in html and html.rstrip().endswith("</html>")
    definition = dashboard.load_definition()
    for i, panel in enumerate(definition["panels"]):
        assert f'id="s{i:02d}"' in html
        assert panel.get("title", "") == "" or panel["title"].split("(")[0].strip()[:30] in html
    # a second run replaces the previous report atomically and identically
    first = {p.name: p.read_bytes() for p in files if p.suffix == ".csv"}
    report.write_report(path, out, tables_dir=tdir)
    assert {n: (out / n).read_bytes() for n in first} == first


def test_report_refuses_a_foreign_directory_and_wrong_tables(scored, tmp_path):
    path, tdir = scored
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("keep me")
    with pytest.raises(InputError, match="not a previous report"):
        report.write_report(path, busy, tables_dir=tdir)
    assert (busy / "thesis.tex").read_text() == "keep me"
    other = tmp_path / "other_tables"
    other.mkdir()
    from _score_fixtures import l_table
    from loganalytics.tables import save
    for c in CONCEPTS:
        save(l_table(c, 2.0), other)
    with pytest.raises(InputError, match="not the one"):
        report.write_report(path, tmp_path / "r2", tables_dir=other)
    assert not (tmp_path / "r2").exists()


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format_version=99), "newer"),
    (lambda d: d["panels"].append({"kind": "pie"}), "unknown kind"),
    (lambda d: d["panels"][2].update(bins="many"), "invalid dashboard definition"),
    (lambda d: d["panels"][2].update(binz=10), "invalid dashboard definition"),
    (lambda d: d.pop("panels"), "invalid dashboard definition"),
])
def test_bad_dashboard_definitions_are_refused(tmp_path, edit, message):
    definition = json.loads((dashboard.definitions_dir() / "default.json").read_text())
    edit(definition)
    path = tmp_path / "d.json"
    path.write_text(json.dumps(definition))
    with pytest.raises(InputError, match=message):
        dashboard.load_definition(path)


def test_a_custom_dashboard_definition_picks_the_panels(scored, tmp_path):
    path, tdir = scored
    custom = tmp_path / "mine.json"
    custom.write_text(json.dumps({"format": "loganalytics.dashboard", "format_version": 1, "title": "Only two",
                                  "concepts": {"wc-hj": {"label": "worst case", "color": "#000000"}},
                                  "panels": [{"kind": "percentile_table", "title": "numbers"},
                                             {"kind": "breakdown", "by": "ego_lane", "title": "lanes"}]}))
    report.write_report(path, tmp_path / "r", tables_dir=tdir, dashboard=custom)
    html = (tmp_path / "r" / "dashboard.html").read_text()
    assert "<title>Only two</title>" in html and "worst case" in html
    assert 'id="s01"' in html and 'id="s02"' not in html


def test_png_export_is_skipped_with_a_reason_without_kaleido(scored, tmp_path):
    pytest.importorskip("plotly")
    try:
        import kaleido  # noqa: F401
        pytest.skip("kaleido is installed here")
    except ImportError:
        pass
    path, tdir = scored
    messages = []
    report.write_report(path, tmp_path / "r", tables_dir=tdir, png=True, notify=messages.append)
    assert len(messages) == 1 and messages[0].startswith("PNG export skipped: kaleido is not installed")


def test_a_log_without_pairs_gives_empty_but_valid_outputs(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    log = frame_file(tmp_path / "one.parquet", agent_frame(n_agents=1, n_frames=5))
    meta = score.write_scored([log], tmp_path / "s.parquet", tables_dir=tdir)
    assert meta["pair_states"] == 0 and meta["logs"][0]["agent_rows"] == 5
    frame, _ = score.read_scored(tmp_path / "s.parquet")
    assert frame.height == 0 and score.value_column("wc-hj") in frame.columns
    report.write_report(tmp_path / "s.parquet", tmp_path / "r", tables_dir=tdir)
    pct = pl.read_csv(tmp_path / "r" / "percentiles.csv")
    assert pct["n"].to_list() == [0] * 7 and pct["mean"].null_count() == 7
    assert pl.read_csv(tmp_path / "r" / "events.csv").height == 0
    assert pl.read_csv(tmp_path / "r" / "counts.csv")["pair_states"].to_list() == [0] * 4
