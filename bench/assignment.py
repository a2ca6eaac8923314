"""Benchmark of the assignment solvers: DPSO against the exact MILP and enumeration.

Run from the repository root::

    python bench/assignment.py            # full run (a few minutes on one core)
    python bench/assignment.py --quick    # fewer instances, for a smoke test

Prints two markdown tables: the agreement of DPSO with the exact optimum on the seeded
random instances of ``random_instance`` (up to 8 vehicles x 4 targets x k = 3), and, per
instance size up to 64 x 16, the median DPSO and MILP times and DPSO's gap to the MILP
optimum (only where the MILP proves optimality within its time limit).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gcs_planner.assignment import InfeasibleError  # noqa: E402
from gcs_planner.assignment.dpso import solve_dpso  # noqa: E402
from gcs_planner.assignment.exact import solve_enumeration  # noqa: E402
from gcs_planner.assignment.milp import solve_milp  # noqa: E402
from gcs_planner.assignment.synthetic import random_instance, random_table  # noqa: E402
from gcs_planner.assignment.table import check_feasible  # noqa: E402

#: (vehicles, targets, seeds): fewer seeds for the large sizes, to keep the run short
SIZES = [(8, 4, 10), (16, 4, 10), (16, 8, 10), (32, 8, 5), (32, 16, 5), (48, 16, 3), (64, 16, 3)]


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def agreement(n: int) -> dict:
    """DPSO (seed = instance seed) and MILP against enumeration on ``n`` random instances."""
    gaps, dpso_t, milp_ok = [], [], 0
    for seed in range(n):
        table = random_instance(seed)
        exact = solve_enumeration(table)
        dpso, t = timed(solve_dpso, table, seed=seed)
        milp = solve_milp(table)
        dpso_t.append(t)
        gaps.append((dpso.objective - exact.objective) / exact.objective)
        milp_ok += abs(milp.objective - exact.objective) <= 1e-9 * exact.objective
    gaps_a = np.array(gaps)
    return {
        "n": n,
        "dpso_exact": int((gaps_a <= 1e-9).sum()),
        "dpso_within_2pct": int((gaps_a <= 0.02).sum()),
        "worst_gap": float(gaps_a.max()),
        "milp_exact": milp_ok,
        "dpso_median_ms": 1e3 * statistics.median(dpso_t),
    }


def sized_table(n_v: int, n_t: int, seed: int):
    """A feasible random table of the given size: odd seeds heterogeneous, some routes missing."""
    rng = np.random.default_rng(10_000 * n_v + 100 * n_t + seed)
    while True:
        table = random_table(rng, n_v, n_t, 3, heterogeneous=seed % 2 == 1, partial=0.2, missing=0.05)
        try:
            check_feasible(table)
            return table
        except InfeasibleError:
            continue


def scaling(sizes, time_limit: float) -> list[dict]:
    rows = []
    for n_v, n_t, n_seeds in sizes:
        d_t, m_t, gaps, optimal, exact_hits = [], [], [], 0, 0
        for seed in range(n_seeds):
            table = sized_table(n_v, n_t, seed)
            dpso, td = timed(solve_dpso, table, seed=seed)
            milp, tm = timed(solve_milp, table, time_limit=time_limit)
            d_t.append(td)
            m_t.append(tm)
            if milp.stats["optimal"]:
                optimal += 1
                gap = (dpso.objective - milp.objective) / milp.objective
                gaps.append(gap)
                exact_hits += gap <= 1e-9
        rows.append(
            {
                "size": f"{n_v} x {n_t} x 3",
                "seeds": n_seeds,
                "dpso_s": statistics.median(d_t),
                "milp_s": statistics.median(m_t),
                "optimal": optimal,
                "gap_median": statistics.median(gaps) if gaps else float("nan"),
                "gap_max": max(gaps) if gaps else float("nan"),
                "exact_hits": exact_hits,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=200, help="random instances for the agreement rate")
    ap.add_argument("--time-limit", type=float, default=60.0, help="MILP time limit per instance, s")
    ap.add_argument("--quick", action="store_true", help="20 instances and one seed per size")
    args = ap.parse_args(argv)
    sizes = [(v, t, 1) for v, t, _ in SIZES] if args.quick else SIZES
    n = 20 if args.quick else args.instances

    t0 = time.perf_counter()
    a = agreement(n)
    print(f"### Agreement on {a['n']} random instances (up to 8 vehicles x 4 targets x k = 3)\n")
    print("| DPSO = optimum | DPSO within 2 % | worst DPSO gap | MILP = enumeration | DPSO median time |")
    print("|---|---|---|---|---|")
    print(
        f"| {a['dpso_exact']}/{a['n']} ({100 * a['dpso_exact'] / a['n']:.1f} %) "
        f"| {a['dpso_within_2pct']}/{a['n']} | {100 * a['worst_gap']:.3f} % "
        f"| {a['milp_exact']}/{a['n']} | {a['dpso_median_ms']:.0f} ms |"
    )
    rows = scaling(sizes, args.time_limit)
    print(f"\n### Scaling (medians over seeds; MILP time limit {args.time_limit:g} s)\n")
    print("| vehicles x targets x k | seeds | DPSO time, s | MILP time, s | MILP optimal | DPSO = MILP | DPSO gap, median | DPSO gap, max |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['size']} | {r['seeds']} | {r['dpso_s']:.3f} | {r['milp_s']:.3f} | {r['optimal']}/{r['seeds']} "
            f"| {r['exact_hits']}/{r['optimal']} | {100 * r['gap_median']:.3f} % | {100 * r['gap_max']:.3f} % |"
        )
    print(f"\nTotal bench time {time.perf_counter() - t0:.0f} s.")


if __name__ == "__main__":
    main()
