"""Planning time per bundled scenario: the planner core in-process, and the whole CLI process.

    python bench/plan.py [--repeats 7] [--solver dpso]

Prints a markdown table of medians over the repeats. The baseline measured in the same run
is a bare ``python -c pass`` start, so the CLI column reads as "times an interpreter start".
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_planner.plan import plan_mission  # noqa: E402
from gcs_planner.scenario import bundled_scenarios, load_scenario  # noqa: E402


def median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--solver", default="dpso")
    args = ap.parse_args()

    def run(*cmd: str) -> None:
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)

    bare = median_s(lambda: run(sys.executable, "-c", "pass"), args.repeats)
    print(f"solver {args.solver}, medians of {args.repeats} runs; "
          f"baseline: bare interpreter start {bare * 1e3:.0f} ms\n")
    print("| scenario | threats | vehicles x targets | routes (ms) | assignment (ms) | core total (ms) "
          "| CLI process (ms) | CLI / bare start |")
    print("|---|---|---|---|---|---|---|---|")
    for path in bundled_scenarios():
        sc = load_scenario(path)
        stages: list[dict] = []
        core = median_s(lambda sc=sc, stages=stages: stages.append(plan_mission(sc, solver=args.solver).timing_ms),
                        args.repeats)
        cli = median_s(lambda p=path: run(sys.executable, "-m", "gcs_planner", "plan", str(p),
                                          "--json", "--solver", args.solver), args.repeats)
        routes = statistics.median(s["routes"] for s in stages)
        assign = statistics.median(s["assignment"] for s in stages)
        print(f"| {sc.name} | {len(sc.threats)} | {len(sc.vehicles)} x {len(sc.targets)} | "
              f"{routes:.0f} | {assign:.0f} | {core * 1e3:.0f} | {cli * 1e3:.0f} | {cli / bare:.1f} |")


if __name__ == "__main__":
    main()
