"""Heading and steer errors of the two estimators on synthetic congested logs with NGSIM-like noise (docs/events.md).

    PYTHONPATH=$PWD python docs/figures/heading_noise.py

Truth: tests/test_io_kinematics.py's ``congested_log`` (stop-and-go 0-12 m/s, an in-lane weave, one lane change
per vehicle), 200 vehicles x 120 s at 10 Hz; positions plus white Gaussian noise of standard deviation sigma on
x and y. Times are the median of 5 runs each, on the same machine in the same process (a ratio, not a benchmark).
"""
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from loganalytics.io.kinematics import Smoothing, estimate
from test_io_kinematics import congested_log

truth = congested_log(n_vehicles=200, seconds=120.0, seed=7)
slow, moving = truth["v"] < 3.0, truth["v"] > 0.5
print("| sigma (m) | estimator | p99.9 abs(steer) | p99 steer error (v > 0.5 m/s) | p99 heading error (v < 3 m/s) "
      "| max heading error | time (ratio to savgol) |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for sigma in (0.01, 0.02, 0.03):
    rng = np.random.default_rng(1)
    x = truth["x"] + rng.normal(0, sigma, truth["x"].size)
    y = truth["y"] + rng.normal(0, sigma, truth["y"].size)
    times = {}
    for heading in ("savgol", "displacement"):
        sm = Smoothing(heading=heading)
        estimate(truth["group"], truth["frame"], x, y, 0.1, sm)  # compile, warm caches
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            k = estimate(truth["group"], truth["frame"], x, y, 0.1, sm)
            runs.append(time.perf_counter() - t0)
        times[heading] = statistics.median(runs)
        err = np.abs(np.angle(np.exp(1j * (k.heading - truth["heading"]))))
        print(f"| {sigma:.2f} | {heading} | {np.quantile(np.abs(k.steer), 0.999):.3f} | "
              f"{np.quantile(np.abs(k.steer - truth['steer'])[moving], 0.99):.4f} | {np.quantile(err[slow], 0.99):.4f} "
              f"| {err.max():.3f} | {times[heading] / times['savgol']:.1f} |")
print(f"rows: {truth['x'].size:,}; savgol median {times['savgol'] * 1e3:.1f} ms (shared 2-core machine)")
