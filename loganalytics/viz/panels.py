"""Dashboard panels: ``(Context, panel spec) -> plotly Figure | HTML fragment``.

Each panel aggregates the scored rows with polars and sends plotly only the aggregate (bin
counts, per-time-bin sums, top-n lists), so the page stays small for logs with millions of
pair states. Register a kind in :data:`PANELS` (and its options in
:data:`loganalytics.viz.dashboard.PANEL_OPTIONS`).
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import polars as pl

from loganalytics.score import inside_column, unsafe_column, value_column


def _axes(fig, spec: Mapping[str, Any], x: str, y: str):
    fig.update_xaxes(title=spec.get("x_title", x))
    fig.update_yaxes(title=spec.get("y_title", y))
    return fig


def _table(header: list[str], rows: list[list[str]], swatches: list[str | None] | None = None) -> str:
    out = ['<table class="la"><tr>' + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for i, row in enumerate(rows):
        cells = [html.escape(str(c)) for c in row]
        if swatches and swatches[i]:
            cells[0] = f'<span class="swatch" style="background:{html.escape(swatches[i])}"></span>{cells[0]}'
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return "".join(out) + "</table>"


def _fmt(x, digits=2) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


# -- tables ------------------------------------------------------------------------------------
def summary(ctx, spec) -> str:
    meta, frame = ctx.meta, ctx.scored
    logs = meta.get("logs", [])
    rows = [[r.get("source", "?").rsplit("/", 1)[-1], r.get("format", "?"), ", ".join(r.get("log_ids", [])[:4]),
             f"{r.get('agent_rows', 0):,}", f"{r.get('pair_states', 0):,}", str(r.get("sha256", ""))[:19] + "..."]
            for r in logs]
    parts = [_table(["log file", "format", "log ids", "agent rows", "pair states", "content sha256"], rows)]
    trows, sw = [], []
    for c in ctx.concepts:
        t = meta["tables"][c]
        unsafe = frame.select(pl.col(unsafe_column(c)).sum()).item() if frame.height else 0
        inside = frame.select(pl.col(inside_column(c)).sum()).item() if frame.height else 0
        grid = "x".join(str(n) for n in t["grid"]["shape"])
        trows.append([ctx.style(c)["label"], grid, f"{t.get('horizon')}", f"{inside:,}", f"{frame.height - inside:,}",
                      f"{unsafe:,}", t["checksum"][:19] + "..."])
        sw.append(ctx.style(c)["color"])
    parts.append(_table(["concept", "grid", "horizon (s)", "in grid", "outside grid", "unsafe", "table checksum"],
                        trows, sw))
    egos = frame.select(pl.struct("log_id", "ego_id").n_unique()).item() if frame.height else 0
    parts.append(f'<p class="note">{frame.height:,} ordered pair states of {egos:,} ego vehicles within the pair window '
                 f"dx {meta['window']['dx']} m, dy {meta['window']['dy']} m; loganalytics {meta.get('tool_version')}. "
                 "V is the HJ value at t = -T: V &lt; 0 means a collision cannot be ruled out under the concept.</p>")
    return "".join(parts)


def percentile_table(ctx, spec) -> str:
    header = ["concept", "mean", "p0", "p5", "p50", "p95", "p100", "n"]
    rows, sw = [], []
    for r in ctx.percentiles.iter_rows(named=True):
        rows.append([ctx.style(r["concept"])["label"], *(_fmt(r[k]) for k in header[1:-1]), f"{r['n']:,}"])
        sw.append(ctx.style(r["concept"])["color"])
    out = _table(header, rows, sw)
    compare = spec.get("compare")
    if compare:
        crow = [[ctx.style(c)["label"], *(_fmt(float(x)) for x in vals), ""]
                for c, vals in compare["rows"].items()]
        out += f'<p class="note">For comparison, {html.escape(compare["label"])}:</p>' + _table(header, crow)
    return out


def confusion_table(ctx, spec) -> str:
    source = spec.get("source", "log")
    frame = ctx.log_confusion if source == "log" else ctx.table_confusion
    ref = ctx.style(ctx.reference)["label"]
    header = ["concept", f"{ref} safe / safe", f"{ref} safe / unsafe", f"{ref} unsafe / safe", f"{ref} unsafe / unsafe",
              "not covered"]
    count = "n_pairs" if source == "log" else "n_points"
    header.append("pair states" if source == "log" else "grid points")
    rows = [[ctx.style(r["concept"])["label"], *(_fmt(r[k]) for k in ("ref_safe_safe", "ref_safe_unsafe",
             "ref_unsafe_safe", "ref_unsafe_unsafe", "not_covered")), f"{r[count]:,}"]
            for r in frame.iter_rows(named=True)]
    return _table(header, rows, [ctx.style(r["concept"])["color"] for r in frame.iter_rows(named=True)])


# -- figures -----------------------------------------------------------------------------------
def value_histogram(ctx, spec):
    import plotly.graph_objects as go

    fig = go.Figure()
    cols = {c: ctx.scored.get_column(value_column(c)).drop_nulls().cast(pl.Float64).to_numpy() for c in ctx.concepts}
    nonempty = [v for v in cols.values() if v.size]
    if spec.get("range"):
        lo, hi = map(float, spec["range"])
    elif nonempty:
        lo, hi = min(float(v.min()) for v in nonempty), max(float(v.max()) for v in nonempty)
    else:
        lo, hi = -1.0, 1.0
    hi = hi if hi > lo else lo + 1.0
    edges = np.linspace(lo, hi, int(spec.get("bins", 100)) + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    for c, v in cols.items():
        counts, _ = np.histogram(np.clip(v, lo, hi), bins=edges)
        st = ctx.style(c)
        fig.add_trace(go.Scatter(x=centers, y=counts, mode="lines", line_shape="hvh", name=st["label"],
                                 line=dict(color=st["color"], width=1.6),
                                 hovertemplate="V in [%{x:.2f}]: %{y:,} pair states<extra>" + st["label"] + "</extra>"))
    fig.add_vline(x=0.0, line=dict(color="#444", dash="dash", width=1))
    if spec.get("log_y"):
        fig.update_yaxes(type="log")
    return _axes(fig, spec, "V", "pair states")


def _time_bins(bin_s: float) -> pl.Expr:
    return ((pl.col("t") / bin_s).floor() * bin_s).alias("tbin")


def unsafe_over_time(ctx, spec):
    import plotly.graph_objects as go

    bin_s = float(spec.get("bin_s", 1.0))
    agg = (ctx.scored.lazy().group_by(_time_bins(bin_s))
           .agg([pl.col(unsafe_column(c)).sum().alias(c) for c in ctx.concepts]).sort("tbin").collect())
    fig = go.Figure()
    for c in ctx.concepts:
        st = ctx.style(c)
        fig.add_trace(go.Scatter(x=agg["tbin"].to_numpy(), y=agg[c].to_numpy(), mode="lines", line_shape="hv",
                                 name=st["label"], line=dict(color=st["color"])))
    return _axes(fig, spec, "t (s)", "unsafe pair states")


def min_value_over_time(ctx, spec):
    import plotly.graph_objects as go

    bin_s = float(spec.get("bin_s", 0.1))
    agg = (ctx.scored.lazy().group_by(_time_bins(bin_s))
           .agg([pl.col(value_column(c)).min().alias(c) for c in ctx.concepts]).sort("tbin").collect())
    fig = go.Figure()
    for c in ctx.concepts:
        st = ctx.style(c)
        fig.add_trace(go.Scattergl(x=agg["tbin"].to_numpy(), y=agg[c].cast(pl.Float64).to_numpy(), mode="lines",
                                   name=st["label"], line=dict(color=st["color"], width=1)))
    fig.add_hline(y=0.0, line=dict(color="#444", dash="dash", width=1))
    return _axes(fig, spec, "t (s)", "min V")


def table_slice(ctx, spec):
    """Zero level set of each table on the dx-dy plane at fixed headings and speeds (paper Fig. 4a)."""
    import plotly.graph_objects as go

    want = {"theta_a": float(spec.get("theta_a", 0.0)), "v_a": float(spec.get("v_a", 18.0)),
            "theta_b": float(spec.get("theta_b", 0.0)), "v_b": float(spec.get("v_b", 25.0))}
    nx, ny = spec.get("resolution", [161, 97])
    tabs = [ctx.tables[c] for c in ctx.concepts]
    dx = np.linspace(min(t.lo[0] for t in tabs), max(t.hi[0] for t in tabs), nx)
    dy = np.linspace(min(t.lo[1] for t in tabs), max(t.hi[1] for t in tabs), ny)
    DX, DY = np.meshgrid(dx, dy, indexing="ij")
    fig, notes = go.Figure(), []
    for c, table in zip(ctx.concepts, tabs):
        fixed = []
        for axis, name in ((2, "theta_a"), (3, "v_a"), (4, "theta_b"), (5, "v_b")):
            value = min(max(want[name], table.lo[axis]), table.hi[axis])
            if value != want[name]:
                notes.append(f"{ctx.style(c)['label']}: {name} {want[name]:g} outside its grid, shown at {value:g}")
            fixed.append(value)
        states = np.column_stack([DX.ravel(), DY.ravel(), *(np.full(DX.size, v) for v in fixed)])
        values = np.asarray(table.value(states), dtype=np.float32).reshape(DX.shape)  # float32 halves the page
        st = ctx.style(c)
        fig.add_trace(go.Contour(x=dx, y=dy, z=values.T, name=st["label"], showlegend=True, showscale=False,
                                 contours=dict(start=0.0, end=0.0, size=1.0, coloring="lines"),
                                 line=dict(color=st["color"], width=2.5), hoverinfo="skip",
                                 colorscale=[[0, st["color"]], [1, st["color"]]]))  # "lines" colouring ignores line.color
    a, b = ctx.tables[ctx.concepts[0]].spec.get("ellipse", (5.4, 2.4))
    ang = np.linspace(0, 2 * np.pi, 121)
    fig.add_trace(go.Scatter(x=a * np.cos(ang), y=b * np.sin(ang), mode="lines", name="collision ellipse (target)",
                             line=dict(color="#444", dash="dot", width=1)))
    title = spec.get("title", "") + (f"<br><sup>theta_A = {want['theta_a']:g} rad, v_A = {want['v_a']:g} m/s, "
                                     f"theta_B = {want['theta_b']:g} rad, v_B = {want['v_b']:g} m/s; inside a curve: "
                                     "unsafe" + ("; " + "; ".join(notes) if notes else "") + "</sup>")
    fig.update_layout(title=title)
    fig.update_yaxes(scaleanchor="x", scaleratio=1)
    return _axes(fig, spec, "dx (m)", "dy (m)")


def top_egos(ctx, spec):
    import plotly.graph_objects as go

    n = int(spec.get("n", 10))
    rank_by = spec.get("concept", ctx.reference)
    rank_by = rank_by if rank_by in ctx.concepts else ctx.concepts[0]
    per_frame = (ctx.scored.lazy().group_by(["log_id", "ego_id", "frame"])
                 .agg([pl.col(unsafe_column(c)).any().alias(c) for c in ctx.concepts]))
    per_ego = (per_frame.group_by(["log_id", "ego_id"])
               .agg([pl.len().alias("frames"), *(pl.col(c).sum().alias(c) for c in ctx.concepts)])
               .filter(pl.col(rank_by) > 0)
               .sort([rank_by, "log_id", "ego_id"], descending=[True, False, False]).head(n).collect())
    several = ctx.scored.get_column("log_id").n_unique() > 1 if ctx.scored.height else False
    names = [f"{lid}:{eid}" if several else f"ego {eid}"
             for lid, eid in zip(per_ego["log_id"].to_list(), per_ego["ego_id"].to_list())]
    fig = go.Figure()
    for c in ctx.concepts:
        st = ctx.style(c)
        fig.add_trace(go.Bar(x=names, y=per_ego[c].to_numpy(), name=st["label"], marker_color=st["color"],
                             customdata=per_ego["frames"].to_numpy(),
                             hovertemplate="%{x}: %{y} unsafe frames of %{customdata} with contenders<extra>"
                                           + st["label"] + "</extra>"))
    fig.update_layout(barmode="group")
    if not names:
        fig.add_annotation(text=f"no ego has an unsafe frame under {ctx.style(rank_by)['label']}", showarrow=False,
                           xref="paper", yref="paper", x=0.5, y=0.5)
    fig.update_layout(title=f"{spec.get('title', '')}<br><sup>ranked by {ctx.style(rank_by)['label']}</sup>")
    return _axes(fig, spec, "ego", "unsafe frames")


def breakdown(ctx, spec):
    import plotly.graph_objects as go

    by = spec.get("by", "lane_relation")
    if by not in ctx.scored.columns:
        raise ValueError(f"the scored file has no column {by!r} to break down by")
    key = pl.col(by).cast(pl.String).fill_null("unknown").alias("group")
    agg = (ctx.scored.lazy().group_by(key)
           .agg([pl.len().alias("n"),
                 *(pl.col(inside_column(c)).sum().alias(f"in_{c}") for c in ctx.concepts),
                 *(pl.col(unsafe_column(c)).sum().alias(f"un_{c}") for c in ctx.concepts)])
           .sort("group").collect())
    fig = go.Figure()
    groups = agg["group"].to_list()
    for c in ctx.concepts:
        st = ctx.style(c)
        inside, unsafe = agg[f"in_{c}"].to_numpy(), agg[f"un_{c}"].to_numpy()
        share = np.where(inside > 0, 100.0 * unsafe / np.maximum(inside, 1), np.nan)
        fig.add_trace(go.Bar(x=groups, y=share, name=st["label"], marker_color=st["color"],
                             customdata=np.column_stack([unsafe, inside]),
                             hovertemplate="%{x}: %{y:.2f}% (%{customdata[0]:,} of %{customdata[1]:,})<extra>"
                                           + st["label"] + "</extra>"))
    fig.update_layout(barmode="group")
    return _axes(fig, spec, by, "unsafe (%)")


PANELS: dict[str, Callable[[Any, Mapping[str, Any]], Any]] = {
    "summary": summary,
    "percentile_table": percentile_table,
    "confusion_table": confusion_table,
    "value_histogram": value_histogram,
    "unsafe_over_time": unsafe_over_time,
    "min_value_over_time": min_value_over_time,
    "table_slice": table_slice,
    "top_egos": top_egos,
    "breakdown": breakdown,
}
