"""Savitzky-Golay kinematics: exact against scipy, circle geometry, gaps, stops, short runs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal

from loganalytics.io.kinematics import Smoothing, _apply, estimate, savgol_matrix, segments


@pytest.mark.parametrize("window,order", [(5, 2), (7, 3), (15, 3)])
def test_matches_scipy_interp_mode_per_segment(window, order):
    rng = np.random.default_rng(window)
    x = rng.normal(size=70)
    start, end = segments(np.zeros(70, int), np.r_[np.arange(45), np.arange(50, 75)])  # a gap after row 45
    for d, got in zip((0, 1, 2), _apply(x, start, end, window, order, (0, 1, 2)), strict=True):
        ref = np.r_[scipy.signal.savgol_filter(x[:45], window, order, deriv=d, mode="interp"),
                    scipy.signal.savgol_filter(x[45:], window, order, deriv=d, mode="interp")]
        np.testing.assert_allclose(got, ref, atol=1e-10)


def test_centre_row_equals_scipy_coefficients():
    np.testing.assert_allclose(savgol_matrix(7, 3, 1)[3], scipy.signal.savgol_coeffs(7, 3, deriv=1, use="dot"),
                               atol=1e-12)


@pytest.mark.parametrize("heading", ["savgol", "displacement"])
def test_circle_heading_speed_steer(heading):
    t = np.arange(300) * 0.1
    radius, v = 80.0, 12.0
    th = v * t / radius
    x, y = radius * np.sin(th), radius * (1 - np.cos(th))
    k = estimate(np.zeros(300, int), np.arange(300), x, y, 0.1, Smoothing(heading=heading))
    if heading == "displacement":
        # a chord at a segment's first or last samples is one-sided: its direction is the tangent at the chord's
        # middle, so it lags by half the turn over the chord (4.8 m / (2 * 80 m) = 0.03 rad); the interior is exact
        err = np.angle(np.exp(1j * (k.heading - th)))
        assert np.abs(err).max() < 4.8 / (2 * radius) + 1e-3
        k = dataclasses.replace(k, heading=k.heading[4:-4], steer=k.steer[9:-9], speed=k.speed[4:-4])
        th, t = th[4:-4], t[4:-4]
    np.testing.assert_allclose(np.angle(np.exp(1j * (k.heading - th))), 0, atol=1e-3)
    np.testing.assert_allclose(k.speed, v, rtol=1e-3)
    np.testing.assert_allclose(k.steer, 2.7 / radius, rtol=2e-2)  # tan(delta) = L * kappa (interior for chords)


def test_gaps_stops_and_single_samples_never_nan():
    # vehicle 0: moves, stops for 3 s, moves on (with a gap); vehicle 1: one sample; vehicle 2: parked
    frames0 = np.r_[np.arange(0, 40), np.arange(60, 100)]
    x0 = np.r_[np.linspace(0, 20, 20), np.full(30, 20.0), np.linspace(20, 40, 30)]
    group = np.r_[np.zeros(80, int), [1], np.full(30, 2)]
    frame = np.r_[frames0, [5], np.arange(30)]
    x = np.r_[x0, [3.0], np.full(30, 7.0)]
    y = np.r_[np.zeros(80), [1.0], np.full(30, -3.0)]
    k = estimate(group, frame, x, y, 0.1, Smoothing(window=7, polyorder=2))
    for arr in (k.heading, k.speed, k.accel, k.steer):
        assert np.isfinite(arr).all()
    assert k.n_gaps == 1 and k.n_single == 1
    assert np.all(k.heading[80:] == 0.0)  # never moving: along the road
    stopped = (k.speed < 1.0) & (group == 0)
    assert stopped.any() and np.all(k.steer[stopped] == 0.0)
    assert np.abs(k.heading[:80]).max() < 1e-6  # straight line: heading carried through the stop


def test_smoothing_validation():
    with pytest.raises(ValueError):
        Smoothing(window=4)
    with pytest.raises(ValueError):
        Smoothing(window=5, polyorder=5)
    assert Smoothing().to_meta(0.1)["window_s"] == 1.5


def test_fused_kernel_matches_numpy_reference():
    rng = np.random.default_rng(11)
    sizes = rng.integers(1, 60, 40)
    group = np.repeat(np.arange(40), sizes)
    frame = np.concatenate([np.cumsum(rng.choice([1, 1, 1, 1, 2, 5], s)) for s in sizes])  # gaps inside vehicles
    x = np.cumsum(rng.uniform(0, 2.0, len(group)))
    y = np.cumsum(rng.normal(0, 0.05, len(group)))
    x[rng.random(len(x)) < 0.2] += 0.0
    # the numpy engine is the reference of the Savitzky-Golay estimator (heading="savgol"); the displacement
    # estimator has its own reference below
    for sm in (Smoothing(heading="savgol"), Smoothing(window=5, polyorder=2, min_speed=8.0, heading="savgol")):
        a = estimate(group, frame, x, y, 0.1, sm)
        b = estimate(group, frame, x, y, 0.1, sm, engine="numpy")
        for name in ("heading", "speed", "accel", "steer"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-8, err_msg=name)
        counts = ("n_segments", "n_gaps", "n_single", "n_steer_clipped")
        assert [getattr(a, c) for c in counts] == [getattr(b, c) for c in counts]


# -- the displacement estimator (default) -------------------------------------------------------------------
def _reference_displacement(group, frame, xs, ys, min_distance, steer_distance, max_span, wheelbase=2.7):
    """The estimator written out with Python loops over plain lists (independent of the numba kernel)."""
    n = len(xs)
    heading, steer, valid = [0.0] * n, [0.0] * n, [False] * n
    rows = list(range(n))
    segs, s = [], 0
    for i in range(1, n + 1):
        if i == n or group[i] != group[i - 1] or frame[i] - frame[i - 1] != 1:
            segs.append((s, i))
            s = i

    def chord(i, s, e, dist):
        lo = hi = i
        while True:
            grew = lo > s or hi < e - 1
            lo, hi = max(lo - 1, s), min(hi + 1, e - 1)
            if math.hypot(xs[hi] - xs[lo], ys[hi] - ys[lo]) >= dist:
                return lo, hi
            if not grew or hi - lo >= max_span:
                return None

    for s, e in segs:
        for i in range(s, e):
            c = chord(i, s, e, min_distance)
            if c:
                heading[i], valid[i] = math.atan2(ys[c[1]] - ys[c[0]], xs[c[1]] - xs[c[0]]), True
        for i in range(s, e):
            c = chord(i, s, e, steer_distance) if valid[i] else None
            if c and valid[c[0]] and valid[c[1]]:
                turn = heading[c[1]] - heading[c[0]]
                turn = math.atan2(math.sin(turn), math.cos(turn))
                steer[i] = max(-1.0, min(1.0, wheelbase * turn / math.hypot(xs[c[1]] - xs[c[0]], ys[c[1]] - ys[c[0]])))
    for g in sorted(set(group)):
        mine = [i for i in rows if group[i] == g]
        ok = [i for i in mine if valid[i]]
        for i in mine:
            if not valid[i]:
                before = [j for j in ok if j < i]
                heading[i] = heading[before[-1]] if before else (heading[ok[0]] if ok else 0.0)
    return np.array(heading), np.array(steer)


def test_displacement_kernel_matches_a_python_reference():
    from loganalytics.io.kinematics import displacement_heading, smoothed_positions

    rng = np.random.default_rng(3)
    sizes = rng.integers(1, 150, 25)
    group = np.repeat(np.arange(25), sizes)
    frame = np.concatenate([np.cumsum(rng.choice([1, 1, 1, 1, 1, 3], s)) for s in sizes])
    speed = np.repeat(rng.choice([0.0, 0.3, 2.0, 15.0], 25), sizes)  # parked, crawling, slow, fast vehicles
    x = np.cumsum(speed * 0.1 + rng.normal(0, 0.02, group.size))
    y = np.cumsum(rng.normal(0, 0.05, group.size))
    sm = Smoothing(window=7, polyorder=2, min_distance=3.0, steer_distance=6.0, max_span_s=4.0)
    heading, steer, _ = displacement_heading(group, frame, x, y, 0.1, sm)
    xs, ys = smoothed_positions(group, frame, x, y, sm)
    ref_h, ref_s = _reference_displacement(group.tolist(), frame.tolist(), xs.tolist(), ys.tolist(), 3.0, 6.0, 40)
    np.testing.assert_allclose(heading, ref_h, atol=1e-12)
    np.testing.assert_allclose(steer, ref_s, atol=1e-12)
    assert np.count_nonzero(steer) > 50 and np.count_nonzero(steer == 0) > 50  # both branches exercised


def congested_log(n_vehicles=20, seconds=60.0, seed=0):
    """Known truth: stop-and-go speeds 0-12 m/s (sinusoid, clipped at 0), a slow in-lane weave (0.1-0.4 m over
    150-300 m) and one 3.66 m lane change over 60 m of travel per vehicle; x is the distance travelled."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 10)) * 0.1
    out = {k: [] for k in ("group", "frame", "x", "y", "v", "heading", "steer")}
    for g in range(n_vehicles):
        v = np.maximum(0.0, 5.0 + 7.0 * np.sin(2 * np.pi * t / rng.uniform(30, 60) + rng.uniform(0, 2 * np.pi)))
        s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
        lam, amp, s_lc = rng.uniform(150, 300), rng.uniform(0.1, 0.4), rng.uniform(0.3, 0.7) * s[-1]
        u = np.clip((s - s_lc) / 60.0, 0, 1)
        du = np.where((s > s_lc) & (s < s_lc + 60.0), 1 / 60.0, 0.0)
        k = 2 * np.pi / lam
        y = amp * np.sin(k * s) + 3.66 * (10 * u**3 - 15 * u**4 + 6 * u**5)
        dy = amp * k * np.cos(k * s) + 3.66 * (30 * u**2 - 60 * u**3 + 30 * u**4) * du
        d2y = -amp * k * k * np.sin(k * s) + 3.66 * (60 * u - 180 * u**2 + 120 * u**3) * du**2
        for key, val in (("group", np.full(t.size, g)), ("frame", np.arange(t.size)), ("x", s), ("y", y), ("v", v),
                         ("heading", np.arctan(dy)), ("steer", 2.7 * d2y / (1 + dy**2) ** 1.5)):
            out[key].append(val)
    return {k: np.concatenate(v) for k, v in out.items()}


