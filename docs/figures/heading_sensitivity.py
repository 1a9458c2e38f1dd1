"""How the scored values move with the heading estimator and the smoothing window (docs/events.md's table).

    PYTHONPATH=$PWD python docs/figures/heading_sensitivity.py [OUT.csv]

Imports the shipped I-80 excerpt with each estimator and Savitzky-Golay window, scores it with the
shipped tables through the public functions (``io.import_log``, ``score.score_frame``,
``report.percentile_table``) and compares each run's values with the previous default
(``savgol``, 15 samples) pair state by pair state.
"""
import sys

import numpy as np
import polars as pl

from loganalytics import io, report, score
from loganalytics.io.kinematics import Smoothing

LOG = "examples/data/ngsim/i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
_, tables = score.select_tables()
concepts = list(tables)
rows = []
base = None
for heading in ("savgol", "displacement"):
    for window in (7, 15, 31):
        imp = io.import_log(LOG, smoothing=Smoothing(window=window, heading=heading))
        f = imp.frame
        scored = score.score_frame(f, tables, adjacency=score.lane_adjacency(imp.meta))
        pct = report.percentile_table(scored, concepts)
        key = scored.select("frame", "ego_id", "other_id", *(score.value_column(c) for c in concepts))
        if heading == "savgol" and window == 15:
            base = key
        rows.append((heading, window, f, scored, pct, key))
out = []
for heading, window, f, scored, pct, key in rows:
    j = key.join(base, on=["frame", "ego_id", "other_id"], suffix="_ref")
    r = {"heading": heading, "window": window,
         "p99.9 |steer|": float(np.quantile(np.abs(f["steer"].to_numpy()), 0.999)),
         "max |heading|": float(np.abs(f["heading"].to_numpy()).max())}
    for c in concepts:
        v = score.value_column(c)
        r[f"{c} p0"] = pct.filter(pl.col("concept") == c)["p0"].item()
        r[f"{c} unsafe"] = int(scored[score.unsafe_column(c)].sum())
        d = (j[v].cast(pl.Float64) - j[f"{v}_ref"].cast(pl.Float64)).abs().drop_nulls()
        r[f"{c} mean|dV|"] = float(d.mean())
        r[f"{c} max|dV|"] = float(d.max())
    out.append(r)
table = pl.DataFrame(out)
pl.Config.set_tbl_cols(-1)
pl.Config.set_tbl_width_chars(400)
print(table)
table.write_csv(sys.argv[1] if len(sys.argv) > 1 else "heading_sensitivity.csv", float_precision=4)
