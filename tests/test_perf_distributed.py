"""Distributed scoring on a local 2-worker dask cluster (loopback): the same scored parquet as a local run."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal

from loganalytics import score, tables
from loganalytics.errors import InputError
from loganalytics.score import distributed
from loganalytics.spec import ConceptSpec

REPO = Path(__file__).resolve().parents[1]  # the repo's own copies of the real excerpts (see their PROVENANCE)
TIDY = REPO / "examples" / "data" / "ngsim" / "i80_0400-0415_emd_reconstructed_cf_pairs_metric_excerpt.csv"
PEACH = REPO / "tests" / "data" / "ngsim" / "peachtree_dtg_export_first1000rows.csv"


def _tiny_table(concept: str, shift: float) -> tables.ValueTable:
    """A small table over the shipped window whose values vary along every axis (not a solved concept)."""
    lo = np.array([-20.0, -8.0, -0.4 * np.pi, 0.0, -0.4 * np.pi, 0.0])
    hi = np.array([20.0, 8.0, 0.4 * np.pi, 30.0, 0.4 * np.pi, 30.0])
    axes = tuple(np.linspace(a, b, n) for a, b, n in zip(lo, hi, (9, 7, 3, 4, 3, 4), strict=True))
    g = np.meshgrid(*axes, indexing="ij")
    values = (g[0] / 5.4) ** 2 + (g[1] / 2.4) ** 2 - 1.0 - shift * (g[3] - g[5]) / 30.0 + 0.1 * g[2] * g[4]
    return tables.ValueTable(concept, axes, values.astype(np.float32), ConceptSpec().to_dict())


@pytest.fixture(scope="module")
def tables_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("tables")
    tables.save(_tiny_table("brake", 0.5), d)
    tables.save(_tiny_table("constant", 1.5), d)
    return d


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("logs")
    return [Path(shutil.copy(TIDY, d / TIDY.name)), Path(shutil.copy(PEACH, d / PEACH.name))]


@pytest.fixture(scope="module")
def client():
    with distributed.connect("local:2") as c:
        yield c


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_local_cluster_has_two_single_threaded_loopback_workers(client):
    info = client.scheduler_info(n_workers=-1)
    assert len(info["workers"]) == 2
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert all(addr.startswith("tcp://127.0.0.1:") and w["nthreads"] == 1 for addr, w in info["workers"].items())
    envs = client.run(lambda: __import__("os").environ.get("NUMBA_NUM_THREADS"))
    assert set(envs.values()) == {"1"}


def test_distributed_parquet_is_byte_identical_to_local(client, tables_dir, logs, tmp_path):
    local, dist = tmp_path / "local.parquet", tmp_path / "dist.parquet"
    kw = dict(tables_dir=tables_dir, chunk_frames=150)  # several chunks per log, so order matters
    meta_local = score.write_scored(logs, local, per_ego=tmp_path / "local_ego.parquet", **kw)
    meta_dist = distributed.score_distributed(logs, concepts=None, client=client, out=dist,
                                              per_ego=tmp_path / "dist_ego.parquet", in_flight=3, **kw)
    assert meta_dist == meta_local and meta_local["pair_states"] > 1000
    assert _sha(dist) == _sha(local)
    assert _sha(tmp_path / "dist_ego.parquet") == _sha(tmp_path / "local_ego.parquet")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["dist.parquet", "dist_ego.parquet", "local.parquet", "local_ego.parquet"])  # no temporaries left


def test_in_memory_result_equals_score_logs(client, tables_dir, logs):
    frame_l, meta_l = score.score_logs(logs[::-1], tables_dir, ["constant"], chunk_frames=400)
    frame_d, meta_d = distributed.score_distributed(logs[::-1], tables_dir, ["constant"], client, chunk_frames=400)
    assert_frame_equal(frame_d, frame_l)
    assert meta_d == meta_l and meta_d["concepts"] == ["constant"]


def test_worker_side_input_errors_reach_the_client_as_one_line(client, tables_dir, tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("hello\n1 2 3\n")
    out = tmp_path / "o.parquet"
    with pytest.raises(InputError) as err:
        distributed.score_distributed([TIDY, bad], tables_dir, None, client, out=out)
    assert "bad.txt" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError, match="no such file"):
        distributed.score_distributed([tmp_path / "missing.csv"], tables_dir, None, client, out=out)
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_worker_refuses_tables_with_another_checksum(tables_dir):
    with pytest.raises(InputError, match="checksum"):
        distributed._worker_tables.__wrapped__(str(tables_dir), ("brake",), ("sha256:" + "0" * 64,))


@pytest.mark.parametrize("address, expected", [
    ("local:2", ("local", 2)), ("local", ("local", 1)), ("tcp://10.0.0.5:8786", ("remote", "tcp://10.0.0.5:8786")),
    ("sched.example.org:8786", ("remote", "tcp://sched.example.org:8786")),
])
def test_parse_address(address, expected):
    assert distributed.parse_address(address) == expected


@pytest.mark.parametrize("address", ["local:0", "local:x", "http://", "", "tcp://host"])
def test_bad_addresses_are_input_errors(address):
    with pytest.raises(InputError):
        distributed.parse_address(address)


def test_unreachable_scheduler_is_an_input_error():
    with pytest.raises(InputError, match="cannot reach"):
        with distributed.connect("tcp://127.0.0.1:9", timeout_s=2):
            pass


def test_cli_score_on_a_running_scheduler_matches_local_cli(client, tables_dir, tmp_path, capsys):
    """``--cluster tcp://host:port``: the path users take to an existing cluster (here the module's)."""
    from loganalytics.cli import main

    base = ["score", str(TIDY), "--tables", str(tables_dir), "--chunk-frames", "300"]
    assert main([*base, "--out", str(tmp_path / "local.parquet")]) == 0
    assert main([*base, "--cluster", client.scheduler.address, "--out", str(tmp_path / "cluster.parquet")]) == 0
    assert _sha(tmp_path / "cluster.parquet") == _sha(tmp_path / "local.parquet")
    assert main([*base, "--cluster", "nonsense", "--out", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [err[-1]] and err[-1].startswith("error: --cluster 'nonsense'")
    assert not (tmp_path / "x.parquet").exists()


def test_cluster_uses_the_logs_site_lane_layout_like_a_local_run(client, tables_dir, tmp_path):
    """Regression: workers scored every log with the generic 'ids differ by one' rule. At I-80, lanes 7
    (on-ramp) and 9 are adjacent; the cluster must say so, as a local run does."""
    from loganalytics import io

    n = 40
    frame = pl.DataFrame({
        "log_id": ["ramp"] * (2 * n), "agent_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
        "t": [0.1 * k for k in range(n)] * 2, "x": [5.0 + k for k in range(n)] + [10.0 + k for k in range(n)],
        "y": [0.0] * n + [-3.0] * n, "heading": [0.0] * (2 * n), "speed": [10.0] * (2 * n),
        "accel": [0.0] * (2 * n), "steer": [0.0] * (2 * n), "lane": [7] * n + [9] * n,
        "length": [4.5] * (2 * n), "width": [1.8] * (2 * n)})
    log = io.write_frame(frame, {"source": "test", "logs": {"ramp": {"site": "i-80"}}}, tmp_path / "ramp.parquet")
    local, dist = tmp_path / "local.parquet", tmp_path / "dist.parquet"
    score.write_scored([log], local, tables_dir=tables_dir)
    distributed.score_distributed([log], tables_dir, None, client, out=dist)
    assert set(pl.read_parquet(dist)["lane_relation"]) == {"adjacent"}
    assert _sha(dist) == _sha(local)


def test_cli_cluster_input_error_is_one_line(tmp_path, capfd):
    """The local workers logged "Compute Failed" and the task's traceback to stderr before the
    client's one `error:` line; the task error reaches the client anyway, so they log nothing."""
    from loganalytics.cli import main

    code = main(["score", str(tmp_path / "missing.csv"), "--cluster", "local:1", "--out", str(tmp_path / "o.parquet")])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and err == [f"error: {tmp_path / 'missing.csv'}: no such file"], err


def test_relative_paths_give_the_same_bytes_as_a_local_run(client, tables_dir, logs, tmp_path, monkeypatch, capsys):
    """Regression (issue 14): workers read absolute paths, and the import source was recorded as that
    absolute path, while a local run recorded the path as given: the same inputs gave other bytes."""
    from loganalytics.cli import main

    monkeypatch.chdir(logs[0].parent)
    rel = [p.name for p in logs]
    base = ["score", *rel, "--tables", str(tables_dir), "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "local.parquet")]) == 0
    assert main([*base, "--cluster", client.scheduler.address, "--out", str(tmp_path / "cluster.parquet")]) == 0
    capsys.readouterr()
    meta = score.read_scored_metadata(tmp_path / "cluster.parquet")
    assert [r["source"] for r in meta["logs"]] == rel and [r["import"]["source"] for r in meta["logs"]] == rel
    assert _sha(tmp_path / "cluster.parquet") == _sha(tmp_path / "local.parquet")


def test_a_dense_frame_is_split_the_same_way_on_the_cluster(client, tables_dir, tmp_path):
    """800 vehicles at one spot (639,200 pairs) exceed one part (DEFAULT_MAX_PAIRS): the workers cut its egos
    into the same parts as a local run, and the files are byte-identical."""
    from loganalytics import io
    from loganalytics.score.chunks import DEFAULT_MAX_PAIRS

    n = 800
    frame = pl.DataFrame({"log_id": "jam", "agent_id": list(range(1, n + 1)), "frame": 0, "t": 0.0, "x": 0.0,
                          "y": 0.0, "heading": 0.0, "speed": 10.0, "accel": 0.0, "steer": 0.0, "lane": 1,
                          "length": 4.5, "width": 1.8})
    log = io.write_frame(frame, {"source": "dense"}, tmp_path / "jam.parquet")
    local, dist = tmp_path / "local.parquet", tmp_path / "dist.parquet"
    notes: list[str] = []
    meta = score.write_scored([log], local, tables_dir=tables_dir)
    distributed.score_distributed([log], tables_dir, None, client, out=dist, notify=notes.append)
    assert meta["pair_states"] == n * (n - 1) > DEFAULT_MAX_PAIRS and score.ScoredFile(local).num_row_groups == 2
    assert len(notes) == 1 and notes[0].startswith("warning:") and "639,200" in notes[0]
    assert _sha(dist) == _sha(local)


class _Listener:
    """A plain TCP listener on loopback that accepts connections and then says nothing, or sends ``reply``."""

    def __init__(self, reply: bytes | None = None):
        import socket
        import threading

        self.sock = socket.create_server(("127.0.0.1", 0))
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self._reply, self._conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self._conns.append(conn)
            if self._reply is not None:
                conn.sendall(self._reply)

    def close(self):
        for conn in self._conns:
            conn.close()
        self.sock.close()


GARBAGE = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" + bytes(range(256))


@pytest.mark.parametrize("reply, message", [(None, "nothing answered as a dask scheduler"),
                                            (GARBAGE, "not a dask scheduler"),
                                            (b"\x08" + b"\0" * 7 + b"\xff" * 8, "nothing answered|not a dask")])
def test_a_listener_that_is_not_dask_is_refused_in_bounded_time(reply, message):
    """Regression (issue 14): `Client()` waited for the handshake with no deadline (a silent listener hung it
    for minutes) and read garbage as a frame length (MemoryError, "out of memory")."""
    import time

    listener = _Listener(reply)
    try:
        start = time.monotonic()
        with pytest.raises(InputError, match=message):
            with distributed.connect(listener.address, timeout_s=2):
                pass
        assert time.monotonic() - start < 6
    finally:
        listener.close()


def test_a_worker_address_is_not_a_scheduler(client):
    worker = next(iter(client.scheduler_info(n_workers=-1)["workers"]))
    with pytest.raises(InputError, match="not a dask scheduler .it says it is Worker"):
        distributed.probe_scheduler(worker, timeout_s=5)


@pytest.mark.parametrize("reply", [None, GARBAGE])
def test_cli_cluster_at_a_non_dask_listener_fails_within_30_s_with_one_line(reply, tmp_path):
    """Through the console script, with the default timeout: status 2, one line, in under 30 s."""
    import subprocess
    import sys
    import time

    listener = _Listener(reply)
    try:
        start = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "loganalytics", "score", str(TIDY), "--cluster", listener.address,
                               "--out", str(tmp_path / "o.parquet")], capture_output=True, text=True, timeout=120)
        took = time.monotonic() - start
    finally:
        listener.close()
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and done.stderr.startswith("error: --cluster tcp://")
    assert took < 30, took
    assert not (tmp_path / "o.parquet").exists() and list(tmp_path.iterdir()) == []