NGSIM_LIKE_SIGMA = 0.02  # m, white: the old estimator then shows the raw I-80 figure (p99.9 |steer| 0.2-0.3)


@pytest.mark.parametrize("heading", ["displacement", "savgol"])
def test_noisy_congested_log_heading_and_steer_within_the_spec(heading):
    truth = congested_log()
    rng = np.random.default_rng(1)
    x = truth["x"] + rng.normal(0, NGSIM_LIKE_SIGMA, truth["x"].size)
    y = truth["y"] + rng.normal(0, NGSIM_LIKE_SIGMA, truth["y"].size)
    k = estimate(truth["group"], truth["frame"], x, y, 0.1, Smoothing(heading=heading))
    err = np.abs(np.angle(np.exp(1j * (k.heading - truth["heading"]))))
    slow = truth["v"] < 3.0
    moving = truth["v"] > 0.5
    p999_steer = np.quantile(np.abs(k.steer), 0.999)
    steer_err = np.quantile(np.abs(k.steer - truth["steer"])[moving], 0.99)
    heading_err = np.quantile(err[slow], 0.99)
    if heading == "displacement":
        assert p999_steer < 0.05 and steer_err < 0.01 and heading_err < 0.03 and err.max() < 0.06
    else:  # the previous estimator: what the issue measured on a raw I-80 file (this test guards the change)
        assert p999_steer > 0.15 and heading_err > 0.04  # measured: 0.29 and 0.056


