"""Fence and rally points through the real link to the mock fleet (sitl_mock, ArduPilot mode):
verified, enabled, refused cleanly; a vehicle sent across a keep-out disc breaches and returns.

The fast twin of tests/sitl/test_arduplane_fence.py. Every socket is on 127.0.0.1; every wait is
bounded; fleets and links are closed.
"""

from __future__ import annotations

import dataclasses
import json
import threading

import pytest

from gcs_planner.fence import Circle, FenceAction, fence_items, geofence, rally_items
from gcs_planner.keepouts import upload_fleet_keepouts
from gcs_planner.link import open_links
from gcs_planner.mission import Autopilot
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import UploadOptions, upload_plan

from .cli_runs import gcs_plan
from .fence_flight import fly_into_disc
from .ports import free_base_port

Fleet = pytest.importorskip("sitl_mock.fleet").Fleet
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("sitl-4v2t")


@pytest.fixture(scope="module")
def plan(scenario):
    return plan_mission(scenario, solver="exact")


def run_upload(plan, fleet, options=None, events=None, **kw):
    """Missions then keep-outs on the four vehicles; ``events`` (if given) gets every keep-out
    progress call as (thread id, vehicle, phase)."""
    links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in (1, 2, 3, 4)])
    try:
        phases: dict[int, set] = {}
        progress = lambda v, p, d, t: phases.setdefault(v, set()).add(p)  # noqa: E731
        reports = upload_plan(plan, links, options=options, progress=progress)

        def keep_progress(v, p, d, t):
            progress(v, p, d, t)
            if events is not None:
                events.append((threading.get_ident(), v, p))

        keep = upload_fleet_keepouts(plan, {lk.vehicle_id: lk for lk in links}, geofence(plan),
                                     progress=keep_progress, **kw)
        return reports, keep, phases, links
    except BaseException:
        for lk in links:
            lk.close()
        raise


@pytest.mark.timeout(60)
def test_fence_and_rally_verified_and_enabled_on_every_vehicle(plan, scenario):
    fence = geofence(plan)
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        events: list = []
        reports, keep, phases, links = run_upload(plan, fleet, action=FenceAction.GUIDED, events=events)
        for lk in links:
            lk.close()
        assert all(r.verified for r in reports)
        # one loop drives all four (issue 13): every call on this thread, and every vehicle's
        # fence under way before any vehicle's is verified
        assert {t for t, _, _ in events} == {threading.get_ident()}
        phases_seen = [(v, p) for _, v, p in events]
        first_verified = min(i for i, (_, p) in enumerate(phases_seen) if p == "fence verified")
        assert {v for v, p in phases_seen[:first_verified] if p == "fence upload"} == {1, 2, 3, 4}
        for k in keep:
            assert k.ok and k.fence_verified and k.rally_verified and k.enabled, k.error
            assert {"fence upload", "fence verified", "rally verified", "fence on"} <= phases[k.vehicle_id]
            ap = fleet.autopilots[k.vehicle_id]
            expect = [Autopilot.ARDUPILOT.stored(it) for it in fence_items(plan, fence)]
            assert [(i.command, i.x, i.y, i.param1) for i in ap.server.fence] == \
                [(i.command, i.x, i.y, i.param1) for i in expect]
            assert len(ap.server.rally) == len(rally_items(plan, fence)) == 4
            assert ap.params["FENCE_ENABLE"][0] == 1.0 and ap.params["FENCE_ACTION"][0] == 6.0
            assert ap.params["FENCE_RET_RALLY"][0] == 1.0
        assert [len(fleet.autopilots[r.vehicle_id].server.items) for r in reports] == [r.items for r in reports]


@pytest.mark.timeout(60)
def test_a_fence_the_vehicle_refuses_fails_that_vehicle_by_name_and_leaves_its_mission(plan, scenario):
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        fleet.autopilots[2].server.max_fence_items = 3  # fewer than the plan's fence needs
        reports, keep, _, links = run_upload(plan, fleet)
        for lk in links:
            lk.close()
        by_id = {k.vehicle_id: k for k in keep}
        assert all(r.verified for r in reports)  # every mission is verified, vehicle 2's too
        assert by_id[2].error.startswith("fence upload refused: MAV_MISSION_NO_SPACE")
        assert not by_id[2].enabled and fleet.autopilots[2].params["FENCE_ENABLE"][0] == 0.0
        assert fleet.autopilots[2].server.fence == [] and len(fleet.autopilots[2].server.items) > 0
        assert all(by_id[v].ok and by_id[v].enabled for v in (1, 3, 4))


@pytest.mark.timeout(60)
def test_a_vehicle_whose_plan_would_touch_the_fence_gets_none_and_is_named(plan, scenario):
    fence = geofence(plan)
    v2 = scenario.vehicle(2)
    bad = dataclasses.replace(fence, exclusions=(*fence.exclusions, Circle(v2.x, v2.y, 50.0, "X")))
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in (1, 2, 3, 4)])
        try:
            keep = upload_fleet_keepouts(plan, {lk.vehicle_id: lk for lk in links}, bad)
        finally:
            for lk in links:
                lk.close()
        by_id = {k.vehicle_id: k for k in keep}
        assert by_id[2].error == "fence not uploaded: its start enters the keep-out disc of threat 'X' (an exclusion fence)"
        assert fleet.autopilots[2].server.fence == [] and fleet.autopilots[2].params["FENCE_ENABLE"][0] == 0.0
        assert all(by_id[v].ok and by_id[v].enabled for v in (1, 3, 4))


