"""Paper Fig. 2 for a held-out traffic-weaving trial, and the CVAE's held-out interval numbers.

    python examples/highway_cvae.py --out highway_cvae.html [--model models/cvae] [--trial NAME] [--agent 1] \
        [--plotlyjs cdn]

Plots, for one held-out trial (default: the first trial of the model's test split) and one
car as the contender (default car1, the robot, the contender of the shipped HOCBF): the true
control (green), draws from the predicted distribution (blue, one per latent sample), the
3-std bounds D_pred clipped to the control limits (red) and the control limits (black), for
steer (tan delta) and accel (m/s^2). Prints coverage of the true control by D_pred and the
mean interval width as a fraction of the control range over all held-out trials.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data" / "traffic_weaving" / "hitl_samples.npz"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("highway_cvae.html"))
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--trial", default=None)
    parser.add_argument("--agent", type=int, default=1, choices=(1, 2))
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plotlyjs", choices=("inline", "cdn"), default="inline",
                        help="inline: self-contained HTML (~4 MB); cdn: small file that loads plotly.js from the web")
    args = parser.parse_args(argv)

    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from loganalytics.atomic import atomic_write_text
    from loganalytics.learn import cvae, highway
    from loganalytics.spec import ConceptSpec

    spec = ConceptSpec()
    model = cvae.load(args.model or highway.default_model_dir())
    frame, _ = highway.read_demos([args.data], min_steps=model.config.history + 1)
    test_ids = model.meta["split"]["test"]
    windows = cvae.build_windows(frame, model.config, future=True)
    held = windows.select(np.isin(windows.log_id, test_ids))
    mean, std = model.predict_windows(held, samples=args.samples, seed=args.seed)
    lo, hi = cvae.interval(mean, std, spec)
    metrics = cvae.interval_metrics(lo, hi, held.fut[:, 0], spec)
    print(json.dumps({"held_out_trials": len(test_ids), **metrics}, indent=2))

    trial = args.trial or test_ids[0]
    one = cvae.build_windows(frame.filter(frame["log_id"] == trial), model.config, future=False)
    one = one.select(one.agent_id == args.agent)
    if not len(one):
        raise SystemExit(f"trial {trial!r} has no frames with a full history")
    m, s, draws = cvae.predict_first(model.params, model.config, model.normalizer, one.hist, samples=args.samples,
                                     seed=args.seed, return_draws=True)
    lo1, hi1 = cvae.interval(m, s, spec)
    track = frame.filter((frame["log_id"] == trial) & (frame["agent_id"] == args.agent)).sort("frame")
    t_all = track["t"].to_numpy()
    t = t_all[one.frame]
    bounds = {"steer": spec.steer_bounds_b, "accel": spec.accel_bounds_b}
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.08,
                        subplot_titles=("steer = tan(delta) [-]", "accel [m/s^2]"))
    for row, (j, name) in enumerate(((0, "steer"), (1, "accel")), start=1):
        first = row == 1
        fig.add_trace(go.Scatter(x=np.repeat(t, draws.shape[0]), y=draws[:, :, j].T.ravel(), mode="markers",
                                 marker=dict(color="rgba(31,119,180,0.18)", size=4), name="predicted distribution",
                                 legendgroup="pred", showlegend=first), row=row, col=1)
        for k, edge in enumerate((lo1[:, j], hi1[:, j])):
            fig.add_trace(go.Scatter(x=t, y=edge, mode="lines", line=dict(color="red", width=2),
                                     name="3-std bounds (D_pred)",
                                     legendgroup="bounds", showlegend=first and k == 0), row=row, col=1)
        fig.add_trace(go.Scatter(x=t_all, y=track[name].to_numpy(), mode="lines+markers",
                                 line=dict(color="green", width=2),
                                 marker=dict(size=4), name="ground truth", legendgroup="gt", showlegend=first),
                                 row=row, col=1)
        for b in bounds[name]:
            fig.add_hline(y=b, line=dict(color="black", dash="dash"), row=row, col=1)
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines", line=dict(color="black", dash="dash"),
                                 name="control limits", showlegend=first), row=row, col=1)
    fig.update_xaxes(title_text="t [s]", row=2, col=1)
    fig.update_layout(title=f"CVAE prediction of car{args.agent}'s control, held-out trial {trial} "
                            f"(K={args.samples}, seed {args.seed})", height=700, template="plotly_white")
    atomic_write_text(args.out,
                      fig.to_html(include_plotlyjs=True if args.plotlyjs == "inline" else "cdn", full_html=True))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
