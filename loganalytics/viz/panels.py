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


def _table(header: list[str], rows: list[list[str]], swatches: list[str | None] | None = None,
           sortable: bool = False, sort_keys: list[list[Any]] | None = None) -> str:
    """An HTML table; ``sortable`` adds click-to-sort headers, ``sort_keys`` per cell the value sorted by."""
    cls = "la sortable" if sortable else "la"
    out = [f'<table class="{cls}"><tr>' + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for i, row in enumerate(rows):
        cells = [html.escape(str(c)) for c in row]
        if swatches and swatches[i]:
            cells[0] = f'<span class="swatch" style="background:{html.escape(swatches[i])}"></span>{cells[0]}'
        keys = sort_keys[i] if sort_keys else [None] * len(cells)
        out.append("<tr>" + "".join(f"<td>{c}</td>" if k is None else f'<td data-sort="{html.escape(str(k))}">{c}</td>'
                                    for c, k in zip(cells, keys, strict=True)) + "</tr>")
    return "".join(out) + "</table>"


def _share(count: int, total: int, digits: int = 2) -> str:
    """``"0.01 % (11 of 91,310)"``: a percentage always with the counts it comes from."""
    if total <= 0:
        return f"- (0 of {total:,})"
    return f"{100.0 * count / total:.{digits}f} % ({count:,} of {total:,})"


def _line(st: Mapping[str, Any], **extra) -> dict:
    return dict(color=st["color"], dash=st.get("dash", "solid"), width=st.get("width", 2.0), **extra)


def _fmt(x, digits=2) -> str:
    """Fixed point, or three significant digits in scientific notation beyond 1e6 (a TTC of a pair barely closing)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    return f"{x:.3g}" if abs(x) >= 1e6 else f"{x:.{digits}f}"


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
                      _share(int(unsafe or 0), int(inside or 0), 3), t["checksum"][:19] + "..."])
        sw.append(ctx.style(c)["color"])
    parts.append(_table(["concept", "grid", "horizon (s)", "in grid", "outside grid", "unsafe (of in grid)",
                         "table checksum"],
                        trows, sw))
    egos = frame.select(pl.struct("log_id", "ego_id").n_unique()).item() if frame.height else 0
    parts.append(f'<p class="note">{frame.height:,} ordered pair states of {egos:,} ego vehicles within the pair '
                 f"window dx {meta['window']['dx']} m, dy {meta['window']['dy']} m; "
                 f"loganalytics {meta.get('tool_version')}. "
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
              "not covered (%)"]
    count = "n_pairs" if source == "log" else "n_points"
    header.append("pair states" if source == "log" else "grid points")
    def cell(pct, n):
        return "" if pct is None else f"{pct:.2f} % ({round(pct * n / 100):,})"

    rows = [[ctx.style(r["concept"])["label"], *(cell(r[k], r[count]) for k in ("ref_safe_safe", "ref_safe_unsafe",
             "ref_unsafe_safe", "ref_unsafe_unsafe")), _fmt(r["not_covered"]), f"{r[count]:,}"]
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
        fig.add_trace(go.Scatter(x=centers, y=np.where(counts > 0, counts, np.nan), mode="lines", line_shape="hvh",
                                 name=st["label"], line=_line(st), connectgaps=False,
                                 hovertemplate="V in [%{x:.2f}]: %{y:,} pair states<extra>" + st["label"] + "</extra>"))
    fig.add_vline(x=0.0, line={"color": "#444", "dash": "dash", "width": 1})
    if spec.get("log_y"):
        fig.update_yaxes(type="log")
    return _axes(fig, spec, "V", "pair states")


def _binned(ctx, bin_s: float, aggs: list[pl.Expr]) -> pl.DataFrame:
    """Per time bin ``[k bin_s, (k + 1) bin_s)`` from the first to the last: ``tbin`` (its start, s), ``n_pairs``
    and ``aggs``. Bins without pair states are rows of nulls, so lines break there instead of bridging the gap."""
    key = (pl.col("t") / bin_s).floor().cast(pl.Int64).alias("k")
    agg = ctx.scored.lazy().group_by(key).agg(pl.len().alias("n_pairs"), *aggs).collect()
    if agg.height == 0:
        return agg.with_columns(pl.lit(None, dtype=pl.Float64).alias("tbin"))
    every = pl.DataFrame({"k": np.arange(agg["k"].min(), agg["k"].max() + 1, dtype=np.int64)})
    return (every.join(agg, on="k", how="left").with_columns((pl.col("k") * bin_s).alias("tbin")).sort("k"))


def unsafe_over_time(ctx, spec):
    """Unsafe pair states per time bin: one row of axes per concept (``layout: rows``, the default) or overlaid."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    bin_s = float(spec.get("bin_s", 1.0))
    agg = _binned(ctx, bin_s, [pl.col(unsafe_column(c)).sum().alias(c) for c in ctx.concepts])
    rows = spec.get("layout", "rows") == "rows"
    fig = (make_subplots(rows=len(ctx.concepts), cols=1, shared_xaxes=True, vertical_spacing=0.03,
                         subplot_titles=None) if rows and ctx.concepts else go.Figure())
    for k, c in enumerate(ctx.concepts):
        st = ctx.style(c)
        y = agg[c].cast(pl.Float64).to_numpy() if agg.height else np.zeros(0)
        total = int(np.nansum(y)) if y.size else 0
        trace = go.Scatter(x=agg["tbin"].to_numpy() if agg.height else [], y=y, mode="lines", line_shape="hv",
                           connectgaps=False, name=f"{st['label']} ({total:,} unsafe pair states)",
                           line=_line(st) if not rows else {"color": st["color"], "width": 1.6},
                           customdata=agg["n_pairs"].to_numpy() if agg.height else [],
                           hovertemplate="t = %{x:.1f} s: %{y:,} unsafe of %{customdata:,} pair states<extra>"
                                         + st["label"] + "</extra>")
        if rows:
            fig.add_trace(trace, row=k + 1, col=1)
            fig.update_yaxes(title_text=st["label"], row=k + 1, col=1, rangemode="tozero")
        else:
            fig.add_trace(trace)
    fig.update_xaxes(title=spec.get("x_title", "t (s)"), row=len(ctx.concepts) if rows else None,
                     col=1 if rows else None)
    if not rows:
        fig.update_yaxes(title=spec.get("y_title", "unsafe pair states"))
    fig.update_layout(title=f"{spec.get('title', '')}<br><sup>{spec.get('y_title', 'unsafe pair states')} per "
                            f"{bin_s:g} s bin; gaps: no pair states</sup>")
    return fig


def min_value_over_time(ctx, spec):
    import plotly.graph_objects as go

    bin_s = float(spec.get("bin_s", 0.1))
    agg = _binned(ctx, bin_s, [pl.col(value_column(c)).min().alias(c) for c in ctx.concepts])
    fig = go.Figure()
    for c in ctx.concepts:
        st = ctx.style(c)
        fig.add_trace(go.Scattergl(x=agg["tbin"].to_numpy() if agg.height else [],
                                   y=agg[c].cast(pl.Float64).to_numpy() if agg.height else [], mode="lines",
                                   connectgaps=False, name=st["label"], line=_line(st)))
    fig.add_hline(y=0.0, line={"color": "#444", "dash": "dash", "width": 1})
    fig.update_layout(title=f"{spec.get('title', '')}<br><sup>lines break where a bin has no pair state in the grid; "
                            "V = 0 dashed</sup>")
    return _axes(fig, spec, "t (s)", "min V")


def scored_by_closed_form(ctx) -> dict[str, bool]:
    """``{concept: True}`` where the scorer evaluated the concept in closed form (Brake, Constant): the method the
    scored file records per table, else :func:`loganalytics.score.kernel.concept_methods` (files without it)."""
    from loganalytics.score.kernel import CLOSED_FORM, concept_methods

    recorded = ctx.meta.get("tables", {})
    return {c: (recorded.get(c, {}).get("method") or concept_methods({c: ctx.tables[c]})[c]) == CLOSED_FORM
            for c in ctx.concepts}


def slice_values(table, states: np.ndarray, closed_form: bool) -> np.ndarray:
    """(N,) float32 values of ``table``'s concept at physical states (N, 6): its closed form where the scorer uses
    it (``closed_form``; exact at any state, as scored), else the table's multilinear lookup."""
    if closed_form:
        from loganalytics.reach.closed_form import closed_form_value
        from loganalytics.score.kernel import table_spec

        return closed_form_value(table.concept, states, table_spec(table)).astype(np.float32)
    return np.asarray(table.value(states), dtype=np.float32)


def table_slice(ctx, spec):
    """Zero level set of each concept on the dx-dy plane at fixed headings and speeds (paper Fig. 4a): table lookups,
    and the closed forms of the concepts the scorer evaluates in closed form (Brake, Constant), as scored."""
    import plotly.graph_objects as go

    want = {"theta_a": float(spec.get("theta_a", 0.0)), "v_a": float(spec.get("v_a", 18.0)),
            "theta_b": float(spec.get("theta_b", 0.0)), "v_b": float(spec.get("v_b", 25.0))}
    nx, ny = spec.get("resolution", [161, 97])
    tabs = [ctx.tables[c] for c in ctx.concepts]
    dx = np.linspace(min(t.lo[0] for t in tabs), max(t.hi[0] for t in tabs), nx)
    dy = np.linspace(min(t.lo[1] for t in tabs), max(t.hi[1] for t in tabs), ny)
    DX, DY = np.meshgrid(dx, dy, indexing="ij")
    fig, notes = go.Figure(), []
    exact = scored_by_closed_form(ctx)
    for c, table in zip(ctx.concepts, tabs, strict=True):
        fixed = []
        for axis, name in ((2, "theta_a"), (3, "v_a"), (4, "theta_b"), (5, "v_b")):
            value = want[name] if exact[c] else min(max(want[name], table.lo[axis]), table.hi[axis])
            if value != want[name]:
                notes.append(f"{ctx.style(c)['label']}: {name} {want[name]:g} outside its grid, shown at {value:g}")
            fixed.append(value)
        states = np.column_stack([DX.ravel(), DY.ravel(), *(np.full(DX.size, v) for v in fixed)])
        values = slice_values(table, states, exact[c]).reshape(DX.shape)  # float32 halves the page
        st = ctx.style(c)
        fig.add_trace(go.Contour(x=dx, y=dy, z=values.T, name=st["label"], showlegend=True, showscale=False,
                                 contours={"start": 0.0, "end": 0.0, "size": 1.0, "coloring": "lines"},
                                 line={"color": st["color"], "width": st.get("width", 2.5),
                                       "dash": st.get("dash", "solid")},
                                 hoverinfo="skip",  # "lines" colouring ignores line.color: one-colour scale
                                 colorscale=[[0, st["color"]], [1, st["color"]]]))
    a, b = ctx.tables[ctx.concepts[0]].spec.get("ellipse", (5.4, 2.4))
    ang = np.linspace(0, 2 * np.pi, 121)
    fig.add_trace(go.Scatter(x=a * np.cos(ang), y=b * np.sin(ang), mode="lines", name="collision ellipse (target)",
                             line={"color": "#444", "dash": "dot", "width": 1}))
    closed = ", ".join(ctx.style(c)["label"] for c in ctx.concepts if exact[c])
    closed = f"; {closed}: closed form, as scored" if closed else ""
    title = spec.get("title", "") + (f"<br><sup>theta_A = {want['theta_a']:g} rad, v_A = {want['v_a']:g} m/s, "
                                     f"theta_B = {want['theta_b']:g} rad, v_B = {want['v_b']:g} m/s; inside a curve: "
                                     "unsafe" + closed + ("; " + "; ".join(notes) if notes else "") + "</sup>")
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
             for lid, eid in zip(per_ego["log_id"].to_list(), per_ego["ego_id"].to_list(), strict=True)]
    n_with = (per_frame.group_by(["log_id", "ego_id"]).agg(pl.col(rank_by).sum()).filter(pl.col(rank_by) > 0)
              .select(pl.len()).collect().item())
    fig = go.Figure()
    for c in ctx.concepts:
        st = ctx.style(c)
        fig.add_trace(go.Bar(x=names, y=per_ego[c].to_numpy(), name=st["label"], marker_color=st["color"],
                             text=per_ego[c].to_numpy(), textposition="outside",
                             customdata=per_ego["frames"].to_numpy(),
                             hovertemplate="%{x}: %{y} unsafe frames of %{customdata} with contenders<extra>"
                                           + st["label"] + "</extra>"))
    fig.update_layout(barmode="group")
    if not names:
        fig.add_annotation(text=f"no ego has an unsafe frame under {ctx.style(rank_by)['label']}", showarrow=False,
                           xref="paper", yref="paper", x=0.5, y=0.5)
    shown = (f"all {n_with:,} egos with an unsafe frame under {ctx.style(rank_by)['label']}" if n_with <= n
             else f"the {len(names):,} of {n_with:,} egos with an unsafe frame under {ctx.style(rank_by)['label']} "
                  "that have the most")
    fig.update_layout(title=f"{spec.get('title', '')}<br><sup>{shown} (at most {n} shown), ranked by "
                            f"{ctx.style(rank_by)['label']}</sup>")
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
                             text=[f"{u:,} of {i:,}" for u, i in zip(unsafe, inside, strict=True)],
                             textposition="outside",
                             textangle=-90, textfont={"size": 10}, cliponaxis=False,
                             customdata=np.column_stack([unsafe, inside]),
                             hovertemplate="%{x}: %{y:.2f}% (%{customdata[0]:,} of %{customdata[1]:,})<extra>"
                                           + st["label"] + "</extra>"))
    fig.update_layout(barmode="group")
    top = max((np.nanmax(t.y) for t in fig.data if len(t.y) and np.isfinite(t.y).any()), default=0.0)
    fig.update_yaxes(range=[0, 1.35 * top if top > 0 else 1.0])  # room above the bars for their count labels
    return _axes(fig, spec, by, "unsafe (%)")


