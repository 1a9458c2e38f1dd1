"""The batch scorer: exact agreement with direct table lookups, chunking, ordering, metadata, bad files."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest
from scipy.interpolate import RegularGridInterpolator

from _score_fixtures import CONCEPTS, agent_frame, all_tables, frame_file, l_table, tables_dir
from loganalytics import pairs, score
from loganalytics.errors import InputError


def _random_pairs(n: int, seed: int) -> pl.DataFrame:
    """Pair rows with random joint states: most inside the fixture grid, some outside, some NaN."""
    rng = np.random.default_rng(seed)
    lo = np.array([-22.0, -9.0, -0.6, -1.0, -0.6, -1.0])
    hi = np.array([22.0, 9.0, 0.6, 31.0, 0.6, 31.0])
    s = rng.uniform(lo, hi, size=(n, 6))
    s[rng.random(n) < 0.02, rng.integers(0, 6)] = np.nan
    cols = dict(zip(score.STATE_COLUMNS, s.T, strict=True))
    return pl.DataFrame({"log_id": "r", "frame": np.arange(n) // 7, "t": (np.arange(n) // 7) * 0.1,
                         "ego_id": np.arange(n) % 7, "other_id": (np.arange(n) + 1) % 7, **cols})


def test_scorer_matches_direct_table_calls_exactly():
    tables = all_tables()
    pair_frame = _random_pairs(20_000, seed=1)
    scored = score.score_pairs(pair_frame, tables)
    states = pair_frame.select(score.STATE_COLUMNS).to_numpy()
    for c in ("wc-hj", "hocbf-hj"):
        table = tables[c]
        want_v, want_in = table.value(states), table.inside(states)
        got_in = scored[score.inside_column(c)].to_numpy()
        np.testing.assert_array_equal(got_in, want_in)
        got_v = scored[score.value_column(c)]
        assert got_v.dtype == pl.Float32
        assert got_v.null_count() == int((~want_in).sum()) > 0  # outside: null, never clipped
        np.testing.assert_array_equal(got_v.to_numpy()[want_in], want_v[want_in])  # bit-exact
        unsafe = scored[score.unsafe_column(c)]
        assert unsafe.null_count() == got_v.null_count()
        np.testing.assert_array_equal(unsafe.to_numpy()[want_in].astype(bool), want_v[want_in] < 0)
        # independent check of the interpolation itself
        ref = RegularGridInterpolator(table.axes, table.values.astype(np.float64))(states[want_in])
        np.testing.assert_allclose(want_v[want_in], ref, atol=1e-5)


def test_brake_and_constant_are_their_closed_forms_at_every_state_not_the_tables():
    """Brake and Constant ignore their (noisy, small) tables: exact at every finite state, in the grid or not."""
    from _closed_form_oracles import sampled_min_l
    from loganalytics.reach.closed_form import closed_form_value
    from loganalytics.spec import ConceptSpec

    tables = all_tables()
    pair_frame = _random_pairs(20_000, seed=4)
    scored = score.score_pairs(pair_frame, tables)
    states = pair_frame.select(score.STATE_COLUMNS).to_numpy()
    finite = np.isfinite(states).all(axis=1)
    outside = ~tables["brake"].inside(states) & finite
    assert outside.sum() > 1000 and (~finite).sum() > 0
    for c in ("brake", "constant"):
        got = scored[score.value_column(c)]
        assert got.dtype == pl.Float32 and got.null_count() == int((~finite).sum())
        np.testing.assert_array_equal(scored[score.inside_column(c)].to_numpy(), finite)
        want = closed_form_value(c, states[finite], ConceptSpec())
        np.testing.assert_allclose(got.to_numpy()[finite], want, atol=1e-5, rtol=1e-6)
        np.testing.assert_array_equal(scored[score.unsafe_column(c)].to_numpy()[finite].astype(bool),
                                      got.to_numpy()[finite] < 0)
        # independent of the closed form: l sampled along the open-loop trajectory, minima refined
        some = np.flatnonzero(finite)[:300]
        ref = sampled_min_l(states[some], ConceptSpec(), brake=c == "brake", n_times=2001)
        np.testing.assert_allclose(got.to_numpy()[some], ref, atol=1e-3)
        assert not np.allclose(got.to_numpy()[finite], tables[c].value(states[finite]), atol=0.1, equal_nan=True)


def test_score_frame_equals_pairs_plus_lookup_and_is_chunk_invariant():
    tables = {c: l_table(c, 0.1 * i) for i, c in enumerate(CONCEPTS[:2])}
    frame = pl.concat([agent_frame(seed=2, log_id="b"), agent_frame(seed=3, log_id="a", n_frames=25)])
    whole = score.score_frame(frame, tables, chunk_frames=10_000)
    assert whole.height > 100
    assert whole.select(score.KEY_COLUMNS).equals(whole.select(score.KEY_COLUMNS).sort(score.KEY_COLUMNS))
    direct = pairs.extract_pairs(frame, window=score.pair_window(tables)).sort(score.KEY_COLUMNS)
    assert whole.select(direct.columns).equals(direct)
    for chunk_frames in (1, 7):
        assert score.score_frame(frame, tables, chunk_frames=chunk_frames).equals(whole)


def test_plan_chunks_bounds_and_covers_every_row():
    frame = score.order_for_chunks(pl.concat([agent_frame(n_agents=6, n_frames=30, log_id="x"),
                                              agent_frame(n_agents=12, n_frames=9, log_id="y", seed=5)]))
    plan = score.plan_chunks(frame, chunk_frames=8, max_candidates=200)
    assert sum(c.length for c in plan) == frame.height
    assert [c.offset for c in plan] == list(np.cumsum([0] + [c.length for c in plan[:-1]]))
    for c in plan:
        rows = score.chunk_rows(frame, c)
        assert rows["log_id"].n_unique() == 1 and rows["log_id"][0] == c.log_id
        n = rows.group_by("frame").len()["len"].to_numpy()
        assert len(n) <= 8 and (n * (n - 1)).sum() - (n[0] * (n[0] - 1)) < 200
        assert (rows["frame"].min(), rows["frame"].max()) == (c.first_frame, c.last_frame)
    # y has 132 candidates per frame: one frame per chunk once the budget is hit
    assert any(c.log_id == "y" and c.first_frame == c.last_frame for c in plan)


def test_ego_safety_is_the_minimum_over_contenders():
    tables = {"wc-hj": l_table("wc-hj", seed=4), "brake": l_table("brake", 0.5)}
    scored = score.score_frame(agent_frame(seed=6), tables)
    ego = score.ego_safety(scored)
    assert ego.height == scored.select("log_id", "frame", "ego_id").unique().height
    for row in ego.sample(20, seed=0).iter_rows(named=True):
        rows = scored.filter((pl.col("frame") == row["frame"]) & (pl.col("ego_id") == row["ego_id"]))
        assert row["n_contenders"] == rows.height
        for s in ("wc_hj", "brake"):
            values = rows[f"value_{s}"]
            assert row[f"min_value_{s}"] == values.min()
            assert row[f"n_unsafe_{s}"] == rows[f"unsafe_{s}"].sum()
            if values.min() is not None:
                assert row[f"worst_other_{s}"] == rows.filter(pl.col(f"value_{s}") == values.min())["other_id"].min()
                assert row[f"unsafe_{s}"] == (values.min() < 0)
    assert isinstance(score.ego_safety(scored.lazy()), pl.LazyFrame)


def test_write_scored_sorts_logs_records_metadata_and_matches_in_memory(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    late = frame_file(tmp_path / "zz.parquet", agent_frame(seed=7, log_id="zz"))
    early = frame_file(tmp_path / "aa.parquet", agent_frame(seed=8, log_id="aa", n_frames=20))
    out, ego = tmp_path / "s.parquet", tmp_path / "e.parquet"
    meta = score.write_scored([late, early], out, tables_dir=tdir, chunk_frames=6, per_ego=ego)
    frame, stored = score.read_scored(out)
    assert stored == json.loads(json.dumps(meta))
    assert frame["log_id"].unique(maintain_order=True).to_list() == ["aa", "zz"]
    assert frame.select(score.KEY_COLUMNS).equals(frame.select(score.KEY_COLUMNS).sort(score.KEY_COLUMNS))
    memory, _ = score.score_logs([early, late], tables_dir=tdir)
    assert frame.equals(memory)
    assert pl.read_parquet(ego).equals(score.ego_safety(memory))
    assert meta["concepts"] == list(CONCEPTS)
    assert meta["format"] == score.SCORED_FORMAT and meta["tool_version"]
    assert {r["log_ids"][0] for r in meta["logs"]} == {"aa", "zz"}
    for r in meta["logs"]:
        assert r["sha256"] == score.content_sha256(r["source"]) and r["format"] == "frame"
    assert {c: t["checksum"] for c, t in meta["tables"].items()} == {c: t.checksum for c, t in all_tables().items()}
    assert meta["pair_states"] == frame.height
    assert pq.ParquetFile(out).num_row_groups > 2  # streamed chunk by chunk


def test_outside_grid_states_are_flagged_not_dropped(tmp_path):
    frame = agent_frame(seed=9).with_columns(pl.when(pl.col("agent_id") == 1).then(40.0)  # v above every grid
                                             .otherwise(pl.col("speed")).alias("speed"))
    tables = {"wc-hj": l_table()}
    scored = score.score_frame(frame, tables)
    involved = scored.filter((pl.col("ego_id") == 1) | (pl.col("other_id") == 1))
    assert involved.height > 0
    assert not involved["inside_wc_hj"].any() and involved["value_wc_hj"].null_count() == involved.height
    assert involved["unsafe_wc_hj"].null_count() == involved.height


def test_same_log_id_in_two_files_is_refused(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    a = frame_file(tmp_path / "a.parquet", agent_frame(log_id="same"))
    b = frame_file(tmp_path / "b.parquet", agent_frame(log_id="same", seed=3))
    with pytest.raises(InputError, match="also in"):
        score.write_scored([a, b], tmp_path / "s.parquet", tables_dir=tdir)
    assert not (tmp_path / "s.parquet").exists()


def test_unknown_concept_and_missing_tables_are_input_errors(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    with pytest.raises(InputError, match="no table for concept"):
        score.select_tables(tdir, ["wc-hj", "nope"])
    with pytest.raises(InputError):
        score.select_tables(tmp_path / "missing")
    assert list(score.select_tables(tdir, ["brake", "wc-hj"])[1]) == ["brake", "wc-hj"]


@pytest.fixture()
def scored_file(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    log = frame_file(tmp_path / "log.parquet", agent_frame(seed=10))
    out = tmp_path / "s.parquet"
    score.write_scored([log], out, tables_dir=tdir)
    return out


def _rewrite_meta(src, dst, edit):
    table = pq.read_table(src)
    meta = json.loads(pq.read_metadata(src).metadata[score.METADATA_KEY])
    edit(meta)
    pq.write_table(table.replace_schema_metadata({score.METADATA_KEY: json.dumps(meta).encode()}), dst)


def test_bad_scored_files_are_refused(scored_file, tmp_path):
    with pytest.raises(InputError, match="no such file"):
        score.read_scored(tmp_path / "nope.parquet")
    junk = tmp_path / "junk.parquet"
    junk.write_text("hello\n")
    with pytest.raises(InputError, match="not a readable parquet"):
        score.read_scored(junk)
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(scored_file.read_bytes()[:-100])
    with pytest.raises(InputError):
        score.read_scored(cut)
    plain = tmp_path / "plain.parquet"
    pl.DataFrame({"a": [1]}).write_parquet(plain)
    with pytest.raises(InputError, match="not a scored file"):
        score.read_scored(plain)
    future = tmp_path / "future.parquet"
    _rewrite_meta(scored_file, future, lambda m: m.update(format_version=score.SCORED_FORMAT_VERSION + 1))
    with pytest.raises(InputError, match="newer"):
        score.read_scored(future)
    lacking = tmp_path / "lacking.parquet"
    _rewrite_meta(scored_file, lacking, lambda m: m.update(concepts=["wc-hj", "other"]))
    with pytest.raises(InputError, match="lacks column"):
        score.read_scored(lacking)


def test_flipped_byte_in_a_data_page_is_detected(scored_file, tmp_path):
    data = bytearray(scored_file.read_bytes())
    md = pq.read_metadata(scored_file)
    col = md.row_group(0).column(md.schema.names.index("value_wc_hj"))
    pos = col.data_page_offset + col.total_compressed_size // 2
    data[pos] ^= 0xFF
    bad = tmp_path / "flipped.parquet"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupt"):
        score.read_scored(bad)


def test_tables_other_than_the_scored_ones_are_refused(scored_file, tmp_path):
    scored = score.ScoredFile(scored_file)
    other = {c: l_table(c, 1.0) for c in CONCEPTS}
    with pytest.raises(InputError, match="not the one"):
        scored.check_tables(other, tmp_path)
    with pytest.raises(InputError, match="has no table"):
        scored.check_tables({"wc-hj": all_tables()["wc-hj"]}, tmp_path)
    scored.check_tables(all_tables(), tmp_path)  # the right ones pass


def test_a_null_state_coordinate_is_outside_every_grid():
    pair_frame = _random_pairs(5, seed=3).with_columns(pl.Series("v_a", [1.0, None, 3.0, 4.0, 5.0]))
    scored = score.score_pairs(pair_frame, {"wc-hj": l_table()})
    assert scored["inside_wc_hj"][1] is False and scored["value_wc_hj"][1] is None


def test_resume_reuses_unchanged_logs_and_rescores_changed_ones(tmp_path):
    tdir = tables_dir(tmp_path / "tables")
    a = frame_file(tmp_path / "a.parquet", agent_frame(seed=31, log_id="a"))
    b = frame_file(tmp_path / "b.parquet", agent_frame(seed=32, log_id="b"))
    out = tmp_path / "s.parquet"
    score.write_scored([a, b], out, tables_dir=tdir, chunk_frames=9)
    events = []
    frame_file(b, agent_frame(seed=33, log_id="b"))  # b changes, a does not
    score.write_scored([a, b], out, tables_dir=tdir, chunk_frames=9, resume=True,
                       progress=lambda e, info: events.append((e, info.get("path"))))
    assert ("reuse", str(a)) in events and ("reuse", str(b)) not in events
    fresh = tmp_path / "fresh.parquet"
    score.write_scored([a, b], fresh, tables_dir=tdir, chunk_frames=9)
    got, got_meta = score.read_scored(out)
    want, want_meta = score.read_scored(fresh)
    assert got.equals(want) and got_meta == want_meta
    # other tables: refused before anything is scored, the file kept
    other = tmp_path / "other"
    other.mkdir()
    from loganalytics.tables import save
    for c in CONCEPTS:
        save(l_table(c, 0.7), other)
    events.clear()
    before = out.read_bytes()
    with pytest.raises(InputError, match="cannot resume.*checksums differ"):
        score.write_scored([a, b], out, tables_dir=other, resume=True, progress=lambda e, info: events.append(e))
    assert events == [] and out.read_bytes() == before


def test_lane_relation_follows_the_site_layout_from_the_import_metadata():
    frame = agent_frame(n_agents=2, n_frames=3, seed=40).with_columns(
        pl.when(pl.col("agent_id") == 1).then(7).otherwise(9).alias("lane"),
        pl.when(pl.col("agent_id") == 1).then(0.0).otherwise(-3.0).alias("y"),
        pl.lit(10.0).alias("speed"), (pl.col("agent_id") * 5.0 + pl.col("frame")).alias("x"))
    assert score.lane_adjacency({"logs": {"syn": {"site": "i-80"}}}) == {"syn": "i-80"}
    assert score.lane_adjacency({"logs": {"syn": {"site": None}}}) is None and score.lane_adjacency(None) is None
    tables = {"wc-hj": l_table()}
    generic = score.score_frame(frame, tables)
    site = score.score_frame(frame, tables, adjacency={"syn": "i-80"})
    assert generic.height == site.height == 6
    assert set(generic["lane_relation"]) == {"other"} and set(site["lane_relation"]) == {"adjacent"}  # I-80: 7 | 9
