"""Paper Fig. 4 from value tables: zero level sets of the four concepts, and the control sets.

    python examples/concept_figures.py --tables value_tables --out figures [--plotlyjs cdn] [--png]

Writes (plotly HTML, self-contained unless ``--plotlyjs cdn``; fixed element ids, so the same tables
give the same bytes; with ``--png`` also a PNG of each through kaleido, which needs a Chromium):

- ``fig4a_level_sets.html``: the zero level set ``V = 0`` of every table in ``--tables`` on the
  dx-dy slice at v_A = 18 m/s, v_B = 25 m/s, theta_A = theta_B = 0 (paper Fig. 4a), with the
  collision ellipse. Inside a curve is unsafe under that concept.
- ``fig4b_controls.html``: at a car-following state with B behind (``--dx``, default -8.5 m, same
  lane), the ego's and the contender's control boxes (steer = tan delta, accel m/s^2), the
  HOCBF-infeasible part shaded gray (for the ego: given the contender's HOCBF-HJ control; for
  the contender: the controls that leave the ego no feasible reply), and the optimal controls of
  WC-HJ (black, box corners) and HOCBF-HJ (green, from the exact vertex enumeration) for the
  gradient of each concept's table at that state (paper Fig. 4b).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

COLORS = {"wc-hj": "black", "hocbf-hj": "green", "brake": "royalblue", "constant": "darkorange"}


def slice_values(tables: dict, v_a: float = 18.0, v_b: float = 25.0, n: int = 241):
    """``(dx, dy, {concept: V})`` on the dx-dy slice at headings 0.

    dx (n,), dy (n // 2 + 1,) in m; each V (n // 2 + 1, n)."""
    ref = next(iter(tables.values()))
    dx = np.linspace(ref.axes[0][0], ref.axes[0][-1], n)
    dy = np.linspace(ref.axes[1][0], ref.axes[1][-1], n // 2 + 1)  # odd n: dx = 0 and dy = 0 are samples
    X, Y = np.meshgrid(dx, dy)
    states = np.stack([X.ravel(), Y.ravel(), 0 * X.ravel(), v_a + 0 * X.ravel(), 0 * X.ravel(),
                       v_b + 0 * X.ravel()], -1)
    return dx, dy, {concept: table.value(states).reshape(X.shape) for concept, table in tables.items()}


def level_sets(tables: dict, v_a: float = 18.0, v_b: float = 25.0, n: int = 241):
    import plotly.graph_objects as go

    ref = next(iter(tables.values()))
    dx, dy, values = slice_values(tables, v_a, v_b, n)
    fig = go.Figure()
    for concept, z in values.items():
        color = COLORS.get(concept, "gray")
        # Constant dashed: where it coincides with Brake, Brake's solid line shows through the gaps
        fig.add_trace(go.Contour(x=dx, y=dy, z=z.astype(np.float32), name=concept, showlegend=True, showscale=False,
                                 contours=dict(start=0, end=0, size=1, coloring="lines"),
                                 line=dict(width=3, color=color, dash="dash" if concept == "constant" else "solid"),
                                 colorscale=[[0, color], [1, color]]))
    a, b = ref.spec["ellipse"]
    t = np.linspace(0, 2 * np.pi, 200)
    fig.add_trace(go.Scatter(x=a * np.cos(t), y=b * np.sin(t), name="collision ellipse", mode="lines",
                             line=dict(color="red", dash="dot")))
    fig.update_layout(title=f"Zero level sets, v_A = {v_a} m/s, v_B = {v_b} m/s, headings 0 (inside: unsafe)",
                      xaxis_title="dx = x_B - x_A (m)", yaxis_title="dy = y_B - y_A (m)",
                      yaxis=dict(scaleanchor="x", scaleratio=1), template="plotly_white")
    return fig


def _controls_at(tables: dict, state: np.ndarray):
    """WC-HJ and HOCBF-HJ optimal controls at one state, and the HOCBF constraint terms there."""
    import jax.numpy as jnp

    from loganalytics import reach
    from loganalytics.reach import boxes
    from loganalytics.reach.hocbf_game import constrained_game
    from loganalytics.spec import ConceptSpec

    hocbf_table = tables["hocbf-hj"]
    spec = ConceptSpec.from_dict(hocbf_table.spec)
    game = reach.make_game("hocbf-hj", spec, hocbf_table.params)
    s = jnp.asarray(state, jnp.float32)
    box_a, box_b = boxes.boxes(s, spec)
    G, H, c = (np.asarray(x, np.float64) for x in game.constraint(s))
    out = {"G": G, "H": H, "c": float(c), "box_a": [np.asarray(x) for x in box_a],
           "box_b": [np.asarray(x) for x in box_b]}
    wc_grad = jnp.asarray(tables["wc-hj"].gradient(state[None])[0], jnp.float32)
    wc = reach.make_game("wc-hj", spec)
    out["wc"] = [np.asarray(u) for u in wc.optimal_control_and_disturbance(s, 0.0, wc_grad)]
    p = jnp.asarray(hocbf_table.gradient(state[None])[0], jnp.float32)
    _, q_a, q_b = boxes.gains(s, p, spec)
    _, u_a, u_b, empty = constrained_game(q_a, q_b, box_a, box_b, *game.constraint(s))
    out["hocbf"] = [np.asarray(u_a), np.asarray(u_b)]
    out["empty"] = bool(empty)
    return out


def control_sets(tables: dict, dx: float = -8.5, v_a: float = 18.0, v_b: float = 25.0, n: int = 201,
                 controls: dict | None = None):
    """Fig. 4b at (dx, 0, 0, v_a, 0, v_b); ``controls``: :func:`_controls_at` there, when already computed."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    state = np.array([dx, 0.0, 0.0, v_a, 0.0, v_b])
    r = _controls_at(tables, state) if controls is None else controls
    G, H, c = r["G"], r["H"], r["c"]
    g_max = float(np.where(G >= 0, r["box_a"][1], r["box_a"][0]) @ G)
    fig = make_subplots(rows=1, cols=2, subplot_titles=("ego A: u_A = (tan delta, accel)",
                                                        "contender B: u_B = (tan delta, accel)"))
    panels = (
        # ego: infeasible where G u_A + H u_B* + c < 0, with u_B* the HOCBF-HJ contender control
        (1, r["box_a"], lambda U: U @ G + float(H @ r["hocbf"][1]) + c < 0, r["wc"][0], r["hocbf"][0]),
        # contender: infeasible (outside U~_B) where H u_B + c + max G u_A < 0
        (2, r["box_b"], lambda U: U @ H + c + g_max < 0, r["wc"][1], r["hocbf"][1]),
    )
    for col, (lo, hi), infeasible, u_wc, u_hj in panels:
        w = np.linspace(lo[0], hi[0], n)
        a = np.linspace(lo[1], hi[1], n)
        W, A = np.meshgrid(w, a)
        mask = infeasible(np.stack([W.ravel(), A.ravel()], -1)).reshape(W.shape).astype(float)
        shade = np.where(mask > 0, 1.0, np.nan).astype(np.float32)
        fig.add_trace(go.Heatmap(x=w, y=a, z=shade, showscale=False, opacity=0.45,
                                 colorscale=[[0, "gray"], [1, "gray"]], name="HOCBF-infeasible", hoverinfo="skip"),
                      row=1, col=col)
        box_x = [lo[0], hi[0], hi[0], lo[0], lo[0]]
        box_y = [lo[1], lo[1], hi[1], hi[1], lo[1]]
        fig.add_trace(go.Scatter(x=box_x, y=box_y, mode="lines", line=dict(color="black"), name="control limits",
                                 showlegend=col == 1), row=1, col=col)
        fig.add_trace(go.Scatter(x=[u_wc[0]], y=[u_wc[1]], mode="markers", marker=dict(color="black", size=14),
                                 name="WC-HJ optimal", showlegend=col == 1), row=1, col=col)
        fig.add_trace(go.Scatter(x=[u_hj[0]], y=[u_hj[1]], mode="markers",
                                 marker=dict(color="green", size=12, symbol="diamond"),
                                 name="HOCBF-HJ optimal", showlegend=col == 1), row=1, col=col)
        fig.update_xaxes(title_text="tan(delta)", row=1, col=col)
        fig.update_yaxes(title_text="accel (m/s^2)", row=1, col=col)
    note = " (U~_B empty here: WC fallback)" if r["empty"] else ""
    v_wc, v_hj = (float(tables[c].value(state[None])[0]) for c in ("wc-hj", "hocbf-hj"))
    fig.update_layout(title=f"Control sets at dx = {dx} m (B behind), dy = 0, v_A = {v_a}, v_B = {v_b} m/s, "
                            f"headings 0<br>V: WC-HJ {v_wc:.2f}, HOCBF-HJ {v_hj:.2f}; gray: HOCBF-infeasible{note}",
                      template="plotly_white", margin=dict(t=110))
    return fig


def to_html(fig, name: str, plotlyjs: str = "inline") -> str:
    """``fig`` as a full HTML page with the fixed element id ``name`` (plotly's default is a random uuid)."""
    return fig.to_html(include_plotlyjs=True if plotlyjs == "inline" else "cdn", div_id=name, full_html=True)


def png_exporter(width: int = 1100, height: int = 700):
    """A function ``fig -> PNG bytes`` through kaleido with MathJax off (no network); needs a Chromium."""
    import sys

    argv, sys.argv = sys.argv, sys.argv[:1]  # kaleido's logger (logistro) parses sys.argv on import: --log clashes
    try:
        import kaleido
    finally:
        sys.argv = argv

    kaleido.start_sync_server(mathjax=False, silence_warnings=True)

    def export(fig) -> bytes:
        return kaleido.calc_fig_sync(fig, opts={"format": "png", "width": width, "height": height})

    return export


def load_ordered(directory) -> dict:
    """The tables of ``directory`` in the order WC-HJ, HOCBF-HJ, Brake, Constant (those present)."""
    from loganalytics import tables as tables_mod

    loaded = tables_mod.load_dir(directory or tables_mod.default_dir())
    return {c: loaded[c] for c in ("wc-hj", "hocbf-hj", "brake", "constant") if c in loaded}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tables", type=Path, default=None, help="directory of value tables (default: the shipped ones)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--dx", type=float, default=-8.5, help="car-following gap for Fig. 4b (m, negative: B behind)")
    ap.add_argument("--plotlyjs", choices=("inline", "cdn"), default="inline",
                    help="inline plotly.js (self-contained, ~4.7 MB a file) or load it from the plotly CDN")
    ap.add_argument("--png", action="store_true", help="also write a PNG of each figure (kaleido + Chromium)")
    args = ap.parse_args()

    from loganalytics.atomic import atomic_write_bytes, atomic_write_text

    loaded = load_ordered(args.tables)
    args.out.mkdir(parents=True, exist_ok=True)
    figures = {"fig4a_level_sets": level_sets(loaded)}
    if "wc-hj" in loaded and "hocbf-hj" in loaded:
        figures["fig4b_controls"] = control_sets(loaded, dx=args.dx)
    export = png_exporter() if args.png else None
    for name, fig in figures.items():
        atomic_write_text(args.out / f"{name}.html", to_html(fig, name, args.plotlyjs))
        print(f"wrote {args.out / f'{name}.html'}")
        if export is not None:
            atomic_write_bytes(args.out / f"{name}.png", export(fig))
            print(f"wrote {args.out / f'{name}.png'}")


if __name__ == "__main__":
    main()
