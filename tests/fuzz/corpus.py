"""Tiny valid inputs for every reader, built from the repo's real excerpts or seeded synthetic data.

Each builder writes one small file (or a model directory) under ``root`` and returns its path;
:func:`build_all` builds them all. Small files keep one fuzz case in the millisecond range.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

ROOT = Path(__file__).resolve().parents[2]
TIDY = ROOT / "examples" / "data" / "ngsim" / "i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
PEACH = ROOT / "tests" / "data" / "ngsim" / "peachtree_dtg_export_first1000rows.csv"
TW_CSV = ROOT / "examples" / "data" / "traffic_weaving" / "hitl_samples.csv"

TABLE_SHAPE = (3, 3, 2, 2, 2, 2)
TABLE_LO = np.array([-20.0, -8.0, -0.5, 0.0, -0.5, 0.0])
TABLE_HI = np.array([20.0, 8.0, 0.5, 30.0, 0.5, 30.0])


def tidy(root: Path, frames: int = 6) -> Path:
    """The first ``frames`` frames of the real tidy I-80 excerpt."""
    lines = TIDY.read_text().splitlines(keepends=True)
    header, body = lines[0], lines[1:]
    first = int(body[0].split(",")[4])
    out = root / "tidy.csv"
    out.write_text(header + "".join(ln for ln in body if int(ln.split(",")[4]) < first + frames))
    return out


def raw(root: Path, aligned: bool = False) -> Path:
    """An 18-column raw NGSIM file (feet, front centre) made from :func:`tidy`."""
    from loganalytics import io
    from loganalytics.io.ngsim_raw import frame_to_raw, write_raw

    frame = io.import_log(tidy(root)).frame
    return write_raw(frame_to_raw(frame), root / ("raw-aligned.txt" if aligned else "raw.txt"), aligned=aligned)


def dtg(root: Path, rows: int = 40) -> Path:
    """The first ``rows`` data rows of the real Peachtree data.transportation.gov export."""
    out = root / "dtg.csv"
    out.write_bytes(b"".join(PEACH.read_bytes().splitlines(keepends=True)[: rows + 1]))
    return out


def agent_frame() -> pl.DataFrame:
    from loganalytics import io

    return io.import_log(tidy(_scratch())).frame


def _scratch() -> Path:
    import tempfile

    return Path(tempfile.mkdtemp(prefix="fuzz-scratch-"))


def mcap(root: Path) -> Path:
    from loganalytics import io

    return io.write_frame(agent_frame(), {"source": "tests/fuzz"}, root / "frame.mcap")


def frame_parquet(root: Path) -> Path:
    from loganalytics import io

    return io.write_frame(agent_frame(), {"source": "tests/fuzz"}, root / "frame.parquet")


def tw_csv(root: Path, rows: int = 24) -> Path:
    """The first ``rows`` steps of the first real traffic-weaving trial."""
    out = root / "tw.csv"
    out.write_bytes(b"".join(TW_CSV.read_bytes().splitlines(keepends=True)[: rows + 1]))
    return out


def _tw_states(T: int = 12) -> np.ndarray:
    """(T, 6) x, y, xd, yd, xdd, ydd of a car at 28 m/s in the upper lane (0.1 s steps)."""
    t = np.arange(T) * 0.1
    s = np.zeros((T, 6), np.float64)
    s[:, 0], s[:, 1], s[:, 2] = -140 + 28 * t, -1.83, 28.0
    return s


def tw_npz(root: Path) -> Path:
    a, b = _tw_states(), _tw_states()
    b[:, 0] -= 12.0
    b[:, 1] = -6.09
    out = root / "tw.npz"
    np.savez(out, car1=a[None], car2=b[None], traj_lengths=np.array([len(a)]), trial_names=np.array(["t1"]),
             dt=np.array(0.1))
    return out


def tw_jld(root: Path) -> Path:
    """A JLD (HDF5 with the Julia user block) holding car1/car2 as (6, T, 1)."""
    import h5py

    a, b = _tw_states().T[:, :, None], _tw_states().T[:, :, None]
    b[0] -= 12.0
    b[1] = -6.09
    out = root / "tw.jld"
    with h5py.File(out, "w", userblock_size=512) as h5:
        h5["car1"], h5["car2"] = a.astype(np.float32), b.astype(np.float32)
    with open(out, "r+b") as fh:
        fh.write(b"Julia data file (HDF5), version 0.1.1")
    return out


def value_table(concept: str = "wc-hj", shift: float = 0.0, seed: int = 0):
    """A tiny ValueTable: V = ellipse level + shift + seeded noise."""
    from loganalytics.spec import ConceptSpec
    from loganalytics.tables import ValueTable

    axes = tuple(np.linspace(lo, hi, n) for lo, hi, n in zip(TABLE_LO, TABLE_HI, TABLE_SHAPE, strict=True))
    dx, dy = np.meshgrid(axes[0], axes[1], indexing="ij")
    base = ((dx / 5.4) ** 2 + (dy / 2.4) ** 2 - 1 + shift)[:, :, None, None, None, None]
    values = np.broadcast_to(base, TABLE_SHAPE) + np.random.default_rng(seed).normal(0, 0.1, TABLE_SHAPE)
    return ValueTable(concept, axes, values.astype(np.float32), ConceptSpec().to_dict(),
                      metadata={"made_by": "tests/fuzz"})


def table_file(root: Path) -> Path:
    from loganalytics import tables

    return tables.save(value_table(), root / "wc-hj.npz")


def tables_dir(root: Path) -> Path:
    """wc-hj and brake tiny tables in ``root/tables``."""
    from loganalytics import tables

    d = root / "tables"
    d.mkdir(parents=True, exist_ok=True)
    tables.save(value_table("wc-hj", 0.0, 0), d)
    tables.save(value_table("brake", 0.4, 1), d)
    return d


def params_json(root: Path) -> Path:
    from loganalytics.hocbf import save_params

    return save_params(root / "params.json", {"family": "linear", "alpha1": [2.0], "alpha2": [1.5]}, seed=0)


def cvae_dir(root: Path) -> Path:
    """A tiny untrained CVAE checkpoint (history 3, hidden 4, latent 2)."""
    from loganalytics.learn import cvae

    config = cvae.CVAEConfig(history=3, horizon=2, hidden=4, latent=2)
    n_f = len(config.features)
    norm = cvae.Normalizer(np.zeros(n_f, np.float32), np.ones(n_f, np.float32), np.zeros(2, np.float32),
                           np.ones(2, np.float32))
    return cvae.save(root / "cvae", cvae.init_params(config, seed=0), config, norm, seed=0)


def scored_parquet(root: Path) -> Path:
    from loganalytics import score

    frame = agent_frame()
    tabs = {"wc-hj": value_table("wc-hj", 0.0, 0), "brake": value_table("brake", 0.4, 1)}
    scored = score.score_frame(frame, tabs)
    meta = score.scored_metadata(tabs, [{"source": "tests/fuzz", "pair_states": scored.height}],
                                 score.pair_window(tabs))
    return score.save_scored(scored, meta, root / "scored.parquet")


BUILDERS = {
    "ngsim-tidy": tidy, "ngsim-raw": raw, "ngsim-raw-aligned": lambda r: raw(r, aligned=True), "ngsim-dtg": dtg,
    "mcap": mcap, "frame": frame_parquet, "tw-csv": tw_csv, "tw-npz": tw_npz, "tw-jld": tw_jld,
    "value-table": table_file, "hocbf-params": params_json, "cvae": cvae_dir, "scored": scored_parquet,
}