# -- episodes and surrogate safety measures --------------------------------------------------------
def _flag(value) -> str:
    return "" if value is None else ("yes" if value else "no")


def episodes(ctx, spec) -> str:
    """The unsafe episodes, worst first (sortable); each row names the timeline frame and time to jump to."""
    ev = ctx.episodes()
    wanted = spec.get("concepts") or ctx.concepts
    ev = ev.filter(pl.col("concept").is_in(wanted)).sort("min_value", "concept", "log_id", "t_start")
    n = int(spec.get("n", 100))
    counts = dict(ev.group_by("concept").len().iter_rows()) if ev.height else {}
    several = ev["log_id"].n_unique() > 1 if ev.height else False
    header = ["concept", *(["log"] if several else []), "ego", "contender", "jump to (timeline)", "duration (s)",
              "frames", "min V", "lane relation", "min TTC (s)", "oversize vehicle", "contender left learned set",
              "ego left safe set"]
    rows, keys, sw = [], [], []
    for r in ev.head(n).iter_rows(named=True):
        rows.append([ctx.style(r["concept"])["label"], *([r["log_id"]] if several else []), r["ego_id"], r["other_id"],
                     f"frame {r['frame_min']} (t = {r['t_min']:.1f} s)", f"{r['duration']:.1f}", r["frames"],
                     f"{r['min_value']:.3f}", r["lane_relation"] or "", _fmt(r["min_ttc"]), _flag(r["oversize"]),
                     _flag(r["contender_left_learned_set"]), _flag(r["ego_left_safe_set"])])
        keys.append([None] * (3 + several) + [r["t_min"]] + [None] * 8)  # "jump to" sorts by time
        sw.append(ctx.style(r["concept"])["color"])
    per = ", ".join(f"{ctx.style(c)['label']} {counts.get(c, 0):,}" for c in wanted)
    note = (f'<p class="note">{ev.height:,} unsafe episodes ({per}); an episode is a maximal run of consecutive '
            "frames in which one ordered pair is unsafe. Worst first"
            + (f", the {n:,} worst shown" if ev.height > n else "")
            + "; click a header to sort. <b>Jump to</b> is the frame of the episode's minimum on the rerun timeline "
            "(<code>loganalytics timeline</code>). The last two columns: whether, in the second before the onset, the "
            "contender's observed control lay outside the learned HOCBF contender set, and the ego's outside "
            "HOCBF-HJ's safe control set (docs/events.md). Empty cells: not measured, or nothing to look back at.</p>")
    if ev.height == 0:
        return note
    return note + '<div class="scroll">' + _table(header, rows, sw, sortable=True, sort_keys=keys) + "</div>"


