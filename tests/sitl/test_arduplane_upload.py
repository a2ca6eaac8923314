"""Verified uploads to real ArduPlane SITL, through the real command line.

"Verified" means the download equals what ArduPlane stores of the mission sent: its float-twin
frames and frame-0 DO items are the same flight, any other difference is a failure.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(240)]


def gcs_plan(*args: str, timeout: float = 150.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def upload_json(urls: list[str], *extra: str) -> dict:
    connect = [a for u in urls for a in ("--connect", u)]
    out = gcs_plan("upload", "sitl-4v2t", *connect, "--json", "--solver", "exact", *extra)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("gcs-plan: error") == 0
    return json.loads(out.stdout)


def test_four_fresh_arduplanes_verify_and_verify_again_over_their_missions(arduplane):
    fleet = arduplane(load_scenario("sitl-4v2t"), speedup=5)
    first = upload_json(fleet.urls)
    assert first["verified"] and not first["embedded_mock"]
    assert [v["vehicle_id"] for v in first["vehicles"]] == [1, 2, 3, 4]
    for v in first["vehicles"]:
        assert v["verified"] and v["autopilot"] == "ardupilot" and v["error"] is None
        assert v["airspeed_limits"] == [10.0, 30.0]  # read from the vehicle (AIRSPEED_MIN/MAX)
    # over the stored missions: a mission of another length (wind legs: one speed item per leg)
    again = upload_json(fleet.urls, "--wind", "0,3")
    for before, after in zip(first["vehicles"], again["vehicles"], strict=True):
        assert after["verified"] and len(after["airspeeds_mps"]) > 1
        assert after["items"] > before["items"]
    # and back to the shorter one: ArduPlane truncates in place, the download shows it did
    third = upload_json(fleet.urls)
    assert [v["items"] for v in third["vehicles"]] == [v["items"] for v in first["vehicles"]]
    assert all(v["verified"] for v in third["vehicles"])


def test_a_plan_outside_arduplanes_airspeed_limits_is_refused_naming_them(arduplane, tmp_path):
    """The paper scenario's 30-50 m/s against AIRSPEED_MAX 30: ArduPlane would silently ignore
    the speed command, so the upload is refused before any item is sent (exit 1, one line each)."""
    sc_path = tmp_path / "fast.json"
    doc = json.loads((ROOT / "missions" / "sitl-4v2t.json").read_text())
    for v in doc["vehicles"]:
        v["v_min"], v["v_max"] = 30.0, 40.0
    sc_path.write_text(json.dumps(doc))
    fleet = arduplane(load_scenario(sc_path), speedup=5, vehicle_ids=[1, 2])
    doc["vehicles"] = doc["vehicles"][:2]
    doc["targets"] = doc["targets"][:1]
    sc_path.write_text(json.dumps(doc))
    connect = [a for u in fleet.urls for a in ("--connect", u)]
    out = gcs_plan("upload", str(sc_path), *connect, "--solver", "exact")
    assert out.returncode == 1
    errors = [line for line in out.stderr.splitlines() if line.startswith("gcs-plan: error:")]
    assert len(errors) == 2 and all("AIRSPEED_MAX" in e and "30" in e for e in errors), out.stderr
