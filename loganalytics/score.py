"""Batch scoring of driving logs against value tables (DESIGN.md §8).

The scored frame is *wide*: one row per ordered pair ``(ego, contender)`` per frame, the pair
frame's columns (:func:`loganalytics.pairs.extract_pairs`) and, for every concept ``c``
(column suffix ``c`` with ``-`` spelled ``_``, e.g. ``wc_hj``):

- ``value_<c>``  float32, the table's ``V(s)`` (dimensionless level of the collision ellipse);
  null where the state lies outside that table's grid (never clipped or extrapolated);
- ``unsafe_<c>`` bool, ``value_<c> < 0``; null where outside;
- ``inside_<c>`` bool, whether the state lay inside the table's closed grid box (NaN states are not).

Rows are sorted by ``log_id, frame, ego_id, other_id``. Pairs live within one frame, so a log
is scored in independent chunks of consecutive frames (no overlap): :func:`plan_chunks` cuts an
agent frame into :class:`Chunk` windows and :func:`score_chunk` is a pure function
``(agent rows of one chunk, tables, window) -> scored rows`` that any worker can run.
:func:`write_scored` streams chunks into one parquet file (one row group per chunk), so memory
is bounded by one log's agent frame plus one chunk's pairs, not by the number of pair states.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from loganalytics.atomic import atomic_path
from loganalytics.errors import InputError, check_format_version

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import TableSet, ValueTable

SCORED_FORMAT = "loganalytics.scored"
SCORED_FORMAT_VERSION = 1
METADATA_KEY = b"loganalytics"

STATE_COLUMNS = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")
KEY_COLUMNS = ("log_id", "frame", "ego_id", "other_id")
DEFAULT_CHUNK_FRAMES = 600
# Upper bound on candidate ordered pairs sum_f n_f (n_f - 1) per chunk before the pair window
# is applied; a chunk also ends after ``chunk_frames`` frames. One frame is never split.
DEFAULT_MAX_CANDIDATES = 4_000_000

Progress = Callable[[str, Mapping[str, Any]], None]


# -- column names -----------------------------------------------------------------------------
def suffix(concept: str) -> str:
    """Column suffix of a concept: ``"wc-hj" -> "wc_hj"``."""
    return concept.replace("-", "_")


def value_column(concept: str) -> str:
    return f"value_{suffix(concept)}"


def unsafe_column(concept: str) -> str:
    return f"unsafe_{suffix(concept)}"


def inside_column(concept: str) -> str:
    return f"inside_{suffix(concept)}"


def scored_suffixes(columns: Iterable[str]) -> list[str]:
    """Concept suffixes present in a scored frame's columns, in column order."""
    return [c[len("value_"):] for c in columns if c.startswith("value_")]


# -- the pure scoring kernel -------------------------------------------------------------------
def pair_window(tables: Mapping[str, "ValueTable"]) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((dx_lo, dx_hi), (dy_lo, dy_hi))`` in m: the union of the tables' dx-dy extents."""
    if not tables:
        raise ValueError("pair_window needs at least one table")
    lo = np.min([t.lo[:2] for t in tables.values()], axis=0)
    hi = np.max([t.hi[:2] for t in tables.values()], axis=0)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def joint_states(pairs: pl.DataFrame) -> np.ndarray:
    """(N, 6) C-contiguous float64 joint states ``(dx, dy, theta_a, v_a, theta_b, v_b)``; nulls -> NaN."""
    return np.ascontiguousarray(_state_rows(pairs).T)


def _state_rows(pairs: pl.DataFrame) -> np.ndarray:
    """(6, N) float64: the joint-state columns as rows (the layout of :meth:`TableSet.lookup`)."""
    out = np.empty((len(STATE_COLUMNS), pairs.height), dtype=np.float64)
    for i, name in enumerate(STATE_COLUMNS):
        out[i] = pairs.get_column(name).cast(pl.Float64).to_numpy()  # float nulls -> NaN, which no grid contains
    return out


def as_table_set(tables: Mapping[str, "ValueTable"]) -> "TableSet":
    """``tables`` as a :class:`loganalytics.tables.TableSet` (itself when it is one)."""
    from loganalytics.tables import TableSet

    return tables if isinstance(tables, TableSet) else TableSet(tables)


