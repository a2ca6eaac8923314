"""Benchmark of the assignment solvers: DPSO against the exact MILP and enumeration.

Run from the repository root::

    python bench/assignment.py            # full run (a few minutes on one core)
    python bench/assignment.py --quick    # fewer instances, for a smoke test

Prints three markdown tables: the agreement of DPSO with the exact optimum on the seeded
random instances of ``random_instance`` (up to 8 vehicles x 4 targets x k = 3); per
instance size up to 64 x 16, the median DPSO and MILP times and DPSO's gap to the MILP
optimum (only where the MILP proves optimality within its time limit); and, the issue's
bar, DPSO at 64 x 16 x 3 on ``--seeds64`` seeded tables (a quarter of them loaded: every
target needs 4, no spares): how often it finds the MILP's optimum, and its wall and
process CPU time (the CPU time is what to read on a shared machine). Where the MILP stops
at its time limit, its best solution is the reference (DPSO counts if it is as good or better).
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

#: (vehicles, targets, seeds, loaded): fewer seeds for the large sizes, to keep the run short.
#: ``loaded``: every target needs 4 and no vehicle is spare, all teams heterogeneous.
SIZES = [
    (8, 4, 10, False),
    (16, 4, 10, False),
    (16, 8, 10, False),
    (32, 8, 5, False),
    (32, 16, 5, False),
    (48, 16, 3, False),
    (64, 16, 3, False),
    (64, 16, 3, True),
]


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def agreement(n: int) -> dict:
    """DPSO (seed = instance seed) and MILP against enumeration on ``n`` random instances."""
    gaps, plain_gaps, dpso_t, milp_ok = [], [], [], 0
    for seed in range(n):
        table = random_instance(seed)
        exact = solve_enumeration(table)
        dpso, t = timed(solve_dpso, table, seed=seed)
        milp = solve_milp(table)
        plain = solve_dpso(table, seed=seed, local_search=False, route_polish=False, lp_bound=False)
        plain_gaps.append((plain.objective - exact.objective) / exact.objective)
        dpso_t.append(t)
        gaps.append((dpso.objective - exact.objective) / exact.objective)
        milp_ok += abs(milp.objective - exact.objective) <= 1e-9 * exact.objective
    gaps_a = np.array(gaps)
    plain_a = np.array(plain_gaps)
    return {
        "n": n,
        "dpso_exact": int((gaps_a <= 1e-9).sum()),
        "dpso_within_2pct": int((gaps_a <= 0.02).sum()),
        "worst_gap": float(gaps_a.max()),
        "milp_exact": milp_ok,
        "dpso_median_ms": 1e3 * statistics.median(dpso_t),
        "plain_exact": int((plain_a <= 1e-9).sum()),
        "plain_worst": float(plain_a.max()),
    }


def sized_table(n_v: int, n_t: int, seed: int, loaded: bool = False):
    """A feasible random table of the given size: odd seeds heterogeneous, some routes missing.

    ``loaded``: every target needs ``n_v // n_t`` vehicles (no spares), all heterogeneous.
    """
    rng = np.random.default_rng(10_000 * n_v + 100 * n_t + seed + (1 if loaded else 0) * 7919)
    while True:
        if loaded:
            required = np.full(n_t, n_v // n_t)
            table = random_table(rng, n_v, n_t, 3, required=required, heterogeneous=True, partial=0.2)
        else:
            table = random_table(rng, n_v, n_t, 3, heterogeneous=seed % 2 == 1, partial=0.2, missing=0.05)
        try:
            check_feasible(table)
            return table
        except InfeasibleError:
            continue


def scaling(sizes, time_limit: float, windows_up_to: int) -> list[dict]:
    rows = []
    for n_v, n_t, n_seeds, loaded in sizes:
        d_t, m_t, w_t, saving, gaps, optimal, exact_hits, no_window = [], [], [], [], [], 0, 0, 0
        for seed in range(n_seeds):
            table = sized_table(n_v, n_t, seed, loaded)
            dpso, td = timed(solve_dpso, table, seed=seed)
            milp, tm = timed(solve_milp, table, time_limit=time_limit)
            d_t.append(td)
            m_t.append(tm)
            if milp.stats["optimal"]:
                optimal += 1
                gap = (dpso.objective - milp.objective) / milp.objective
                gaps.append(gap)
                exact_hits += gap <= 1e-9
            if n_v <= windows_up_to:
                try:
                    paper, tw = timed(solve_milp, table, time_limit=time_limit, elongation=False)
                    w_t.append(tw)
                    saving.append((paper.objective - milp.objective) / paper.objective)
                except InfeasibleError:
                    no_window += 1
        rows.append(
            {
                "size": f"{n_v} x {n_t} x 3" + (" loaded" if loaded else ""),
                "seeds": n_seeds,
                "dpso_s": statistics.median(d_t),
                "milp_s": statistics.median(m_t),
                "optimal": optimal,
                "gap_median": statistics.median(gaps) if gaps else float("nan"),
                "gap_max": max(gaps) if gaps else float("nan"),
                "exact_hits": exact_hits,
                "windows_s": statistics.median(w_t) if w_t else float("nan"),
                "saving": statistics.median(saving) if saving else float("nan"),
                "no_window": no_window,
                "windows_run": n_v <= windows_up_to,
            }
        )
    return rows


def at_64x16(n: int) -> dict:
    """DPSO against the MILP optimum on ``n`` seeded 64 x 16 x 3 tables (the last quarter loaded)."""
    wall, cpu, hits, proven, milp_proven = [], [], 0, 0, 0
    for seed in range(n):
        table = sized_table(64, 16, seed, seed >= n - n // 4)
        milp = solve_milp(table)
        opt = milp.objective  # the optimum, or the best the MILP found in its time limit
        milp_proven += bool(milp.stats["optimal"])
        c0 = time.process_time()
        dpso, t = timed(solve_dpso, table, seed=seed)
        cpu.append(time.process_time() - c0)
        wall.append(t)
        hits += dpso.objective <= opt + 1e-9 * opt  # as good as the MILP (or better, where it timed out)
        proven += bool(dpso.stats.get("proven_optimal"))
    return {"n": n, "hits": hits, "proven": proven, "milp_proven": milp_proven, "wall": statistics.median(wall),
            "cpu": statistics.median(cpu), "cpu_max": max(cpu)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=200, help="random instances for the agreement rate")
    ap.add_argument("--time-limit", type=float, default=60.0, help="MILP time limit per instance, s")
    ap.add_argument("--windows-up-to", type=int, default=64, help="run the paper's window form up to this many vehicles")
    ap.add_argument("--quick", action="store_true", help="20 instances and one seed per size")
    ap.add_argument("--seeds64", type=int, default=24, help="seeded 64 x 16 x 3 tables for the DPSO bar")
    ap.add_argument("--only64", action="store_true", help="only the 64 x 16 x 3 table")
    args = ap.parse_args(argv)
    if args.only64:
        print_64(at_64x16(args.seeds64))
        return
    sizes = [(v, t, 1, loaded) for v, t, _, loaded in SIZES] if args.quick else SIZES
    n = 20 if args.quick else args.instances

    t0 = time.perf_counter()
    a = agreement(n)
    print(f"### Agreement on {a['n']} random instances (up to 8 vehicles x 4 targets x k = 3)\n")
    print(
        "| DPSO = optimum | DPSO within 2 % | worst DPSO gap | MILP = enumeration | DPSO median time "
        "| swarm alone = optimum | swarm alone, worst gap |"
    )
    print("|---|---|---|---|---|---|---|")
    print(
        f"| {a['dpso_exact']}/{a['n']} ({100 * a['dpso_exact'] / a['n']:.1f} %) "
        f"| {a['dpso_within_2pct']}/{a['n']} | {100 * a['worst_gap']:.3f} % "
        f"| {a['milp_exact']}/{a['n']} | {a['dpso_median_ms']:.0f} ms "
        f"| {a['plain_exact']}/{a['n']} | {100 * a['plain_worst']:.2f} % |"
    )
    rows = scaling(sizes, args.time_limit, args.windows_up_to)
    print(f"\n### Scaling (medians over seeds; MILP time limit {args.time_limit:g} s)\n")
    print(
        "| vehicles x targets x k | seeds | DPSO, s | MILP, s | MILP optimal | DPSO = MILP "
        "| DPSO gap, median | DPSO gap, max | MILP without elongation, s | elongation saves | no common window |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        windows = (
            f"{r['windows_s']:.3f} | {100 * r['saving']:.2f} % | {r['no_window']}/{r['seeds']}"
            if r["windows_run"]
            else "- | - | -"
        )
        print(
            f"| {r['size']} | {r['seeds']} | {r['dpso_s']:.3f} | {r['milp_s']:.3f} | {r['optimal']}/{r['seeds']} "
            f"| {r['exact_hits']}/{r['optimal']} | {100 * r['gap_median']:.3f} % | {100 * r['gap_max']:.3f} % "
            f"| {windows} |"
        )
    print_64(at_64x16(args.seeds64))
    print(f"\nTotal bench time {time.perf_counter() - t0:.0f} s.")


def print_64(r: dict) -> None:
    print(f"\n### DPSO at 64 x 16 x 3 ({r['n']} seeded tables, {r['n'] // 4} of them loaded)\n")
    print("| DPSO = MILP optimum (or better) | MILP proven optimal | proven optimal by DPSO's bound "
          "| DPSO wall, median | DPSO CPU, median | DPSO CPU, max |")
    print("|---|---|---|---|---|---|")
    print(f"| {r['hits']}/{r['n']} ({100 * r['hits'] / r['n']:.0f} %) | {r['milp_proven']}/{r['n']} "
          f"| {r['proven']}/{r['n']} "
          f"| {r['wall']:.3f} s | {r['cpu']:.3f} s | {r['cpu_max']:.3f} s |")


if __name__ == "__main__":
    main()
