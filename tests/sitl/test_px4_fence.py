"""The keep-outs on real PX4 SITL (v1.15, SIH airplane): fence and rally points verified as
PX4 stores them, GF_ACTION set in PX4's bytewise parameter encoding and checked back."""

from __future__ import annotations

import os
import shutil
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

from .conftest import px4_free_ids

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]


@pytest.fixture
def px4_vehicle_1(px4_start_script: str):
    """One PX4 instance booted at sitl-4v2t's vehicle 1 start; yields its link URL."""
    script = px4_start_script
    sc = load_scenario("sitl-4v2t")
    lat, lon = to_global(sc.origin, sc.vehicle(1).x, sc.vehicle(1).y)
    instance = px4_free_ids(1)[0] - 1  # PX4 instance I is system id I + 1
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