def score_pairs(pairs: pl.DataFrame, tables: Mapping[str, "ValueTable"]) -> pl.DataFrame:
    """Add ``value_/unsafe_/inside_<c>`` for every table to a pair frame (one fused lookup for all tables).

    The row order is kept. ``value`` is float32 and null where the state is outside the grid;
    ``unsafe`` is ``value < 0`` and null there too; ``inside`` is never null.
    """
    return _with_scores(pairs, as_table_set(tables), _state_rows(pairs))


def _with_scores(pairs: pl.DataFrame, tables: "TableSet", states: np.ndarray) -> pl.DataFrame:
    """``pairs`` plus the score columns of ``states`` (6, N), the pairs' joint states.

    ``value`` and ``unsafe`` are built as Arrow arrays over the lookup's own buffers with the
    inside flags as their validity bitmap: nulls outside the grid without another pass.
    """
    import pyarrow as pa

    def masked(kind, n: int, data: np.ndarray, valid) -> pl.Series:
        return pl.from_arrow(pa.Array.from_buffers(kind, n, [valid, pa.py_buffer(data)]))

    values, inside = tables.lookup(states)
    new: list[pl.Series] = []
    for k, concept in enumerate(tables):
        ins = inside[k] & ~np.isnan(values[k])
        valid = pa.py_buffer(np.packbits(ins, bitorder="little"))  # Arrow validity bits: 1 = not null
        unsafe_bits = np.packbits(values[k] < 0, bitorder="little")
        new += [
            masked(pa.float32(), len(ins), values[k], valid).alias(value_column(concept)),
            masked(pa.bool_(), len(ins), unsafe_bits, valid).alias(unsafe_column(concept)),
            pl.Series(inside_column(concept), ins, dtype=pl.Boolean),
        ]
    return pairs.with_columns(new)


def lane_adjacency(import_meta: Mapping[str, Any] | None) -> dict[str, str] | None:
    """``{log_id: site}`` for the logs whose site the importer knew (its lane adjacency), else None.

    Passed to :func:`loganalytics.pairs.extract_pairs` so that ``lane_relation`` follows the
    site's lane layout (e.g. I-80's on-ramp) instead of "ids differ by one".
    """
    from loganalytics.io.sites import SITES, canonical_site

    def known(site) -> bool:  # other importers (traffic-weaving) name sites without an NGSIM lane layout
        try:
            return canonical_site(site) in SITES
        except ValueError:
            return False

    logs = (import_meta or {}).get("logs") or {}
    sites = {str(lid): info["site"] for lid, info in logs.items()
             if isinstance(info, Mapping) and info.get("site") and known(info["site"])}
    return sites or None


def score_chunk(frame_chunk: pl.DataFrame, tables: Mapping[str, "ValueTable"], window=None,
                adjacency: Mapping[str, str] | None = None) -> pl.DataFrame:
    """Score the agent rows of whole frames: pairs within ``window`` (default: the tables'), sorted by key.

    ``adjacency`` (:func:`lane_adjacency` of the import metadata) decides ``lane_relation``.
    Pure: the result depends only on the arguments, so chunks can run on any worker and in any
    order; concatenating the chunks of a log in frame order gives the log's scored frame.
    """
    from loganalytics import pairs as pairs_mod

    tables = as_table_set(tables)
    if window is None:
        window = pair_window(tables)
    parts = [_with_scores(block.frame(), tables, block.states)
             for block in pairs_mod.pair_blocks(frame_chunk, window=window, adjacency=adjacency)]
    if not parts:
        return score_pairs(pairs_mod.empty_pairs(), tables)
    return parts[0] if len(parts) == 1 else pl.concat(parts, how="vertical")


def is_key_sorted(frame: pl.DataFrame) -> bool:
    """Whether rows are strictly increasing in ``(log_id, frame, ego_id, other_id)`` (one vectorized pass)."""
    if frame.height < 2:
        return True
    d = [pl.col(c).diff() for c in ("frame", "ego_id", "other_id")]
    same_log = pl.col("log_id") == pl.col("log_id").shift(1)
    later_log = pl.col("log_id") > pl.col("log_id").shift(1)
    step = later_log | (same_log & ((d[0] > 0) | ((d[0] == 0) & ((d[1] > 0) | ((d[1] == 0) & (d[2] > 0))))))
    return bool(frame.select(step.slice(1).all()).item())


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


