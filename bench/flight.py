"""Arrival spread of the paper mission flown on the mock fleet, over seeds and wind.

    python bench/flight.py [--seeds 3] [--wind 0,8] [--speedup 50] [--still-air-plan] [--no-align]
                           [--clock real|sim] [--loss 0.0]
    python bench/flight.py --autopilot px4 [--seeds 1] [--reserve 0.3] [--speedup 4] [--log-dir DIR]
                           [--corrected-only]
    python bench/flight.py --autopilot arduplane [--seeds 3] [--wind 0,8] [--open-loop] ...
    python bench/flight.py --loss-seeds 20

``--loss-seeds N`` flies issue 13's paper flight exactly as
``tests/test_flight_sim.py::test_the_paper_flight_in_8_mps_wind_with_20_percent_loss_arrives_together``
does (simulated clock, 8 m/s from the west, still-air plan, 20 % loss each way), once per loss
seed 0..N-1, and prints per seed each coalition's spread, its members' distance from its TOT
and the CPU seconds of the flight; it exits 1 if any seed breaks the test's bounds.

``--autopilot arduplane`` runs ``bench/flight_arduplane.py`` (its options follow): the same
missions on four ArduPlane SITL instances and on the mock, side by side, through the CLI.

``--autopilot px4`` flies ``missions/px4-sih-4v2t.json`` on four PX4 SITL SIH airplanes instead
(``gcs_planner.sitl.start_px4``, instances 0-3, fresh each run, in still air, SIH at
``--speedup`` (PX4_SIM_SPEED_FACTOR; default here 4: two minutes a run, six in real time),
with the landing opt-in and the plan's ``--reserve``.

The plan is made for the wind the fleet flies in (``plan --wind``: ground-speed windows
every heading allows, an airspeed per leg); with ``--still-air-plan`` it is not, and only
the correction (which estimates the wind from telemetry) can make up for it. The start is
the aligned push of ``gcs_planner.hold`` unless ``--no-align`` (then every vehicle leaves
its hold wherever it is). For each wind speed, wind direction (N, E, S, W) and seed (which
sets how long the fleet keeps holding first, so the holds are entered at other phases),
the plan is flown twice on a fresh in-process mock fleet: without and with in-flight speed
correction. With ``--clock sim`` the fleet and the ground station run in one process on one
simulated clock (tests/harness, optionally ``--loss`` on the in-memory pipes): deterministic
and several times faster than real time at ``--speedup``. Prints per run the per-coalition spread (max minus min arrival time, seconds of
the vehicles' clock) and a median / max table of the spreads.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_planner.link import open_links  # noqa: E402
from gcs_planner.plan import plan_mission  # noqa: E402
from gcs_planner.runner import fly  # noqa: E402
from gcs_planner.scenario import load_scenario  # noqa: E402
from gcs_planner.upload import upload_plan  # noqa: E402
from sitl_mock.fleet import Fleet  # noqa: E402


def fly_sim(plan, wind: tuple[float, float], correct: bool, delay_s: float, align: bool,
            loss: float) -> list[float]:
    """The same flight on the simulated clock (tests/harness), in this process."""
    from sitl_mock.link import FaultModel
    from tests.harness import SimWorld

    fleet = Fleet(scenario=plan.scenario, realtime=False, boot_s=0, wind=wind, step_s=0.1)
    world = SimWorld(fleet, faults=FaultModel(loss=loss, seed=1), step_s=0.1)
    links = world.open_links()
    reports = upload_plan(plan, links)
    assert all(r.verified for r in reports), [r.error for r in reports]
    by_id = {link.vehicle_id: link for link in links}
    missions = {r.vehicle_id: r.mission for r in reports}
    report = fly(plan, by_id, missions, correct=correct, start_delay_s=delay_s, align=align,
                 snapshot_every_s=1.0)
    return [spread for _, _, _, spread in report.coalitions]


def main_loss_seeds(seeds: int) -> int:
    """The paper flight of tests/test_flight_sim.py, once per loss seed (see the docstring)."""
    import time

    from tests.test_flight_sim import ON_TOT_S, SPREAD_BOUND_S, check_against_truth, paper_flight

    plan = plan_mission(load_scenario(), solver="exact")
    failed, cpus = [], []
    for seed in range(seeds):
        cpu = time.process_time()
        report, truth, missions, _ = paper_flight(plan, loss_seed=seed)
        cpus.append(time.process_time() - cpu)
        spreads = [s for *_, s in report.coalitions]
        off = [max(abs(report.arrival_s[v] - tot) for v in ids) for _, ids, tot, _ in report.coalitions]
        ok = all(s is not None and s <= SPREAD_BOUND_S for s in spreads) and max(off) <= ON_TOT_S
        try:
            check_against_truth(report, truth, missions)
        except AssertionError:
            ok = False
        if not ok:
            failed.append(seed)
        print(f"loss seed {seed:2d}: spreads " + ", ".join(f"{s:.3f}" for s in spreads)
              + " s; off the TOT " + ", ".join(f"{o:.3f}" for o in off)
              + f" s; CPU {cpus[-1]:.2f} s; {'ok' if ok else 'FAILED'}", flush=True)
    print(f"\n{seeds - len(failed)} of {seeds} seeds within the test's bounds; CPU median "
          f"{statistics.median(cpus):.2f} s, max {max(cpus):.2f} s" + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0


def fly_once(plan, wind: tuple[float, float], correct: bool, delay_s: float, speedup: float,
             base_port: int, align: bool) -> list[float]:
    sc = plan.scenario
    with Fleet(scenario=sc, base_port=base_port, speedup=speedup, boot_s=0, wind=wind) as fleet:
        links = open_links([f"udpout:127.0.0.1:{fleet.port(v.id)}" for v in sc.vehicles])
        try:
            reports = upload_plan(plan, links)
            assert all(r.verified for r in reports), [r.error for r in reports]
            by_id = {link.vehicle_id: link for link in links}
            missions = {r.vehicle_id: r.mission for r in reports}
            report = fly(plan, by_id, missions, correct=correct, start_delay_s=delay_s, align=align)
        finally:
            for link in links:
                link.close()
    return [spread for _, _, _, spread in report.coalitions]


def fly_px4_once(plan, correct: bool, reserve: float, speedup: float = 1.0,
                 log: Path | None = None) -> list[float]:
    """One flight of ``plan`` on fresh PX4 SITL instances (one per vehicle), stopped afterwards
    (with ``log``, its flight log written there, as ``gcs-plan upload --fly --log`` does)."""
    from gcs_planner.flightlog import FlightLog
    from gcs_planner.sitl import start_px4
    from gcs_planner.upload import UploadOptions

    sc = plan.scenario
    with start_px4(sc, speedup=speedup) as fleet:
        fleet.wait_ready(30.0)
        links = open_links(fleet.urls, timeout_s=30.0)
        try:
            reports = upload_plan(plan, links, options=UploadOptions(allow_no_landing=True))
            assert all(r.verified for r in reports), [r.error for r in reports]
            by_id = {link.vehicle_id: link for link in links}
            with FlightLog.open(log) if log is not None else contextlib.nullcontext() as flight_log:
                report = fly(plan, by_id, {r.vehicle_id: r.mission for r in reports}, correct=correct,
                             on_snapshot=None if flight_log is None else flight_log.write)
        finally:
            for link in links:
                link.close()
    return [spread for _, _, _, spread in report.coalitions]


def main_px4(seeds: int, reserve: float, speedup: float, log_dir: Path | None = None,
             corrected_only: bool = False) -> None:
    plan = plan_mission(load_scenario("px4-sih-4v2t"), solver="exact", reserve=reserve)
    rows: dict[bool, list[float]] = {}
    for seed in range(seeds):
        for correct in (True,) if corrected_only else (False, True):
            log = None if log_dir is None else log_dir / f"px4-run{seed}-{'on' if correct else 'off'}.jsonl"
            spreads = fly_px4_once(plan, correct, reserve, speedup, log)
            rows.setdefault(correct, []).extend(spreads)
            print(f"px4 run {seed} speedup {speedup:g} reserve {reserve:g} correction {'on ' if correct else 'off'}: spreads "
                  + ", ".join(f"{s:.2f}" for s in spreads) + " s", flush=True)
    print("\n| autopilot | correction | runs x coalitions | median spread (s) | max spread (s) |")
    print("|---|---|---|---|---|")
    for correct, spreads in sorted(rows.items()):
        print(f"| PX4 SITL SIH | {'on' if correct else 'off'} | {len(spreads)} | "
              f"{statistics.median(spreads):.2f} | {max(spreads):.2f} |")


def main() -> None:
    if sys.argv[1:3] == ["--autopilot", "arduplane"]:
        from bench.flight_arduplane import main as main_arduplane

        sys.argv = [sys.argv[0], *sys.argv[3:]]
        return main_arduplane()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--wind", default="0,8", help="wind speeds, m/s, comma-separated")
    ap.add_argument("--speedup", type=float, default=None, help="default 50 (the mock), 4 (PX4 SITL)")
    ap.add_argument("--base-port", type=int, default=26540)
    ap.add_argument("--still-air-plan", action="store_true", help="plan without the wind")
    ap.add_argument("--no-align", action="store_true", help="start without the aligned push")
    ap.add_argument("--clock", choices=["real", "sim"], default="real",
                    help="real: UDP in real time at --speedup; sim: one process, simulated clock")
    ap.add_argument("--loss", type=float, default=0.0, help="with --clock sim: datagram loss each way")
    ap.add_argument("--autopilot", choices=["mock", "px4", "arduplane"], default="mock",
                    help="arduplane: first on the command line, then bench/flight_arduplane.py's options")
    ap.add_argument("--reserve", type=float, default=0.3, help="with --autopilot px4: the plan's reserve")
    ap.add_argument("--loss-seeds", type=int, default=None,
                    help="fly the test suite's paper flight (20 %% loss) once per loss seed 0..N-1")
    ap.add_argument("--log-dir", type=Path, default=None,
                    help="with --autopilot px4: write each flight's log (--log) into this folder")
    ap.add_argument("--corrected-only", action="store_true",
                    help="with --autopilot px4: only the flights with correction")
    args = ap.parse_args()
    if args.loss_seeds is not None:
        sys.exit(main_loss_seeds(args.loss_seeds))
    if args.autopilot == "px4":
        main_px4(args.seeds, args.reserve, args.speedup or 4.0, args.log_dir, args.corrected_only)
        return
    args.speedup = args.speedup or 50.0
    scenario = load_scenario()
    rows: dict[tuple[float, bool], list[float]] = {}
    port = args.base_port
    for speed in (float(w) for w in args.wind.split(",")):
        directions = [(0.0, 0.0)] if speed == 0 else [(0.0, speed), (speed, 0.0), (0.0, -speed), (-speed, 0.0)]
        for wind in directions:
            plan = plan_mission(scenario, solver="exact",
                                wind_en=(0.0, 0.0) if args.still_air_plan else wind)
            for seed in range(args.seeds):
                delay = float(np.random.default_rng(seed).uniform(0.0, 60.0))
                for correct in (False, True):
                    port += 100
                    if args.clock == "sim":
                        spreads = fly_sim(plan, wind, correct, delay, not args.no_align, args.loss)
                    else:
                        spreads = fly_once(plan, wind, correct, delay, args.speedup, port, not args.no_align)
                    rows.setdefault((speed, correct), []).extend(spreads)
                    print(f"wind {wind} seed {seed} hold +{delay:4.1f} s correction "
                          f"{'on ' if correct else 'off'}: spreads "
                          + ", ".join(f"{s:.2f}" for s in spreads) + " s", flush=True)
    print(f"\nplan for the wind: {not args.still_air_plan}; aligned push: {not args.no_align}")
    print("\n| wind (m/s) | correction | runs x coalitions | median spread (s) | max spread (s) |")
    print("|---|---|---|---|---|")
    for (speed, correct), spreads in sorted(rows.items()):
        print(f"| {speed:g} | {'on' if correct else 'off'} | {len(spreads)} | "
              f"{statistics.median(spreads):.2f} | {max(spreads):.2f} |")


if __name__ == "__main__":
    main()
