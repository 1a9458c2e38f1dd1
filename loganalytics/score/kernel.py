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
#: The ego's observed controls per pair state. The contender's are not stored: they are its own row as ego at the
#: same frame (pair (B, A): the pair window is symmetric for the shipped tables), ``events`` joins them from there;
#: storing them too cost 3-4 % of scoring (they vary on every row, the ego's repeat over its contenders).
CONTROL_PAIR_COLUMNS = ("accel_a", "steer_a")


def pair_window(tables: Mapping[str, ValueTable]) -> tuple[tuple[float, float], tuple[float, float]]:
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


def as_table_set(tables: Mapping[str, ValueTable]) -> TableSet:
    """``tables`` as a :class:`loganalytics.tables.TableSet` (itself when it is one)."""
    from loganalytics.tables import TableSet

    return tables if isinstance(tables, TableSet) else TableSet(tables)


def concept_methods(tables: Mapping[str, ValueTable]) -> dict[str, str]:
    """``{concept: "closed-form" | "table"}``: how each concept of ``tables`` is scored (recorded per concept
    in the scored file's metadata). A table whose key and concept are Brake or Constant: its closed form."""
    return {c: CLOSED_FORM if c in CLOSED_FORM_CONCEPTS and t.concept == c else TABLE_LOOKUP
            for c, t in tables.items()}


def table_spec(table: ValueTable):
    """The :class:`~loganalytics.spec.ConceptSpec` a table was built under (its header's ``spec``)."""
    import dataclasses

    from loganalytics.spec import ConceptSpec

    known = {f.name for f in dataclasses.fields(ConceptSpec)}
    return ConceptSpec.from_dict({k: v for k, v in table.spec.items() if k in known})


class _Plan:
    """How one table set is scored: the looked-up tables as their own :class:`TableSet` (its fused stack
    built once) and the closed-form concepts grouped by spec parameters (one kernel pass per group)."""

    def __init__(self, tables: TableSet):
        methods = concept_methods(tables)
        looked = {c: t for c, t in tables.items() if methods[c] == TABLE_LOOKUP}
        self.order = list(tables)
        self.looked = as_table_set(looked) if looked else None
        from loganalytics.reach.closed_form import kernel_params

        self.exact: dict[tuple[float, ...], tuple[Any, list[str]]] = {}  # kernel parameters -> (spec, concepts)
        for c in (c for c in tables if methods[c] == CLOSED_FORM):
            spec = table_spec(tables[c])
            self.exact.setdefault(kernel_params(spec), (spec, []))[1].append(c)
        first = next(iter(tables.values()), None)  # every table shares the target set (docs/design.md §6)
        self.ellipse = tuple(float(v) for v in table_spec(first).ellipse) if first is not None else (5.4, 2.4)


_PLANS: dict[int, tuple[Any, _Plan]] = {}


def _plan(tables: TableSet) -> _Plan:
    """The :class:`_Plan` of ``tables``, made once per table-set object (kept while it lives)."""
    import weakref

    key = id(tables)
    found = _PLANS.get(key)
    if found is not None and found[0]() is tables:
        return found[1]
    plan = _Plan(tables)
    _PLANS[key] = (weakref.ref(tables, lambda _, key=key: _PLANS.pop(key, None)), plan)
    return plan


def score_pairs(pairs: pl.DataFrame, tables: Mapping[str, ValueTable]) -> pl.DataFrame:
    """``pairs`` (a pair frame, :data:`loganalytics.pairs.PAIR_COLUMNS`, plus ``length_a, width_a,
    length_b, width_b`` in m and optionally ``accel_a, steer_a, accel_b, steer_b`` when known) with
    :func:`pair_columns` added. The row order is kept."""
    n = pairs.height
    sides = None
    if all(f"{c}_{k}" in pairs.columns for c in SIZE_COLUMNS for k in "ab"):
        def both(c):  # the ego's values then the contender's: "agent rows" 0..n-1 and n..2n-1
            return np.concatenate([pairs.get_column(f"{c}_{k}").cast(pl.Float64).to_numpy() for k in "ab"])

        heading = np.concatenate([pairs.get_column(c).cast(pl.Float64).to_numpy() for c in ("theta_a", "theta_b")])
        speed = np.concatenate([pairs.get_column(c).cast(pl.Float64).to_numpy() for c in ("v_a", "v_b")])
        controls = all(f"{c}_{k}" in pairs.columns for c in CONTROL_COLUMNS for k in "ab")
        sides = PairAgents(np.arange(n), np.arange(n, 2 * n), speed * np.cos(heading), both("length"),
                           both("width"), both("accel") if controls else None, both("steer") if controls else None)
    new = pair_columns(pairs, _state_rows(pairs), as_table_set(tables), sides)
    return pairs.drop([s.name for s in new], strict=False).with_columns(new)


