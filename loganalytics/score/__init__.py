"""Batch scoring of driving logs against value tables (docs/design.md §8).

The scored frame is *wide*: one row per ordered pair ``(ego, contender)`` per frame, the pair
frame's columns (:func:`loganalytics.pairs.extract_pairs`) and, for every concept ``c``
(column suffix ``c`` with ``-`` spelled ``_``, e.g. ``wc_hj``):

- ``value_<c>``  float32, the table's ``V(s)`` (dimensionless level of the collision ellipse);
  null where the state lies outside that table's grid (never clipped or extrapolated);
- ``unsafe_<c>`` bool, ``value_<c> < 0``; null where outside;
- ``inside_<c>`` bool, whether the state lay inside the table's closed grid box (NaN states are not).

Rows are sorted by ``log_id, frame, ego_id, other_id``. Modules, one job each:

- :mod:`~loganalytics.score.columns`      column names, row key, format name and metadata key;
- :mod:`~loganalytics.score.kernel`       agent rows of whole frames -> pair states -> per-pair columns;
- :mod:`~loganalytics.score.chunks`       a log cut into windows of whole frames;
- :mod:`~loganalytics.score.prepare`      one input file imported, recorded and planned;
- :mod:`~loganalytics.score.ego`          the per-ego minimum over contenders;
- :mod:`~loganalytics.score.run`          the run loop: logs -> chunks -> a scored frame or parquet file;
- :mod:`~loganalytics.score.writer`       the parallel parquet writer (one row group per chunk);
- :mod:`~loganalytics.score.resume`       ``--resume``: rows reused from an existing scored file;
- :mod:`~loganalytics.score.reader`       :class:`ScoredFile`, reading scored files, verified;
- :mod:`~loganalytics.score.distributed`  the run loop on a dask cluster (imported on use).

The names below are the package's interface; the modules' other names are internal. The
package is also callable: ``loganalytics.score(log, tables)`` is :func:`loganalytics.api.score`.
"""

from loganalytics._callable import callable_as
from loganalytics.digest import content_sha256
from loganalytics.score.chunks import DEFAULT_CHUNK_FRAMES, Chunk, chunk_rows, order_for_chunks, plan_chunks
from loganalytics.score.columns import (
    KEY_COLUMNS,
    METADATA_KEY,
    SCORED_FORMAT,
    SCORED_FORMAT_VERSION,
    STATE_COLUMNS,
    inside_column,
    scored_suffixes,
    suffix,
    unsafe_column,
    value_column,
)
from loganalytics.score.ego import ego_safety
from loganalytics.score.kernel import empty_scored, lane_adjacency, pair_window, score_chunk, score_pairs
from loganalytics.score.prepare import PreparedLog, prepare_log
from loganalytics.score.reader import ScoredFile, read_scored, read_scored_metadata
from loganalytics.score.run import (
    Progress,
    iter_scored,
    score_frame,
    score_logs,
    scored_metadata,
    select_tables,
    write_scored,
)
from loganalytics.score.writer import EncodedChunk, encode_chunk, save_scored

__all__ = [
    "DEFAULT_CHUNK_FRAMES", "KEY_COLUMNS", "METADATA_KEY", "SCORED_FORMAT", "SCORED_FORMAT_VERSION", "STATE_COLUMNS",
    "Chunk", "EncodedChunk", "PreparedLog", "Progress", "ScoredFile",
    "chunk_rows", "content_sha256", "ego_safety", "empty_scored", "encode_chunk", "inside_column", "iter_scored",
    "lane_adjacency", "order_for_chunks", "pair_window", "plan_chunks", "prepare_log",
    "read_scored", "read_scored_metadata", "save_scored", "score_chunk", "score_frame", "score_logs", "score_pairs",
    "scored_metadata", "scored_suffixes", "select_tables", "suffix", "unsafe_column", "value_column", "write_scored",
]

callable_as(__name__, "loganalytics.api:score")  # loganalytics.score(log, tables) is the API's score
