"""The highway pipeline of paper §VI-B: traffic-weaving demos -> CVAE intervals -> HOCBF data.

- :func:`read_demos` reads logs (any traffic-weaving layout, a directory of ``.jld`` trials,
  or any format :mod:`loganalytics.io` knows) into one agent-state frame.
- :func:`predict_frame` runs a CVAE on every (log, agent as contender, frame) with a full
  history and returns the prediction table of ``loganalytics predict``.
- :func:`pair_dataset` turns the frame into HOCBF demonstrations: joint states
  ``s = (dx, dy, theta_A, v_A, theta_B, v_B)`` with the ego A = the human car (agent 2), its
  controls ``u_A`` and the contender's (agent 1) ground-truth controls ``u_B``, plus the
  contender specs of the three modes (``gt``, ``box`` over the spec's bounds, ``interval`` =
  D_pred of the CVAE).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.errors import InputError

HUMAN_ID = 2  # car2: the human driver (the ego of the learned HOCBF)
ROBOT_ID = 1  # car1: the robot (the contender)
PREDICTION_COLUMNS = ("log_id", "agent_id", "frame", "mean_steer", "std_steer", "mean_accel", "std_accel",
                      "lo_steer", "hi_steer", "lo_accel", "hi_accel")
PREDICTIONS_FORMAT = "loganalytics.cvae-predictions"
MODES = ("interval", "gt", "box")


def default_model_dir() -> Path:
    """The shipped CVAE: ``$LOGANALYTICS_CVAE`` if set, else the package's (:mod:`loganalytics.resources`)."""
    from loganalytics import resources

    return resources.path("cvae")


def read_demos(paths: Sequence[str | Path], spec=None, min_steps: int = 1, notify=None):
    """One agent-state frame from several inputs, plus their metadata list; ``notify`` gets the
    importers' ``warning:`` lines (implausible motion, duplicates...).

    Traffic-weaving layouts (and directories of ``.jld`` files) are read by
    :mod:`loganalytics.io.traffic_weaving`; anything else goes through ``io.import_log``.
    Each metadata dict carries the input's ``content_sha256`` (:func:`loganalytics.digest.content_sha256`).
    A log id that occurs in two inputs is an InputError.
    """
    import polars as pl

    from loganalytics.digest import content_sha256
    from loganalytics.inputs import check_input_file
    from loganalytics.io import traffic_weaving as tw

    frames, metas, seen = [], [], {}
    for path in map(Path, paths):
        check_input_file(path, directory=True)  # a FIFO would block the head read
        if path.is_dir():
            head = b""
        else:
            with path.open("rb") as fh:
                head = fh.read(1024)
        if tw.sniff(path, head) is not None:
            log = tw.import_traffic_weaving(path, spec=spec, min_steps=min_steps)
        else:
            from loganalytics import io

            log = io.import_log(path)
        frame, meta = log.frame, log.meta
        for line in log.warnings if notify else ():
            notify(f"warning: {line}")
        for log_id in frame["log_id"].unique().to_list():
            if log_id in seen:
                raise InputError(path, f"log {log_id!r} was already read from {seen[log_id]}")
            seen[log_id] = str(path)
        frames.append(frame)
        metas.append({**meta, "content_sha256": content_sha256(path)})
    if not frames:
        raise InputError(None, "no input logs")
    return pl.concat(frames, how="vertical_relaxed").sort("log_id", "agent_id", "frame"), metas