class PairAgents:
    """What the measures read of each pair's two agents: ``ego``, ``other`` (M,) int64 row indices into the
    per-agent arrays ``vx`` (speed cos heading, m/s), ``length``, ``width`` (m) and the optional
    ``accel`` (m/s^2), ``steer`` (tan delta), each float64 (rows,)."""

    def __init__(self, ego, other, vx, length, width, accel=None, steer=None):
        as64 = lambda a: None if a is None else np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self.ego = np.ascontiguousarray(ego, dtype=np.int64)
        self.other = np.ascontiguousarray(other, dtype=np.int64)
        self.vx, self.length, self.width = as64(vx), as64(length), as64(width)
        self.accel, self.steer = as64(accel), as64(steer)

    @classmethod
    def of(cls, block: pairs_mod.PairBlock, agents: pl.DataFrame | None) -> PairAgents | None:
        """A block's pairs over ``agents``, the agent rows it was made from sorted by :func:`key_order` (the rows
        ``block.ego`` and ``block.other`` index); None when ``agents`` is None or lacks the sizes."""
        if agents is None or any(c not in agents.columns for c in SIZE_COLUMNS):
            return None

        def col(c):
            return agents.get_column(c).cast(pl.Float64).to_numpy() if c in agents.columns else None

        controls = all(c in agents.columns for c in CONTROL_COLUMNS)
        return cls(block.ego, block.other, col("speed") * np.cos(col("heading")), col("length"), col("width"),
                   col("accel") if controls else None, col("steer") if controls else None)


def pair_columns(pairs: pl.DataFrame, states: np.ndarray, tables: TableSet,
                 agents: PairAgents | None = None) -> list[pl.Series]:
    """Every column the scorer adds to a block of pairs, each of ``pairs.height`` rows.

    ``pairs``: the block's pair frame; ``states``: its (6, N) float64 joint states
    (:data:`~loganalytics.score.columns.STATE_COLUMNS` as rows, NaN where unknown); ``agents``: the
    pairs' two vehicles (:class:`PairAgents`: sizes, and the observed controls when known). This is
    the one place where per-pair columns are computed: the concepts' scores
    (:func:`concept_columns`) and, with ``agents``, the surrogate safety measures, the oversize flag
    and the controls (:func:`measure_columns`; :data:`~loganalytics.score.columns.MEASURE_COLUMNS`,
    :data:`~loganalytics.score.columns.CONTROL_UNITS`).
    """
    tables = as_table_set(tables)
    out = concept_columns(states, tables)
    if agents is not None:
        out += measure_columns(pairs, states, agents, _plan(tables).ellipse)
    return out


def measure_columns(pairs: pl.DataFrame, states: np.ndarray, agents: PairAgents, ellipse=(5.4, 2.4)) -> list[pl.Series]:
    """``ttc`` (s), ``thw`` (s), ``drac`` (m/s^2), float32, null where :mod:`loganalytics.ssm` leaves them
    undefined (every lane relation but a contender ahead in the same lane); ``oversize`` (bool, either
    vehicle larger than ``ellipse`` covers, :mod:`loganalytics.geometry`); and, when ``agents`` has them,
    the ego's ``accel_a, steer_a`` (float32). One serial numba pass over the pairs that computes
    :func:`loganalytics.ssm.surrogate_measures` and :func:`loganalytics.geometry.oversize_pair` (tested equal),
    reading each vehicle's ``v cos(theta)`` once per agent row instead of once per pair."""
    from loganalytics import geometry, ssm

    same = (pairs.get_column("lane_relation") == "same").fill_null(False).to_numpy()
    n = len(same)
    controls = agents.accel is not None and agents.steer is not None
    out, big = np.empty((3, n), np.float32), np.empty(n, np.bool_)
    ctl = np.empty((2, n) if controls else (2, 0), np.float32)
    empty = np.empty(0)
    max_length, max_width = geometry.oversize_limits(ellipse)
    _measures_kernel(np.ascontiguousarray(states[0], dtype=np.float64), same, agents.ego, agents.other, agents.vx,
                     agents.length, agents.width, agents.accel if controls else empty,
                     agents.steer if controls else empty, controls, max_length, max_width, ssm.MIN_HEADWAY_SPEED,
                     out, big, ctl)
    cols = [*(_nullable_f32(name, v) for name, v in zip(ssm.MEASURES, out, strict=True)),
            pl.Series("oversize", big, dtype=pl.Boolean)]
    if controls:
        cols += [pl.Series(name, ctl[i], dtype=pl.Float32) for i, name in enumerate(CONTROL_PAIR_COLUMNS)]
    return cols