# -- chunk planning ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Chunk:
    """A window of whole frames of one log: rows ``[offset, offset + length)`` of the ordered frame."""

    log_id: str
    first_frame: int
    last_frame: int
    offset: int
    length: int
    candidates: int  # sum over its frames of n_f (n_f - 1): ordered pairs before the window


def order_for_chunks(frame: pl.DataFrame) -> pl.DataFrame:
    """The agent frame sorted by ``log_id, frame, agent_id``: the order :func:`plan_chunks` slices."""
    return frame.sort(["log_id", "frame", "agent_id"])


def plan_chunks(ordered: pl.DataFrame, chunk_frames: int = DEFAULT_CHUNK_FRAMES,
                max_candidates: int = DEFAULT_MAX_CANDIDATES) -> list[Chunk]:
    """Cut a frame sorted by :func:`order_for_chunks` into windows of whole frames.

    A chunk holds at most ``chunk_frames`` frames of one log and, beyond its first frame, fewer
    than ``max_candidates`` candidate ordered pairs, so a frame with thousands of vehicles gets
    a chunk of its own instead of blowing up memory. The plan depends only on the data.
    """
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
    if ordered.height == 0:
        return []
    per_frame = (
        ordered.lazy()
        .group_by(["log_id", "frame"], maintain_order=True)
        .agg(pl.len().alias("n"))
        .with_columns(
            pl.col("n").cum_sum().over("log_id").alias("end"),
            (pl.col("n") * (pl.col("n") - 1)).alias("cand"),
            pl.int_range(pl.len()).over("log_id").alias("rank"),
        )
        .with_columns(
            (pl.col("rank") // chunk_frames).alias("by_frames"),
            (pl.col("cand").cum_sum().over("log_id") // max(1, max_candidates)).alias("by_pairs"),
        )
        .with_columns(
            (
                (pl.col("log_id") != pl.col("log_id").shift(1))
                | (pl.col("by_frames") != pl.col("by_frames").shift(1))
                | (pl.col("by_pairs") != pl.col("by_pairs").shift(1))
            ).fill_null(True).cum_sum().alias("chunk")
        )
        .collect()
    )
    groups = (
        per_frame.group_by("chunk", maintain_order=True)
        .agg(
            pl.col("log_id").first(),
            pl.col("frame").first().alias("first_frame"),
            pl.col("frame").last().alias("last_frame"),
            pl.col("n").sum().alias("length"),
            pl.col("cand").sum().alias("candidates"),
        )
        .with_columns((pl.col("length").cum_sum() - pl.col("length")).alias("offset"))
    )
    return [
        Chunk(str(r["log_id"]), int(r["first_frame"]), int(r["last_frame"]), int(r["offset"]),
              int(r["length"]), int(r["candidates"]))
        for r in groups.iter_rows(named=True)
    ]


def chunk_rows(ordered: pl.DataFrame, chunk: Chunk) -> pl.DataFrame:
    """The agent rows of ``chunk`` (a zero-copy slice of the ordered frame)."""
    return ordered.slice(chunk.offset, chunk.length)


# -- per-ego safety ----------------------------------------------------------------------------
def ego_safety(scored: pl.DataFrame | pl.LazyFrame) -> pl.DataFrame | pl.LazyFrame:
    """Per ``(log_id, frame, ego_id)``: the minimum over contenders, per concept.

    Columns: ``log_id, frame, t, ego_id, n_contenders`` and per concept suffix ``c``:
    ``min_value_<c>`` (null when no contender was inside the grid), ``worst_other_<c>`` (the
    contender attaining it, lowest id on ties), ``unsafe_<c>`` (``min_value_<c> < 0``),
    ``n_unsafe_<c>`` and ``n_inside_<c>``. Returns the same kind (eager or lazy) it was given.
    """
    lazy = scored.lazy()
    names = lazy.collect_schema().names()
    aggs: list[pl.Expr] = [pl.col("t").first(), pl.len().cast(pl.UInt32).alias("n_contenders")]
    post: list[pl.Expr] = []
    suffixes = scored_suffixes(names)
    for s in suffixes:
        v = pl.col(f"value_{s}")
        aggs += [
            v.min().alias(f"min_value_{s}"),
            pl.col("other_id").sort_by(v, nulls_last=True, maintain_order=True).first().alias(f"worst_other_{s}"),
            pl.col(f"unsafe_{s}").sum().cast(pl.UInt32).alias(f"n_unsafe_{s}"),
            pl.col(f"inside_{s}").sum().cast(pl.UInt32).alias(f"n_inside_{s}"),
        ]
        post += [
            pl.when(pl.col(f"min_value_{s}").is_not_null()).then(pl.col(f"worst_other_{s}")).alias(f"worst_other_{s}"),
            (pl.col(f"min_value_{s}") < 0).alias(f"unsafe_{s}"),
        ]
    out = (
        lazy.sort(list(KEY_COLUMNS))
        .group_by(["log_id", "frame", "ego_id"], maintain_order=True)
        .agg(aggs)
        .with_columns(post)
        .select(["log_id", "frame", "t", "ego_id", "n_contenders",
                 *[f"{k}_{s}" for s in suffixes for k in ("min_value", "worst_other", "unsafe", "n_unsafe", "n_inside")]])
    )
    return out.collect() if isinstance(scored, pl.DataFrame) else out


# -- logs -> scored parquet --------------------------------------------------------------------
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


def empty_scored(tables, window) -> pl.DataFrame:
    """A zero-row scored frame with the full schema (from an empty agent frame)."""
    empty = pl.DataFrame(schema={"log_id": pl.String, "agent_id": pl.Int64, "frame": pl.Int64, "t": pl.Float64,
                                 "x": pl.Float64, "y": pl.Float64, "heading": pl.Float64, "speed": pl.Float64,
                                 "accel": pl.Float64, "steer": pl.Float64, "lane": pl.Int64,
                                 "length": pl.Float64, "width": pl.Float64})
    return score_chunk(empty, tables, window)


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


@dataclasses.dataclass(frozen=True)
class EncodedChunk:
    """A scored chunk already encoded as a one-row-group parquet file (:func:`encode_chunk`), as
    dask workers return it: ``key`` is ``(log_id, first frame)``, ``ego_safety`` the encoded
    :func:`ego_safety` of the chunk when it was asked for."""

    key: tuple[str, int]
    n_rows: int
    scored: bytes
    ego_safety: bytes | None = None

    def frame(self) -> pl.DataFrame:
        import pyarrow.parquet as pq

        return pl.from_arrow(pq.read_table(io.BytesIO(self.scored)).replace_schema_metadata(None))


def chunk_key(chunk: pl.DataFrame) -> tuple[str, int]:
    """``(log_id, first frame)`` of a non-empty scored chunk: the order of row groups in a scored file."""
    return str(chunk["log_id"][0]), int(chunk["frame"][0])


def encode_chunk(chunk: pl.DataFrame) -> bytes:
    """A scored (or ego-safety) chunk as a standalone parquet file of one row group, with the
    scored files' writer options; :class:`_ChunkWriter` concatenates such parts."""
    from loganalytics.parquet_concat import encode

    table = chunk.to_arrow()
    return encode(table, **parquet_options(table.schema))


@contextlib.contextmanager
def _encoder_pool():
    """Threads that encode chunks (pyarrow releases the GIL): one per core, at most 4."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                            thread_name_prefix="loganalytics-encode") as pool:
        yield pool


def save_scored(scored: pl.DataFrame, meta: Mapping[str, Any], out: str | os.PathLike,
                chunk_rows: int = 1 << 20) -> Path:
    """Write an in-memory scored frame (sorted by key) and its metadata atomically, as :func:`write_scored` does."""
    out = Path(out)
    with _encoder_pool() as pool, atomic_path(out) as tmp:
        writer = _ChunkWriter(tmp, pool)
        try:
            for start in range(0, scored.height, chunk_rows):
                writer.write(scored.slice(start, chunk_rows))
            writer.finish(meta, scored.head(0))
        except BaseException:
            writer.abort()
            raise
    return out


class PreviousScores:
    """An existing scored file that ``--resume`` may copy logs from (row groups hold one log each)."""

    def __init__(self, path: Path, meta: Mapping[str, Any]):
        import pyarrow.parquet as pq

        self.path, self.meta = path, meta
        self._file = pq.ParquetFile(path, page_checksum_verification=True)
        self._by_sha = {}
        for record in meta.get("logs", []):
            self._by_sha.setdefault(record.get("sha256"), record)
        self._groups: dict[str, list[int]] = {}
        for i in range(self._file.metadata.num_row_groups):
            ids = self._file.read_row_group(i, columns=["log_id"]).column("log_id").unique().to_pylist()
            if len(ids) != 1:
                raise InputError(path, "cannot resume: a row group spans several logs (not written by score)")
            self._groups.setdefault(str(ids[0]), []).append(i)

    @classmethod
    @contextlib.contextmanager
    def open(cls, path: Path, tables: Mapping[str, "ValueTable"], window, notify=None):
        """The file as a source of reusable logs, or ``None`` (with a notice) when it was made differently."""
        from loganalytics import __version__

        try:
            meta = read_scored_metadata(path)
        except InputError as exc:
            if notify:
                notify(f"note: --resume cannot reuse {path.name} ({exc.message}); scoring every log")
            yield None
            return
        (dx_lo, dx_hi), (dy_lo, dy_hi) = window
        reasons = []
        if meta.get("tool_version") != __version__:
            reasons.append(f"tool version {meta.get('tool_version')} != {__version__}")
        if meta.get("concepts") != list(tables):
            reasons.append(f"concepts {meta.get('concepts')} != {list(tables)}")
        elif any(meta["tables"].get(c, {}).get("checksum") != t.checksum for c, t in tables.items()):
            reasons.append("other value tables (checksums differ)")
        if meta.get("window") != {"dx": [dx_lo, dx_hi], "dy": [dy_lo, dy_hi]}:
            reasons.append("another pair window")
        if reasons:
            if notify:
                notify(f"note: --resume cannot reuse {path.name}: {'; '.join(reasons)}; scoring every log")
            yield None
            return
        previous = cls(path, meta)
        try:
            yield previous
        finally:
            previous._file.close()

    def record(self, sha256: str) -> dict[str, Any] | None:
        """The stored record of a file with this content hash, if it was scored here."""
        record = self._by_sha.get(sha256)
        return None if record is None else dict(record)

    def chunks(self, log_ids: Sequence[str]) -> Iterator[pl.DataFrame]:
        """The stored rows of these logs, one row group at a time."""
        import pyarrow as pa

        for lid in log_ids:
            for i in self._groups.get(lid, []):
                try:
                    group = self._file.read_row_group(i)
                except (pa.ArrowException, OSError) as exc:
                    raise InputError(self.path, f"cannot resume from a corrupt file ({' '.join(str(exc).split())[:120]})") from None
                yield pl.from_arrow(group.replace_schema_metadata(None))


def parquet_options(schema) -> dict[str, Any]:
    """Writer options of scored files: zstd, page CRCs, dictionaries only for the string columns,
    statistics only for the key and value columns.

    Dictionary-encoding float columns is wasted work (every value differs): leaving it out
    writes about 30% faster and slightly smaller. Statistics serve row-group skipping (by log,
    frame, agent, or ``value_<c> < 0`` for the unsafe moments); computing them for the state and
    lane columns too cost about 10% of the encoding time.
    """
    import pyarrow as pa

    strings = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)
               or pa.types.is_string_view(f.type) or pa.types.is_dictionary(f.type)]
    stats = [f.name for f in schema if f.name in KEY_COLUMNS or f.name == "t" or f.name.startswith(("value_", "min_value_"))]
    return {"compression": "zstd", "write_page_checksum": True, "use_dictionary": strings,
            "write_statistics": stats or False}


class _ChunkWriter:
    """One parquet file of sorted chunks, one row group each, written as concatenated parts.

    Each chunk is encoded on its own (:func:`encode_chunk`, on a thread of ``pool``, or on a
    dask worker) and the parts are appended in arrival order, so encoding overlaps scoring and
    runs on every core. Parts that did not arrive in key order are moved into key order by
    :meth:`finish` (byte copies, no re-encoding), so the file does not depend on the order of
    the inputs or of the workers.
    """

    MAX_PENDING = 4  # chunks encoding at once (memory: their rows and parts)

    def __init__(self, path: Path, pool=None):
        from loganalytics.parquet_concat import Concatenator

        self.path, self._pool = Path(path), pool
        self._fh = open(self.path, "wb")
        self._cat = Concatenator(self._fh)
        self._pending: list[tuple[tuple[str, int], Any]] = []  # (key, future or bytes), arrival order
        self._keys: list[tuple[str, int]] = []

    def write(self, chunk: pl.DataFrame) -> None:
        if chunk.height == 0:
            return
        job = self._pool.submit(encode_chunk, chunk) if self._pool is not None else encode_chunk(chunk)
        self._pending.append((chunk_key(chunk), job))
        self._drain(self.MAX_PENDING)

    def write_encoded(self, key: tuple[str, int], part: bytes) -> None:
        self._pending.append((key, part))
        self._drain(self.MAX_PENDING)

    def _drain(self, keep: int) -> None:
        """Append finished parts in order; wait while more than ``keep`` are pending."""
        while self._pending:
            key, job = self._pending[0]
            if not isinstance(job, bytes):
                if len(self._pending) <= keep and not job.done():
                    return
                job = job.result()
            self._cat.append(job)
            self._keys.append(key)
            self._pending.pop(0)

    def finish(self, meta: Mapping[str, Any], empty: pl.DataFrame) -> None:
        self._drain(0)
        if not self._keys:
            self._cat.append(encode_chunk(empty))
        raw = {METADATA_KEY: json.dumps(meta, sort_keys=True).encode("utf-8")}
        if self._keys == sorted(self._keys):
            self._cat.finish(raw)
            self._fh.close()
            return
        self._fh.close()
        self._rewrite_in_key_order(raw)

    def _rewrite_in_key_order(self, raw: Mapping[bytes, bytes]) -> None:
        from loganalytics.parquet_concat import Concatenator

        layout = self._cat.layout
        order = sorted(range(len(self._keys)), key=self._keys.__getitem__)
        with atomic_path(self.path) as tmp, open(self.path, "rb") as source, open(tmp, "wb") as fh:
            cat = Concatenator(fh)
            cat.copy_parts(source, [layout[i] for i in order])
            cat.finish(raw)

    def abort(self) -> None:
        for _, job in self._pending:
            if not isinstance(job, bytes):
                job.cancel()
        self._pending.clear()
        with contextlib.suppress(Exception):
            self._fh.close()


# -- reading scored files ----------------------------------------------------------------------
def read_scored_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a scored parquet file; :class:`InputError` if it is not one we can read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a directory, expected a scored .parquet file")
    try:
        file_meta = pq.read_metadata(path)
        schema = file_meta.schema.to_arrow_schema()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(path, f"not a readable parquet file ({' '.join(str(exc).split())[:160]})") from None
    raw = (file_meta.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise InputError(path, "not a scored file: no 'loganalytics' metadata (make one with `loganalytics score`)")
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise InputError(path, "scored file metadata is not valid JSON (corrupt file?)") from None
    if not isinstance(meta, dict) or meta.get("format") != SCORED_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise InputError(path, f"not a scored file: format is {got!r}, expected {SCORED_FORMAT!r}")
    check_format_version(path, meta.get("format_version"), SCORED_FORMAT_VERSION, "scored-file",
                         "upgrade loganalytics or re-score")
    concepts = meta.get("concepts")
    if not isinstance(concepts, list) or not concepts or not all(isinstance(c, str) for c in concepts):
        raise InputError(path, "scored file metadata lists no concepts")
    names = set(schema.names)
    need = set(KEY_COLUMNS) | {"t", *STATE_COLUMNS}
    for c in concepts:
        need |= {value_column(c), unsafe_column(c), inside_column(c)}
    missing = sorted(need - names)
    if missing:
        raise InputError(path, f"scored file lacks column(s) {', '.join(missing)}")
    return meta


def read_scored(path: str | os.PathLike, columns: Sequence[str] | None = None,
                filters=None) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Read a scored file, verifying page checksums; ``(frame, metadata)``.

    ``columns`` selects columns, ``filters`` rows (pyarrow DNF, e.g. ``[("log_id", "=", "0750")]``).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    meta = read_scored_metadata(path)
    try:
        table = pq.read_table(path, columns=None if columns is None else list(columns), filters=filters,
                              page_checksum_verification=True)
        # no schema metadata for polars (it is returned as ``meta``): from_arrow panics on invalid UTF-8 there
        table = table.replace_schema_metadata(None)
        table.validate(full=True)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise InputError(path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})") from None
    _check_column_map(path, table.column_names)
    return pl.from_arrow(table), meta


def _check_column_map(path: Path, names: Sequence[str]) -> None:
    """Refuse a footer whose column-chunk records do not match the schema (the footer has no checksum:
    two swapped records would swap two columns' values with every page CRC valid).

    Call only after pyarrow has read ``names``: touching a corrupt chunk record from Python first can
    abort the process (an untranslated C++ exception).
    """
    import pyarrow.parquet as pq

    try:
        file_meta = pq.read_metadata(path)
        leaves = [file_meta.schema.column(j).path for j in range(len(file_meta.schema))]
        wanted = [j for j, leaf in enumerate(leaves) if leaf in set(names)]
        for i in range(file_meta.num_row_groups):
            group = file_meta.row_group(i)
            if group.num_columns != len(leaves) or any(group.column(j).path_in_schema != leaves[j] for j in wanted):
                raise InputError(path, f"scored file is corrupt: row group {i}'s column chunks do not match the schema")
    except (OSError, ValueError) as exc:  # ValueError includes a mis-decoded (UTF-8) name
        raise InputError(path, f"scored file is corrupt ({' '.join(str(exc).split())[:160]})") from None


def iter_scored_groups(path: str | os.PathLike, columns: Sequence[str] | None = None,
                       log_id: str | None = None) -> Iterator[pl.DataFrame]:
    """The rows of a scored file one row group at a time (page checksums verified), optionally of one log.

    Memory stays at one row group (one scoring chunk) whatever the file's size.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    read_scored_metadata(path)
    try:
        with pq.ParquetFile(path, page_checksum_verification=True) as source:
            for i in range(source.metadata.num_row_groups):
                if log_id is not None:
                    ids = source.read_row_group(i, columns=["log_id"]).column("log_id").unique().to_pylist()
                    if log_id not in ids:
                        continue
                group = pl.from_arrow(source.read_row_group(i, columns=None if columns is None else list(columns)))
                if log_id is not None and len(ids) > 1:
                    group = group.filter(pl.col("log_id") == log_id)
                yield group
    except (pa.ArrowException, OSError) as exc:
        raise InputError(path, f"scored file is corrupt or truncated ({' '.join(str(exc).split())[:160]})") from None


def check_tables_match(path: str | os.PathLike, meta: Mapping[str, Any],
                       tables: Mapping[str, "ValueTable"], tables_dir: str | os.PathLike) -> None:
    """Refuse tables that differ from the ones a scored file was made with (by checksum)."""
    for concept in meta["concepts"]:
        if concept not in tables:
            raise InputError(tables_dir, f"has no table for concept {concept!r}, which {Path(path).name} was scored with")
        want = meta.get("tables", {}).get(concept, {}).get("checksum")
        if want != tables[concept].checksum:
            raise InputError(tables_dir, f"the {concept!r} table (checksum {tables[concept].checksum[:19]}...) is not "
                                         f"the one {Path(path).name} was scored with ({str(want)[:19]}...); "
                                         "pass --tables with the original tables or re-score")


__all__ = [
    "Chunk", "EncodedChunk", "chunk_key", "encode_chunk", "DEFAULT_CHUNK_FRAMES", "KEY_COLUMNS", "METADATA_KEY", "PreviousScores", "SCORED_FORMAT", "SCORED_FORMAT_VERSION",
    "STATE_COLUMNS", "check_tables_match", "chunk_rows", "content_sha256", "ego_safety", "inside_column",
    "empty_scored", "import_log_file", "is_key_sorted", "iter_scored", "iter_scored_groups", "lane_adjacency", "joint_states", "order_for_chunks", "pair_window", "plan_chunks", "read_scored",
    "read_scored_metadata", "save_scored", "score_chunk", "score_frame", "score_logs", "score_pairs", "scored_metadata",
    "scored_suffixes", "select_tables", "suffix", "unsafe_column", "value_column", "write_scored",
]

