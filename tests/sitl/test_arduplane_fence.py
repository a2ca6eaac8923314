"""The keep-outs on real ArduPlane SITL: fence and rally points uploaded and verified on four
vehicles, the fence enabled; one vehicle sent into a keep-out disc breaches and returns."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.fence import FenceAction, check_plan_inside, fence_items, geofence, rally_items
from gcs_planner.keepouts import upload_keepouts
from gcs_planner.link import Link, ParamRead
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import upload_vehicle

from ..fence_flight import fly_into_disc

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]


def test_four_arduplanes_take_mission_fence_and_rally_verified_and_the_fence_enabled(arduplane):
    sc = load_scenario("sitl-4v2t")
    fleet = arduplane(sc, speedup=10)
    connect = [a for u in fleet.urls for a in ("--connect", u)]
    out = subprocess.run([sys.executable, "-m", "gcs_planner", "upload", "sitl-4v2t", *connect, "--vehicles", "4",
                          "--json", "--solver", "exact"], cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["verified"] and doc["fence"]["action"] == "rtl" and doc["fence"]["rally"]
    n_fence = 4 + sum(1 for t in sc.threats if t.radius_m > 0)
    for v in doc["vehicles"]:
        k = v["keepouts"]
        assert v["verified"] and k["error"] is None, k
        assert (k["fence_items"], k["fence_verified"], k["rally_items"], k["rally_verified"]) == (n_fence, True, 4, True)
        assert k["enabled"] and k["parameters"] == {"FENCE_TYPE": 4.0, "FENCE_ACTION": 1.0,
                                                    "FENCE_RET_RALLY": 1.0, "FENCE_ENABLE": 1.0}
    # the parameters as a fresh ground station reads them (SERIAL1: the first client has gone)
    with Link(fleet.urls[0].rsplit(":", 1)[0] + f":{int(fleet.urls[0].rsplit(':', 1)[1]) + 2}") as link:
        ident = link.wait_vehicle()
        read = ParamRead(("FENCE_ENABLE", "FENCE_ACTION"), ident.system_id, ident.component_id)
        link.run(read)
        assert read.values == {"FENCE_ENABLE": 1.0, "FENCE_ACTION": 1.0}


def test_arduplane_sent_into_a_keep_out_disc_reports_the_breach_and_returns(arduplane):
    """Vehicle 1 alone: its mission, the plan's fence and rally points, fence enabled (RTL);
    after takeoff it is repositioned (GUIDED) to a point beyond keep-out S1, so that its leg
crosses the disc: ArduPlane says "Polygon fence
    breached" and switches to RTL (toward the nearest rally point)."""
    sc = load_scenario("sitl-4v2t")
    plan = plan_mission(sc, solver="exact")
    fence = geofence(plan)
    check_plan_inside(plan, fence)
    fleet = arduplane(sc, speedup=20, vehicle_ids=[1])
    with Link(fleet.urls[0]) as link:
        assert link.wait_ready(60.0)
        rep, _ = upload_vehicle(plan, link)
        assert rep.verified, rep.error
        keep = upload_keepouts(link, fence_items(plan, fence), rally_items(plan, fence), action=FenceAction.RTL)
        assert keep.ok and keep.enabled, keep.error
        disc = next(t for t in sc.threats if t.id == "S1")
        texts = fly_into_disc(link, sc.origin, (disc.x, disc.y), disc.radius_m, sc.altitude_m, timeout_s=240.0)
    assert "Polygon fence breached" in texts, texts
