"""Heading, speed, acceleration and steering from noisy positions.

NGSIM carries positions (and a speed and acceleration) but no heading or steering. Positions
are smoothed per vehicle with a Savitzky-Golay fit (a local polynomial of order ``polyorder`` over
``window`` samples); speed and acceleration are its first and second derivatives. Heading and
steer come from one of two estimators (``Smoothing.heading``):

- ``"displacement"`` (the default): the heading at a sample is the direction of the chord of the
  smoothed path between the nearest samples before and after it that lie at least
  ``min_distance`` m apart (the span grows symmetrically, one sample per side at a time, up to
  ``max_span_s``); where the vehicle has not moved that far within the span (a standstill, a crawl)
  the heading is held from the nearest sample that has one. The curvature is the heading change
  between the ends of a chord of at least ``steer_distance`` m divided by its length, and
  ``steer = tan(delta) = L * curvature``. Position noise of standard deviation ``sigma`` gives a
  heading error of about ``sqrt(2) sigma / min_distance`` whatever the speed, where a velocity
  direction's error grows like ``sigma / (v T)``: at 1 m/s in a 1.5 s window the old estimate
  turned 0.15 m of noise into 0.1 rad and, through ``1 / v^2``, into steer estimates four times
  the spec's bound (docs/events.md has the measurement);
- ``"savgol"`` (the previous estimator): ``heading = atan2(y', x')``, ``yaw rate = (x' y'' - y' x'') /
  (x'^2 + y'^2)``, ``steer = L * yaw_rate / v`` from the Savitzky-Golay derivatives, below ``min_speed``
  heading carried from the nearest moving sample and steer 0.

Windows never straddle a gap in the frame sequence or another vehicle: each run of
consecutive frames ("segment") is filtered on its own. Near a segment's ends the window is
shifted inward and the polynomial evaluated off-centre (scipy's ``mode="interp"``); a segment
shorter than the window uses one window as long as the segment (order reduced to fit); a
one-sample segment gets zero derivatives. Headings are held across gaps within a vehicle (0 =
along the road when a vehicle never moves far enough). Steer estimates beyond ``max_steer`` are
clipped and counted. Nothing here produces NaN from finite input.

The kernels are numba, parallel over vehicles (``prange``); ``engine="numpy"`` is a vectorized
reference of the Savitzky-Golay estimator (one ``scipy.ndimage.correlate1d`` per derivative).
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numba
import numpy as np

DEFAULT_WINDOW = 15  # samples (1.5 s at 10 Hz)
DEFAULT_POLYORDER = 3
DEFAULT_MIN_SPEED = 1.0  # m/s
DEFAULT_MAX_STEER = 1.0  # |tan delta| (45 deg), beyond any road car's lock
DEFAULT_HEADING = "displacement"
DEFAULT_MIN_DISTANCE = 4.0  # m of travel a heading chord spans at least (about a car length)
DEFAULT_STEER_DISTANCE = 10.0  # m of travel a curvature chord spans at least
DEFAULT_MAX_SPAN_S = 10.0  # s: the longest chord; slower than min_distance / max_span_s (0.4 m/s) holds the heading
HEADINGS = ("displacement", "savgol")


@dataclasses.dataclass(frozen=True)
class Smoothing:
    """Filter settings, recorded in the frame's metadata."""

    window: int = DEFAULT_WINDOW
    polyorder: int = DEFAULT_POLYORDER
    min_speed: float = DEFAULT_MIN_SPEED
    max_steer: float = DEFAULT_MAX_STEER
    wheelbase: float | None = None  # None: ConceptSpec().wheelbase
    heading: str = DEFAULT_HEADING
    min_distance: float = DEFAULT_MIN_DISTANCE
    steer_distance: float = DEFAULT_STEER_DISTANCE
    max_span_s: float = DEFAULT_MAX_SPAN_S

    def __post_init__(self) -> None:
        if self.heading not in HEADINGS:
            raise ValueError(f"heading estimator must be one of {', '.join(HEADINGS)}, got {self.heading!r}")
        for name in ("min_distance", "steer_distance", "max_span_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if int(self.window) != self.window or self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"smoothing window must be an odd integer >= 3, got {self.window}")
        if not 1 <= self.polyorder < self.window:
            raise ValueError(f"polyorder must be in [1, window), got {self.polyorder}")
        if not (math.isfinite(self.min_speed) and self.min_speed > 0):
            raise ValueError(f"min_speed must be positive, got {self.min_speed}")

    def resolved_wheelbase(self) -> float:
        if self.wheelbase is not None:
            return float(self.wheelbase)
        from loganalytics.spec import ConceptSpec

        return ConceptSpec().wheelbase

    def to_meta(self, dt: float) -> dict:
        return {
            "filter": "savitzky-golay",
            "window_samples": self.window,
            "window_s": round(self.window * dt, 9),
            "polyorder": self.polyorder,
            "min_speed_m_s": self.min_speed,
            "max_abs_steer": self.max_steer,
            "wheelbase_m": self.resolved_wheelbase(),
            "edges": "window shifted inside each gap-free segment (scipy mode='interp')",
            "heading": self.heading,
            **({"heading_min_distance_m": self.min_distance, "steer_min_distance_m": self.steer_distance,
                "max_span_s": self.max_span_s} if self.heading == "displacement" else {}),
        }


@lru_cache(maxsize=64)
def savgol_matrix(window: int, polyorder: int, deriv: int) -> np.ndarray:
    """(window, window) matrix M: ``M[o] @ samples`` is the ``deriv``-th derivative (per sample
    step) at window position ``o`` of the order-``polyorder`` least-squares polynomial."""
    p = min(polyorder, window - 1)
    half = max((window - 1) / 2.0, 0.5)
    z = (np.arange(window) - (window - 1) / 2.0) / half  # in [-1, 1] for conditioning
    vander = z[:, None] ** np.arange(p + 1)[None, :]
    pinv = np.linalg.pinv(vander)  # (p+1, window)
    q = np.arange(p + 1)
    falling = np.ones(p + 1)
    for k in range(deriv):
        falling = falling * (q - k)
    power = np.clip(q - deriv, 0, None)
    basis = np.where(q >= deriv, falling * z[:, None] ** power, 0.0)  # (window, p+1)
    out = basis @ pinv / half**deriv
    out.setflags(write=False)
    return out


def segments(group: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: start and end (exclusive) of its gap-free run. Rows sorted by (group, frame)."""
    n = len(frame)
    brk = np.ones(n, dtype=bool)
    if n > 1:
        brk[1:] = (group[1:] != group[:-1]) | (frame[1:] - frame[:-1] != 1)
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:], n)
    seg = np.cumsum(brk) - 1
    return starts[seg], ends[seg]


def _apply(values: np.ndarray, start: np.ndarray, end: np.ndarray, window: int, polyorder: int,
           derivs: tuple[int, ...]):
    """Savitzky-Golay derivatives of ``values`` (per sample step), one segment at a time.

    Rows whose centred window lies inside their segment (nearly all) use one correlation with
    the centre coefficients over the whole array; only the rows near a segment's ends (and short
    segments) gather their own off-centre coefficients.
    """
    from scipy.ndimage import correlate1d

    n = len(values)
    idx = np.arange(n)
    length = end - start
    w_row = np.minimum(length, window)
    half = window // 2
    ws = np.where(length >= window, np.clip(idx - half, start, end - window), start)
    off = idx - ws
    interior = (length >= window) & (off == half)
    out = []
    for d in derivs:
        centre = savgol_matrix(window, polyorder, d)[half]
        res = correlate1d(values, centre, mode="nearest") if n else np.zeros(0)
        res[~interior] = 0.0
        out.append(res)
    edge = np.flatnonzero(~interior)
    for w in np.unique(w_row[edge]):
        rows = edge[w_row[edge] == w]
        if w < 2:
            continue  # one-sample segments: derivatives 0, value itself
        for k, d in enumerate(derivs):
            m = savgol_matrix(int(w), polyorder, d)[off[rows]]  # (rows, w)
            acc = np.zeros(len(rows))
            for j in range(int(w)):
                acc += m[:, j] * values[ws[rows] + j]
            out[k][rows] = acc
    for k, d in enumerate(derivs):
        if d == 0:
            single = w_row < 2
            out[k][single] = values[single]
    return out


def _carry(values: np.ndarray, valid: np.ndarray, first: np.ndarray, last: np.ndarray, default: float) -> np.ndarray:
    """Fill invalid entries from the nearest valid one inside [first, last] (previous first)."""
    n = len(values)
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(valid, idx, -1))
    nxt = np.minimum.accumulate(np.where(valid, idx, n)[::-1])[::-1]
    out = np.full(n, default, dtype=float)
    use_prev = (prev >= first) & (prev >= 0)
    use_next = ~use_prev & (nxt < last)
    out[use_prev] = values[prev[use_prev]]
    out[use_next] = values[nxt[use_next]]
    out[valid] = values[valid]
    return out


@dataclasses.dataclass(frozen=True)
class Kinematics:
    heading: np.ndarray  # rad
    speed: np.ndarray  # m/s, |(x', y')|
    accel: np.ndarray  # m/s^2, d speed / dt
    steer: np.ndarray  # tan(delta)
    n_segments: int
    n_gaps: int  # breaks inside one vehicle's frame sequence
    n_single: int  # one-sample segments
    n_steer_clipped: int  # |steer| estimates above max_steer (noise at low speed), clipped


def _coefficient_tables(window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray]:
    """(window+1, window, window) tables: [w, o, j] = coefficient of sample j for the 1st / 2nd
    derivative at position o of a w-sample window (w < 2 rows stay zero)."""
    c1 = np.zeros((window + 1, window, window))
    c2 = np.zeros((window + 1, window, window))
    for w in range(2, window + 1):
        c1[w, :w, :w] = savgol_matrix(w, polyorder, 1)
        c2[w, :w, :w] = savgol_matrix(w, polyorder, 2)
    return c1, c2


@numba.njit(inline="always")
def _segment_end(frame, s, g1):
    """End (exclusive) of the gap-free segment that starts at row ``s`` of a vehicle whose rows end at ``g1``:
    the first row whose frame does not follow the previous row's by exactly 1."""
    e = s + 1
    while e < g1 and frame[e] - frame[e - 1] == 1:
        e += 1
    return e


@numba.njit(inline="always")
def _window_start(i, s, e, window):
    """First row of row ``i``'s Savitzky-Golay window inside segment ``[s, e)``: centred on ``i``, shifted
    inward near the ends; the segment's start when the segment is shorter than ``window``."""
    if e - s >= window:
        return min(max(i - window // 2, s), e - window)
    return s


@numba.njit(inline="always")
def _hold_heading(heading, valid, g0, g1):
    """Headings of a vehicle's rows ``[g0, g1)`` that are not ``valid``, in place: the previous valid row's, and
    before the first valid row that row's (unchanged where no row is valid)."""
    last = -1
    for i in range(g0, g1):
        if valid[i]:
            if last < 0:
                for k in range(g0, i):
                    heading[k] = heading[i]
            last = i
        elif last >= 0:
            heading[i] = heading[last]


@numba.njit(inline="always")
def _chord(xs, ys, i, s, e, min_distance, max_span):
    """``(lo, hi)``: the shortest span around ``i`` inside ``[s, e)`` whose chord is >= ``min_distance``,
    grown one sample per side at a time (one side once the other hits the segment's end); ``(-1, -1)``
    when no span of at most ``max_span`` samples reaches it."""
    lo = i
    hi = i
    while True:
        grew = False
        if lo > s:
            lo -= 1
            grew = True
        if hi < e - 1:
            hi += 1
            grew = True
        if np.hypot(xs[hi] - xs[lo], ys[hi] - ys[lo]) >= min_distance:
            return lo, hi
        if not grew or hi - lo >= max_span:
            return -1, -1


@numba.njit(cache=True, nogil=True, parallel=True)
def _displacement_kernel(starts, frame, x, y, c0, window, min_distance, steer_distance, max_span, wheelbase,
                         max_steer):
    """Heading (rad) and steer (tan delta) of rows sorted by (vehicle, frame), and the smoothed positions.

    ``starts`` (n_vehicles + 1,) are the first rows of each vehicle; ``c0`` the Savitzky-Golay value
    coefficients ``[w, o, j]`` of :func:`_coefficient_tables`. Returns ``(heading, steer, n_clipped, xs, ys)``;
    see the module docstring for the estimator.
    """
    n = x.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    heading = np.zeros(n)
    steer = np.zeros(n)
    valid = np.zeros(n, dtype=np.bool_)
    clipped = np.zeros(starts.shape[0] - 1, np.int64)
    for g in numba.prange(starts.shape[0] - 1):
        g0, g1 = starts[g], starts[g + 1]
        s = g0
        while s < g1:  # one gap-free segment [s, e)
            e = _segment_end(frame, s, g1)
            w = min(e - s, window)
            for i in range(s, e):  # the smoothed positions of the segment (one sample: itself)
                if w < 2:
                    xs[i] = x[i]
                    ys[i] = y[i]
                    continue
                ws = _window_start(i, s, e, window)
                o = i - ws
                ax = 0.0
                ay = 0.0
                for j in range(w):
                    ax += c0[w, o, j] * x[ws + j]
                    ay += c0[w, o, j] * y[ws + j]
                xs[i] = ax
                ys[i] = ay
            for i in range(s, e):
                lo, hi = _chord(xs, ys, i, s, e, min_distance, max_span)
                if lo >= 0:
                    heading[i] = np.arctan2(ys[hi] - ys[lo], xs[hi] - xs[lo])
                    valid[i] = True
            for i in range(s, e):
                if not valid[i]:
                    continue
                lo, hi = _chord(xs, ys, i, s, e, steer_distance, max_span)
                if lo < 0 or not (valid[lo] and valid[hi]):
                    continue
                turn = heading[hi] - heading[lo]
                turn = np.arctan2(np.sin(turn), np.cos(turn))
                st = wheelbase * turn / np.hypot(xs[hi] - xs[lo], ys[hi] - ys[lo])
                if st > max_steer or st < -max_steer:
                    clipped[g] += 1
                    st = max_steer if st > 0 else -max_steer
                steer[i] = st
            s = e
        _hold_heading(heading, valid, g0, g1)
    return heading, steer, clipped.sum(), xs, ys


def _fused_kernel():
    """The numba kernel of :func:`estimate` (compiled on first use, cached on disk)."""
    global _FUSED
    if _FUSED is None:
        import numba

        @numba.njit(cache=True, nogil=True, parallel=True)
        def fused(group, frame, x, y, c1, c2, window, dt, min_speed, wheelbase, max_steer):
            n = len(x)
            heading = np.zeros(n)
            speed = np.zeros(n)
            accel = np.zeros(n)
            steer = np.zeros(n)
            moving = np.zeros(n, dtype=np.bool_)
            # vehicles (runs of one group) are independent: one parallel task each
            n_groups = 0
            for i in range(n):
                if i == 0 or group[i] != group[i - 1]:
                    n_groups += 1
            starts = np.empty(n_groups + 1, np.int64)
            g = 0
            for i in range(n):
                if i == 0 or group[i] != group[i - 1]:
                    starts[g] = i
                    g += 1
            starts[n_groups] = n
            seg_count = np.zeros(n_groups, np.int64)
            single_count = np.zeros(n_groups, np.int64)
            clip_count = np.zeros(n_groups, np.int64)
            for g in numba.prange(n_groups):
                g0, g1 = starts[g], starts[g + 1]
                s = g0
                while s < g1:  # one gap-free segment [s, e)
                    e = _segment_end(frame, s, g1)
                    seg_count[g] += 1
                    if e - s == 1:
                        single_count[g] += 1
                    w = min(e - s, window)
                    for i in range(s, e):
                        ws = _window_start(i, s, e, window)
                        o = i - ws
                        vx = 0.0
                        vy = 0.0
                        ax = 0.0
                        ay = 0.0
                        for j in range(w):
                            a1 = c1[w, o, j]
                            a2 = c2[w, o, j]
                            vx += a1 * x[ws + j]
                            vy += a1 * y[ws + j]
                            ax += a2 * x[ws + j]
                            ay += a2 * y[ws + j]
                        vx /= dt
                        vy /= dt
                        ax /= dt * dt
                        ay /= dt * dt
                        v = np.hypot(vx, vy)
                        speed[i] = v
                        if v >= min_speed:
                            moving[i] = True
                            heading[i] = np.arctan2(vy, vx)
                            accel[i] = (vx * ax + vy * ay) / v
                            st = wheelbase * (vx * ay - vy * ax) / (v * v * v)
                            if st > max_steer or st < -max_steer:
                                clip_count[g] += 1
                                st = max_steer if st > 0 else -max_steer
                            steer[i] = st
                    s = e
                _hold_heading(heading, moving, g0, g1)  # not moving: from the nearest moving sample
            return (heading, speed, accel, steer, seg_count.sum(), n_groups, single_count.sum(),
                    clip_count.sum())

        _FUSED = fused
    return _FUSED


_FUSED = None


def estimate(group: np.ndarray, frame: np.ndarray, x: np.ndarray, y: np.ndarray, dt: float,
             smoothing: Smoothing = Smoothing(),
             *, engine: str = "numba") -> Kinematics:
    """Smoothed kinematics for rows sorted by (group, frame). ``group`` identifies a vehicle
    (any integer code), ``frame`` is the integer sample index, ``x``/``y`` in m, ``dt`` in s.

    ``engine="numba"``: one fused pass (the default); ``"numpy"``: the vectorized reference
    implementation (the tests check that both agree)."""
    group = np.ascontiguousarray(group, dtype=np.int64)
    frame = np.ascontiguousarray(frame, dtype=np.int64)
    x = np.ascontiguousarray(x, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if engine == "numba":
        c1, c2 = _coefficient_tables(smoothing.window, smoothing.polyorder)
        heading, speed, accel, steer, n_seg, n_groups, n_single, n_clip = _fused_kernel()(
            group, frame, x, y, c1, c2, smoothing.window, float(dt), float(smoothing.min_speed),
            smoothing.resolved_wheelbase(), float(smoothing.max_steer))
        if smoothing.heading == "displacement":
            heading, steer, n_clip = displacement_heading(group, frame, x, y, dt, smoothing)
        return Kinematics(heading=heading, speed=speed, accel=accel, steer=steer, n_segments=int(n_seg),
                          n_gaps=int(n_seg - n_groups), n_single=int(n_single), n_steer_clipped=int(n_clip))
    if engine != "numpy":
        raise ValueError(f"engine must be 'numba' or 'numpy', got {engine!r}")
    if smoothing.heading != "savgol":
        raise ValueError("the numpy reference engine implements heading='savgol' only")
    start, end = segments(group, frame)
    w, p = smoothing.window, smoothing.polyorder
    vx, ax = _apply(x, start, end, w, p, (1, 2))
    vy, ay = _apply(y, start, end, w, p, (1, 2))
    vx, vy, ax, ay = vx / dt, vy / dt, ax / dt**2, ay / dt**2
    speed = np.hypot(vx, vy)
    moving = speed >= smoothing.min_speed
    # the same vehicle, across gaps: first/last row of the group
    n = len(frame)
    gbrk = np.ones(n, dtype=bool)
    if n > 1:
        gbrk[1:] = group[1:] != group[:-1]
    gstarts = np.flatnonzero(gbrk)
    gends = np.append(gstarts[1:], n)
    gid = np.cumsum(gbrk) - 1
    heading = _carry(np.arctan2(vy, vx), moving, gstarts[gid], gends[gid], 0.0)
    safe = np.where(moving, speed, 1.0)
    steer = np.where(moving, smoothing.resolved_wheelbase() * (vx * ay - vy * ax) / safe**3, 0.0)
    n_clipped = int(np.count_nonzero(np.abs(steer) > smoothing.max_steer))
    steer = np.clip(steer, -smoothing.max_steer, smoothing.max_steer)
    accel = np.where(moving, (vx * ax + vy * ay) / safe, 0.0)
    seg_starts = np.flatnonzero(start == np.arange(len(start)))
    return Kinematics(
        heading=heading, speed=speed, accel=accel, steer=steer,
        n_segments=len(seg_starts), n_gaps=len(seg_starts) - len(gstarts),
        n_single=int(np.count_nonzero(end[seg_starts] - seg_starts == 1)),
        n_steer_clipped=n_clipped,
    )


def smoothed_positions(group: np.ndarray, frame: np.ndarray, x: np.ndarray, y: np.ndarray,
                       smoothing: Smoothing = Smoothing()) -> tuple[np.ndarray, np.ndarray]:
    """The Savitzky-Golay fit of ``x``, ``y`` at every row (rows sorted by (group, frame); per segment; numpy)."""
    start, end = segments(np.asarray(group), np.asarray(frame))
    (xs,) = _apply(np.asarray(x, dtype=float), start, end, smoothing.window, smoothing.polyorder, (0,))
    (ys,) = _apply(np.asarray(y, dtype=float), start, end, smoothing.window, smoothing.polyorder, (0,))
    return xs, ys


def _value_coefficients(window: int, polyorder: int) -> np.ndarray:
    """(window+1, window, window): [w, o, j] = coefficient of sample j for the fitted value at position o."""
    c0 = np.zeros((window + 1, window, window))
    for w in range(2, window + 1):
        c0[w, :w, :w] = savgol_matrix(w, polyorder, 0)
    return c0


def displacement_heading(group: np.ndarray, frame: np.ndarray, x: np.ndarray, y: np.ndarray, dt: float,
                         smoothing: Smoothing = Smoothing()) -> tuple[np.ndarray, np.ndarray, int]:
    """``(heading, steer, n_clipped)`` of the displacement estimator (module docstring) for rows sorted by
    (group, frame); ``dt`` (s) converts ``max_span_s`` to samples."""
    group = np.ascontiguousarray(group, dtype=np.int64)
    frame = np.ascontiguousarray(frame, dtype=np.int64)
    if group.size == 0:
        return np.zeros(0), np.zeros(0), 0
    starts = np.append(np.flatnonzero(np.r_[True, group[1:] != group[:-1]]), group.size).astype(np.int64)
    max_span = max(2, round(smoothing.max_span_s / dt))
    heading, steer, n_clip, _, _ = _displacement_kernel(
        starts, frame, np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64),
        _value_coefficients(smoothing.window, smoothing.polyorder), smoothing.window, float(smoothing.min_distance),
        float(smoothing.steer_distance), max_span, smoothing.resolved_wheelbase(), float(smoothing.max_steer))
    return heading, steer, int(n_clip)
