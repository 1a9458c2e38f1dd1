"""The run loop: logs -> chunks -> scored rows, in memory or streamed into one parquet file.

:func:`iter_scored` imports, chunks and scores each log in turn; :func:`write_scored` streams
the chunks into one parquet file (one row group per chunk), so memory is bounded by one log's
agent frame plus one chunk's pairs, not by the number of pair states.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from loganalytics.atomic import atomic_path
from loganalytics.errors import InputError
from loganalytics.score.chunks import DEFAULT_CHUNK_FRAMES, chunk_rows, order_for_chunks, plan_chunks
from loganalytics.score.columns import KEY_COLUMNS, SCORED_FORMAT, SCORED_FORMAT_VERSION, suffix
from loganalytics.score.ego import ego_safety
from loganalytics.score.kernel import empty_scored, lane_adjacency, pair_window, score_chunk
from loganalytics.score.resume import PreviousScores
from loganalytics.score.writer import EncodedChunk, _ChunkWriter, _encoder_pool, encode_chunk

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import TableSet, ValueTable

Progress = Callable[[str, Mapping[str, Any]], None]


def score_frame(frame: pl.DataFrame, tables: Mapping[str, "ValueTable"], window=None,
                chunk_frames: int = DEFAULT_CHUNK_FRAMES, adjacency: Mapping[str, str] | None = None) -> pl.DataFrame:
    """Score a whole agent-state frame in memory (all its logs); see the module docstring for columns."""
    if window is None:
        window = pair_window(tables)
    ordered = order_for_chunks(frame)
    parts = [score_chunk(chunk_rows(ordered, c), tables, window, adjacency) for c in plan_chunks(ordered, chunk_frames)]
    if not parts:  # no agent rows: the schema of an empty pair frame
        return score_chunk(frame.head(0), tables, window, adjacency)
    return pl.concat(parts, how="vertical")


def select_tables(tables_dir: str | os.PathLike | None = None,
                  concepts: Sequence[str] | None = None) -> tuple[Path, "TableSet"]:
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


def content_sha256(path: str | os.PathLike) -> str:
    """``sha256:<hex>`` of a file's bytes, or of a directory's files (relative names and bytes, sorted)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for file in files:
        if file is not path:
            digest.update(str(file.relative_to(path)).encode("utf-8") + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return "sha256:" + digest.hexdigest()


def table_record(table: "ValueTable") -> dict[str, Any]:
    """What the scored file records about a table: checksum and grid."""
    return {
        "checksum": table.checksum,
        "grid": {"lo": [float(x) for x in table.lo], "hi": [float(x) for x in table.hi],
                 "shape": [int(n) for n in table.shape]},
        "horizon": table.spec.get("horizon"),
    }


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))


def import_log_file(path: Path, fmt: str):
    """:func:`loganalytics.io.import_log` of ``path``, with a missing file as an :class:`InputError`."""
    from loganalytics import io

    if not path.exists():
        raise InputError(path, "no such file")
    return io.import_log(path, format=fmt)


def log_record(path: Path, imported, format: str, log_ids: Sequence[str], sha256: str | None = None) -> dict[str, Any]:
    """What the scored file records about one input file (``pair_states`` is filled in while scoring)."""
    meta = dict(imported.meta or {})
    return {
        "source": str(Path(path).resolve()),
        "format": meta.get("format", meta.get("detected_format", format)),
        "sha256": sha256 or content_sha256(path),
        "log_ids": list(log_ids),
        "agent_rows": int(imported.frame.height),
        "pair_states": 0,
        "import": _jsonable(meta),
    }


def iter_scored(paths: Sequence[str | os.PathLike], tables: Mapping[str, "ValueTable"], *, format: str = "auto",
                chunk_frames: int = DEFAULT_CHUNK_FRAMES, window=None, progress: Progress | None = None,
                previous: "PreviousScores | None" = None) -> Iterator[tuple[dict[str, Any], pl.DataFrame | None]]:
    """Import, chunk and score each log in turn.

    Yields ``(log_record, scored_chunk)`` for every non-empty chunk and, once a log is done,
    ``(log_record, None)`` with the record complete (source, detected format, sha256, log ids,
    row and pair counts, the importer's metadata). With ``previous``, a file whose content hash
    was already scored there (same tables, tool version, concepts and window) is not imported:
    its stored chunks are yielded instead.
    """
    if window is None:
        window = pair_window(tables)
    seen: dict[str, Path] = {}

    from loganalytics import pairs as pairs_mod

    def claim(path: Path, log_ids: Sequence[str]) -> None:
        for lid in log_ids:
            if lid in seen:
                raise InputError(path, f"log_id {lid!r} is also in {seen[lid]}; score each log once")
            seen[lid] = path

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
            if stored is not None:
                record = {**stored, "source": str(path.resolve())}
                claim(path, record["log_ids"])
                if progress:
                    progress("reuse", {"index": index, "path": str(path), "pairs": record["pair_states"]})
                for chunk in previous.chunks(record["log_ids"]):
                    yield record, chunk
                yield record, None
                continue
        imported = import_log_file(path, format)
        frame = imported.frame
        log_ids = sorted(str(x) for x in frame.get_column("log_id").unique().to_list()) if frame.height else []
        claim(path, log_ids)
        record = log_record(path, imported, format, log_ids, sha)
        adjacency = lane_adjacency(imported.meta)
        ordered = order_for_chunks(frame).select(pairs_mod.INPUT_COLUMNS)
        del imported, frame  # only the sorted copy of the columns the pairs need stays in memory
        plan = plan_chunks(ordered, chunk_frames)
        if progress:
            progress("plan", {"index": index, "n_chunks": len(plan), "path": str(path)})
        for chunk in plan:
            scored = score_chunk(chunk_rows(ordered, chunk), tables, window, adjacency)
            record["pair_states"] += scored.height
            if progress:
                progress("chunk", {"index": index, "chunk": chunk, "pairs": scored.height})
            if scored.height:
                yield record, scored
        yield record, None


