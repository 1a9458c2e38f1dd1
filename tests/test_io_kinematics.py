"""Savitzky-Golay kinematics: exact against scipy, circle geometry, gaps, stops, short runs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from loganalytics.io.kinematics import Smoothing, _apply, estimate, savgol_matrix, segments


@pytest.mark.parametrize("window,order", [(5, 2), (7, 3), (15, 3)])
def test_matches_scipy_interp_mode_per_segment(window, order):
    rng = np.random.default_rng(window)
    x = rng.normal(size=70)
    start, end = segments(np.zeros(70, int), np.r_[np.arange(45), np.arange(50, 75)])  # a gap after row 45
    for d, got in zip((0, 1, 2), _apply(x, start, end, window, order, (0, 1, 2))):
        ref = np.r_[scipy.signal.savgol_filter(x[:45], window, order, deriv=d, mode="interp"),
                    scipy.signal.savgol_filter(x[45:], window, order, deriv=d, mode="interp")]
        np.testing.assert_allclose(got, ref, atol=1e-10)


def test_centre_row_equals_scipy_coefficients():
    np.testing.assert_allclose(savgol_matrix(7, 3, 1)[3], scipy.signal.savgol_coeffs(7, 3, deriv=1, use="dot"), atol=1e-12)


def test_circle_heading_speed_steer():
    t = np.arange(300) * 0.1
    radius, v = 80.0, 12.0
    th = v * t / radius
    x, y = radius * np.sin(th), radius * (1 - np.cos(th))
    k = estimate(np.zeros(300, int), np.arange(300), x, y, 0.1)
    np.testing.assert_allclose(np.angle(np.exp(1j * (k.heading - th))), 0, atol=1e-3)
    np.testing.assert_allclose(k.speed, v, rtol=1e-3)
    np.testing.assert_allclose(k.steer, 2.7 / radius, rtol=2e-2)  # tan(delta) = L * kappa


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
    for sm in (Smoothing(), Smoothing(window=5, polyorder=2, min_speed=8.0)):  # the second: many slow rows
        a = estimate(group, frame, x, y, 0.1, sm)
        b = estimate(group, frame, x, y, 0.1, sm, engine="numpy")
        for name in ("heading", "speed", "accel", "steer"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-8, err_msg=name)
        assert (a.n_segments, a.n_gaps, a.n_single, a.n_steer_clipped) == (b.n_segments, b.n_gaps, b.n_single, b.n_steer_clipped)
