"""Planning time: per bundled scenario (core in-process and the whole CLI), and at scale.

    python bench/plan.py [--repeats 7] [--core-repeats 30] [--solver dpso]
    python bench/plan.py --scaling [--repeats 3] [--plot docs/img/plan-scaling.png]

The first form prints a markdown table of medians over the repeats (the in-process core,
which takes milliseconds, over ``--core-repeats`` plans); its baselines, measured
in the same run, are a bare ``python -c pass`` start, so the CLI column reads as "times an
interpreter start", and the import floor (``IMPORT_FLOOR``: the libraries the command
cannot do without), so that what the CLI adds of its own shows. The package's bytecode is
compiled first (``python -m compileall gcs_planner``), as an install leaves it: the
libraries of the floor run from their compiled bytecode, and with ``PYTHONDONTWRITEBYTECODE``
set (as in some sandboxes) the CLI would otherwise compile its ~12k lines on every run. The
CLI and the floor are timed both on the wall and in CPU time (their processes' user + system
time, which other jobs on the machine distort less). ``--scaling`` plans seeded random
scenarios (``bench/scenarios.py``:
vehicles west, targets east, threats between, some with keep-out discs) over threats
22 ... 4000 (4 vehicles x 2 targets) and teams 4 x 2 ... 64 x 16 (1000 threats), each row
in a fresh process so that its peak memory (``ru_maxrss``) is its own; it prints the time
per stage, the process CPU time of the core and the peak memory, fits the exponent of
``time ~ size^p`` on log-log axes and draws the figure.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Stages of ``Plan.timing_ms`` (``search`` is ``routes`` less ``graph``: Yen's k-best), and the total.
STAGES = ("graph", "search", "assignment", "smoothing", "paths", "separation", "total")
#: What ``gcs-plan plan --json`` cannot avoid importing: the DPSO's slot assignments need
#: scipy.optimize's linear_sum_assignment, the routes scipy.spatial and scipy.sparse.csgraph,
#: the scenario's validation pydantic's BaseModel (``import pydantic`` alone defers it), the
#: plan JSON's geofence pymap3d (latitudes, longitudes) and the MAVLink ids of its items
#: (pymavlink's common dialect). The smoothing needs no scipy.optimize, the JSON no rich.
#: It starts and exits as ``gcs-plan`` does (OpenBLAS on one thread, ``gc.freeze()`` last:
#: ``cli.run``), so that the difference is the command's own work.
IMPORT_FLOOR = ("import os; os.environ.setdefault('OPENBLAS_NUM_THREADS', '1'); "
                "import click, numpy, pymap3d, scipy.optimize, scipy.spatial, scipy.sparse.csgraph; "
                "from pydantic import BaseModel; from pymavlink.dialects.v20 import common; import gc; gc.freeze()")
#: Issue 12's bars for the paper scenario: the planner core's median and the whole CLI process's.
PAPER_CORE_BAR_S, PAPER_CLI_BAR_S = 0.010, 0.8
#: (threats, vehicles, targets, vehicles per target)
THREAT_ROWS = [(22, 4, 2, 2), (100, 4, 2, 2), (400, 4, 2, 2), (1000, 4, 2, 2), (2000, 4, 2, 2), (4000, 4, 2, 2)]
TEAM_ROWS = [(1000, 4, 2, 2), (1000, 8, 4, 2), (1000, 16, 8, 2), (1000, 32, 16, 2), (1000, 64, 16, 4)]


def machine_speed_s() -> float:
    """CPU time of a 10M-step pure-Python loop, median of 3: how fast the machine is now (on
    this shared development machine it ranged 0.83-1.6 s over a day, with nothing else running)."""
    def loop() -> None:
        i = 0
        while i < 10_000_000:
            i += 1

    times = []
    for _ in range(3):
        c0 = time.process_time()
        loop()
        times.append(time.process_time() - c0)
    return statistics.median(times)


def median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def median_process_s(cmd: list[str], repeats: int) -> tuple[float, float]:
    """Medians of a command's wall time and of its CPU time (user + system, from the
    children's rusage: less sensitive than the wall to other jobs on the machine)."""
    wall, cpu = [], []
    for _ in range(repeats):
        r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall.append(time.perf_counter() - t0)
        cpu.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return statistics.median(wall), statistics.median(cpu)


