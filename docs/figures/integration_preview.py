"""Score the shipped I-80 excerpt with the issue-16 columns added as the integration recipe says, then write
``events.csv``, the SSM tables and the dashboard (the figures and numbers of docs/events.md).

    PYTHONPATH=$PWD python docs/figures/integration_preview.py OUT_DIR

Until pairs.py carries the vehicles' sizes and controls, this joins them from the agent frame here
(exactly what the recipe asks pairs.py to do); everything else is the public functions of
``loganalytics.events``, ``ssm``, ``geometry``, ``responsibility`` and ``viz``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import polars as pl

from loganalytics import events, geometry, hocbf, io, report, responsibility, score, ssm, tables
from loganalytics.viz import dashboard

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"


def with_agent_columns(pairs: pl.DataFrame, agents: pl.DataFrame) -> pl.DataFrame:
    """What pairs.py must add: length/width/steer/accel of the ego (``_a``) and the contender (``_b``)."""
    cols = ("length", "width", "steer", "accel")
    rows = agents.select("log_id", "frame", "agent_id", *cols)
    for side, key in (("a", "ego_id"), ("b", "other_id")):
        pairs = pairs.join(rows.rename({"agent_id": key, **{c: f"{c}_{side}" for c in cols}}),
                           on=["log_id", "frame", key], how="left")
    return pairs


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tdir, tabs = score.select_tables()
    params = hocbf.load_params(tdir / "hocbf_params.json")
    imported = io.import_log(LOG)
    agents = imported.frame
    t0 = time.perf_counter()
    scored = score.score_frame(agents, tabs, adjacency=score.lane_adjacency(imported.meta))
    t_score = time.perf_counter() - t0
    t0 = time.perf_counter()
    scored = with_agent_columns(scored, agents)
    scored = ssm.with_ssm(scored).with_columns(geometry.oversize_expr(tables.load_dir(tdir)["wc-hj"].spec["ellipse"]))
    states = score.joint_states(scored)
    u_a = scored.select("steer_a", "accel_a").to_numpy()
    u_b = scored.select("steer_b", "accel_b").to_numpy()
    values = {c: scored[score.value_column(c)].cast(pl.Float64).to_numpy() for c in tabs}
    added = responsibility.state_columns(tabs, states, u_a, u_b, values, params=params)
    scored = scored.hstack(added)
    compliant = added.select(pl.selectors.starts_with("compliant_"))
    t_extra = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = events.events(scored, list(tabs))
    t_events = time.perf_counter() - t0
    ev.write_csv(out / "events.csv", float_precision=6)
    concepts = list(tabs)
    pct = pl.concat([report.percentile_table(scored, concepts), ssm.ssm_percentiles(scored)])
    pct.write_csv(out / "percentiles.csv", float_precision=6)
    share = ssm.ttc_share(ev)
    share.write_csv(out / "ttc_share.csv", float_precision=6)
    tally = events.counts(scored, ev, concepts)
    tally.write_csv(out / "counts.csv")

    meta = {"concepts": concepts, "tables": {c: score.table_record(t) for c, t in tabs.items()},
            "window": {"dx": list(score.pair_window(tabs)[0]), "dy": list(score.pair_window(tabs)[1])},
            "logs": [score.log_record(LOG, imported, "ngsim-tidy", [agents["log_id"][0]])],
            "tool_version": "preview"}
    definition = dashboard.load_definition()
    ctx = dashboard.Context(scored=scored, meta=meta, tables=tabs,
                            percentiles=report.percentile_table(scored, concepts),
                            log_confusion=report.log_confusion(scored, concepts),
                            table_confusion=tables.confusion(tabs),
                            definition=definition, events=ev, ssm=ssm.ssm_percentiles(scored))
    (out / "dashboard.html").write_text(dashboard.render_html(ctx, dashboard.build_figures(ctx)), encoding="utf-8")

    pl.Config.set_tbl_cols(-1)
    pl.Config.set_tbl_width_chars(200)
    pl.Config.set_tbl_rows(40)
    print(f"{scored.height:,} pair states; score {t_score:.2f} s, issue-16 columns {t_extra:.2f} s, "
          f"events {t_events:.2f} s (shared 2-core machine)")
    print(pct)
    print(share)
    print(tally)
    print(ev.group_by("concept", maintain_order=True).agg(
        pl.len().alias("episodes"), pl.col("oversize").sum().alias("oversize"),
        pl.col("contender_left_learned_set").sum().alias("contender_left"),
        pl.col("ego_left_safe_set").sum().alias("ego_left"),
        pl.col("contender_left_learned_set").is_null().sum().alias("contender_unknown")))
    print("oversize pair states:", int(scored["oversize"].sum()), "of", scored.height)
    for c in compliant.columns:
        col = scored[c]
        print(f"{c}: reported at {col.is_not_null().sum():,} states, compliant {int(col.sum() or 0):,}")
    print("contender outside learned set:", int(scored["contender_outside_learned_set"].sum() or 0),
          "unknown (empty set):", scored["contender_outside_learned_set"].null_count(),
          "| ego outside safe set:", int(scored["ego_outside_safe_set"].sum() or 0))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "preview"))
