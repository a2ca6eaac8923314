"""Verified uploads to real PX4 SITL (v1.15, SIH airplane), through the real command line.

PX4 instance I is system id I + 1, so each test's scenario (``missions/px4-sih-4v2t.json``)
gets the ids of free instances. "Verified" means the download equals what PX4 stores of the
mission sent (a takeoff keeps no pitch); PX4's fixed-wing default ``MIS_TKO_LAND_REQ = 2``
refuses to start a mission without a landing, so ours are refused before upload unless
``--allow-no-landing`` says to change it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_planner.link import Download, Link, LinkError
from gcs_planner.mission import Autopilot, mission_differences, vehicle_mission
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import verified_upload

from ..ports import free_base_port
from .conftest import px4_free_ids
from .relay import UdpRelay

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(240)]


def px4_scenario(tmp_path: Path, n: int, **vehicle: float) -> Path:
    """``px4-sih-4v2t`` with its first ``n`` vehicles (and targets for them) given the system ids
    of free PX4 instances; ``vehicle`` overrides their fields (speeds, say)."""
    doc = json.loads((ROOT / "missions" / "px4-sih-4v2t.json").read_text())
    doc["vehicles"] = doc["vehicles"][:n]
    for v, vid in zip(doc["vehicles"], px4_free_ids(n), strict=True):
        v["id"] = vid
        v.update(vehicle)
    if n < 4:
        doc["targets"] = [dict(doc["targets"][0], uavs_required=n)]
    path = tmp_path / f"px4-{n}.json"
    path.write_text(json.dumps(doc))
    return path


def gcs_plan(*args: str, timeout: float = 150.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def connect(urls: list[str]) -> list[str]:
    return [a for u in urls for a in ("--connect", u)]


def errors(out: subprocess.CompletedProcess) -> list[str]:
    return [line for line in out.stderr.splitlines() if line.startswith("gcs-plan: error:")]


def test_four_px4_refuse_a_mission_without_landing_then_verify_with_the_opt_in(px4, tmp_path):
    sc_path = px4_scenario(tmp_path, 4)
    fleet = px4(load_scenario(sc_path))
    args = ["upload", str(sc_path), *connect(fleet.urls), "--solver", "exact", "--json"]
    refused = gcs_plan(*args)
    assert refused.returncode == 1
    report = json.loads(refused.stdout)
    assert not report["verified"] and len(errors(refused)) == 4, refused.stderr
    for v in report["vehicles"]:
        assert v["autopilot"] == "px4" and v["airspeed_limits"] == [10.0, 20.0]  # FW_AIRSPD_MIN/MAX
        assert "MIS_TKO_LAND_REQ = 2" in v["error"] and "--allow-no-landing" in v["error"]
        assert v["changed_params"] == {}
    allowed = gcs_plan(*args, "--allow-no-landing")
    assert allowed.returncode == 0, allowed.stderr
    report = json.loads(allowed.stdout)
    assert report["verified"] and [v["vehicle_id"] for v in report["vehicles"]] == [v.vehicle_id for v in
                                                                                    fleet.vehicles]
    for v in report["vehicles"]:
        assert v["verified"] and v["error"] is None
        assert v["changed_params"] == {"MIS_TKO_LAND_REQ": [2.0, 0.0]}  # read back from the vehicle
        assert f"vehicle {v['vehicle_id']}: set MIS_TKO_LAND_REQ from 2 to 0" in allowed.stderr
    # over the stored missions, the parameter already allows them: nothing to change, verified
    again = gcs_plan(*args, "--allow-no-landing", "--wind", "0,0.5")
    assert again.returncode == 0, again.stderr
    report = json.loads(again.stdout)
    assert all(v["verified"] and v["changed_params"] == {} for v in report["vehicles"])
    assert "set MIS_TKO_LAND_REQ" not in again.stderr


def test_a_plan_outside_px4s_airspeed_limits_is_refused_naming_them(px4, tmp_path):
    """22-28 m/s against FW_AIRSPD_MAX 20: refused before any item is sent, one line each."""
    sc_path = px4_scenario(tmp_path, 2, v_min=22.0, v_max=28.0)
    fleet = px4(load_scenario(sc_path))
    out = gcs_plan("upload", str(sc_path), *connect(fleet.urls), "--solver", "exact", "--allow-no-landing")
    assert out.returncode == 1
    lines = errors(out)
    assert len(lines) == 2 and all("FW_AIRSPD_MIN / FW_AIRSPD_MAX" in e and "[10, 20]" in e for e in lines), \
        out.stderr
    assert "set MIS_TKO_LAND_REQ" not in out.stderr  # refused before anything was changed


def test_an_interrupted_upload_to_px4_keeps_its_previous_mission(px4, tmp_path):
    """PX4 silenced (a relay drops its packets) once it has asked for item 20 of the new mission:
    the upload fails after its 9 s of silence, the report says the vehicle keeps its previous
    mission, and once it is back a download shows exactly that mission."""
    sc_path = px4_scenario(tmp_path, 1)
    sc = load_scenario(sc_path)
    vid = sc.vehicles[0].id
    gcs_port = free_base_port(1) + 1
    with UdpRelay(gcs_port) as relay:
        px4(sc, gcs_ports=[relay.vehicle_port])
        with Link(f"udpin:127.0.0.1:{gcs_port}") as link:
            link.wait_vehicle(30.0)
            old = vehicle_mission(plan_mission(sc, solver="exact"), vid, Autopilot.PX4).items
            new = vehicle_mission(plan_mission(sc, solver="exact", reserve=0.3), vid, Autopilot.PX4).items
            assert len(new) > 20 and mission_differences(old, new, Autopilot.PX4)
            verified_upload(link, old)
            relay.silence_after_request(20)
            t0 = time.monotonic()
            with pytest.raises(LinkError) as failed:
                verified_upload(link, new)
            took = time.monotonic() - t0
            assert relay.silenced.is_set() and relay.dropped > 0
            assert "keeps its previous mission" in failed.value.reason and "invalid" not in failed.value.reason
            assert took < 9.0 + 3.0
            relay.resume()
            down = Download(vid, 1)
            for _ in range(5):  # PX4 may still be ending its side of the abandoned transfer
                if link.run(down).ok:
                    break
                time.sleep(1.0)
                down = Download(vid, 1)
            assert down.outcome is not None and down.outcome.ok, down.outcome
            assert mission_differences(old, down.items, Autopilot.PX4) == []
