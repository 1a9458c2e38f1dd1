"""Conditional VAE of a contender's controls given both cars' history (paper §VI-B).

Architecture (flax linen; sizes from the paper): an LSTM (hidden 8) encodes the history
``x`` (``history`` = 10 frames of both cars' features, see :data:`FEATURE_NAMES`), a second
LSTM encodes the contender's future controls ``y`` (``horizon`` = 5 frames of
``(steer, accel)``), Dense heads give the prior ``p(z|x)`` and posterior ``q(z|x,y)`` over a
continuous latent ``z`` (dimension 8, diagonal Gaussians), and an LSTM decoder (hidden 8),
fed ``[h_x, z]`` at each step, outputs a diagonal Gaussian over each future control.
Training maximizes the ELBO ``E_q log p(y|x,z) - KL(q || p)`` (KL weight warmed up linearly).

A prediction at frame ``t`` conditions on frames ``t-history .. t-1`` and its first step is
the control applied at frame ``t``. From ``K`` prior samples ``z_k`` the predicted control is
the Gaussian mixture of the decoder outputs; its mean and standard deviation are exact
mixture moments. ``D_pred = mean +- 3 std``, clipped to the contender's control bounds.

Units: steer = tan(delta) [-], accel [m/s^2]; features are standardized with the training
set's mean and std (stored in the checkpoint). Checkpoints: see :func:`save` / :func:`load`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics import jsonfile
from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file

CONTROL_NAMES = ("steer", "accel")
# Per history frame, for contender c and the other car o (road frame, SI units).
FEATURE_NAMES = (
    "y_c", "heading_c", "speed_c", "accel_c", "steer_c",
    "dx_oc", "dy_oc", "heading_o", "speed_o", "accel_o", "steer_o",
)
_TRACK_COLUMNS = ("x", "y", "heading", "speed", "accel", "steer")
FORMAT = "loganalytics.cvae"
FORMAT_VERSION = 1
PARAMS_FILE = "cvae.msgpack"
META_FILE = "cvae.json"


@dataclasses.dataclass(frozen=True)
class CVAEConfig:
    history: int = 10
    horizon: int = 5
    hidden: int = 8
    latent: int = 8
    features: tuple[str, ...] = FEATURE_NAMES
    controls: tuple[str, ...] = CONTROL_NAMES

    def __post_init__(self) -> None:
        for name in ("history", "horizon", "hidden", "latent"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 10_000:
                raise ValueError(f"CVAE config {name!r} must be an integer in [1, 10000], got {value!r}")
        for name in ("features", "controls"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not value or not all(isinstance(v, str) for v in value):
                raise ValueError(f"CVAE config {name!r} must be a non-empty list of names, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CVAEConfig:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclasses.dataclass(frozen=True)
class Normalizer:
    """Standardization of features (F,) and controls (2,), fitted on the training windows."""

    x_mean: np.ndarray
    x_std: np.ndarray
    u_mean: np.ndarray
    u_std: np.ndarray

    @classmethod
    def fit(cls, hist: np.ndarray, fut: np.ndarray) -> Normalizer:
        x, u = hist.reshape(-1, hist.shape[-1]), fut.reshape(-1, fut.shape[-1])
        return cls(x.mean(0), np.maximum(x.std(0), 1e-6), u.mean(0), np.maximum(u.std(0), 1e-6))

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [float(v) for v in getattr(self, k)] for k in ("x_mean", "x_std", "u_mean", "u_std")}

    @classmethod
    def from_dict(cls, d: Mapping[str, Sequence[float]]) -> Normalizer:
        return cls(**{k: np.asarray(d[k], np.float32) for k in ("x_mean", "x_std", "u_mean", "u_std")})


# --------------------------------------------------------------------------- windows from frames


@dataclasses.dataclass(frozen=True)
class Windows:
    """History windows ``hist`` (N, H, F), future controls ``fut`` (N, P, 2) or None, and keys."""

    hist: np.ndarray
    fut: np.ndarray | None
    log_id: np.ndarray
    agent_id: np.ndarray  # the contender
    frame: np.ndarray  # the frame whose control the first predicted step is
    skipped: dict[str, int]

    def __len__(self) -> int:
        return len(self.hist)

    def select(self, mask: np.ndarray) -> Windows:
        return Windows(self.hist[mask], None if self.fut is None else self.fut[mask], self.log_id[mask],
                       self.agent_id[mask], self.frame[mask], dict(self.skipped))


def _tracks(frame, source) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Per log: (log_id, frames (T,), agent ids (2,), tracks (2, T, 6) of _TRACK_COLUMNS)."""
    import polars as pl

    missing = [c for c in ("log_id", "agent_id", "frame") + _TRACK_COLUMNS if c not in frame.columns]
    if missing:
        raise InputError(source, f"frame lacks column(s) {missing}")
    out = []
    for (log_id,), log in frame.sort("log_id", "agent_id", "frame").group_by("log_id", maintain_order=True):
        agents = log["agent_id"].unique(maintain_order=True).to_numpy()
        if len(agents) != 2:
            raise InputError(source, f"log {log_id!r} has {len(agents)} agents; the CVAE models a pair (exactly 2)")
        per = [log.filter(pl.col("agent_id") == a) for a in agents]
        frames = per[0]["frame"].to_numpy()
        if not np.array_equal(frames, per[1]["frame"].to_numpy()):
            raise InputError(source, f"log {log_id!r}: the two agents are not recorded on the same frames")
        if len(frames) > 1 and np.any(np.diff(frames) != 1):
            raise InputError(source, f"log {log_id!r}: frames are not consecutive (gap after frame "
                                     f"{frames[np.argmax(np.diff(frames) != 1)]})")
        tracks = np.stack([p.select(_TRACK_COLUMNS).to_numpy().astype(np.float64) for p in per])
        out.append((str(log_id), frames, agents, tracks))
    return out