def train_cvae_model(demos: Sequence[str | Path], out: str | Path, *, steps: int = 3000, lr: float = 3e-3,
                     batch_size: int = 512, kl_warmup: int = 500, test_fraction: float = 0.2, seed: int = 0,
                     samples: int = 64, progress: bool = True, notify=None) -> dict[str, Any]:
    """``loganalytics learn cvae``: read demos, split by trial (seeded), train, score the held-out
    trials (coverage and width of D_pred), save the checkpoint with its provenance; returns the
    recorded metadata. ``notify`` gets the importers' warning lines."""
    from loganalytics.learn import cvae

    config = cvae.CVAEConfig()
    frame, metas = read_demos(demos, min_steps=config.history + 1, notify=notify)
    windows = cvae.build_windows(frame, config, future=True, source=Path(demos[0]))
    train_ids, test_ids = cvae.split_logs(windows.log_id, test_fraction, seed)
    train_w = windows.select(np.isin(windows.log_id, train_ids))
    test_w = windows.select(np.isin(windows.log_id, test_ids))
    result = cvae.train(train_w, config, steps=steps, lr=lr, batch_size=batch_size, kl_warmup=kl_warmup, seed=seed,
                        progress=progress)
    held_out: dict[str, Any] = {}
    if len(test_w):
        mean, std = cvae.predict_first(result.params, config, result.normalizer, test_w.hist, samples=samples,
                                       seed=seed)
        lo, hi = cvae.interval(mean, std)
        held_out = cvae.interval_metrics(lo, hi, test_w.fut[:, 0])
        held_out.update(neg_elbo=cvae.neg_elbo(result.params, config, result.normalizer, test_w, seed), samples=samples,
                        seed=seed, n_std=3.0)
    meta = dict(
        seed=seed,
        split={"by": "log_id (trial)", "test_fraction": test_fraction, "seed": seed, "train": train_ids,
               "test": test_ids},
        training={"steps": steps, "lr": lr, "batch_size": batch_size, "kl_warmup": kl_warmup,
                  "optimizer": "adam (optax)",
                  "windows": len(train_w), "roles": "each trial twice (each car as the contender)",
                  "final": result.final,
                  "loss_first_last": [float(result.loss_history[0]), float(result.loss_history[-1])]},
        held_out=held_out,
        data=[{"source": str(m.get("source")), "format": m.get("format"), "content_sha256": m.get("content_sha256")}
              for m in metas],
        command=f"loganalytics learn cvae {' '.join(map(str, demos))} --out {out} --steps {steps} --lr {lr} "
                f"--batch-size {batch_size} --kl-warmup {kl_warmup} --test-fraction {test_fraction} --seed {seed}",
    )
    cvae.save(out, result.params, config, result.normalizer, **meta)
    return meta


def predict_frame(model, frame, *, samples: int = 64, seed: int = 0, spec=None, source=None, n_std: float = 3.0):
    """Predictions for every agent as the contender at every frame with a full history.

    Returns ``(table, counts)``: ``table`` has :data:`PREDICTION_COLUMNS` (the first predicted
    step = the control at ``frame``; ``lo/hi`` = D_pred, mean +- ``n_std`` std clipped to the
    contender bounds of ``spec``); ``counts`` has ``predicted`` and the omitted rows
    (``no_history``: the first ``history`` frames of each agent; ``null_feature``).
    """
    import polars as pl

    from loganalytics.learn import cvae

    windows = cvae.build_windows(frame, model.config, future=False, source=source)
    mean, std = cvae.predict_first(model.params, model.config, model.normalizer, windows.hist, samples=samples,
                                   seed=seed)
    lo, hi = cvae.interval(mean, std, spec, n_std)
    mean, std, lo, hi = (np.asarray(a, np.float64) for a in (mean, std, lo, hi))
    table = pl.DataFrame({
        "log_id": windows.log_id.astype(str), "agent_id": windows.agent_id, "frame": windows.frame,
        "mean_steer": mean[:, 0], "std_steer": std[:, 0], "mean_accel": mean[:, 1], "std_accel": std[:, 1],
        "lo_steer": lo[:, 0], "hi_steer": hi[:, 0], "lo_accel": lo[:, 1], "hi_accel": hi[:, 1],
    }, schema_overrides={"log_id": pl.String, "agent_id": pl.Int64, "frame": pl.Int64}).sort(
        "log_id", "agent_id", "frame")
    counts = {"predicted": table.height, **windows.skipped}
    counts.pop("no_future", None)
    return table, counts


def predict_file(log: str | Path, out: str | Path, *, model: str | Path | None = None, samples: int = 64,
                 seed: int = 0, notify=None) -> dict[str, Any]:
    """``loganalytics predict``: :func:`predict_frame` of every agent of ``log`` (a traffic-weaving log or
    an imported frame) with the CVAE in ``model`` (default: the shipped one), written to ``out``
    (:func:`write_predictions`); returns the metadata written (``counts``: predicted and omitted rows).
    ``notify`` gets the importer's warning lines."""
    from loganalytics import __version__, resources
    from loganalytics.learn import cvae

    model_dir = Path(model) if model is not None else default_model_dir()
    net = cvae.load(model_dir)
    frame, metas = read_demos([log], notify=notify)
    table, counts = predict_frame(net, frame, samples=samples, seed=seed, source=log)
    meta = {
        "tool_version": __version__,
        "model": resources.portable(model_dir),
        "model_params_sha256": net.meta["params_sha256"],
        "history": net.config.history,
        "samples": samples,
        "seed": seed,
        "n_std": 3.0,
        "source": str(log),
        "source_format": metas[0].get("format"),
        "source_sha256": metas[0]["content_sha256"],
        "n_logs": table["log_id"].n_unique(),
        "counts": counts,
        "omitted": "frames without a full history (the first `history` frames of each agent) are omitted",
    }
    write_predictions(table, meta, out)
    return meta