def test_standstill_keeps_the_heading_of_the_approach():
    # 20 s at 8 m/s along heading 0.05 rad, stopped, then on; positions with NGSIM-like noise. A stop shorter than
    # max_span_s is bridged by chords from the approach to the departure; a longer one holds the last heading.
    for stop_s, bridged in ((8.0, True), (30.0, False)):
        t = np.arange(int((40 + stop_s) * 10)) * 0.1
        v = np.where((t >= 20) & (t < 20 + stop_s), 0.0, 8.0)
        s = np.concatenate([[0.0], np.cumsum(v[1:] * 0.1)])
        rng = np.random.default_rng(4)
        x = s * np.cos(0.05) + rng.normal(0, NGSIM_LIKE_SIGMA, t.size)
        y = s * np.sin(0.05) + rng.normal(0, NGSIM_LIKE_SIGMA, t.size)
        k = estimate(np.zeros(t.size, int), np.arange(t.size), x, y, 0.1)
        stopped = (t > 21) & (t < 19 + stop_s)
        assert np.abs(k.heading - 0.05).max() < 0.02 and np.abs(k.steer[stopped]).max() < 0.005
        middle = (t > 30) & (t < 10 + stop_s)  # more than 5 s (half the span) from either end of the stop
        if not bridged:
            assert np.ptp(k.heading[middle]) == 0.0 and np.all(k.steer[middle] == 0.0)