def features(contender: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Per-frame features (T, F) of :data:`FEATURE_NAMES` from two tracks (T, 6) of x, y, heading, speed, accel,
    steer."""
    x_c, y_c = contender[:, 0], contender[:, 1]
    return np.column_stack([
        y_c, contender[:, 2], contender[:, 3], contender[:, 4], contender[:, 5],
        other[:, 0] - x_c, other[:, 1] - y_c, other[:, 2], other[:, 3], other[:, 4], other[:, 5],
    ])


def build_windows(frame, config: CVAEConfig = CVAEConfig(), future: bool = True, source=None) -> Windows:
    """Sliding windows over every log and both contender roles (each pair used twice).

    With ``future`` (training/evaluation) a window at frame ``t`` needs frames ``t-H..t+P-1``;
    without it (prediction) frames ``t-H..t-1``. Windows touching a null feature are
    skipped and counted in ``skipped["null_feature"]``; ``skipped["no_history"]`` counts the
    (agent, frame) rows with fewer than ``H`` earlier frames.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    H, P = config.history, config.horizon
    need = H + (P if future else 0)
    hists, futs, log_ids, agent_ids, frame_ids = [], [], [], [], []
    skipped = {"no_history": 0, "no_future": 0, "null_feature": 0}
    tracks = _tracks(frame, source)
    if not tracks:
        raise InputError(source, "no logs in the input")
    for log_id, frames, agents, tr in tracks:
        T = len(frames)
        if T < H + 1:
            raise InputError(source, f"log {log_id!r} has {T} frames, fewer than the CVAE's history of {H} plus one")
        for c in (0, 1):
            feats = features(tr[c], tr[1 - c])  # (T, F)
            ctrl = tr[c][:, [5, 4]]  # (T, 2): steer, accel
            n = max(T - need + 1 if future else T - H, 0)
            skipped["no_history"] += min(H, T)
            skipped["no_future"] += T - H - n
            h = sliding_window_view(feats, (H, feats.shape[1]))[:n, 0]  # (n, H, F): frames t-H..t-1
            ok = np.isfinite(h).all(axis=(1, 2))
            if future:
                fu = sliding_window_view(ctrl, (P, 2))[H:H + n, 0]  # (n, P, 2): frames t..t+P-1
                ok &= np.isfinite(fu).all(axis=(1, 2))
                futs.append(fu[ok])
            skipped["null_feature"] += int((~ok).sum())
            hists.append(h[ok])
            log_ids.append(np.full(int(ok.sum()), log_id, dtype=object))
            agent_ids.append(np.full(int(ok.sum()), agents[c], np.int64))
            frame_ids.append(frames[H:H + n][ok])
    hist = np.concatenate(hists).astype(np.float32)
    fut = np.concatenate(futs).astype(np.float32) if future else None
    return Windows(hist, fut, np.concatenate(log_ids).astype(str), np.concatenate(agent_ids),
                   np.concatenate(frame_ids).astype(np.int64), skipped)


def split_logs(log_ids: Sequence[str], test_fraction: float = 0.2, seed: int = 0) -> tuple[list[str], list[str]]:
    """Seeded split of distinct log ids into (train, test), each sorted. At least one of each when possible."""
    names = sorted(set(map(str, log_ids)))
    order = np.random.default_rng(seed).permutation(len(names))
    n_test = int(round(test_fraction * len(names)))
    n_test = min(max(n_test, 1 if test_fraction > 0 and len(names) > 1 else 0), len(names) - 1 if len(names) > 1 else 0)
    test = sorted(names[i] for i in order[:n_test])
    train = sorted(names[i] for i in order[n_test:])
    return train, test


# --------------------------------------------------------------------------- the model


@functools.lru_cache(maxsize=8)
def _module(config: CVAEConfig):
    import flax.linen as nn
    import jax
    import jax.numpy as jnp

    class LSTM(nn.Module):
        """A standard LSTM layer over (B, T, F) -> (final h (B, H), outputs (B, T, H)); one fused
        input and one recurrent matrix, a ``lax.scan`` over time (cheap to compile)."""

        hidden: int

        @nn.compact
        def __call__(self, xs):
            H = self.hidden
            w_in = self.param("w_in", nn.initializers.lecun_normal(), (xs.shape[-1], 4 * H))
            w_rec = self.param("w_rec", nn.initializers.orthogonal(), (H, 4 * H))
            bias = self.param("bias", nn.initializers.zeros_init(), (4 * H,))

            def step(carry, x):
                c, h = carry
                i, f, g, o = jnp.split(x @ w_in + h @ w_rec + bias, 4, axis=-1)
                c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
                h = jax.nn.sigmoid(o) * jnp.tanh(c)
                return (c, h), h

            zeros = jnp.zeros(xs.shape[:1] + (H,), xs.dtype)
            (_, h), hs = jax.lax.scan(step, (zeros, zeros), jnp.swapaxes(xs, 0, 1))
            return h, jnp.swapaxes(hs, 0, 1)

    class CVAE(nn.Module):
        cfg: CVAEConfig

        def setup(self):
            c = self.cfg
            self.hist_lstm = LSTM(c.hidden)
            self.fut_lstm = LSTM(c.hidden)
            self.prior_head = nn.Dense(2 * c.latent)
            self.post_head = nn.Dense(2 * c.latent)
            self.dec_lstm = LSTM(c.hidden)
            self.out_head = nn.Dense(2 * len(c.controls))

        def encode(self, hist):
            return self.hist_lstm(hist)[0]  # (B, hidden)

        def prior(self, h_x):
            mu, logvar = jnp.split(self.prior_head(h_x), 2, axis=-1)
            return mu, logvar

        def posterior(self, h_x, fut):
            h_y = self.fut_lstm(fut)[0]
            mu, logvar = jnp.split(self.post_head(jnp.concatenate([h_x, h_y], -1)), 2, axis=-1)
            return mu, logvar

        def decode(self, h_x, z):
            inp = jnp.concatenate([h_x, z], -1)
            seq = jnp.broadcast_to(inp[:, None, :], (inp.shape[0], self.cfg.horizon, inp.shape[-1]))
            mu, log_sigma = jnp.split(self.out_head(self.dec_lstm(seq)[1]), 2, axis=-1)
            return mu, jnp.clip(log_sigma, -7.0, 3.0)  # (B, P, 2) each

        def __call__(self, hist, fut, key):
            h_x = self.encode(hist)
            mu_p, lv_p = self.prior(h_x)
            mu_q, lv_q = self.posterior(h_x, fut)
            z = mu_q + jnp.exp(0.5 * lv_q) * jax.random.normal(key, mu_q.shape)
            return self.decode(h_x, z), (mu_q, lv_q), (mu_p, lv_p)

        def sample(self, hist, key, k: int):
            h_x = self.encode(hist)
            mu_p, lv_p = self.prior(h_x)
            b = h_x.shape[0]
            eps = jax.random.normal(key, (k,) + mu_p.shape)
            z = (mu_p + jnp.exp(0.5 * lv_p) * eps).reshape(k * b, -1)  # K latent samples per window
            mu, log_sigma = self.decode(jnp.tile(h_x, (k, 1)), z)
            return mu.reshape((k, b) + mu.shape[1:]), log_sigma.reshape((k, b) + mu.shape[1:])  # (K, B, P, 2) x2

    return CVAE(config)


def init_params(config: CVAEConfig, seed: int = 0):
    import jax
    import jax.numpy as jnp

    hist = jnp.zeros((1, config.history, len(config.features)), jnp.float32)
    fut = jnp.zeros((1, config.horizon, len(config.controls)), jnp.float32)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    return _init_fn(config)(k1, hist, fut, k2)["params"]


@functools.lru_cache(maxsize=8)
def _init_fn(config: CVAEConfig):
    import jax

    return jax.jit(_module(config).init)


def elbo_terms(params, config: CVAEConfig, hist, fut, key):
    """Per-window ``(nll, kl)`` (B,) in standardized units: ``-ELBO = nll + kl``."""
    import jax.numpy as jnp

    (mu, log_sigma), (mu_q, lv_q), (mu_p, lv_p) = _module(config).apply({"params": params}, hist, fut, key)
    nll = jnp.sum(0.5 * ((fut - mu) / jnp.exp(log_sigma)) ** 2 + log_sigma + 0.5 * jnp.log(2 * jnp.pi), axis=(1, 2))
    kl = 0.5 * jnp.sum(lv_p - lv_q + (jnp.exp(lv_q) + (mu_q - mu_p) ** 2) / jnp.exp(lv_p) - 1.0, axis=-1)
    return nll, kl


@dataclasses.dataclass
class TrainResult:
    params: Any
    normalizer: Normalizer
    loss_history: np.ndarray  # (steps,) training -ELBO (KL-weighted) per window, per step's minibatch
    final: dict[str, float]  # mean loss of the last 100 steps


def train(windows: Windows, config: CVAEConfig = CVAEConfig(), *, steps: int = 3000, lr: float = 3e-3,
          batch_size: int = 512, kl_warmup: int = 500, seed: int = 0, progress: bool = True,
          chunk: int = 100) -> TrainResult:
    """Fit the CVAE by Adam on the (KL-annealed) negative ELBO; minibatches drawn with ``seed``."""
    import jax
    import jax.numpy as jnp
    import optax

    if windows.fut is None or len(windows) == 0:
        raise ValueError("training needs windows with future controls (build_windows(..., future=True))")
    norm = Normalizer.fit(windows.hist, windows.fut)
    hist = jnp.asarray((windows.hist - norm.x_mean) / norm.x_std, jnp.float32)
    fut = jnp.asarray((windows.fut - norm.u_mean) / norm.u_std, jnp.float32)
    n = hist.shape[0]
    bs = min(batch_size, n)
    params = init_params(config, seed)
    opt = optax.adam(lr)
    state = opt.init(params)

    def loss_fn(p, idx, key, step):
        nll, kl = elbo_terms(p, config, hist[idx], fut[idx], key)
        w = jnp.minimum(1.0, (step + 1) / max(kl_warmup, 1))
        return jnp.mean(nll + w * kl)

    @jax.jit
    def run_chunk(carry, steps_idx):
        def body(c, step):
            p, s, key = c
            key, k_idx, k_z = jax.random.split(key, 3)
            idx = jax.random.randint(k_idx, (bs,), 0, n)  # minibatch drawn with replacement
            loss, grad = jax.value_and_grad(loss_fn)(p, idx, k_z, step)
            upd, s = opt.update(grad, s, p)
            return (optax.apply_updates(p, upd), s, key), loss

        return jax.lax.scan(body, carry, steps_idx)

    carry = (params, state, jax.random.PRNGKey(seed + 1))
    losses = []
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

    from loganalytics.progress import bar as progress_bar

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
               TextColumn("{task.fields[loss]}"))
    with progress_bar(*columns, enabled=progress, transient=False) as bar:
        task = bar.add_task("training CVAE", total=steps, loss="")
        done = 0
        while done < steps:
            m = min(chunk, steps - done)
            carry, loss = run_chunk(carry, jnp.arange(done, done + m))
            losses.append(np.asarray(loss))
            done += m
            bar.update(task, advance=m, loss=f"-ELBO {float(loss[-1]):.3f}")
    history = np.concatenate(losses)
    final = {"loss_last_100_steps": float(history[-100:].mean())}
    return TrainResult(carry[0], norm, history, final)


