"""The run loop: logs -> chunks -> scored rows, in memory or streamed into one parquet file.

:func:`iter_scored` prepares, chunks and scores each log in turn (or reuses its rows from a
previous file, :mod:`~loganalytics.score.resume`); :func:`write_scored` streams the chunks
into one parquet file (one row group per chunk, :mod:`~loganalytics.score.writer`), so memory
is bounded by one log's agent frame plus one chunk's pairs, not by the number of pair states.
The same stream, produced on a dask cluster (:mod:`~loganalytics.score.distributed`), goes
through :func:`write_stream` or :func:`collect_stream` to the same file or frame.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import polars as pl

from loganalytics import pairs as pairs_mod
from loganalytics.atomic import atomic_path, check_outputs
from loganalytics.digest import content_sha256
from loganalytics.errors import InputError, printable
from loganalytics.score.chunks import DEFAULT_CHUNK_FRAMES, DEFAULT_MAX_PAIRS, chunk_rows, order_for_chunks, plan_chunks
from loganalytics.score.columns import (
    CONTROL_UNITS,
    KEY_COLUMNS,
    MEASURE_UNITS,
    SCORED_FORMAT,
    SCORED_FORMAT_VERSION,
    suffix,
)
from loganalytics.score.ego import ego_safety
from loganalytics.score.kernel import (
    as_table_set,
    concept_methods,
    empty_scored,
    key_order,
    pair_window,
    score_block,
    score_chunk,
)
from loganalytics.score.prepare import LogIds, prepare_log
from loganalytics.score.resume import PreviousScores
from loganalytics.score.writer import ChunkWriter, EncodedChunk, encode_chunk, encoder_pool

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import TableSet, ValueTable

#: ``progress(event, info)``: events "log" (index, n_logs, path), "plan" (index, n_chunks, path),
#: "reuse" (index, path, pairs) and "chunk" (index, chunk, pairs).
Progress = Callable[[str, Mapping[str, Any]], None]


def score_parts(rows: pl.DataFrame, tables: Mapping[str, ValueTable], window,
                adjacency: Mapping[str, str] | None = None,
                max_pairs: int = DEFAULT_MAX_PAIRS) -> Iterator[pl.DataFrame]:
    """The scored rows of a chunk's agent rows (whole frames), in key order, in parts of at most
    ``max_pairs`` pair states: :func:`~loganalytics.score.kernel.score_chunk` cut between egos
    (an ego's contenders stay in one part), so a frame of thousands of vehicles at one spot is
    scored in bounded memory. Empty parts are not yielded; concatenated, the parts are ``score_chunk``'s rows.
    """
    tables = as_table_set(tables)
    rows = key_order(rows)  # the order the blocks' row indices refer to (a chunk of a prepared log already is)
    for block in pairs_mod.pair_blocks(rows, window=window, adjacency=adjacency, chunk_pairs=max_pairs):
        yield score_block(block, tables, rows)


def dense_frames_warning(path: str | os.PathLike, dense: Mapping[str, Any]) -> str | None:
    """The ``warning:`` line for a log whose record names dense frames
    (:func:`~loganalytics.score.chunks.dense_frames`), or None when it has none."""
    if not dense or not dense.get("count"):
        return None
    top = dense["examples"][0]
    return (f"warning: {printable(path)}: {dense['count']:,} frame(s) may hold more than {dense['max_pairs']:,} pair "
            f"states each (the densest, log {printable(top['log_id'])!r} frame {top['frame']}: up to "
            f"{top['pair_bound']:,}); their egos are scored in parts of at most {dense['max_pairs']:,}, so memory "
            "stays bounded (recorded as dense_frames)")


def record_warnings(path: str | os.PathLike, record: Mapping[str, Any]) -> list[str]:
    """The ``warning:`` lines of one scored input: its importer's (implausible motion, duplicates,
    leaders it could not import...; recorded as ``import_warnings``) and dense frames."""
    lines = [f"warning: {printable(line)}" for line in record.get("import_warnings", ())]
    dense = dense_frames_warning(path, record.get("dense_frames"))
    return lines + ([dense] if dense else [])


def score_frame(frame: pl.DataFrame, tables: Mapping[str, ValueTable], window=None,
                chunk_frames: int = DEFAULT_CHUNK_FRAMES, adjacency: Mapping[str, str] | None = None) -> pl.DataFrame:
    """Score a whole agent-state frame in memory (all its logs); see the module docstring for columns."""
    if window is None:
        window = pair_window(tables)
    ordered = order_for_chunks(frame)
    parts = [part for c in plan_chunks(ordered, chunk_frames, window=window)
             for part in score_parts(chunk_rows(ordered, c), tables, window, adjacency)]
    if not parts:  # no agent rows or no pairs: the schema of an empty pair frame
        return score_chunk(frame.head(0), tables, window, adjacency)
    return pl.concat(parts, how="vertical")


def select_tables(tables_dir: str | os.PathLike | None = None,
                  concepts: Sequence[str] | None = None) -> tuple[Path, TableSet]:
    """Load the tables of ``tables_dir`` (default :func:`tables.default_dir`), keep ``concepts``.

    Concepts are ordered as listed, or as in the paper (WC-HJ, HOCBF-HJ, Brake, Constant, then
    others by name) when all are taken.
    """
    from loganalytics import tables as tables_mod

    directory = Path(tables_dir) if tables_dir is not None else tables_mod.default_dir()
    found = tables_mod.load_dir(directory)
    if concepts is None or len(concepts) == 0:
        known = [c for c in tables_mod.KNOWN_CONCEPTS if c in found]
        return directory, tables_mod.TableSet({c: found[c] for c in known + sorted(set(found) - set(known))})
    missing = [c for c in concepts if c not in found]
    if missing:
        raise InputError(directory, f"no table for concept(s) {', '.join(missing)}; "
                                    f"this directory has {', '.join(sorted(found))}")
    return directory, tables_mod.TableSet({c: found[c] for c in dict.fromkeys(concepts)})


def table_record(table: ValueTable, method: str = "table") -> dict[str, Any]:
    """What the scored file records about a table: checksum, grid, and how its concept was scored
    (``method``: ``"closed-form"``, exact at every pair state, or ``"table"``, interpolated in the grid)."""
    return {
        "method": method,
        "checksum": table.checksum,
        "grid": {"lo": [float(x) for x in table.lo], "hi": [float(x) for x in table.hi],
                 "shape": [int(n) for n in table.shape]},
        "horizon": table.spec.get("horizon"),
    }


def iter_scored(paths: Sequence[str | os.PathLike], tables: Mapping[str, ValueTable], *, format: str = "auto",
                chunk_frames: int = DEFAULT_CHUNK_FRAMES, window=None, progress: Progress | None = None,
                previous: PreviousScores | None = None, notify: Callable[[str], None] | None = None,
                max_pairs: int = DEFAULT_MAX_PAIRS) -> Iterator[tuple[dict[str, Any], pl.DataFrame | None]]:
    """Import, chunk and score each log in turn.

    Yields ``(log_record, scored_part)`` for every non-empty part of a chunk (:func:`score_parts`:
    at most ``max_pairs`` pair states) and, once a log is done, ``(log_record, None)`` with the
    record complete (source, detected format, sha256, log ids, row and pair counts, dense frames,
    the importer's metadata). With ``previous``, a file whose content hash was already scored
    there (same tables, tool version, concepts and window) is not imported: its stored chunks are
    yielded instead. ``notify`` gets the ``warning:`` line of a log with dense frames.
    """
    if window is None:
        window = pair_window(tables)
    log_ids = LogIds()
    for index, raw in enumerate(paths):
        path = Path(raw)
        if progress:
            progress("log", {"index": index, "n_logs": len(paths), "path": str(path)})
        sha = None
        if previous is not None:
            if not path.exists():
                raise InputError(path, "no such file")
            sha = content_sha256(path)
            stored = previous.record(sha)
            if stored is not None:  # named as given now, as a fresh run would
                record = {**stored, "source": str(path), "import": {**stored.get("import", {}), "source": str(path)}}
                log_ids.claim(path, record["log_ids"])
                if progress:
                    progress("reuse", {"index": index, "path": str(path), "pairs": record["pair_states"]})
                for chunk in previous.chunks(record["log_ids"]):
                    yield record, chunk
                yield record, None
                continue
        log = prepare_log(path, format, chunk_frames, sha, window=window, max_pairs=max_pairs)
        record = log.record
        log_ids.claim(path, record["log_ids"])
        for warning in record_warnings(path, record) if notify else ():
            notify(warning)
        if progress:
            progress("plan", {"index": index, "n_chunks": len(log.plan), "path": str(path)})
        for chunk in log.plan:
            n_pairs = 0
            for scored in score_parts(log.rows(chunk), tables, window, log.adjacency, log.max_pairs):
                n_pairs += scored.height
                record["pair_states"] += scored.height
                yield record, scored
            if progress:
                progress("chunk", {"index": index, "chunk": chunk, "pairs": n_pairs})
        yield record, None


def scored_metadata(tables: Mapping[str, ValueTable], logs: list[dict[str, Any]], window,
                    tables_dir: Path | None = None) -> dict[str, Any]:
    """The JSON stored under parquet key ``b"loganalytics"`` (see docs/score.md)."""
    from loganalytics import __version__

    (dx_lo, dx_hi), (dy_lo, dy_hi) = window
    methods = concept_methods(tables)
    return {
        "format": SCORED_FORMAT,
        "format_version": SCORED_FORMAT_VERSION,
        "tool": "loganalytics",
        "tool_version": __version__,
        "concepts": list(tables),
        "columns": {c: suffix(c) for c in tables},
        "tables_dir": None if tables_dir is None else str(tables_dir),  # as given, like the logs' sources
        "tables": {c: table_record(t, methods[c]) for c, t in tables.items()},
        "units": {**MEASURE_UNITS, **CONTROL_UNITS},  # of the per-pair columns beside the concepts
        "window": {"dx": [dx_lo, dx_hi], "dy": [dy_lo, dy_hi]},
        "logs": logs,
        "pair_states": int(sum(r["pair_states"] for r in logs)),
        "seed": None,  # scoring draws no random numbers
    }


def score_logs(paths: Sequence[str | os.PathLike], tables_dir: str | os.PathLike | None = None,
               concepts: Sequence[str] | None = None, format: str = "auto",
               chunk_frames: int = DEFAULT_CHUNK_FRAMES, window=None,
               progress: Progress | None = None) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Score logs in memory: ``(scored frame sorted by key, metadata)``. See :func:`write_scored` for files."""
    directory, tables = select_tables(tables_dir, concepts)
    window = pair_window(tables) if window is None else window
    stream = iter_scored(paths, tables, format=format, chunk_frames=chunk_frames, window=window, progress=progress)
    return collect_stream(stream, tables, window, directory)


def collect_stream(stream: Iterable[tuple[dict[str, Any], pl.DataFrame | EncodedChunk | None]], tables, window,
                   directory) -> tuple[pl.DataFrame, dict[str, Any]]:
    """The scored frame (sorted by key) and metadata of a stream like :func:`iter_scored`'s."""
    parts, logs = [], []
    for record, scored in stream:
        if scored is None:
            logs.append(record)
        else:
            parts.append(scored.frame() if isinstance(scored, EncodedChunk) else scored)
    if parts:
        frame = pl.concat(parts, how="vertical").sort(list(KEY_COLUMNS), maintain_order=True)
    else:
        frame = empty_scored(tables, window)
    return frame, scored_metadata(tables, logs, window, directory)


def write_scored(paths: Sequence[str | os.PathLike], out: str | os.PathLike, tables_dir=None,
                 concepts: Sequence[str] | None = None, format: str = "auto",
                 chunk_frames: int = DEFAULT_CHUNK_FRAMES, window=None, per_ego: str | os.PathLike | None = None,
                 progress: Progress | None = None, resume: bool = False, notify=None,
                 cluster=None) -> dict[str, Any]:
    """Score logs into one parquet file, chunk by chunk; returns the metadata written.

    The file appears atomically (temporary file + rename) and only when every log scored;
    rows are sorted by ``log_id, frame, ego_id, other_id`` whatever the order of ``paths``.
    Data pages carry CRC checksums, verified by :func:`read_scored`. With ``per_ego``, the
    :func:`ego_safety` summary is written alongside (per chunk, so it costs no extra pass).
    With ``resume``, logs whose content was already scored in an existing ``out`` with the same
    tables, tool version, concepts and window are copied from it instead of re-scored; the result
    equals a fresh run. ``notify`` gets one line when the existing file cannot be reused.
    ``cluster``: score on a dask cluster instead (an address for
    :func:`loganalytics.score.distributed.connect`, or a client); the same file results.
    """
    out = Path(out)
    check_outputs([out, per_ego], [*paths, tables_dir], suffix=".parquet")
    if cluster is not None:
        if resume:
            raise InputError(None, "--resume is not available with --cluster yet; score locally to resume")
        from loganalytics.score import distributed

        return distributed.write_scored(paths, out, tables_dir, concepts, format=format, chunk_frames=chunk_frames,
                                        window=window, per_ego=per_ego, progress=progress, cluster=cluster,
                                        notify=notify)
    directory, tables = select_tables(tables_dir, concepts)
    window = pair_window(tables) if window is None else window
    previous = PreviousScores.open(out, tables, window, notify) if resume and out.exists() else None
    stream = iter_scored(paths, tables, format=format, chunk_frames=chunk_frames, window=window,
                         progress=progress, previous=previous, notify=notify)
    return write_stream(stream, out, tables, window, directory, per_ego=per_ego)


def write_stream(stream, out: str | os.PathLike, tables, window, directory, *,
                 per_ego: str | os.PathLike | None = None) -> dict[str, Any]:
    """Write a stream of ``(log record, scored chunk)`` and, once per log, ``(log record, None)``
    items (as yielded by :func:`iter_scored`, locally or from a cluster, where chunks may come
    encoded) into the scored parquet, atomically; returns the metadata written. Chunks must
    arrive in key order per log (row groups are reordered by key at the end)."""
    logs: list[dict[str, Any]] = []
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(encoder_pool())
        writers = [ChunkWriter(stack.enter_context(atomic_path(out)), pool)]
        if per_ego is not None:
            writers.append(ChunkWriter(stack.enter_context(atomic_path(per_ego)), pool))
        try:
            for record, scored in stream:
                if scored is None:
                    logs.append(record)
                elif isinstance(scored, EncodedChunk):
                    writers[0].write_encoded(scored.key, scored.scored)
                    if per_ego is not None:
                        ego = scored.ego_safety or encode_chunk(ego_safety(scored.frame()))
                        writers[1].write_encoded(scored.key, ego)
                else:
                    writers[0].write(scored)
                    if per_ego is not None:
                        writers[1].write(ego_safety(scored))
            meta = scored_metadata(tables, logs, window, directory)
            empty = empty_scored(tables, window)
            writers[0].finish(meta, empty)
            if per_ego is not None:
                writers[1].finish({**meta, "kind": "ego_safety"}, ego_safety(empty))
        except BaseException:
            for w in writers:
                w.abort()
            raise
    return meta