def _nullable_f32(name: str, values: np.ndarray) -> pl.Series:
    """A float32 series over ``values``' buffer, null where NaN (an Arrow validity bitmap, no copy of the data)."""
    import pyarrow as pa

    valid = pa.py_buffer(np.packbits(~np.isnan(values), bitorder="little"))
    return pl.from_arrow(pa.Array.from_buffers(pa.float32(), len(values), [valid, pa.py_buffer(values)])).alias(name)


@numba.njit(cache=True, nogil=True)
def _measures_kernel(dx, same, ego, other, vx, length, width, accel, steer, controls, max_length, max_width,
                     min_speed, out, big, ctl):
    """Per pair k of agents ``i = ego[k]``, ``j = other[k]``: ``out[:, k] = (ttc, thw, drac)`` (NaN: null) as
    :func:`loganalytics.ssm.surrogate_measures` defines them (``vx``: each agent's ``v cos(theta)``),
    ``big[k]`` the oversize flag of :func:`loganalytics.geometry.oversize_pair`, and with ``controls``
    ``ctl[:, k] = (accel[i], steer[i])`` (the ego's). Serial: the pass is memory-bound, and a
    parallel one cost more CPU than it saved wall time on a loaded 2-core machine."""
    for k in range(dx.shape[0]):
        i, j = ego[k], other[k]
        ahead = same[k] and dx[k] > 0.0
        gap = dx[k] - 0.5 * (length[i] + length[j])
        ego_speed = vx[i]
        closing = ego_speed - vx[j]
        open_gap = ahead and gap > 0.0
        approaching = open_gap and closing > 0.0
        out[0, k] = gap / closing if approaching else np.nan
        out[1, k] = gap / ego_speed if open_gap and ego_speed > min_speed else np.nan
        out[2, k] = closing * closing / (2.0 * gap) if approaching else (0.0 if ahead else np.nan)
        big[k] = length[i] > max_length or width[i] > max_width or length[j] > max_length or width[j] > max_width
        if controls:
            ctl[0, k], ctl[1, k] = accel[i], steer[i]


def concept_columns(states: np.ndarray, tables: TableSet) -> list[pl.Series]:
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
        exact = dict(zip(CLOSED_FORM_CONCEPTS, closed_form_columns(states, spec), strict=True))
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


def score_block(block: pairs_mod.PairBlock, tables: TableSet, agents: pl.DataFrame | None = None) -> pl.DataFrame:
    """The scored rows of one pair block: its pair frame plus :func:`pair_columns`. ``agents``: the agent rows
    it was made from, sorted by :func:`key_order` (for the vehicle sizes; without them no measure columns)."""
    pairs = block.frame()
    return pairs.with_columns(pair_columns(pairs, block.states, tables, PairAgents.of(block, agents)))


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


def score_chunk(frame_chunk: pl.DataFrame, tables: Mapping[str, ValueTable], window=None,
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
            empty = empty.with_columns(pl.lit(None, dtype=pl.Float64).alias(f"{c}_{k}")
                                       for k in "ab" for c in (*SIZE_COLUMNS, *CONTROL_COLUMNS))
        return score_pairs(empty, tables).drop([f"{c}_{k}" for c in SIZE_COLUMNS for k in "ab"], strict=False)
    return parts[0] if len(parts) == 1 else pl.concat(parts, how="vertical")


def empty_scored(tables, window) -> pl.DataFrame:
    """A zero-row scored frame with the full schema (from an empty agent frame)."""
    from loganalytics.io.frame import FRAME_SCHEMA

    return score_chunk(pl.DataFrame(schema=FRAME_SCHEMA), tables, window)