def neg_elbo(params, config: CVAEConfig, norm: Normalizer, windows: Windows, seed: int = 0) -> float:
    """Mean -ELBO per window (standardized units) on ``windows`` (e.g. held-out trials)."""
    import jax
    import jax.numpy as jnp

    hist = jnp.asarray((windows.hist - norm.x_mean) / norm.x_std, jnp.float32)
    fut = jnp.asarray((windows.fut - norm.u_mean) / norm.u_std, jnp.float32)
    nll, kl = elbo_terms(params, config, hist, fut, jax.random.PRNGKey(seed))
    return float(jnp.mean(nll + kl))


# --------------------------------------------------------------------------- prediction


@functools.lru_cache(maxsize=16)
def _sample_fn(config: CVAEConfig, k: int):
    import jax

    module = _module(config)
    return jax.jit(lambda params, hist, key: module.apply({"params": params}, hist, key, k, method="sample"))


def predict_first(params, config: CVAEConfig, norm: Normalizer, hist: np.ndarray, *, samples: int = 64, seed: int = 0,
                  return_draws: bool = False, batch: int = 8192):
    """Predicted first-step control distribution, physical units.

    ``hist`` (N, H, F) raw features. Returns ``mean (N, 2)``, ``std (N, 2)`` (moments of the
    K-component Gaussian mixture) and, with ``return_draws``, ``draws (K, N, 2)``: one
    control drawn from each component.
    """
    import jax
    import jax.numpy as jnp

    fn = _sample_fn(config, samples)
    key = jax.random.PRNGKey(seed)
    means, stds, draws = [], [], []
    for start in range(0, len(hist), batch):
        part = (hist[start:start + batch] - norm.x_mean) / norm.x_std
        n = len(part)
        size = min(batch, max(256, 1 << (n - 1).bit_length()))  # pad to a power of two: few compilations
        part = jnp.asarray(np.concatenate([part, np.zeros((size - n,) + part.shape[1:], part.dtype)]), jnp.float32)
        key, k_z, k_d = jax.random.split(key, 3)
        mu, log_sigma = fn(params, part, k_z)  # (K, B, P, 2)
        mu, sigma = mu[:, :n, 0], jnp.exp(log_sigma[:, :n, 0])
        m = mu.mean(0)
        var = (sigma**2).mean(0) + mu.var(0)
        scale = jnp.asarray(norm.u_std)
        means.append(np.asarray(m * scale + norm.u_mean))
        stds.append(np.asarray(jnp.sqrt(var) * scale))
        if return_draws:
            d = mu + sigma * jax.random.normal(k_d, mu.shape)
            draws.append(np.asarray(d * scale + norm.u_mean))
    mean = np.concatenate(means) if means else np.zeros((0, 2))
    std = np.concatenate(stds) if stds else np.zeros((0, 2))
    if return_draws:
        return mean, std, (np.concatenate(draws, axis=1) if draws else np.zeros((samples, 0, 2)))
    return mean, std