@pytest.mark.timeout(60)
def test_a_position_outside_the_fence_for_a_moment_does_not_refuse_it(plan, scenario):
    """A freshly booted autopilot may report a position far off for a moment (ArduPlane SITL
    did, once, in CI): the fence waits for a later position inside and is uploaded. Vehicle 3
    reports one 100 m outside until the upload says it waits; then it is back inside."""
    fence = geofence(plan)
    autopilot = None
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        autopilot = fleet.autopilots[3]
        east = autopilot.state.east
        with fleet.lock:
            autopilot.state.east = fence.inclusion[0, 0] - 100.0
        waited = []

        def back_inside(vid, phase, done, total):
            if vid == 3 and phase == "fence waits for a position inside":
                waited.append(phase)
                with fleet.lock:  # (in the loop's thread: the next position the mock sends is inside)
                    autopilot.state.east = east

        links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in (1, 2, 3, 4)])
        try:
            keep = upload_fleet_keepouts(plan, {lk.vehicle_id: lk for lk in links}, fence, progress=back_inside)
        finally:
            for lk in links:
                lk.close()
        by_id = {k.vehicle_id: k for k in keep}
        assert waited and by_id[3].error is None and by_id[3].fence_verified and by_id[3].enabled
        assert autopilot.params["FENCE_ENABLE"][0] == 1.0 and len(autopilot.server.fence) == len(fence_items(plan, fence))


@pytest.mark.timeout(60)
def test_a_vehicle_outside_its_fence_gets_none_and_is_named(plan, scenario):
    fence = geofence(plan)
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        with fleet.lock:  # vehicle 3 sits in the area but outside the inset inclusion fence
            fleet.autopilots[3].state.east = fence.inclusion[0, 0] - 100.0
        reports, keep, _, links = run_upload(plan, fleet)
        for lk in links:
            lk.close()
        by_id = {k.vehicle_id: k for k in keep}
        assert not by_id[3].fence_verified and not by_id[3].enabled
        assert by_id[3].error == "fence not uploaded: it is 100 m outside the inclusion fence"
        assert fleet.autopilots[3].params["FENCE_ENABLE"][0] == 0.0 and fleet.autopilots[3].server.fence == []
        assert all(by_id[v].enabled for v in (1, 2, 4))


@pytest.mark.timeout(60)
def test_px4_vehicles_store_fence_and_rally_as_sent_and_get_gf_action(plan, scenario):
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20, identity="px4") as fleet:
        # PX4 would not start a mission without a landing: allowed, as the CLI's --allow-no-landing
        reports, keep, _, links = run_upload(plan, fleet, options=UploadOptions(allow_no_landing=True),
                                             action=FenceAction.RTL)
        for lk in links:
            lk.close()
        assert all(r.verified for r in reports), [r.error for r in reports]
        assert all(k.ok and k.enabled and k.parameters == {"GF_ACTION": 3.0} for k in keep), [k.error for k in keep]
        ap = fleet.autopilots[1]
        assert [(i.frame, i.z) for i in ap.server.rally] == [(6, 120.0)] * 4  # as sent: PX4 keeps it


@pytest.mark.timeout(90)
def test_a_vehicle_sent_across_a_keep_out_disc_reports_the_breach_and_flies_rtl(plan, scenario):
    disc = next(t for t in scenario.threats if t.id == "S1")
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        reports, keep, _, links = run_upload(plan, fleet, action=FenceAction.RTL)
        try:
            assert all(k.enabled for k in keep)
            texts = fly_into_disc(links[0], scenario.origin, (disc.x, disc.y), disc.radius_m,
                                  scenario.altitude_m, timeout_s=60.0)
        finally:
            for lk in links:
                lk.close()
        assert "Polygon fence breached" in texts
        snap = fleet.vehicle(1)
        assert snap.mode.name == "RTL"  # and stays so once the breach has cleared


@pytest.mark.timeout(150)
def test_upload_command_uploads_the_fence_by_default_and_not_with_no_fence():
    """In-process (tests/cli_runs.py), the embedded fleet as ever: the real process is
    smoke-tested in test_upload_fleet.py."""
    out = gcs_plan("upload", "sitl-4v2t", "--json", "--solver", "exact", "--speedup", "20")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["verified"] and doc["fence"]["action"] == "rtl"
    assert all(v["keepouts"]["enabled"] and v["keepouts"]["fence_verified"] for v in doc["vehicles"])
    out = gcs_plan("upload", "sitl-4v2t", "--json", "--solver", "exact", "--speedup", "20", "--no-fence")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["fence"] is None and all("keepouts" not in v for v in doc["vehicles"])
