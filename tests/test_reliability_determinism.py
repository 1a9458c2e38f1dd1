"""Determinism: the same inputs and seeds give byte-identical scored parquet and report CSVs, and
seeded learning (HOCBF fit, CVAE training) reproduces and records its seed.

The scored parquet carries no timestamps (metadata: tool version, tables' checksums, logs'
content hashes and paths as given), so two runs, local or on a dask cluster, are compared byte
for byte.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from fuzz import corpus


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("det")
    return [corpus.tidy(root / "a" if (root / "a").mkdir() is None else root),
            corpus.tw_csv(root)], corpus.tables_dir(root)


def test_scoring_and_report_are_byte_identical(tmp_path, inputs, capsys):
    from loganalytics.cli import main

    logs, tables = inputs
    outs = []
    for run in ("one", "two"):
        scored = tmp_path / run / "scored.parquet"
        assert main(["score", *map(str, logs), "--tables", str(tables), "--out", str(scored)]) == 0
        assert main(["report", str(scored), "--tables", str(tables), "--out", str(tmp_path / run / "report")]) == 0
        outs.append(tmp_path / run)
    capsys.readouterr()
    assert _sha(outs[0] / "scored.parquet") == _sha(outs[1] / "scored.parquet")
    csvs = sorted(p.name for p in (outs[0] / "report").glob("*.csv"))
    assert {"percentiles.csv", "confusion.csv", "log_confusion.csv"} <= set(csvs)
    for name in csvs:
        assert _sha(outs[0] / "report" / name) == _sha(outs[1] / "report" / name), name


def test_cluster_scoring_and_its_report_are_byte_identical_to_local(tmp_path, inputs, capsys, monkeypatch):
    """`score --cluster local:2` with the inputs named relative to the working directory (workers read
    absolute paths): the same scored bytes and report CSVs as a local run."""
    from loganalytics.cli import main

    logs, tables = inputs
    monkeypatch.chdir(logs[0].parents[1])
    rel = [str(p.relative_to(logs[0].parents[1])) for p in logs]
    for run, extra in (("local", []), ("cluster", ["--cluster", "local:2"])):
        scored = tmp_path / run / "scored.parquet"
        assert main(["score", *rel, "--tables", str(tables), "--out", str(scored), *extra]) == 0
        assert main(["report", str(scored), "--tables", str(tables), "--out", str(tmp_path / run / "report")]) == 0
    capsys.readouterr()
    assert _sha(tmp_path / "local" / "scored.parquet") == _sha(tmp_path / "cluster" / "scored.parquet")
    for name in ("percentiles.csv", "confusion.csv", "log_confusion.csv"):
        assert _sha(tmp_path / "local" / "report" / name) == _sha(tmp_path / "cluster" / "report" / name), name


def test_input_order_does_not_change_the_scored_file(tmp_path, inputs):
    from loganalytics import score

    logs, tables = inputs
    a, _ = score.read_scored(Path(score.write_scored(logs, tmp_path / "a.parquet", tables) and tmp_path / "a.parquet"))
    b, _ = score.read_scored(Path(score.write_scored(logs[::-1], tmp_path / "b.parquet", tables)
                                  and tmp_path / "b.parquet"))
    assert a.equals(b)


# a 1-D double integrator: x = (p, v), u_A accelerates, barrier b = p (relative degree 2)
def _di_system():
    from loganalytics import hocbf

    return hocbf.ControlAffineSystem(f=lambda x: jnp.stack([x[1], 0.0 * x[1]]), g=lambda x: jnp.array([[0.0], [1.0]]),
                                     h=lambda x: jnp.array([[0.0], [2.0]]))


def test_hocbf_fit_reproduces_with_its_seed():
    from loganalytics.learn import hocbf as learn

    rng = np.random.default_rng(0)
    states = np.stack([rng.uniform(0.5, 5, 256), rng.uniform(-2, 2, 256)], axis=1).astype(np.float32)
    u_a = rng.uniform(-1, 1, (256, 1)).astype(np.float32)
    kw = dict(barrier=lambda x: x[0], system=_di_system(), family="linear", u_b=np.zeros((256, 1), np.float32),
              steps=300, progress=False)
    a, b = learn.fit(states, u_a, seed=7, **kw), learn.fit(states, u_a, seed=7, **kw)
    assert a.params["alpha1"] == b.params["alpha1"] and a.params["alpha2"] == b.params["alpha2"]
    np.testing.assert_array_equal(a.loss_history, b.loss_history)
    assert "7" in repr(a.params.get("training", a.params))  # the seed is recorded with the parameters


def test_cvae_training_reproduces_and_records_its_seed(tmp_path):
    import jax

    from loganalytics import io
    from loganalytics.learn import cvae

    frame = io.import_log(corpus.TW_CSV).frame
    config = cvae.CVAEConfig(history=4, horizon=2, hidden=4, latent=2)
    windows = cvae.build_windows(frame, config)
    runs = [cvae.train(windows, config, steps=30, batch_size=64, kl_warmup=5, seed=11, progress=False, chunk=10)
            for _ in range(2)]
    same = jax.tree_util.tree_map(lambda x, y: bool(np.array_equal(x, y)), runs[0].params, runs[1].params)
    assert jax.tree_util.tree_all(same)
    np.testing.assert_array_equal(runs[0].loss_history, runs[1].loss_history)
    model = cvae.save(tmp_path / "m", runs[0].params, config, runs[0].normalizer, seed=11)
    assert cvae.load(model).meta["seed"] == 11
