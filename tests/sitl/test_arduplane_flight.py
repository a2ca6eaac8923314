"""Whole flights on real ArduPlane SITL through the real command line: arming (with its prearm
refusals while the EKF settles), takeoff from a home far from the start, the hold, the aligned
push, the in-flight correction, the arrival report; wind; Ctrl-C leaving every vehicle in LOITER.

Bounds here are generous (a flight runs at a speedup that keeps CI short, on a loaded machine);
``bench/flight.py --autopilot arduplane`` carries the figures. The suite flies the wind case
(8 m/s from the west, the plan made for still air, so only the correction's wind estimate
keeps them together). The still-air flight, a subset of what it checks, is the bench's
(``python bench/flight.py --autopilot arduplane --seeds 1 --wind 0``): the suite's two cores
fly these beside the PX4 flight (tests/conftest.py), and every minute counts.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs_planner.scenario import load_scenario
from gcs_planner.sitl import sim_wind_params

from ..flight_story import flight_story

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.slow]
SPEEDUP = 10.0  # four instances take about half a core: the suite flies PX4 beside them (tests/conftest.py)
#: ArduPlane's LOITER custom mode
LOITER = 12


def fly_args(urls: list[str], *extra: str) -> list[str]:
    connect = [a for u in urls for a in ("--connect", u)]
    return [sys.executable, "-m", "gcs_planner", "upload", "sitl-4v2t", *connect, "--fly", "--json",
            "--solver", "exact", "--speedup", f"{SPEEDUP:g}", *extra]


@pytest.mark.timeout(600)
@pytest.mark.parametrize("wind", [(8.0, 0.0)], ids=["8mps-from-west"])
def test_four_arduplanes_take_off_far_from_their_starts_and_arrive_together(arduplane, wind, tmp_path):
    fleet = arduplane(load_scenario("sitl-4v2t"), speedup=SPEEDUP, home="origin",
                      params=sim_wind_params(wind) if any(wind) else None)
    t0 = time.monotonic()
    log = tmp_path / "flight.jsonl"
    out = subprocess.run(fly_args(fleet.urls, "--log", str(log)), cwd=ROOT, capture_output=True, text=True,
                         timeout=560,
                         start_new_session=True)  # its own scheduling group (test_px4_flight.py)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    spreads = {t["id"]: t["spread_s"] for t in report["targets"]}
    assert set(spreads) == {1, 2}
    # generous: a loaded machine slows SITL unevenly (1.9 s seen once with eight instances and a
    # suite beside it; 0.05 s alone); the bench carries the figure
    assert all(s <= 3.0 for s in spreads.values()), (spreads, time.monotonic() - t0, flight_story(log, range(1, 5)))
    arrivals = {v["id"]: v["arrival_s"] for v in report["vehicles"]}
    for t in report["targets"]:  # together, and near the time planned for them
        for vid in t["vehicles"]:
            assert abs(arrivals[vid] - t["tot_s"]) < 0.1 * t["tot_s"]
    # the plain dashboard (stderr is not a terminal) printed in every phase, not only from the push
    printed = {line.split("phase=")[1].split()[0] for line in out.stderr.splitlines() if "phase=" in line}
    assert {"streams", "arming", "holding", "aligning", "enroute", "done"} <= printed, printed


def _modes(fleet) -> dict[int, int]:
    """Each vehicle's custom mode, read on its second MAVLink port (SERIAL1: 5762 + 10 I), so the
    ground station's link (SERIAL0) is not needed."""
    modes = {}
    for v in fleet.vehicles:
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5762 + 10 * v.instance}", source_system=251)
        try:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None, f"vehicle {v.vehicle_id}: no HEARTBEAT on SERIAL1"
            modes[v.vehicle_id] = hb.custom_mode
        finally:
            conn.close()
    return modes


@pytest.mark.timeout(300)
def test_ctrl_c_in_flight_leaves_every_arduplane_in_loiter(arduplane):
    fleet = arduplane(load_scenario("sitl-4v2t"), speedup=SPEEDUP, home="start")
    proc = subprocess.Popen(fly_args(fleet.urls), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 200
        seen = []
        while time.monotonic() < deadline:  # until the vehicles are up and on their way
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if " AUTO " in line:  # a vehicle flying its mission
                break
        assert proc.poll() is None, "".join(seen[-20:])
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err[-2000:]
        assert "LOITER" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert set(_modes(fleet).values()) == {LOITER}
