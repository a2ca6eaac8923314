"""What separation costs: the 4D check alone at 4-64 vehicles, and the whole separation
step (fans, layers, check) inside planning, against the rest of planning in the same run.

    python bench/separation.py [--repeats 5] [--sizes 4,8,16,32,64] [--plan-64]

The check alone runs on synthetic trajectories in a 60 km x 60 km area (R = 286 m,
38-48 m/s): "coalitions", N routes of 4 legs from the west edge to N/4 targets on the east
edge in coalitions of 4 (as the planner's routes run, 25-35 min of flight), and "tangle",
N routes of 5 legs between random points all over the area (a stress case: every pair
crosses several times, flights of up to 1.6 h). The planning rows time ``separation.separate`` on the planner's own
output (before separation) for each bundled scenario, and with ``--plan-64`` for a
64-vehicle, 16-target scenario: the stage's own time in ``plan_mission``'s ``timing_ms``
against the rest of the same plans. Medians over the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_planner.plan import plan_mission  # noqa: E402
from gcs_planner.scenario import bundled_scenarios, load_scenario, parse_scenario  # noqa: E402
from gcs_planner.separation import Trajectory, altitude_layers, closest_approaches  # noqa: E402
from gcs_planner.smoothing import smooth  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(out)


def coalition_routes(n: int, seed: int = 0) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    targets = rng.uniform(2000, 58000, max(1, n // 4))
    trajs = []
    for i in range(n):
        y0, yt = rng.uniform(1000, 59000), targets[i // 4 % len(targets)]
        xs = np.sort(rng.uniform(8000, 52000, 3))
        ys = np.clip(np.linspace(y0, yt, 5)[1:4] + rng.normal(0, 4000, 3), 1000, 59000)
        w = np.vstack([[2000, y0], np.stack([xs, ys], axis=1), [58000, yt]])
        trajs.append(Trajectory(i + 1, smooth(w, 286.0), float(rng.uniform(38, 48)), 1000.0, 296.0))
    return trajs


def tangle(n: int, seed: int = 0) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    trajs = []
    for i in range(n):
        w = np.vstack([[rng.uniform(0, 2000), rng.uniform(0, 60000)], rng.uniform(5000, 55000, (4, 2)),
                       [rng.uniform(58000, 60000), rng.uniform(0, 60000)]])
        trajs.append(Trajectory(i + 1, smooth(w, 286.0), float(rng.uniform(38, 48)), 1000.0, 296.0))
    return trajs


def check(trajs: list[Trajectory], horizontal_m: float = 300.0) -> None:
    ca = closest_approaches(trajs, exact_below_m=3 * horizontal_m)
    close = ca.horizontal_m < horizontal_m
    altitude_layers(len(trajs), ca.pairs[close], ca.horizontal_m[close], 32, allow_conflicts=True)


def big_scenario(n_v: int = 64, n_t: int = 16, seed: int = 0):
    rng = np.random.default_rng(seed)
    size = 60000.0
    return parse_scenario({
        "name": f"bench-{n_v}v{n_t}t", "origin": {"lat": 47.4, "lon": 8.5}, "area_m": [0, 0, size, size],
        "altitude_m": 1000.0,
        "threats": [{"id": f"T{k}", "x": float(x), "y": float(y), "power": 1.0}
                    for k, (x, y) in enumerate(rng.uniform(8000, 52000, (30, 2)))],
        "vehicles": [{"id": i + 1, "x": float(rng.uniform(1000, 4000)), "y": float(rng.uniform(1000, 59000)),
                      "v_min": 30.0, "v_max": 50.0, "max_turn_rate_deg_s": 10.0} for i in range(n_v)],
        "targets": [{"id": j + 1, "x": float(rng.uniform(56000, 59000)), "y": float(rng.uniform(1000, 59000)),
                     "uavs_required": n_v // n_t} for j in range(n_t)],
    })


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", default="4,8,16,32,64")
    ap.add_argument("--plan-64", action="store_true", help="also plan a 64-vehicle scenario (slow)")
    args = ap.parse_args()

    print(f"medians of {args.repeats} runs\n")
    print("| vehicles | pairs | coalitions: longest flight (s) | check + layers (ms) "
          "| tangle: longest flight (s) | check + layers (ms) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in (int(x) for x in args.sizes.split(",")):
        row = f"| {n} | {n * (n - 1) // 2} |"
        for make in (coalition_routes, tangle):
            trajs = make(n)
            ms = median_ms(lambda t=trajs: check(t), args.repeats)
            row += f" {max(t.arrival_s for t in trajs):.0f} | {ms:.1f} |"
        print(row)

    scenarios = [load_scenario(p) for p in bundled_scenarios()]
    if args.plan_64:
        scenarios.append(big_scenario())
    print("\n| scenario | vehicles | the rest of planning (ms) | separation (ms) | separation / the rest "
          "| fans | layers |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for sc in scenarios:
        plans = [plan_mission(sc, solver="exact", allow_conflicts=True) for _ in range(args.repeats)]
        ms = statistics.median(p.timing_ms["separation"] for p in plans)
        before = statistics.median(p.timing_ms["total"] - p.timing_ms["separation"] for p in plans)
        rep = plans[-1].separation
        print(f"| {sc.name} | {len(sc.vehicles)} | {before:.1f} | {ms:.1f} | {ms / before:.3f} | "
              f"{len(rep.fans)} | {rep.layers} |")


if __name__ == "__main__":
    main()
