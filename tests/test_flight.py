"""Fly the paper mission on the mock fleet: synchronised start, correction, arrival report.

The bounds here are looser than the figures bench/flight.py measures (README), so that a
loaded CI machine does not fail them; each flight takes seconds at --speedup.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.flight import Flight
from gcs_planner.link import open_links
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import upload_plan
from sitl_mock.fleet import Fleet

from .ports import free_base_port
from .processes import sitl_mock_process

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SPREAD_BOUND_S = 0.6  # bench/flight.py measures well under 0.3 s with correction


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_scenario(), solver="exact")


def fly(plan, wind=(0.0, 0.0), correct=True, speedup=40.0, snapshots=None, start_delay_s=0.0):
    base = free_base_port(4)
    with Fleet(scenario=plan.scenario, base_port=base, speedup=speedup, boot_s=2.0, wind=wind) as fleet:
        links = open_links([f"udpout:127.0.0.1:{fleet.port(v.id)}" for v in plan.scenario.vehicles])
        try:
            reports = upload_plan(plan, links)  # the airspeeds of the wind the plan was made for
            assert all(r.verified for r in reports)
            by_id = {link.vehicle_id: link for link in links}
            missions = {r.vehicle_id: r.mission for r in reports}
            flight = Flight(plan, by_id, missions, correct=correct, start_delay_s=start_delay_s,
                            on_snapshot=None if snapshots is None else snapshots.append)
            report = flight.run()
            truth = {vid: fleet.vehicle(vid) for vid in by_id}
        finally:
            for link in links:
                link.close()
    return report, truth, missions


@pytest.mark.parametrize("wind", [(0.0, 0.0), (0.0, -8.0), (8.0, 0.0)], ids=["still", "north-8", "west-8"])
def test_coalitions_arrive_together_with_correction(plan, wind) -> None:
    """The still-air plan: in wind only the correction (wind from telemetry) keeps them together."""
    snaps: list = []
    report, truth, missions = fly(plan, wind=wind, snapshots=snaps)
    for tid, ids, tot, spread in report.coalitions:
        assert spread is not None and spread <= SPREAD_BOUND_S, (tid, spread)
        for vid in ids:
            # the measured arrival agrees with the mock's own record of reaching the target
            s = truth[vid]
            m = missions[vid]
            start = s.reached_at[m.speed_seq]
            assert report.arrival_s[vid] == pytest.approx(s.reached_at[m.target_seq] - start, abs=1.5)
            if wind == (0.0, 0.0):  # in still air the speed reserve makes up the loiter exit
                assert report.arrival_s[vid] == pytest.approx(tot, abs=8.0)
    phases = {s.phase for s in snaps}
    assert {"arming", "holding", "aligning", "enroute", "done"} <= phases
    d = report.to_dict()
    assert {v["id"] for v in d["vehicles"]} == {1, 2, 3, 4}
    assert all("spread_s" in t for t in d["targets"])


#: Open-loop bound of the tests; bench/flight.py measures the spreads the README quotes.
OPEN_LOOP_BOUND_S = 2.0


@pytest.mark.parametrize(("wind", "hold_s"), [((0.0, 0.0), 0.0), ((0.0, 8.0), 23.0)], ids=["still", "south-8"])
def test_without_correction_the_aligned_push_and_a_wind_plan_keep_them_together(wind, hold_s) -> None:
    """No correction: every vehicle leaves its hold at its start point at the push, and the
    plan (made for the wind) carries the airspeeds that hold the planned ground speeds."""
    planned = plan_mission(load_scenario(), solver="exact", wind_en=wind)
    report, truth, missions = fly(planned, wind=wind, correct=False, start_delay_s=hold_s)
    assert not report.correcting
    for tid, ids, tot, spread in report.coalitions:
        assert spread is not None and spread <= OPEN_LOOP_BOUND_S, (tid, spread)
        for vid in ids:
            s, m = truth[vid], missions[vid]
            # the start point (again, right after the speed command) is reached at the push
            assert s.reached_at[m.speed_seq + 1] - s.reached_at[m.speed_seq] <= 0.5
            assert report.arrival_s[vid] == pytest.approx(tot, abs=5.0)


def test_upload_fly_json_from_the_cli(tmp_path: Path) -> None:
    fig = tmp_path / "arrivals.png"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_planner", "upload", "--vehicles", "4", "--fly", "--speedup", "40",
         "--json", "--solver", "exact", "--plot", str(fig)],
        capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    d = json.loads(proc.stdout)
    assert d["correction"] is True
    assert all(v["arrival_s"] > 0 for v in d["vehicles"])
    assert all(t["spread_s"] <= SPREAD_BOUND_S for t in d["targets"])
    assert fig.read_bytes()[:4] == b"\x89PNG"
    # stderr is not a terminal: the dashboard prints plain periodic lines there, not escapes
    assert "phase=enroute" in proc.stderr and "\x1b[" not in proc.stderr
    for vid in range(1, 5):
        assert f"uav {vid} tgt" in proc.stderr


def test_connect_to_a_separate_sitl_mock_in_wind(tmp_path: Path) -> None:
    base = free_base_port(4)
    with sitl_mock_process(base, "--scenario", str(ROOT / "missions" / "paper-4v2t.json"),
                           "--wind-mps", "6,-5", "--speedup", "40", "--boot-s", "1"):
        urls = [a for k in range(1, 5) for a in ("--connect", f"udpout:127.0.0.1:{base + k}")]
        proc = subprocess.run(
            # --no-fence: the mission's straight climb-out to 1000 m (not part of the plan) drifts in
            # this wind into T8's keep-out disc, and the fence rightly sends vehicle 1 home (docs/fence.md)
            [sys.executable, "-m", "gcs_planner", "upload", *urls, "--wind", "6,-5", "--fly", "--json",
             "--solver", "exact", "--no-fence"],
            capture_output=True, text=True, cwd=ROOT, timeout=240)
        assert proc.returncode == 0, proc.stderr[-2000:]
        d = json.loads(proc.stdout)
        assert all(t["spread_s"] <= SPREAD_BOUND_S for t in d["targets"]), d


def test_ctrl_c_leaves_every_vehicle_loitering() -> None:
    import signal

    from sitl_mock import Mode

    sc = load_scenario()
    base = free_base_port(4)
    with Fleet(scenario=sc, base_port=base, speedup=30, boot_s=0.5) as fleet:
        urls = [a for v in sc.vehicles for a in ("--connect", f"udpout:127.0.0.1:{base + v.id}")]
        proc = subprocess.Popen([sys.executable, "-m", "gcs_planner", "upload", *urls, "--fly",
                                 "--solver", "exact"], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert fleet.wait_for(lambda f: all(f.vehicle(v.id).reached for v in sc.vehicles)
                                  and any(len(f.vehicle(v.id).reached) > 4 for v in sc.vehicles),
                                  timeout=120), "the fleet never got under way"
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        assert proc.returncode == 130, err[-1500:]
        assert "LOITER" in err.strip().splitlines()[-1] and "Traceback" not in err
        assert fleet.wait_for(lambda f: all(f.vehicle(v.id).mode is Mode.LOITER for v in sc.vehicles),
                              timeout=10)
