"""The scoring kernel: agent rows of whole frames -> pair states -> per-pair score columns.

:func:`score_chunk` is a pure function ``(agent rows of one chunk, tables, window) -> scored
rows`` that any worker can run: the band join of :func:`loganalytics.pairs.pair_blocks` makes
the pairs, and :func:`pair_columns` adds the columns computed per pair. Everything else (the
run loop, the writer, resume, the cluster) moves those rows without looking inside them, so a
new per-pair measure is one function called from :func:`pair_columns` (and, if it needs more
of an agent's state than :data:`AGENT_COLUMNS`, a column added there).

Concepts are evaluated by :func:`concept_methods`: Brake and Constant, which play one fixed
control, by their exact closed forms (:mod:`loganalytics.reach.closed_form`) at every pair
state, with no grid (their tables serve the node comparison of Table II only); every other
concept by one fused multilinear lookup of its table (:meth:`loganalytics.tables.TableSet.lookup`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
import polars as pl

from loganalytics import pairs as pairs_mod
from loganalytics.score.columns import STATE_COLUMNS, inside_column, unsafe_column, value_column

if TYPE_CHECKING:  # pragma: no cover
    from loganalytics.tables import TableSet, ValueTable

#: Per-agent columns gathered onto each pair, for the ego (``_a``) and the contender (``_b``): the sizes (m)
#: for the measures, and the observed controls (accel m/s^2, steer tan delta), stored for responsibility.
SIZE_COLUMNS = ("length", "width")
CONTROL_COLUMNS = ("accel", "steer")
#: The agent-frame columns the kernel reads (the run loop keeps only these of an imported log).
AGENT_COLUMNS = (*pairs_mod.INPUT_COLUMNS, *SIZE_COLUMNS, *CONTROL_COLUMNS)
#: The concepts scored by their closed form at every state, never by a table (and how that is recorded).
CLOSED_FORM_CONCEPTS = ("brake", "constant")
CLOSED_FORM, TABLE_LOOKUP = "closed-form", "table"
CONTROL_PAIR_COLUMNS = ("accel_a", "steer_a", "accel_b", "steer_b")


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


def concept_methods(tables: Mapping[str, "ValueTable"]) -> dict[str, str]:
    """``{concept: "closed-form" | "table"}``: how each concept of ``tables`` is scored (recorded per concept
    in the scored file's metadata). A table whose key and concept are Brake or Constant: its closed form."""
    return {c: CLOSED_FORM if c in CLOSED_FORM_CONCEPTS and t.concept == c else TABLE_LOOKUP
            for c, t in tables.items()}


def table_spec(table: "ValueTable"):
    """The :class:`~loganalytics.spec.ConceptSpec` a table was built under (its header's ``spec``)."""
    import dataclasses

    from loganalytics.spec import ConceptSpec

    known = {f.name for f in dataclasses.fields(ConceptSpec)}
    return ConceptSpec.from_dict({k: v for k, v in table.spec.items() if k in known})


class _Plan:
    """How one table set is scored: the looked-up tables as their own :class:`TableSet` (its fused stack
    built once) and the closed-form concepts grouped by spec parameters (one kernel pass per group)."""

    def __init__(self, tables: "TableSet"):
        methods = concept_methods(tables)
        looked = {c: t for c, t in tables.items() if methods[c] == TABLE_LOOKUP}
        self.order = list(tables)
        self.looked = as_table_set(looked) if looked else None
        from loganalytics.reach.closed_form import kernel_params

        self.exact: dict[tuple[float, ...], tuple[Any, list[str]]] = {}  # kernel parameters -> (spec, concepts)
        for c in (c for c in tables if methods[c] == CLOSED_FORM):
            spec = table_spec(tables[c])
            self.exact.setdefault(kernel_params(spec), (spec, []))[1].append(c)
        first = next(iter(tables.values()), None)  # every table shares the target set (DESIGN.md §6)
        self.ellipse = tuple(float(v) for v in table_spec(first).ellipse) if first is not None else (5.4, 2.4)


_PLANS: dict[int, tuple[Any, _Plan]] = {}


def _plan(tables: "TableSet") -> _Plan:
    """The :class:`_Plan` of ``tables``, made once per table-set object (kept while it lives)."""
    import weakref

    key = id(tables)
    found = _PLANS.get(key)
    if found is not None and found[0]() is tables:
        return found[1]
    plan = _Plan(tables)
    _PLANS[key] = (weakref.ref(tables, lambda _, key=key: _PLANS.pop(key, None)), plan)
    return plan


def score_pairs(pairs: pl.DataFrame, tables: Mapping[str, "ValueTable"]) -> pl.DataFrame:
    """``pairs`` (a pair frame, :data:`loganalytics.pairs.PAIR_COLUMNS`, plus ``length_a, width_a,
    length_b, width_b`` in m when known) with :func:`pair_columns` added. The row order is kept."""
    sizes = {c: pairs.get_column(c).cast(pl.Float64).to_numpy() for c in _pair_size_columns() if c in pairs.columns}
    if not all(f"{c}_{k}" in sizes for c in SIZE_COLUMNS for k in "ab"):
        sizes = {}
    new = pair_columns(pairs, _state_rows(pairs), as_table_set(tables), sizes or None)
    return pairs.drop([s.name for s in new], strict=False).with_columns(new)


def _pair_size_columns() -> tuple[str, ...]:
    return tuple(f"{c}_{k}" for k in ("a", "b") for c in (*SIZE_COLUMNS, *CONTROL_COLUMNS))


def pair_columns(pairs: pl.DataFrame, states: np.ndarray, tables: "TableSet",
                 sizes: Mapping[str, np.ndarray] | None = None) -> list[pl.Series]:
    """Every column the scorer adds to a block of pairs, each of ``pairs.height`` rows.

    ``pairs``: the block's pair frame; ``states``: its (6, N) float64 joint states
    (:data:`~loganalytics.score.columns.STATE_COLUMNS` as rows, NaN where unknown); ``sizes``:
    ``length_a, width_a, length_b, width_b`` (N,) in m of the ego and the contender, and optionally
    their controls ``accel_a, steer_a, accel_b, steer_b``. This is the one place where per-pair
    columns are computed: the concepts' scores (:func:`concept_columns`) and, with ``sizes``, the
    surrogate safety measures and the oversize flag (:func:`measure_columns`; columns
    :data:`~loganalytics.score.columns.MEASURE_COLUMNS`), then the controls as float32 columns.
    """
    tables = as_table_set(tables)
    out = concept_columns(states, tables)
    if sizes is not None:
        out += measure_columns(pairs, states, sizes, _plan(tables).ellipse)
        out += [pl.Series(name, np.asarray(sizes[name], dtype=np.float32), dtype=pl.Float32)
                for name in CONTROL_PAIR_COLUMNS if name in sizes]
    return out


def measure_columns(pairs: pl.DataFrame, states: np.ndarray, sizes: Mapping[str, np.ndarray],
                    ellipse=(5.4, 2.4)) -> list[pl.Series]:
    """``ttc`` (s), ``thw`` (s), ``drac`` (m/s^2), float32, null where :mod:`loganalytics.ssm` leaves them
    undefined (every lane relation but a contender ahead in the same lane), and ``oversize`` (bool, either
    vehicle larger than ``ellipse`` covers, :mod:`loganalytics.geometry`). One fused numba pass computing
    :func:`loganalytics.ssm.surrogate_measures` and :func:`loganalytics.geometry.oversize_pair` (tested equal)."""
    from loganalytics import geometry, ssm

    same = (pairs.get_column("lane_relation") == "same").fill_null(False).to_numpy()
    n = len(same)
    out, big = np.empty((3, n), np.float32), np.empty(n, np.bool_)
    max_length, max_width = geometry.oversize_limits(ellipse)
    cols = [np.ascontiguousarray(sizes[c], dtype=np.float64) for c in ("length_a", "width_a", "length_b", "width_b")]
    _measures_kernel(np.ascontiguousarray(states, dtype=np.float64), same, *cols, max_length, max_width,
                     ssm.MIN_HEADWAY_SPEED, out, big)
    return [*(_nullable_f32(name, v) for name, v in zip(ssm.MEASURES, out)), pl.Series("oversize", big, dtype=pl.Boolean)]


def _nullable_f32(name: str, values: np.ndarray) -> pl.Series:
    """A float32 series over ``values``' buffer, null where NaN (an Arrow validity bitmap, no copy of the data)."""
    import pyarrow as pa

    valid = pa.py_buffer(np.packbits(~np.isnan(values), bitorder="little"))
    return pl.from_arrow(pa.Array.from_buffers(pa.float32(), len(values), [valid, pa.py_buffer(values)])).alias(name)


@numba.njit(parallel=True, cache=True, nogil=True)
def _measures_kernel(states, same, length_a, width_a, length_b, width_b, max_length, max_width, min_speed, out, big):
    """Per pair k: ``out[:, k] = (ttc, thw, drac)`` (NaN: null) as :func:`loganalytics.ssm.surrogate_measures`
    defines them, ``big[k]`` the oversize flag of :func:`loganalytics.geometry.oversize_pair`."""
    for k in numba.prange(states.shape[1]):
        dx = states[0, k]
        ahead = same[k] and dx > 0.0
        gap = dx - 0.5 * (length_a[k] + length_b[k])
        ego_speed = states[3, k] * math.cos(states[2, k])
        closing = ego_speed - states[5, k] * math.cos(states[4, k])
        open_gap = ahead and gap > 0.0
        approaching = open_gap and closing > 0.0
        out[0, k] = gap / closing if approaching else np.nan
        out[1, k] = gap / ego_speed if open_gap and ego_speed > min_speed else np.nan
        out[2, k] = closing * closing / (2.0 * gap) if approaching else (0.0 if ahead else np.nan)
        big[k] = (length_a[k] > max_length or width_a[k] > max_width or length_b[k] > max_length
                  or width_b[k] > max_width)


def concept_columns(states: np.ndarray, tables: "TableSet") -> list[pl.Series]:
    """``value_/unsafe_/inside_<c>`` for every concept of ``tables`` at ``states`` (6, N), in table order.

    Table concepts (:func:`concept_methods`): one fused lookup; ``value`` is float32 and null
    where the state is outside that grid, ``unsafe`` is ``value < 0`` and null there too.
    Closed-form concepts (Brake, Constant): their exact value at every state (float64 kernel,
    stored as float32), null only where a coordinate is not finite; ``inside`` is then "the state
    is finite". ``inside`` is never null. ``value`` and ``unsafe`` are Arrow arrays over the
    computed buffers with the inside flags as their validity bitmap: nulls without another pass.
    """
    import pyarrow as pa

    from loganalytics.reach.closed_form import closed_form_columns

    def masked(kind, n: int, data: np.ndarray, valid) -> pl.Series:
        return pl.from_arrow(pa.Array.from_buffers(kind, n, [valid, pa.py_buffer(data)]))

    plan = _plan(tables)
    found: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if plan.looked is not None:
        values, inside = plan.looked.lookup(states)
        for k, concept in enumerate(plan.looked):
            found[concept] = values[k], inside[k] & ~np.isnan(values[k])
    if plan.exact:
        states = np.ascontiguousarray(states, dtype=np.float64)
    for spec, concepts in plan.exact.values():
        exact = dict(zip(CLOSED_FORM_CONCEPTS, closed_form_columns(states, spec)))
        for concept in concepts:
            v = exact[concept].astype(np.float32)
            found[concept] = v, np.isfinite(v)
    new: list[pl.Series] = []
    for concept in plan.order:
        v, ins = found[concept]
        valid = pa.py_buffer(np.packbits(ins, bitorder="little"))  # Arrow validity bits: 1 = not null
        unsafe_bits = np.packbits(v < 0, bitorder="little")
        new += [
            masked(pa.float32(), len(ins), v, valid).alias(value_column(concept)),
            masked(pa.bool_(), len(ins), unsafe_bits, valid).alias(unsafe_column(concept)),
            pl.Series(inside_column(concept), ins, dtype=pl.Boolean),
        ]
    return new


def block_sizes(block: "pairs_mod.PairBlock", agents: pl.DataFrame | None) -> dict[str, np.ndarray] | None:
    """``length_a, width_a, length_b, width_b`` (M,) float64 of a block's pairs (and ``accel_a, steer_a,
    accel_b, steer_b`` where ``agents`` has the controls), gathered from ``agents``: the agent rows the block
    was made from, sorted by ``log_id, frame, agent_id`` (the rows ``block.ego`` and ``block.other`` index).
    None when ``agents`` is None or lacks the size columns."""
    if agents is None or any(c not in agents.columns for c in SIZE_COLUMNS):
        return None
    names = [*SIZE_COLUMNS, *(c for c in CONTROL_COLUMNS if c in agents.columns)]
    source = np.empty((len(names), agents.height))
    for i, c in enumerate(names):
        source[i] = agents.get_column(c).cast(pl.Float64).to_numpy()
    gathered = np.empty((2 * len(names), len(block)))
    _gather_kernel(source, np.ascontiguousarray(block.ego, dtype=np.int64),
                   np.ascontiguousarray(block.other, dtype=np.int64), gathered)
    return {f"{c}_{side}": gathered[2 * i + j] for i, c in enumerate(names) for j, side in enumerate("ab")}


@numba.njit(parallel=True, cache=True, nogil=True)
def _gather_kernel(source, ego, other, out):
    """``out[2 i] = source[i, ego]``, ``out[2 i + 1] = source[i, other]``: the agent columns onto the pairs."""
    m = source.shape[0]
    for k in numba.prange(ego.shape[0]):
        i, j = ego[k], other[k]
        for c in range(m):
            out[2 * c, k] = source[c, i]
            out[2 * c + 1, k] = source[c, j]


def score_block(block: "pairs_mod.PairBlock", tables: "TableSet", agents: pl.DataFrame | None = None) -> pl.DataFrame:
    """The scored rows of one pair block: its pair frame plus :func:`pair_columns`. ``agents``: the agent rows
    it was made from, sorted by :func:`key_order` (for the vehicle sizes; without them no measure columns)."""
    pairs = block.frame()
    return pairs.with_columns(pair_columns(pairs, block.states, tables, block_sizes(block, agents)))


def key_order(rows: pl.DataFrame) -> pl.DataFrame:
    """Agent rows sorted by ``log_id, frame, agent_id``: the order of the pair join's row indices."""
    return rows.sort("log_id", "frame", "agent_id")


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
    rows = key_order(frame_chunk)
    parts = [score_block(block, tables, rows)
             for block in pairs_mod.pair_blocks(rows, window=window, adjacency=adjacency)]
    if not parts:
        empty = pairs_mod.empty_pairs()
        if all(c in frame_chunk.columns for c in (*SIZE_COLUMNS, *CONTROL_COLUMNS)):
            empty = empty.with_columns(pl.lit(None, dtype=pl.Float64).alias(c) for c in _pair_size_columns())
        return score_pairs(empty, tables).drop([f"{c}_{k}" for c in SIZE_COLUMNS for k in "ab"], strict=False)
    return parts[0] if len(parts) == 1 else pl.concat(parts, how="vertical")


def empty_scored(tables, window) -> pl.DataFrame:
    """A zero-row scored frame with the full schema (from an empty agent frame)."""
    from loganalytics.io.frame import FRAME_SCHEMA

    return score_chunk(pl.DataFrame(schema=FRAME_SCHEMA), tables, window)