def ssm_table(ctx, spec) -> str:
    """Percentiles of TTC, time headway and DRAC beside the concepts', and the episodes' TTC share."""
    from loganalytics import ssm

    table = ctx.ssm if ctx.ssm is not None else ssm.ssm_percentiles(ctx.scored)
    if table.height == 0:
        return ('<p class="note">This scored file has no <code>ttc</code>, <code>thw</code>, <code>drac</code> '
                "columns (scored before surrogate measures were added); re-score it to see them here.</p>")
    header = ["measure", "mean", "p0", "p5", "p50", "p95", "p100", "n"]
    names = {"ttc": "TTC (s)", "thw": "time headway (s)", "drac": "DRAC (m/s^2)"}
    rows = [[names.get(r["concept"], r["concept"]), *(_fmt(r[k]) for k in header[1:-1]), f"{r['n']:,}"]
            for r in table.iter_rows(named=True)]
    out = _table(header, rows)
    threshold = float(spec.get("threshold_s", ssm.TTC_THRESHOLD_S))
    share = ssm.ttc_share(ctx.episodes(), threshold) if "ttc" in ctx.scored.columns else None
    if share is not None and share.height:
        srows = [[ctx.style(r["concept"])["label"], f"{r['episodes']:,}", f"{r['with_ttc']:,}",
                  _share(r["below"], r["episodes"], 1)] for r in share.iter_rows(named=True)]
        out += _table(["concept", "unsafe episodes", "with a TTC", f"minimum TTC < {threshold:g} s"], srows,
                      [ctx.style(r["concept"])["color"] for r in share.iter_rows(named=True)])
    return out + ('<p class="note">Same-lane pairs with the contender ahead only (gap = dx - (length_A + length_B)/2); '
                  "TTC where the ego closes in, headway where it moves, DRAC = closing^2 / (2 gap), 0 when "
                  "not closing. See docs/events.md.</p>")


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
    "episodes": episodes,
    "ssm_table": ssm_table,
}
