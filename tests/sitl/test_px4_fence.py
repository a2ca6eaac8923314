"""The keep-outs on real PX4 SITL (v1.15, SIH airplane): fence and rally points verified as
PX4 stores them, GF_ACTION set in PX4's bytewise parameter encoding and checked back."""

from __future__ import annotations

import os
import random
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest

from gcs_planner.fence import FenceAction, breach_at, fence_items, geofence, rally_items
from gcs_planner.keepouts import upload_keepouts
from gcs_planner.link import Download, Link
from gcs_planner.mission import MISSION_TYPE_FENCE, MISSION_TYPE_RALLY, Autopilot, to_global
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario

from .conftest import px4_instance_range

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]


def px4_start_script() -> Path:
    given = os.environ.get("PX4_SITL")
    candidates = [Path(given)] if given else []
    candidates += [p / "shared" / "px4" for p in (ROOT.parent, ROOT.parent.parent)]
    for c in candidates:
        script = c / "start.sh" if c.is_dir() else c.parent / "start.sh"
        if script.is_file():
            return script
    pytest.skip("PX4 SITL not available: set PX4_SITL or put shared/px4 beside the checkout")


def free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.fixture
def px4_vehicle_1():
    """One PX4 instance booted at sitl-4v2t's vehicle 1 start; yields its link URL."""
    script = px4_start_script()
    sc = load_scenario("sitl-4v2t")
    lat, lon = to_global(sc.origin, sc.vehicle(1).x, sc.vehicle(1).y)
    where = px4_instance_range()
    instance = next(i for i in random.sample(where, len(where))
                    if all(free(p) for p in (18570 + i, 24550 + i, 24580 + i)))
    work = tempfile.mkdtemp(prefix="px4-fence-")
    env = dict(os.environ, PX4_HOME_LAT=f"{lat / 1e7:.7f}", PX4_HOME_LON=f"{lon / 1e7:.7f}",
               PX4_HOME_ALT=f"{sc.origin.alt_m}")
    with open(Path(work) / "px4.log", "wb") as log:
        proc = subprocess.Popen([str(script), str(instance), work], env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    try:
        yield f"udpin:127.0.0.1:{24550 + instance}"
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        shutil.rmtree(work, ignore_errors=True)


def test_px4_takes_fence_and_rally_verified_and_gf_action(px4_vehicle_1):
    sc = load_scenario("sitl-4v2t")
    plan = plan_mission(sc, solver="exact")
    fence = geofence(plan)
    with Link(px4_vehicle_1) as link:
        ident = link.wait_vehicle(30.0)
        assert ident.autopilot is Autopilot.PX4
        assert link.wait_ready(30.0)
        rep = upload_keepouts(link, fence_items(plan, fence), rally_items(plan, fence), action=FenceAction.RTL,
                              position_breach=lambda la, lo: breach_at(fence, sc.origin, la, lo))
        assert rep.ok, rep.error
        assert rep.fence_verified and rep.rally_verified and rep.enabled
        assert rep.parameters == {"GF_ACTION": 3.0}  # decoded from PX4's bytewise INT32
        down = Download(ident.system_id, ident.component_id, mission_type=MISSION_TYPE_FENCE)
        assert link.run(down).ok
        assert [(i.command, i.x, i.y, i.param1) for i in down.items] == \
            [(i.command, i.x, i.y, i.param1) for i in fence_items(plan, fence)]
        down = Download(ident.system_id, ident.component_id, mission_type=MISSION_TYPE_RALLY)
        assert link.run(down).ok and len(down.items) == len(plan.assigned)
