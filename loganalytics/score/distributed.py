"""Distributed scoring with dask.distributed: logs, or frame-window chunks of one big log, over workers.

``connect("local:N")`` starts a local cluster of N single-threaded worker processes on loopback;
any other address names the scheduler of an existing cluster (``tcp://host:port``). Workers
receive only small task descriptions (a log path, a frame window, the tables directory and the
tables' checksums): they read the log and load the tables themselves from the paths, check the
checksums against the client's, score a chunk and encode it as the scored file's row group
(:func:`loganalytics.score.writer.encode_chunk`). The client only concatenates those parts, in
plan order (:mod:`loganalytics.parquet_concat`), so the output is the same file, byte for byte,
as a local run's, and the encoding, the most expensive step of writing, runs on the workers.
Workers and the local loop share every step: :func:`~loganalytics.score.prepare.prepare_log`,
:func:`~loganalytics.score.kernel.score_chunk`, and the stream consumers of
:mod:`loganalytics.score.run`.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import logging
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from loganalytics import __version__
from loganalytics.errors import InputError
from loganalytics.score.chunks import DEFAULT_CHUNK_FRAMES, DEFAULT_MAX_PAIRS, Chunk
from loganalytics.score.ego import ego_safety
from loganalytics.score.kernel import pair_window, score_chunk
from loganalytics.score.prepare import LogIds, PreparedLog, prepare_log
from loganalytics.score.run import collect_stream, record_warnings, score_parts, select_tables, write_stream
from loganalytics.score.writer import EncodedChunk, chunk_key, encode_chunk

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

    from loganalytics.tables import ValueTable

_LOCAL = re.compile(r"^local(?::(\d+))?$")
_REMOTE = re.compile(r"^(?:(tcp|tls|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d+$")

# Each worker process runs one task at a time on one thread; the hot loops (numba, polars, BLAS)
# are told to use one thread too, so N workers use N cores and do not oversubscribe them.
WORKER_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "POLARS_MAX_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def parse_address(address: str) -> tuple[str, int | str]:
    """``"local:N"`` -> ``("local", N)``; ``"tcp://host:port"`` (or ``host:port``) -> ``("remote", address)``."""
    text = address.strip()
    m = _LOCAL.match(text)
    if m:
        n = int(m.group(1) or 1)
        if n < 1:
            raise InputError(None, f"--cluster {address!r}: local:N needs N >= 1 workers")
        return "local", n
    if _REMOTE.match(text):
        return "remote", text if "://" in text else f"tcp://{text}"
    raise InputError(None, f"--cluster {address!r}: expected local:N or a scheduler address like tcp://host:8786")


#: Seconds a scheduler address has to answer (TCP connect, dask handshake, identity) before it is refused.
CONNECT_TIMEOUT_S = 20.0


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> dict[str, Any]:
    """The identity of the dask scheduler at ``address`` (``tcp://host:port``); :class:`InputError`
    within ``timeout_s`` when nothing listens there, when what listens does not speak dask's
    protocol (a listener that accepts and says nothing, or sends anything else), or when it is not
    a scheduler (e.g. a worker's address).

    ``distributed.Client`` waits for the handshake without a deadline, so a silent listener hung
    it for minutes, and garbage was read as a frame length (a MemoryError). The probe runs dask's
    own connect, handshake and ``identity`` call on a private event loop in a daemon thread,
    bounded by ``timeout_s`` (plus a second, so that dask's own connect timeout, which says
    "nothing listens", comes first when nothing does).
    """
    import asyncio
    import threading

    from distributed.comm import connect as comm_connect

    async def ask() -> Any:
        comm = await comm_connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    outcome: dict[str, Any] = {}

    def run() -> None:
        try:
            outcome["reply"] = asyncio.run(asyncio.wait_for(ask(), timeout_s + 1.0))
        except BaseException as exc:  # reported below, in the caller's thread
            outcome["error"] = exc

    thread = threading.Thread(target=run, name="loganalytics-probe-scheduler", daemon=True)
    thread.start()
    thread.join(timeout_s + 6.0)
    error = outcome.get("error")
    if thread.is_alive() or isinstance(error, (asyncio.TimeoutError, TimeoutError)):
        raise InputError(None, f"--cluster {address}: nothing answered as a dask scheduler in {timeout_s:g} s "
                               "(a listener that is not dask, or a scheduler too busy to answer)")
    if isinstance(error, OSError) and "reply" not in outcome and not _is_comm_error(error):
        raise InputError(None, f"--cluster {address}: cannot reach the dask scheduler: "
                               f"{' '.join(str(error).split()) or type(error).__name__}")
    if error is not None:
        raise InputError(None, f"--cluster {address}: not a dask scheduler (what answered does not speak dask's "
                               f"protocol: {type(error).__name__})")
    reply = outcome.get("reply")
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise InputError(None, f"--cluster {address}: not a dask scheduler (it says it is {kind or 'nothing'})")
    return reply


def _is_comm_error(error: BaseException) -> bool:
    """Whether ``error`` is dask's "the connection broke mid-message" (an OSError subclass), i.e. the peer
    accepted and then spoke something other than dask, rather than "could not connect"."""
    from distributed.comm.core import CommClosedError

    return isinstance(error, CommClosedError) and "Timed out trying to connect" not in str(error)


@contextlib.contextmanager
def connect(address: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Client]:
    """A dask ``Client`` for ``address``, closed (with its local cluster, if one was started) on exit.

    ``local:N`` starts N worker processes with one thread each, scheduler and workers bound to
    127.0.0.1 only, no dashboard, and dask's logging silenced to errors. Anything else is the
    address of a running scheduler, checked first by :func:`probe_scheduler` (``tcp://``): an
    unreachable address, or one where something other than a dask scheduler listens, is an
    :class:`InputError` within ``timeout_s``, not a hang.
    """
    from distributed import Client, LocalCluster

    kind, arg = parse_address(address)
    if kind == "remote":
        if str(arg).startswith("tcp://"):
            probe_scheduler(arg, timeout_s)
        try:
            client = Client(arg, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise InputError(None, f"cannot reach the dask scheduler at {arg}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    quiet = ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.worker", "distributed.core",
             "distributed.http.proxy", "distributed.utils_perf")
    levels = {name: logging.getLogger(name).level for name in quiet}
    for name in quiet:
        logging.getLogger(name).setLevel(logging.ERROR)
    try:
        # No dashboard; the scheduler's small HTTP server (health routes) on a free loopback port.
        with LocalCluster(n_workers=arg, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                          silence_logs=logging.CRITICAL, memory_limit=0,  # task errors reach the client
                          env=WORKER_ENV) as cluster, Client(cluster, timeout=timeout_s) as client:
            client.wait_for_workers(arg, timeout=timeout_s)
            yield client
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def n_workers(client) -> int:
    """Number of workers the scheduler knows now."""
    return len(client.scheduler_info(n_workers=-1)["workers"])


# -- worker side -------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _worker_tables(tables_dir: str, concepts: tuple[str, ...], checksums: tuple[str, ...]) -> dict[str, ValueTable]:
    """Load (once per worker process) the tables the client chose, refusing any whose checksum differs."""
    _, tables = select_tables(tables_dir, list(concepts))
    for concept, want in zip(concepts, checksums, strict=True):
        got = tables[concept].checksum
        if got != want:
            raise InputError(tables_dir, f"on worker {os.uname().nodename} (pid {os.getpid()}) the {concept!r} "
                                         f"table has checksum {got[:19]}..., the client's has {want[:19]}...; "
                                         "every worker needs the same tables directory")
    return tables


def _import_task(path: str, source: str, fmt: str, chunk_frames: int, window, max_pairs: int) -> PreparedLog:
    """Import one log (``path``, absolute; recorded as ``source``, the name the client was given) on a
    worker (it stays in that worker's memory for the chunk tasks)."""
    return prepare_log(path, fmt, chunk_frames, window=window, max_pairs=max_pairs, source=source)


def _warm_task(tables_dir: str, concepts: tuple[str, ...], checksums: tuple[str, ...]) -> dict[str, Any]:
    """Load the tables on this worker and score two agents once (numba kernels compiled or loaded from cache)."""
    import polars as pl

    from loganalytics.io.frame import FRAME_SCHEMA

    tables = _worker_tables(tables_dir, concepts, checksums)
    two = pl.DataFrame({"log_id": "warm-up", "agent_id": [1, 2], "frame": 0, "t": 0.0, "x": [0.0, 5.0], "y": 0.0,
                        "heading": 0.0, "speed": 10.0, "accel": 0.0, "steer": 0.0, "lane": 1, "length": 4.5,
                        "width": 1.8}, schema=FRAME_SCHEMA)
    encode_chunk(score_chunk(two, tables))
    return {"pid": os.getpid(), "host": os.uname().nodename, "version": __version__}


def _plan_of(log: PreparedLog) -> tuple[dict[str, Any], list[Chunk]]:
    """The small part of :func:`_import_task`'s result that travels to the client."""
    return log.record, log.plan


def _score_task(log: PreparedLog, chunk: Chunk, tables_dir: str, concepts: tuple[str, ...],
                checksums: tuple[str, ...], window, per_ego: bool) -> list[EncodedChunk]:
    """Score and encode one chunk on a worker: its non-empty parts (:func:`~loganalytics.score.run.score_parts`),
    each as one row group's parquet bytes."""
    tables = _worker_tables(tables_dir, concepts, checksums)
    out = []
    for scored in score_parts(log.rows(chunk), tables, window, log.adjacency, log.max_pairs):
        ego = encode_chunk(ego_safety(scored)) if per_ego else None
        out.append(EncodedChunk(chunk_key(scored), scored.height, encode_chunk(scored), ego))
    return out


# -- client side -------------------------------------------------------------------------------
def warm_up(client: Client, tables: Mapping[str, ValueTable], tables_dir: str | os.PathLike) -> dict[str, Any]:
    """Make every worker load ``tables`` from ``tables_dir`` now (checked by checksum) and compile the lookup.

    Fails fast, with one :class:`InputError`, when a worker cannot read the tables or has other
    ones; afterwards the first chunk on each worker costs no more than the others. Returns
    ``{worker address: {"pid", "host", "version"}}``; a worker with another loganalytics version
    is an :class:`InputError` too (its output could differ).
    """
    names, checksums = tuple(tables), tuple(t.checksum for t in tables.values())
    directory = str(Path(tables_dir).resolve())
    workers = list(client.scheduler_info(n_workers=-1)["workers"])
    futures = {w: client.submit(_warm_task, directory, names, checksums, workers=[w], allow_other_workers=False,
                                pure=False) for w in workers}
    found = {w: f.result() for w, f in futures.items()}
    other = {w: r["version"] for w, r in found.items() if r["version"] != __version__}
    if other:
        w, v = next(iter(other.items()))
        raise InputError(None, f"worker {w} runs loganalytics {v}, this client {__version__}; "
                               "install the same version on every worker")
    return found


def iter_scored_distributed(paths: Sequence[str | os.PathLike], tables: Mapping[str, ValueTable], client: Client, *,
                            tables_dir: str | os.PathLike, format: str = "auto", chunk_frames: int | None = None,
                            window=None, progress=None, in_flight: int | None = None,
                            logs_ahead: int | None = None, per_ego: bool = False, notify=None,
                            max_pairs: int = DEFAULT_MAX_PAIRS) -> Iterator[tuple[dict[str, Any], EncodedChunk | None]]:
    """:func:`loganalytics.score.run.iter_scored` over a dask cluster: the same ``(record, chunk)`` sequence,
    with each chunk as an :class:`~loganalytics.score.writer.EncodedChunk` (``per_ego``: with its
    :func:`~loganalytics.score.ego.ego_safety` encoded too).

    Workers import the logs (``logs_ahead`` at a time, default workers + 1) and keep each
    imported frame in their memory; the client receives only each log's chunk plan, then keeps
    ``in_flight`` chunk tasks running (default 2 per worker + 1) and yields their results strictly
    in plan order. Memory on the client is bounded by the in-flight chunks' encoded parts. Paths
    are read as absolute paths and recorded as given, as a local run records them.
    """
    chunk_frames = DEFAULT_CHUNK_FRAMES if chunk_frames is None else chunk_frames
    window = pair_window(tables) if window is None else window
    workers = max(1, n_workers(client))
    in_flight = in_flight or 2 * workers + 1
    logs_ahead = logs_ahead or workers + 1
    names = tuple(tables)
    checksums = tuple(t.checksum for t in tables.values())
    directory = str(Path(tables_dir).resolve())
    given = [str(p) for p in paths]
    paths = [os.path.abspath(p) for p in paths]  # workers may not share the client's working directory

    imports: dict[int, Any] = {}

    def submit_import(i: int) -> None:
        if i < len(paths) and i not in imports:
            prepared = client.submit(_import_task, paths[i], given[i], format, chunk_frames, window, max_pairs,
                                     pure=False)
            imports[i] = (prepared, client.submit(_plan_of, prepared, pure=False))

    def tasks():
        """(log index, record, chunk future | None) in plan order; None closes a log."""
        log_ids = LogIds()
        for i in range(len(paths)):
            for j in range(i, i + logs_ahead):
                submit_import(j)
            if progress:
                progress("log", {"index": i, "n_logs": len(paths), "path": given[i]})
            prepared, plan_future = imports.pop(i)
            record, plan = plan_future.result()
            log_ids.claim(given[i], record["log_ids"])
            for warning in record_warnings(given[i], record) if notify else ():
                notify(warning)
            if progress:
                progress("plan", {"index": i, "n_chunks": len(plan), "path": given[i]})
            for chunk in plan:
                yield i, record, chunk, client.submit(_score_task, prepared, chunk, directory, names, checksums, window,
                                                      per_ego, pure=False)
            del prepared, plan_future  # the chunk tasks keep the imported frame alive while they need it
            yield i, record, None, None

    window_q: collections.deque = collections.deque()
    source = tasks()
    try:
        while True:
            while len([x for x in window_q if x[3] is not None]) < in_flight:
                item = next(source, None)
                if item is None:
                    break
                window_q.append(item)
            if not window_q:
                return
            i, record, chunk, future = window_q.popleft()
            if future is None:
                yield record, None
                continue
            parts = future.result()
            future.release()
            n_rows = sum(part.n_rows for part in parts)
            record["pair_states"] += n_rows
            if progress:
                progress("chunk", {"index": i, "chunk": chunk, "pairs": n_rows})
            for part in parts:
                yield record, part
    finally:
        for _, _, _, future in window_q:
            if future is not None:
                future.cancel()
        for prepared, plan_future in imports.values():
            prepared.cancel()
            plan_future.cancel()


def score_distributed(paths: Sequence[str | os.PathLike], tables_dir: str | os.PathLike | None = None,
                      concepts: Sequence[str] | None = None, client: Client | None = None, *,
                      out: str | os.PathLike | None = None, format: str = "auto", chunk_frames: int | None = None,
                      window=None, per_ego: str | os.PathLike | None = None, progress=None,
                      in_flight: int | None = None, notify=None):
    """Score logs on a dask cluster; the same result as :func:`loganalytics.score.score_logs` / ``write_scored``.

    Without ``out``: returns ``(scored frame, metadata)`` like ``score_logs``. With ``out``: writes
    the scored parquet (atomically, chunk by chunk, same row groups and metadata as a local
    ``write_scored``; ``per_ego`` as there) and returns the metadata. ``tables_dir`` must name
    the same tables on every worker (checked by checksum). ``client``: from :func:`connect`.
    """
    if client is None:
        raise ValueError("score_distributed needs a dask client (see loganalytics.score.distributed.connect)")
    directory, tables = select_tables(tables_dir, concepts)
    window = pair_window(tables) if window is None else window
    warm_up(client, tables, directory)
    stream = iter_scored_distributed(paths, tables, client, tables_dir=directory, format=format,
                                     chunk_frames=chunk_frames, window=window, progress=progress, in_flight=in_flight,
                                     per_ego=per_ego is not None and out is not None, notify=notify)
    if out is None:
        return collect_stream(stream, tables, window, directory)
    return write_stream(stream, out, tables, window, directory, per_ego=per_ego)


def write_scored(paths: Sequence[str | os.PathLike], out: str | os.PathLike, tables_dir=None,
                 concepts: Sequence[str] | None = None, format: str = "auto", chunk_frames: int | None = None,
                 window=None, per_ego: str | os.PathLike | None = None, progress=None, *,
                 cluster: str | Client, notify=None) -> dict[str, Any]:
    """:func:`loganalytics.score.run.write_scored` on a cluster (an address for :func:`connect`, or a client).

    What ``write_scored(..., cluster=ADDRESS)`` (``loganalytics score --cluster``) calls; returns the metadata
    written.
    """
    kwargs = dict(out=out, format=format, chunk_frames=chunk_frames, window=window, per_ego=per_ego, progress=progress,
                  notify=notify)
    if not isinstance(cluster, str):
        return score_distributed(paths, tables_dir, concepts, cluster, **kwargs)
    with connect(cluster) as client:
        return score_distributed(paths, tables_dir, concepts, client, **kwargs)
