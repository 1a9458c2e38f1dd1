"""The scoring kernel: agent rows of whole frames -> pair states -> per-pair score columns.

:func:`score_chunk` is a pure function ``(agent rows of one chunk, tables, window) -> scored
rows`` that any worker can run: the band join of :func:`loganalytics.pairs.pair_blocks` makes
the pairs, and :func:`pair_columns` adds the columns computed per pair. Everything else (the
run loop, the writer, resume, the cluster) moves those rows without looking inside them, so a
new per-pair measure is one function called from :func:`pair_columns` (and, if it needs more
of an agent's state than :data:`AGENT_COLUMNS`, a column added there).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from loganalytics import pairs as pairs_mod
from loganalytics.score.columns import STATE_COLUMNS, inside_column, unsafe_column, value_column

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import TableSet, ValueTable

#: The agent-frame columns the kernel reads (the run loop keeps only these of an imported log).
AGENT_COLUMNS = pairs_mod.INPUT_COLUMNS


def pair_window(tables: Mapping[str, "ValueTable"]) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((dx_lo, dx_hi), (dy_lo, dy_hi))`` in m: the union of the tables' dx-dy extents."""
    if not tables:
        raise ValueError("pair_window needs at least one table")
    lo = np.min([t.lo[:2] for t in tables.values()], axis=0)
    hi = np.max([t.hi[:2] for t in tables.values()], axis=0)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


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
    """``pairs`` (a pair frame, :data:`loganalytics.pairs.PAIR_COLUMNS`) with :func:`pair_columns` added.

    The row order is kept.
    """
    return pairs.with_columns(pair_columns(pairs, _state_rows(pairs), as_table_set(tables)))


def pair_columns(pairs: pl.DataFrame, states: np.ndarray, tables: "TableSet") -> list[pl.Series]:
    """Every column the scorer adds to a block of pairs, each of ``pairs.height`` rows.

    ``pairs``: the block's pair frame; ``states``: its (6, N) float64 joint states
    (:data:`~loganalytics.score.columns.STATE_COLUMNS` as rows, NaN where unknown). This is the
    one place where per-pair columns are computed; today the concepts' scores.
    """
    return concept_columns(states, tables)


def concept_columns(states: np.ndarray, tables: "TableSet") -> list[pl.Series]:
    """``value_/unsafe_/inside_<c>`` for every table of ``tables``, from one fused lookup of ``states`` (6, N).

    ``value`` is float32 and null where the state is outside the grid; ``unsafe`` is
    ``value < 0`` and null there too; ``inside`` is never null. ``value`` and ``unsafe`` are
    Arrow arrays over the lookup's own buffers with the inside flags as their validity bitmap:
    nulls outside the grid without another pass.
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
    return new


def score_block(block: "pairs_mod.PairBlock", tables: "TableSet") -> pl.DataFrame:
    """The scored rows of one pair block: its pair frame plus :func:`pair_columns`."""
    pairs = block.frame()
    return pairs.with_columns(pair_columns(pairs, block.states, tables))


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
    tables = as_table_set(tables)
    if window is None:
        window = pair_window(tables)
    parts = [score_block(block, tables)
             for block in pairs_mod.pair_blocks(frame_chunk, window=window, adjacency=adjacency)]
    if not parts:
        return score_pairs(pairs_mod.empty_pairs(), tables)
    return parts[0] if len(parts) == 1 else pl.concat(parts, how="vertical")


def empty_scored(tables, window) -> pl.DataFrame:
    """A zero-row scored frame with the full schema (from an empty agent frame)."""
    from loganalytics.io.frame import FRAME_SCHEMA

    return score_chunk(pl.DataFrame(schema=FRAME_SCHEMA), tables, window)