def interval(mean: np.ndarray, std: np.ndarray, spec=None, n_std: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """``D_pred = mean +- n_std std`` (N, 2), clipped to the contender's bounds ``spec.steer_bounds_b,
    accel_bounds_b``."""
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    lo_b = np.array([spec.steer_bounds_b[0], spec.accel_bounds_b[0]])
    hi_b = np.array([spec.steer_bounds_b[1], spec.accel_bounds_b[1]])
    lo = np.clip(mean - n_std * std, lo_b, hi_b)
    hi = np.clip(mean + n_std * std, lo_b, hi_b)
    return lo, hi


def interval_metrics(lo: np.ndarray, hi: np.ndarray, true: np.ndarray, spec=None) -> dict[str, Any]:
    """Coverage of ``true`` (N, 2) by [lo, hi] and mean width as a fraction of the control range, per control."""
    from loganalytics.spec import as_spec

    spec = as_spec(spec)
    rng = np.array([np.diff(spec.steer_bounds_b)[0], np.diff(spec.accel_bounds_b)[0]])
    covered = (true >= lo) & (true <= hi)
    lo_b = np.array([spec.steer_bounds_b[0], spec.accel_bounds_b[0]])
    hi_b = np.array([spec.steer_bounds_b[1], spec.accel_bounds_b[1]])
    in_bounds = (true >= lo_b) & (true <= hi_b)
    out: dict[str, Any] = {"n": int(len(true))}
    for j, name in enumerate(CONTROL_NAMES):
        out[f"coverage_{name}"] = float(covered[:, j].mean()) if len(true) else float("nan")
        inside = in_bounds[:, j]
        out[f"coverage_in_bounds_{name}"] = float(covered[inside, j].mean()) if inside.any() else float("nan")
        out[f"width_fraction_{name}"] = float(((hi - lo)[:, j] / rng[j]).mean()) if len(true) else float("nan")
    out["coverage_both"] = float(covered.all(axis=1).mean()) if len(true) else float("nan")
    return out


# --------------------------------------------------------------------------- checkpoints


@dataclasses.dataclass(frozen=True)
class CVAEModel:
    """A loaded checkpoint: parameters, config, normalizer and the recorded metadata."""

    params: Any
    config: CVAEConfig
    normalizer: Normalizer
    meta: dict[str, Any]
    path: Path | None = None

    def predict_windows(self, windows: Windows, samples: int = 64, seed: int = 0):
        return predict_first(self.params, self.config, self.normalizer, windows.hist, samples=samples, seed=seed)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _meta_checksum(meta: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of ``cvae.json`` without its ``checksum`` field (covers the
    config and the normalizer, which the parameters' own sha256 does not)."""
    body = {k: v for k, v in meta.items() if k != "checksum"}
    return _sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode("utf-8"))


def save(out_dir: str | Path, params, config: CVAEConfig, normalizer: Normalizer, **meta: Any) -> Path:
    """Write ``<out_dir>/cvae.msgpack`` (flax.serialization msgpack of the parameter tree, no
    pickle) and ``<out_dir>/cvae.json`` (format, version, config, normalizer, sha256 of the
    msgpack, plus ``meta``: seed, split, training record, provenance). Atomic per directory."""
    import flax.serialization

    from loganalytics import __version__
    from loganalytics.atomic import atomic_dir

    blob = flax.serialization.to_bytes(params)
    body = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "tool_version": __version__,
        "config": config.to_dict(),
        "normalizer": normalizer.to_dict(),
        "params_file": PARAMS_FILE,
        "params_sha256": _sha256(blob),
        **meta,
    }
    body = json.loads(json.dumps(body, default=_json_default))  # plain JSON, as load() will see it
    body["checksum"] = _meta_checksum(body)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        (tmp / PARAMS_FILE).write_bytes(blob)
        (tmp / META_FILE).write_text(json.dumps(body, indent=2, sort_keys=True, default=_json_default) + "\n")
    return out_dir


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def load(model_dir: str | Path) -> CVAEModel:
    """Read a checkpoint written by :func:`save`; InputError on a missing file, a format or
    version mismatch, a checksum mismatch or a parameter tree that does not fit the config."""
    import flax.serialization
    import jax

    model_dir = Path(model_dir)
    meta_path, params_path = model_dir / META_FILE, model_dir / PARAMS_FILE
    for p in (meta_path, params_path):
        if not p.exists():
            raise InputError(p, "no such file (a CVAE model directory holds cvae.json and cvae.msgpack)")
        check_input_file(p)
    meta = jsonfile.load(meta_path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise InputError(meta_path, f"not a CVAE checkpoint (format {found!r}, want {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise InputError(meta_path,
                         f"checkpoint format version {meta.get('format_version')!r}, this tool reads {FORMAT_VERSION}")
    if meta.get("checksum") != _meta_checksum(meta):
        raise InputError(meta_path, "checksum mismatch: cvae.json was modified or corrupted")
    blob = params_path.read_bytes()
    if _sha256(blob) != meta.get("params_sha256"):
        raise InputError(params_path,
                         "checksum mismatch: the parameters do not match cvae.json (modified or corrupted)")
    try:
        config = CVAEConfig.from_dict(meta["config"])
        normalizer = Normalizer.from_dict(meta["normalizer"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(meta_path, f"bad config/normalizer: {exc}") from None
    if config.features != FEATURE_NAMES or config.controls != CONTROL_NAMES:
        raise InputError(meta_path, f"checkpoint features {list(config.features)} / controls {list(config.controls)} "
                                    "differ from this tool's")
    template = jax.eval_shape(lambda: init_params(config))  # structure and shapes only, nothing compiled
    try:
        params = flax.serialization.from_bytes(template, blob)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(params_path,
                         f"parameters do not fit the recorded config: {' '.join(str(exc).split())[:200]}") from None
    shape = lambda a: tuple(np.shape(a) if not hasattr(a, "shape") else a.shape)  # noqa: E731
    try:
        same = jax.tree_util.tree_structure(template) == jax.tree_util.tree_structure(params) and all(
            shape(a) == shape(b)
            for a, b in zip(jax.tree_util.tree_leaves(template), jax.tree_util.tree_leaves(params), strict=True))
    except TypeError:
        same = False
    if not same:
        raise InputError(params_path, "parameter shapes do not fit the recorded config")
    return CVAEModel(params, config, normalizer, meta, model_dir)
