"""The verified upload against the mock fleet (sitl_mock): in-process, and as a separate process.

Every socket is on 127.0.0.1; every wait is bounded; fleets, links and processes are closed.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gcs_planner.link import Link, LinkError, open_links
from gcs_planner.mission import Autopilot, vehicle_mission
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import UploadOptions, upload_plan

from .ports import free_base_port
from .processes import sitl_mock_process

Fleet = pytest.importorskip("sitl_mock.fleet").Fleet

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent




@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None)


@pytest.fixture(scope="module")
def plan(scenario):
    return plan_mission(scenario, solver="exact")


def urls(fleet, ids=(1, 2, 3, 4)):
    return [f"udpout:127.0.0.1:{fleet.port(k)}" for k in ids]


def stored_items(fleet, vid):
    return list(fleet.autopilots[vid].server.items)


@pytest.mark.timeout(60)
def test_plan_uploads_verified_to_the_in_process_fleet(plan, scenario):
    base = free_base_port()
    with Fleet(scenario=scenario, base_port=base, speedup=20) as fleet:
        links = open_links(urls(fleet))
        try:
            phases: dict[int, set] = {}
            reports = upload_plan(plan, links, progress=lambda v, p, d, t: phases.setdefault(v, set()).add(p))
        finally:
            for lk in links:
                lk.close()
        assert [r.vehicle_id for r in reports] == [vp.id for vp in plan.assigned]
        for r in reports:
            assert r.verified, r.error
            assert r.autopilot == "ardupilot"
            assert r.airspeed_limits == [30.0, 50.0]  # the mock's AIRSPEED_MIN/MAX from v_min/v_max
            assert {"limits", "upload", "verify", "verified"} <= phases[r.vehicle_id]
            # what the mock stored is what was planned (item 0: ArduPilot keeps its own home)
            expected = vehicle_mission(plan, r.vehicle_id, Autopilot.ARDUPILOT, on_ground=True).items
            got = stored_items(fleet, r.vehicle_id)
            assert len(got) == len(expected) == r.items
            for a, b in zip(expected[1:], got[1:], strict=True):
                a = Autopilot.ARDUPILOT.stored(a)  # as ArduPilot keeps it: float-twin frames
                assert (b.command, b.frame, b.x, b.y) == (a.command, a.frame, a.x, a.y)
                assert (b.param1, b.param2, b.param3, b.param4, b.z) == (a.param1, a.param2, a.param3, a.param4, a.z)


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("identity", "legacy"), [("px4", False), ("ardupilot", True)])
def test_px4_conventions_and_legacy_requests(plan, scenario, identity, legacy):
    base = free_base_port()
    with Fleet(scenario=scenario, base_port=base, speedup=20, identity=identity, legacy_requests=legacy) as fleet:
        links = open_links(urls(fleet))
        try:
            reports = upload_plan(plan, links, options=UploadOptions(allow_no_landing=True))
        finally:
            for lk in links:
                lk.close()
        for r in reports:
            assert r.verified, r.error
            assert r.autopilot == identity
            # PX4 (as its fixed-wing defaults) requires a landing: the opt-in set it, and says so
            assert r.changed_params == ({"MIS_TKO_LAND_REQ": [2.0, 0.0]} if identity == "px4" else {})
            ap = Autopilot(identity)
            expected = vehicle_mission(plan, r.vehicle_id, ap, on_ground=True).items
            got = stored_items(fleet, r.vehicle_id)
            assert [(g.command, g.x, g.y) for g in got] == [(e.command, e.x, e.y) for e in expected]
            assert (got[0].command == 22) is (identity == "px4")  # PX4: no home item, takeoff first


@pytest.mark.timeout(60)
def test_a_booting_vehicle_is_waited_for_not_failed(plan, scenario):
    base = free_base_port()
    with Fleet(scenario=scenario, base_port=base, speedup=1, boot_s=2.0) as fleet:
        links = open_links(urls(fleet))
        try:
            assert any(lk.booting for lk in links)
            t0 = time.monotonic()
            reports = upload_plan(plan, links, options=UploadOptions(ready_timeout_s=20))
        finally:
            for lk in links:
                lk.close()
    assert all(r.verified for r in reports), [r.error for r in reports]
    assert time.monotonic() - t0 >= 1.0  # it did wait for the boot to end


@pytest.mark.timeout(90)
def test_cli_uploads_to_a_separately_started_sitl_mock(tmp_path):
    base = free_base_port()
    # the vehicles stand at their starts: one 5000 km away would be outside its own fence
    with sitl_mock_process(base, "--scenario", str(ROOT / "missions" / "paper-4v2t.json"), "--speedup", "20"):
        # wait (bounded) until all four answer: a Link per vehicle sees its HEARTBEAT
        links = open_links([f"udpout:127.0.0.1:{base + k}" for k in (1, 2, 3, 4)], timeout_s=20)
        for lk in links:
            lk.close()
        args = [sys.executable, "-m", "gcs_planner", "upload", "--vehicles", "4", "--solver", "exact", "--json"]
        for k in (1, 2, 3, 4):
            args += ["--connect", f"udpout:127.0.0.1:{base + k}"]
        out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        report = json.loads(out.stdout)
        assert report["verified"] is True and report["embedded_mock"] is False
        assert [v["vehicle_id"] for v in report["vehicles"]] == [1, 2, 3, 4]
        for v in report["vehicles"]:
            assert v["verified"] and v["items"] >= 7 and v["speed_mps"] > 0 and v["tot_s"] > 0


@pytest.mark.timeout(60)
def test_cli_embedded_fleet_human_output(tmp_path):
    out = subprocess.run([sys.executable, "-m", "gcs_planner", "upload", "--vehicles", "4", "--solver", "exact",
                          "--speedup", "20"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "embedded mock fleet" in out.stderr
    assert out.stdout.count("verified") == 4
    for vid in (1, 2, 3, 4):
        assert f"│       {vid} │" in out.stdout


@pytest.mark.timeout(30)
def test_two_links_to_the_same_vehicle_are_refused(scenario):
    base = free_base_port()
    with (Fleet(scenario=scenario, base_port=base, speedup=20) as fleet,
          pytest.raises(LinkError, match="reach system id 1")):
        open_links([f"udpout:127.0.0.1:{fleet.port(1)}", f"udpout:127.0.0.1:{fleet.port(1)}"])


@pytest.mark.timeout(30)
def test_a_scenario_vehicle_with_no_link_is_refused(plan, scenario):
    base = free_base_port()
    with Fleet(scenario=scenario, base_port=base, speedup=20) as fleet:
        links = open_links(urls(fleet, ids=(1, 2, 3)))
        try:
            with pytest.raises(LinkError, match="no link reaches system id 4"):
                upload_plan(plan, links)
        finally:
            for lk in links:
                lk.close()


def test_no_thread_left_behind(plan, scenario):
    """The ground station starts no thread (one loop, driven by the caller), and a fleet and
    links used and closed here leave none behind (checked in the test itself, so it can fail
    whichever tests ran before)."""
    before = set(threading.enumerate())
    during: list[set] = []
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20) as fleet:
        links = open_links(urls(fleet))
        try:
            reports = upload_plan(plan, links, progress=lambda *a: during.append(set(threading.enumerate())))
        finally:
            for lk in links:
                lk.close()
        assert all(r.verified for r in reports)
        fleet_threads = {t for t in threading.enumerate() if t.name.startswith("sitl-mock")}
        assert len(fleet_threads) == 1  # the mock's own loop
    assert during and all(d - before <= fleet_threads for d in during)  # no link or upload thread
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and set(threading.enumerate()) - before:
        time.sleep(0.05)
    assert not set(threading.enumerate()) - before, set(threading.enumerate()) - before


def test_link_refuses_a_port_in_use():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        from gcs_planner.link import ConnectionSpecError

        with pytest.raises(ConnectionSpecError, match="already in use"):
            Link(f"udpin:127.0.0.1:{port}")


@pytest.mark.timeout(90)
def test_cli_reports_the_one_failing_vehicle_and_exits_1_while_the_others_verify(plan, tmp_path):
    """Vehicles 1-3: a separate sitl-mock; vehicle 4: MAVSDK with an AIRSPEED_MAX below its plan."""
    from .test_upload_mavsdk import MavsdkVehicle

    speed4 = plan.vehicle(4).speed_mps
    limit = float(int(speed4) - 2)
    base = free_base_port(3)
    three = json.loads((ROOT / "missions" / "paper-4v2t.json").read_text())
    three["vehicles"] = three["vehicles"][:3]  # vehicles 1-3 at their starts, inside their fences
    (tmp_path / "three.json").write_text(json.dumps(three))
    with sitl_mock_process(base, "--scenario", str(tmp_path / "three.json"), "--speedup", "20"):
        v4 = MavsdkVehicle(4, params={"AIRSPEED_MIN": 20.0, "AIRSPEED_MAX": limit})
        try:
            links = open_links([f"udpout:127.0.0.1:{base + k}" for k in (1, 2, 3)], timeout_s=20)
            for lk in links:
                lk.close()
            args = [sys.executable, "-m", "gcs_planner", "upload", "--solver", "exact", "--json"]
            for url in [f"udpout:127.0.0.1:{base + k}" for k in (1, 2, 3)] + [v4.url]:
                args += ["--connect", url]
            out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=60)
        finally:
            v4.close()
    assert out.returncode == 1
    report = json.loads(out.stdout)
    by_id = {v["vehicle_id"]: v for v in report["vehicles"]}
    assert report["verified"] is False
    assert all(by_id[k]["verified"] for k in (1, 2, 3))
    assert not by_id[4]["verified"] and by_id[4]["airspeed_limits"] == [20.0, limit]
    err_lines = [ln for ln in out.stderr.splitlines() if ln.startswith("gcs-plan: error:")]
    assert len(err_lines) == 1
    assert err_lines[0].startswith("gcs-plan: error: vehicle 4: planned airspeed")
    assert f"[20, {limit:g}] m/s" in err_lines[0] and "AIRSPEED_MAX" in err_lines[0]


@pytest.mark.timeout(60)
def test_px4_requiring_a_landing_is_refused_before_upload_naming_the_parameter(plan, scenario):
    with Fleet(scenario=scenario, base_port=free_base_port(), speedup=20, identity="px4") as fleet:
        links = open_links(urls(fleet))
        try:
            reports = upload_plan(plan, links)
        finally:
            for lk in links:
                lk.close()
        for r in reports:
            assert not r.verified and r.changed_params == {}
            assert "MIS_TKO_LAND_REQ = 2" in r.error and "--allow-no-landing" in r.error
            assert "mission not uploaded" in r.error and stored_items(fleet, r.vehicle_id) == []
            assert fleet.autopilots[r.vehicle_id].params["MIS_TKO_LAND_REQ"][0] == 2  # never changed silently