def test_the_kernels_smoothed_positions_equal_the_numpy_savitzky_golay():
    from loganalytics.io.kinematics import _displacement_kernel, _value_coefficients, smoothed_positions

    rng = np.random.default_rng(5)
    sizes = rng.integers(1, 60, 30)
    group = np.repeat(np.arange(30), sizes)
    frame = np.concatenate([np.cumsum(rng.choice([1, 1, 1, 2], s)) for s in sizes])
    x, y = rng.normal(size=group.size).cumsum(), rng.normal(size=group.size).cumsum()
    starts = np.append(np.flatnonzero(np.r_[True, group[1:] != group[:-1]]), group.size).astype(np.int64)
    *_, xs, ys = _displacement_kernel(starts, frame.astype(np.int64), x, y, _value_coefficients(15, 3), 15, 4.0, 10.0,
                                      100, 2.7, 1.0)
    ref_x, ref_y = smoothed_positions(group, frame, x, y, Smoothing())
    np.testing.assert_allclose(xs, ref_x, atol=1e-9)
    np.testing.assert_allclose(ys, ref_y, atol=1e-9)


def test_shared_segment_walk_matches_the_numpy_segments_and_windows():
    """The numba kernels' one segment walk (``_segment_end``, ``_window_start``) against the numpy reference's
    ``segments`` and its window starts, on a gap-heavy sequence with one-sample and shorter-than-window runs."""
    from loganalytics.io.kinematics import _segment_end, _window_start

    rng = np.random.default_rng(3)
    n, window = 400, 7
    group = np.sort(rng.integers(0, 12, n))
    frame = np.cumsum(rng.choice([1, 1, 1, 1, 2, 5], n))
    start, end = segments(group, frame)
    got_start, got_end, got_ws = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    vehicle = np.append(np.flatnonzero(np.r_[True, group[1:] != group[:-1]]), n)
    for g0, g1 in zip(vehicle[:-1], vehicle[1:], strict=True):
        s = g0
        while s < g1:
            e = _segment_end(frame, s, g1)
            got_start[s:e], got_end[s:e] = s, e
            got_ws[s:e] = [_window_start(i, s, e, window) for i in range(s, e)]
            s = e
    np.testing.assert_array_equal(got_start, start)
    np.testing.assert_array_equal(got_end, end)
    assert (end - start == 1).any() and ((end - start > 1) & (end - start < window)).any()
    idx = np.arange(n)
    want_ws = np.where(end - start >= window, np.clip(idx - window // 2, start, end - window), start)  # as _apply
    np.testing.assert_array_equal(got_ws, want_ws)