def bundled(args: argparse.Namespace) -> None:
    from gcs_planner.plan import plan_mission
    from gcs_planner.scenario import bundled_scenarios, load_scenario

    def run(*cmd: str) -> None:
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)

    run(sys.executable, "-m", "compileall", "-q", "gcs_planner")  # as an install leaves it
    bare = median_s(lambda: run(sys.executable, "-c", "pass"), args.repeats)
    floor, floor_cpu = median_process_s([sys.executable, "-c", IMPORT_FLOOR], args.repeats)
    print(f"solver {args.solver}, medians of {args.repeats} runs ({args.core_repeats} of the in-process core), "
          "the package's bytecode compiled; "
          f"baselines: bare interpreter start {bare * 1e3:.0f} ms, the import floor "
          f"(python -c '{IMPORT_FLOOR}') {floor * 1e3:.0f} ms, {floor_cpu * 1e3:.0f} ms of CPU; "
          f"a 10M-step Python loop {machine_speed_s():.2f} s of CPU\n")
    print("| scenario | threats | vehicles x targets | routes (ms) | assignment (ms) | core total (ms) "
          "| core CPU (ms) | CLI process (ms) | CLI CPU (ms) | CLI / bare start | CLI less the import floor (ms) "
          "| CLI CPU less the floor's (ms) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    paper: tuple[float, float] | None = None  # (core, CLI) of the paper scenario, s
    for path in bundled_scenarios():
        sc = load_scenario(path)
        plan_mission(sc, solver=args.solver)  # warm: first-call costs are not planning
        stages: list[dict] = []
        cpu: list[float] = []

        def once(sc=sc, stages=stages, cpu=cpu) -> None:
            c0 = time.process_time()
            stages.append(plan_mission(sc, solver=args.solver).timing_ms)
            cpu.append(time.process_time() - c0)

        core = median_s(once, args.core_repeats)
        cli, cli_cpu = median_process_s([sys.executable, "-m", "gcs_planner", "plan", str(path),
                                         "--json", "--solver", args.solver], args.repeats)
        routes = statistics.median(s["routes"] for s in stages)
        assign = statistics.median(s["assignment"] for s in stages)
        print(f"| {sc.name} | {len(sc.threats)} | {len(sc.vehicles)} x {len(sc.targets)} | "
              f"{routes:.1f} | {assign:.1f} | {core * 1e3:.1f} | {statistics.median(cpu) * 1e3:.1f} "
              f"| {cli * 1e3:.0f} | {cli_cpu * 1e3:.0f} | {cli / bare:.1f} | {(cli - floor) * 1e3:.0f} "
              f"| {(cli_cpu - floor_cpu) * 1e3:.0f} |")
        if sc.name == "paper-4v2t":
            paper = (core, cli)
    if paper is not None:
        core, cli = paper
        verdict = "met" if core <= PAPER_CORE_BAR_S and cli <= PAPER_CLI_BAR_S else "NOT met"
        print(f"\npaper-4v2t against issue 12's bars: core {core * 1e3:.1f} ms (bar {PAPER_CORE_BAR_S * 1e3:.0f}), "
              f"CLI {cli * 1e3:.0f} ms (bar {PAPER_CLI_BAR_S * 1e3:.0f}): {verdict}")


def one_row(spec: str, repeats: int, solver: str) -> None:
    """Plan one random scenario ``threats,vehicles,targets,per_target`` and print JSON (child process)."""
    from bench.scenarios import random_scenario
    from gcs_planner.plan import plan_mission

    n, v, t, per = map(int, spec.split(","))
    runs = []
    for seed in range(repeats):
        sc = random_scenario(seed + 1, n, v, t, per)
        c0, t0 = time.process_time(), time.perf_counter()
        plan = plan_mission(sc, solver=solver, allow_conflicts=True)  # dense teams need > 8 layers
        runs.append({**plan.timing_ms, "search": plan.timing_ms["routes"] - plan.timing_ms["graph"],
                     "wall": (time.perf_counter() - t0) * 1e3,
                     "cpu": (time.process_time() - c0) * 1e3, "objective": plan.objective})
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    print(json.dumps({"spec": [n, v, t, per], "median": med, "peak_mb": peak_mb, "runs": len(runs)}))


def fit_exponent(x: list[float], y: list[float]) -> float:
    """Slope of log y against log x (least squares): the p of y ~ x^p."""
    import numpy as np

    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def scaling(args: argparse.Namespace) -> None:
    def row(spec: tuple[int, int, int, int]) -> dict:
        out = subprocess.run([sys.executable, __file__, "--row", ",".join(map(str, spec)),
                              "--repeats", str(args.repeats), "--solver", args.solver],
                             cwd=ROOT, check=True, capture_output=True, text=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    bare = median_s(lambda: subprocess.run([sys.executable, "-c", "import numpy, scipy.sparse"],
                                           check=True, capture_output=True), 3)
    print(f"solver {args.solver}; medians over {args.repeats} seeded scenarios per row; every row in "
          f"a fresh process (a bare interpreter with numpy and scipy.sparse starts in {bare * 1e3:.0f} ms; "
          f"a 10M-step Python loop takes {machine_speed_s():.2f} s of CPU)\n")
    head = ("| threats | vehicles x targets (per target) | " + " | ".join(f"{s} (ms)" for s in STAGES)
            + " | core CPU (ms) | peak memory (MB) |")
    print(head)
    print("|" + "---|" * (len(STAGES) + 4))
    results: dict[str, list[dict]] = {"threats": [], "teams": []}
    for key, rows in (("threats", THREAT_ROWS), ("teams", TEAM_ROWS)):
        for spec in rows:
            r = row(spec)
            results[key].append(r)
            n, v, t, per = spec
            m = r["median"]
            print(f"| {n} | {v} x {t} ({per}) | " + " | ".join(f"{m[s]:.1f}" for s in STAGES)
                  + f" | {m['cpu']:.1f} | {r['peak_mb']:.0f} |", flush=True)
    th = [r for r in results["threats"] if r["spec"][0] >= 100]
    tm = results["teams"]
    p_threats = fit_exponent([r["spec"][0] for r in th], [r["median"]["total"] for r in th])
    p_threats_cpu = fit_exponent([r["spec"][0] for r in th], [r["median"]["cpu"] for r in th])
    pairs = [r["spec"][1] * r["spec"][2] for r in tm]
    p_teams = fit_exponent(pairs, [r["median"]["total"] for r in tm])
    p_teams_cpu = fit_exponent(pairs, [r["median"]["cpu"] for r in tm])
    print(f"\nfitted exponents (log-log least squares): total time ~ threats^{p_threats:.2f} "
          f"(CPU ^{p_threats_cpu:.2f}, 100-4000 threats, 4 x 2); "
          f"~ (vehicles x targets)^{p_teams:.2f} (CPU ^{p_teams_cpu:.2f}, 1000 threats)")
    if args.plot:
        draw(results, Path(args.plot), p_threats_cpu, p_teams_cpu)
        print(f"figure written to {args.plot}")


def draw(results: dict, out: Path, p_threats: float, p_teams: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), dpi=110)
    for ax, key, xlabel, p in ((axes[0], "threats", "threats (4 vehicles x 2 targets)", p_threats),
                               (axes[1], "teams", "vehicles x targets (1000 threats)", p_teams)):
        rows = results[key]
        x = [r["spec"][0] if key == "threats" else r["spec"][1] * r["spec"][2] for r in rows]
        for stage, style in zip((*STAGES, "cpu"), ("-o", "-s", "-^", "-v", "-x", "-P", "-D", "--D"), strict=True):
            y = [max(r["median"][stage], 1e-3) for r in rows]
            label = {"cpu": "total, process CPU", "total": "total, wall"}.get(stage, stage)
            ax.loglog(x, y, style, label=label, lw=2.2 if stage in ("total", "cpu") else 1.2)
        mem = ax.twinx()
        mem.plot(x, [r["peak_mb"] for r in rows], ":", color="0.4", label="peak memory")
        mem.set_ylabel("peak memory (MB)")
        mem.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("time (ms)")
        ax.set_title(f"CPU total ~ x^{p:.2f}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("gcs-plan: planning time per stage and peak memory (bench/plan.py --scaling)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=None, help="runs per row (default 7, or 3 with --scaling)")
    ap.add_argument("--core-repeats", type=int, default=30, help="in-process plans per scenario (default 30)")
    ap.add_argument("--solver", default="dpso")
    ap.add_argument("--scaling", action="store_true", help="random scenarios of growing size")
    ap.add_argument("--plot", default=str(ROOT / "docs" / "img" / "plan-scaling.png"),
                    help="figure of --scaling (empty: none)")
    ap.add_argument("--row", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.row:
        one_row(args.row, args.repeats or 1, args.solver)
    elif args.scaling:
        args.repeats = args.repeats or 3
        scaling(args)
    else:
        args.repeats = args.repeats or 7
        bundled(args)


if __name__ == "__main__":
    main()