def scored_metadata(tables: Mapping[str, "ValueTable"], logs: list[dict[str, Any]], window,
                    tables_dir: Path | None = None) -> dict[str, Any]:
    """The JSON stored under parquet key ``b"loganalytics"`` (see docs/score.md)."""
    from loganalytics import __version__

    (dx_lo, dx_hi), (dy_lo, dy_hi) = window
    return {
        "format": SCORED_FORMAT,
        "format_version": SCORED_FORMAT_VERSION,
        "tool": "loganalytics",
        "tool_version": __version__,
        "concepts": list(tables),
        "columns": {c: suffix(c) for c in tables},
        "tables_dir": None if tables_dir is None else str(Path(tables_dir).resolve()),
        "tables": {c: table_record(t) for c, t in tables.items()},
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
    parts, logs = [], []
    for record, scored in iter_scored(paths, tables, format=format, chunk_frames=chunk_frames,
                                      window=window, progress=progress):
        if scored is None:
            logs.append(record)
        else:
            parts.append(scored)
    if parts:
        frame = pl.concat(parts, how="vertical").sort(list(KEY_COLUMNS), maintain_order=True)
    else:
        frame = empty_scored(tables, window)
    return frame, scored_metadata(tables, logs, window, directory)


def write_scored(paths: Sequence[str | os.PathLike], out: str | os.PathLike, tables_dir=None,
                 concepts: Sequence[str] | None = None, format: str = "auto",
                 chunk_frames: int = DEFAULT_CHUNK_FRAMES, window=None, per_ego: str | os.PathLike | None = None,
                 progress: Progress | None = None, resume: bool = False, notify=None) -> dict[str, Any]:
    """Score logs into one parquet file, chunk by chunk; returns the metadata written.

    The file appears atomically (temporary file + rename) and only when every log scored;
    rows are sorted by ``log_id, frame, ego_id, other_id`` whatever the order of ``paths``.
    Data pages carry CRC checksums, verified by :func:`read_scored`. With ``per_ego``, the
    :func:`ego_safety` summary is written alongside (per chunk, so it costs no extra pass).
    With ``resume``, logs whose content was already scored in an existing ``out`` with the same
    tables, tool version, concepts and window are copied from it instead of re-scored; the result
    equals a fresh run. ``notify`` gets one line when the existing file cannot be reused.
    """
    out = Path(out)
    directory, tables = select_tables(tables_dir, concepts)
    window = pair_window(tables) if window is None else window
    with contextlib.ExitStack() as stack:
        previous = None
        if resume and out.exists():
            previous = stack.enter_context(PreviousScores.open(out, tables, window, notify))
        stream = iter_scored(paths, tables, format=format, chunk_frames=chunk_frames, window=window,
                             progress=progress, previous=previous)
        return write_stream(stream, out, tables, window, directory, per_ego=per_ego)


def write_stream(stream, out: str | os.PathLike, tables, window, directory, *,
                 per_ego: str | os.PathLike | None = None) -> dict[str, Any]:
    """Write a stream of ``(log record, None)`` / ``(None, scored chunk)`` items (as yielded by
    :func:`iter_scored`, locally or from a cluster) into the scored parquet, atomically; returns
    the metadata written. Chunks must arrive in key order per log (row groups are reordered by
    key at the end)."""
    logs: list[dict[str, Any]] = []
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(_encoder_pool())
        writers = [_ChunkWriter(stack.enter_context(atomic_path(out)), pool)]
        if per_ego is not None:
            writers.append(_ChunkWriter(stack.enter_context(atomic_path(per_ego)), pool))
        try:
            for record, scored in stream:
                if scored is None:
                    logs.append(record)
                elif isinstance(scored, EncodedChunk):
                    writers[0].write_encoded(scored.key, scored.scored)
                    if per_ego is not None:
                        writers[1].write_encoded(scored.key, scored.ego_safety or encode_chunk(ego_safety(scored.frame())))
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
