"""Dashboard readability: episode table, SSM table, counts beside shares, gaps in time series, honest titles."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from loganalytics.viz import dashboard, panels


def _scored(with_ssm: bool = False) -> pl.DataFrame:
    # two pairs over 0-1 s and 5-6 s (a 4 s gap with no pair states); pair (1, 2) unsafe at 0.2-0.4 s
    t = np.r_[np.arange(11) * 0.1, 5.0 + np.arange(11) * 0.1]
    frame = np.rint(t * 10).astype(int)
    value = np.where((t > 0.15) & (t < 0.45), -0.5, 1.0)
    rows = pl.DataFrame({"log_id": "L", "frame": frame, "t": t, "ego_id": 1, "other_id": 2,
                         "value_wc_hj": pl.Series(value, dtype=pl.Float32), "lane_relation": "same",
                         "ego_lane": 1, "other_lane": 1})
    rows = rows.with_columns((pl.col("value_wc_hj") < 0).alias("unsafe_wc_hj"), pl.lit(True).alias("inside_wc_hj"))
    if with_ssm:
        rows = rows.with_columns(pl.lit(2.0).alias("ttc"), pl.lit(1.0).alias("thw"), pl.lit(0.5).alias("drac"))
    return rows


def _ctx(scored, **kw):
    meta = {"concepts": ["wc-hj"], "tables": {"wc-hj": {"checksum": "sha256:x", "grid": {"shape": [2]}, "horizon": 2}},
            "window": {"dx": [-20, 20], "dy": [-8, 8]}, "logs": []}
    return dashboard.Context(scored=scored, meta=meta, tables={}, percentiles=pl.DataFrame(),
                             log_confusion=pl.DataFrame(), table_confusion=pl.DataFrame(),
                             definition=dashboard.load_definition(), **kw)


def test_episode_table_lists_episodes_worst_first_with_the_time_to_jump_to():
    html = panels.episodes(_ctx(_scored()), {"n": 10})
    assert "1 unsafe episodes (WC-HJ 1)" in html and 'class="la sortable"' in html
    assert '<td data-sort="0.2">frame 2 (t = 0.2 s)</td>' in html and "-0.500" in html
    empty = panels.episodes(_ctx(_scored().with_columns(pl.lit(False).alias("unsafe_wc_hj"))), {})
    assert "0 unsafe episodes" in empty and "<table" not in empty


def test_ssm_table_needs_the_columns_and_shows_the_ttc_share():
    assert "re-score it" in panels.ssm_table(_ctx(_scored()), {})
    html = panels.ssm_table(_ctx(_scored(with_ssm=True)), {"threshold_s": 3.0})
    assert "TTC (s)" in html and "minimum TTC &lt; 3 s" in html and "100.0 % (1 of 1)" in html


def test_shares_always_come_with_their_counts():
    assert panels._share(11, 91_310) == "0.01 % (11 of 91,310)"
    assert panels._share(0, 0) == "- (0 of 0)"
    fig = panels.breakdown(_ctx(_scored()), {"by": "lane_relation"})
    assert fig.data[0].text == ("3 of 22",)


def test_time_series_break_across_bins_without_pair_states():
    ctx = _ctx(_scored())
    fig = panels.min_value_over_time(ctx, {"bin_s": 1.0})
    y = np.asarray(fig.data[0].y, dtype=float)
    assert y.size == 7 and np.isnan(y[2:5]).all() and not np.isnan(y[[0, 1, 5, 6]]).any()  # bins 2-4 s are empty
    assert fig.data[0].connectgaps is False
    rows = panels.unsafe_over_time(ctx, {"bin_s": 1.0})
    assert np.isnan(np.asarray(rows.data[0].y, dtype=float)[2:5]).all()


def test_top_egos_title_says_how_many_egos_it_shows():
    fig = panels.top_egos(_ctx(_scored()), {"n": 10, "title": "Egos with the most unsafe frames"})
    assert "all 1 egos with an unsafe frame under WC-HJ (at most 10 shown)" in fig.layout.title.text


def test_concepts_get_distinct_line_styles():
    definition = dashboard.load_definition()
    styles = [dashboard.concept_style(definition, c, i)
              for i, c in enumerate(["wc-hj", "hocbf-hj", "brake", "constant"])]
    assert len({s["dash"] for s in styles}) == 4 and styles[0]["width"] > styles[1]["width"]


def test_the_default_dashboard_has_the_new_panels_and_validates():
    kinds = [p["kind"] for p in dashboard.load_definition()["panels"]]
    assert {"episodes", "ssm_table"} <= set(kinds)
    assert kinds[2] == "value_histogram"  # tests/test_score_report.py edits panel 2's bins


@pytest.mark.parametrize("bad", [{"kind": "episodes", "n": 0}, {"kind": "ssm_table", "threshold_s": -1}])
def test_bad_options_of_the_new_panels_are_refused(tmp_path, bad):
    import json

    from loganalytics.errors import InputError

    path = tmp_path / "d.json"
    path.write_text(json.dumps({"format": "loganalytics.dashboard", "format_version": 1, "panels": [bad]}))
    with pytest.raises(InputError, match="invalid dashboard definition"):
        dashboard.load_definition(path)


def test_table_slice_draws_brake_and_constant_from_their_closed_forms_as_scored():
    """The slice panel's Brake/Constant values are the scorer's (closed form, exact at any state), not the tables'
    interpolation between nodes; a looked-up concept keeps its table's values."""
    from loganalytics.reach import synthesize
    from loganalytics.reach.closed_form import closed_form_value
    from loganalytics.score.kernel import concept_columns, concept_methods, value_column
    from loganalytics.score.run import table_record
    from loganalytics.spec import ConceptSpec
    from loganalytics.tables import TableSet

    tables = TableSet({c: synthesize(c, grid=(9, 5, 3, 5, 3, 5), method="closed-form", progress=False)
                       for c in ("brake", "constant")})
    methods = concept_methods(tables)
    meta = {"concepts": list(tables), "tables": {c: table_record(t, methods[c]) for c, t in tables.items()}}
    ctx = dashboard.Context(scored=pl.DataFrame(), meta=meta, tables=tables, percentiles=pl.DataFrame(),
                            log_confusion=pl.DataFrame(), table_confusion=pl.DataFrame(),
                            definition=dashboard.load_definition())
    want = {"theta_a": 0.05, "v_a": 18.0, "theta_b": -0.03, "v_b": 25.0}  # headings between the table's nodes
    fig = panels.table_slice(ctx, {"resolution": [41, 23], **want})
    drawn = {trace.name: trace for trace in fig.data}
    dx, dy = np.asarray(drawn["Brake"].x), np.asarray(drawn["Brake"].y)
    DX, DY = np.meshgrid(dx, dy, indexing="ij")
    states = np.column_stack([DX.ravel(), DY.ravel(), *(np.full(DX.size, want[k]) for k in
                                                        ("theta_a", "v_a", "theta_b", "v_b"))])
    scored = {s.name: s.to_numpy() for s in concept_columns(np.ascontiguousarray(states.T), tables)}
    for concept, label in (("brake", "Brake"), ("constant", "Constant")):
        z = np.asarray(drawn[label].z, dtype=np.float32).T.reshape(-1)
        np.testing.assert_array_equal(z, scored[value_column(concept)])
        exact = closed_form_value(concept, states, ConceptSpec()).astype(np.float32)
        np.testing.assert_array_equal(z, exact)
        assert np.abs(z - tables[concept].value(states)).max() > 1e-3  # the table differs between its nodes
    assert "Brake, Constant: closed form, as scored" in fig.layout.title.text