def write_predictions(table, meta: dict[str, Any], out_path: str | Path) -> Path:
    """Parquet (atomic) with ``meta`` as JSON under the key ``loganalytics``."""
    import json

    import pyarrow.parquet as pq

    from loganalytics.atomic import atomic_path

    arrow = table.to_arrow()
    payload = {"format": PREDICTIONS_FORMAT, "format_version": 1, **meta}
    arrow = arrow.replace_schema_metadata({b"loganalytics": json.dumps(payload, sort_keys=True, default=str).encode()})
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".parquet":
        raise InputError(out_path, "the prediction output must end in .parquet")
    with atomic_path(out_path) as tmp:
        pq.write_table(arrow, tmp, compression="zstd")
    return out_path


# --------------------------------------------------------------------------- HOCBF demonstrations


@dataclasses.dataclass(frozen=True)
class PairData:
    """HOCBF demonstrations of one (ego, contender) role assignment, one row per (log, frame).

    ``states`` (N, 6) DESIGN order; ``u_a``, ``u_b`` (N, 2) ground-truth (steer, accel);
    ``lo``, ``hi`` (N, 2) D_pred of the contender (NaN where no prediction was given);
    ``log_id``, ``frame`` (N,).
    """

    states: np.ndarray
    u_a: np.ndarray
    u_b: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    log_id: np.ndarray
    frame: np.ndarray

    def __len__(self) -> int:
        return len(self.states)

    def select(self, mask) -> PairData:
        return PairData(*(getattr(self, f.name)[mask] for f in dataclasses.fields(self)))

    def contender(self, mode: str, spec=None):
        """The ``u_b`` argument of ``learn.hocbf.fit/evaluate`` for ``mode`` in :data:`MODES`."""
        from loganalytics.spec import as_spec

        if mode == "gt":
            return self.u_b
        if mode == "box":
            spec = as_spec(spec)
            return ("box", np.array([spec.steer_bounds_b[0], spec.accel_bounds_b[0]], np.float32),
                    np.array([spec.steer_bounds_b[1], spec.accel_bounds_b[1]], np.float32))
        if mode == "interval":
            if not np.isfinite(self.lo).all():
                raise ValueError("interval mode needs a CVAE prediction for every sample (drop the others first)")
            return ("interval", self.lo.astype(np.float32), self.hi.astype(np.float32))
        raise ValueError(f"unknown contender mode {mode!r}; choose one of {MODES}")


def pair_dataset(frame, predictions=None, ego_id: int = HUMAN_ID, contender_id: int = ROBOT_ID) -> PairData:
    """Join ego and contender rows on (log_id, frame) into joint states, controls and D_pred.

    ``predictions`` (the :func:`predict_frame` table) supplies the contender's ``lo/hi``; rows
    without one get NaN (use ``data.select(np.isfinite(data.lo).all(1))``).
    """
    import polars as pl

    cols = ["log_id", "frame", "x", "y", "heading", "speed", "steer", "accel"]
    ego = frame.filter(pl.col("agent_id") == ego_id).select(cols)
    other = frame.filter(pl.col("agent_id") == contender_id).select(cols)
    joined = ego.join(other, on=["log_id", "frame"], how="inner", suffix="_b").sort("log_id", "frame")
    if predictions is not None:
        pred = predictions.filter(pl.col("agent_id") == contender_id).select("log_id", "frame", "lo_steer", "hi_steer",
                                                                             "lo_accel", "hi_accel")
        joined = joined.join(pred, on=["log_id", "frame"], how="left")
    else:
        joined = joined.with_columns(pl.lit(None, pl.Float64).alias(c)
                                     for c in ("lo_steer", "hi_steer", "lo_accel", "hi_accel"))
    j = {c: joined[c].cast(pl.Float64).to_numpy() for c in joined.columns if c != "log_id"}  # nulls -> NaN
    states = np.column_stack([j["x_b"] - j["x"], j["y_b"] - j["y"], j["heading"], j["speed"], j["heading_b"],
                              j["speed_b"]])
    return PairData(
        states=states.astype(np.float32),
        u_a=np.column_stack([j["steer"], j["accel"]]).astype(np.float32),
        u_b=np.column_stack([j["steer_b"], j["accel_b"]]).astype(np.float32),
        lo=np.column_stack([j["lo_steer"], j["lo_accel"]]).astype(np.float32),
        hi=np.column_stack([j["hi_steer"], j["hi_accel"]]).astype(np.float32),
        log_id=joined["log_id"].to_numpy().astype(str),
        frame=joined["frame"].to_numpy().astype(np.int64),
    )
