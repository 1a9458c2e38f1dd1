"""One input file made ready to score: imported, recorded, ordered for chunking and planned.

:func:`prepare_log` is the step shared by the local run loop (:mod:`loganalytics.score.run`)
and the dask workers (:mod:`loganalytics.score.distributed`); :class:`LogIds` refuses a log id
that two input files share.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from loganalytics.digest import content_sha256
from loganalytics.errors import InputError
from loganalytics.score.chunks import (
    DEFAULT_CHUNK_FRAMES,
    DEFAULT_MAX_PAIRS,
    Chunk,
    chunk_rows,
    dense_frames,
    frame_pair_bounds,
    order_for_chunks,
    plan_chunks,
)
from loganalytics.score.kernel import AGENT_COLUMNS, lane_adjacency


@dataclasses.dataclass(frozen=True)
class PreparedLog:
    """An input file ready to score.

    ``agents``: its agent rows in chunk order (:func:`order_for_chunks`), only the columns the
    kernel reads (:data:`~loganalytics.score.kernel.AGENT_COLUMNS`); ``record``: what the scored
    file records about it (:func:`log_record`; ``pair_states`` is counted while scoring);
    ``plan``: its chunks; ``adjacency``: the lane layout of its site(s), for ``lane_relation``;
    ``max_pairs``: the most pair states scored at once (a dense frame's egos are cut into parts).
    """

    agents: pl.DataFrame
    record: dict[str, Any]
    plan: list[Chunk]
    adjacency: dict[str, str] | None
    max_pairs: int = DEFAULT_MAX_PAIRS

    def rows(self, chunk: Chunk) -> pl.DataFrame:
        """The agent rows of one chunk of the plan."""
        return chunk_rows(self.agents, chunk)


def prepare_log(path: str | os.PathLike, format: str = "auto", chunk_frames: int = DEFAULT_CHUNK_FRAMES,
                sha256: str | None = None, *, window=None, max_pairs: int = DEFAULT_MAX_PAIRS,
                source: str | os.PathLike | None = None) -> PreparedLog:
    """Import ``path`` and plan its chunks for the pair ``window``; ``sha256``: its content hash when
    already computed; ``source``: the name to record for it (default ``path``: the name as given,
    which a cluster worker, reading an absolute path, must be told).

    Only the sorted copy of the columns the kernel reads stays in memory, not the imported frame.
    """
    path = Path(path)
    imported = import_log_file(path, format)
    frame = imported.frame
    log_ids = sorted(str(x) for x in frame.get_column("log_id").unique().to_list()) if frame.height else []
    agents = order_for_chunks(frame).select(AGENT_COLUMNS)
    bounds = frame_pair_bounds(agents, window)
    record = log_record(path if source is None else Path(source), imported, format, log_ids,
                        sha256 or content_sha256(path))  # the bytes read, whatever name is recorded
    if source is not None:
        record["import_warnings"] = _renamed(record["import_warnings"], path, Path(source))
    record["dense_frames"] = dense_frames(agents, bounds, max_pairs)
    plan = plan_chunks(agents, chunk_frames, window=window, max_pairs=max_pairs, bounds=bounds)
    return PreparedLog(agents, record, plan, lane_adjacency(imported.meta), max_pairs)


def import_log_file(path: Path, fmt: str):
    """:func:`loganalytics.io.import_log` of ``path``, with a missing file as an :class:`InputError`."""
    from loganalytics import io

    if not path.exists():
        raise InputError(path, "no such file")
    return io.import_log(path, format=fmt)


def log_record(path: Path, imported, format: str, log_ids: Sequence[str], sha256: str | None = None) -> dict[str, Any]:
    """What the scored file records about one input file (``pair_states`` is filled in while scoring).

    ``path`` is recorded as given (here and as the importer's ``source``), never resolved: the
    record, and so the scored file, then does not depend on the directory it was made in or on
    where a cluster worker found the file.
    """
    meta = {**(imported.meta or {}), "source": str(path)}
    return {
        "source": str(path),
        "format": meta.get("format", meta.get("detected_format", format)),
        "sha256": sha256 or content_sha256(path),
        "log_ids": list(log_ids),
        "agent_rows": int(imported.frame.height),
        "pair_states": 0,
        "import": _jsonable(meta),
        "import_warnings": [str(line) for line in getattr(imported, "warnings", ())],
    }


def _renamed(lines, read_as: Path, recorded: Path) -> list[str]:
    """The importer's warning lines naming the file as recorded (a worker reads it by another name)."""
    return [line.replace(str(read_as), str(recorded)) for line in lines]


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))


class LogIds:
    """The log ids of one scoring run so far: each may come from one input file only."""

    def __init__(self) -> None:
        self._source: dict[str, str] = {}

    def claim(self, path: str | os.PathLike, log_ids: Sequence[str]) -> None:
        """Record that ``path`` holds ``log_ids``; :class:`InputError` if another file had one of them."""
        for lid in log_ids:
            if lid in self._source:
                raise InputError(path, f"log_id {lid!r} is also in {self._source[lid]}; score each log once")
            self._source[lid] = str(path)
