"""Smoothing benchmark: time per route and how exactly the length is matched.

Run from the repository root: ``python bench/smoothing.py``. Random routes are random
walks of n legs; "long" legs are 1-15 R plus the transitions' footprints (every corner
fits at its root), "mixed" legs are 0.3-15 R (some legs shorter than their transitions).
Prints, per family and size, the median time of ``smooth`` and of ``Path.sample(50)``,
the share of routes matched to 1e-9, the worst relative length error, and the worst
deviation from the route in R.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path as FsPath

import numpy as np

sys.path.insert(0, str(FsPath(__file__).resolve().parents[1]))

from gcs_planner.smoothing import max_deviation, smooth, transition_footprint  # noqa: E402

RADIUS = 286.5  # 50 m/s at 10 deg/s, the paper scenario's vehicles


def route(rng: np.random.Generator, n_legs: int, family: str) -> np.ndarray:
    turns = rng.uniform(-0.8 * math.pi, 0.8 * math.pi, n_legs - 1)
    th = rng.uniform(-math.pi, math.pi) + np.concatenate([[0.0], np.cumsum(turns)])
    if family == "long":
        feet = np.concatenate([[0.0], [transition_footprint(b, RADIUS) for b in turns], [0.0]])
        legs = feet[:-1] + feet[1:] + rng.uniform(1.0, 15.0, n_legs) * RADIUS
    else:
        legs = rng.uniform(0.3, 15.0, n_legs) * RADIUS
    steps = legs[:, None] * np.column_stack([np.cos(th), np.sin(th)])
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def main() -> None:
    rng = np.random.default_rng(7)
    print(f"R = {RADIUS} m, 200 routes per row")
    print(
        "| legs | family | smooth ms (median) | sample(50) ms | matched to 1e-9 | worst rel. error | worst deviation / R |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n_legs in (2, 8, 32):
        for family in ("long", "mixed"):
            t_smooth, t_sample, errs, devs = [], [], [], []
            for _ in range(200):
                w = route(rng, n_legs, family)
                t0 = time.perf_counter()
                path = smooth(w, RADIUS)
                t1 = time.perf_counter()
                path.sample(50.0)
                t2 = time.perf_counter()
                t_smooth.append(t1 - t0)
                t_sample.append(t2 - t1)
                length = float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
                errs.append(abs(path.length_m / length - 1.0))
                devs.append(max_deviation(path, w, spacing_m=RADIUS / 20) / RADIUS)
            exact = sum(e <= 1e-9 for e in errs) / len(errs)
            print(
                f"| {n_legs} | {family} | {1e3 * statistics.median(t_smooth):.2f} | "
                f"{1e3 * statistics.median(t_sample):.2f} | {100 * exact:.1f} % | "
                f"{max(errs):.1e} | {max(devs):.3f} |"
            )


if __name__ == "__main__":
    main()
