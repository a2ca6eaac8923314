"""Mission files: QGroundControl .plan (read back by MAVSDK's importer) and QGC WPL 110
(read back by pymavlink's mavwp loader, which MAVProxy uses); atomic writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink import mavwp

from gcs_planner.export import ExportError, export_missions, mission_files, plan_document
from gcs_planner.mission import POSITIONAL, Autopilot, plan_missions
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario

from .cli_runs import gcs_plan

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_scenario(None), solver="exact")


def file_items(mission):
    """The items as a file carries them: no ArduPilot home, float frame 3 (2, MAV_FRAME_MISSION,
    for a command without a position, as QGroundControl writes it), renumbered."""
    items = list(mission.items)[1:] if mission.autopilot.home_item else list(mission.items)
    return [replace(it, seq=i, frame=3 if it.command in POSITIONAL else 2, current=int(i == 0))
            for i, it in enumerate(items)]


@pytest.mark.parametrize("autopilot", [Autopilot.ARDUPILOT, Autopilot.PX4])
def test_plan_document_shape(plan, autopilot):
    m = plan_missions(plan, autopilot)[1]
    doc = plan_document(plan, m)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mis = doc["mission"]
    assert mis["version"] == 2 and mis["vehicleType"] == 1
    assert mis["firmwareType"] == (3 if autopilot is Autopilot.ARDUPILOT else 12)
    assert len(mis["items"]) == len(file_items(m))
    assert [it["doJumpId"] for it in mis["items"]] == list(range(1, len(mis["items"]) + 1))
    assert all(it["type"] == "SimpleItem" and len(it["params"]) == 7 for it in mis["items"])
    lat, lon, alt = mis["plannedHomePosition"]
    assert alt == plan.scenario.origin.alt_m
    json.dumps(doc, allow_nan=False)  # strict JSON: no NaN anywhere


class MavsdkImporter:
    """MAVSDK's MissionRaw needs a System: a MAVSDK ground station talking to a MAVSDK
    autopilot on 127.0.0.1 provides one."""

    def __init__(self):
        mavsdk = pytest.importorskip("mavsdk")
        import socket

        from mavsdk.plugins.mission_raw import MissionRaw

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.vehicle = mavsdk.Mavsdk(mavsdk.Configuration.create_manual(1, 1, True))
        self.vehicle.add_any_connection(f"udpin://127.0.0.1:{port}")
        self.gcs = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        self.gcs.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = self.gcs.first_autopilot(10.0)
        assert system is not None
        self.mission_raw = MissionRaw(system)

    def read(self, path: Path):
        return self.mission_raw.import_qgroundcontrol_mission(str(path)).mission_items

    def close(self):
        self.gcs.destroy()
        self.vehicle.destroy()


@pytest.mark.interop
@pytest.mark.timeout(60)
def test_mavsdk_reads_exported_plans_back_to_the_same_items(plan, tmp_path):
    importer = MavsdkImporter()
    try:
        for autopilot in (Autopilot.ARDUPILOT, Autopilot.PX4):
            paths = export_missions(plan, tmp_path / autopilot.value, "plan", autopilot)
            missions = plan_missions(plan, autopilot)
            assert len(paths) == len(missions)
            for path, (vid, m) in zip(paths, missions.items(), strict=True):
                assert f"vehicle{vid}" in path.name
                got = importer.read(path)
                want = file_items(m)
                assert len(got) == len(want)
                for g, w in zip(got, want, strict=True):
                    assert (g.seq, g.frame, g.command, g.current, g.autocontinue) == (
                        w.seq, w.frame, w.command, w.current, w.autocontinue)
                    assert (g.param1, g.param2, g.param3, g.param4) == (w.param1, w.param2, w.param3, w.param4)
                    assert (g.x, g.y) == (w.x, w.y) and g.z == pytest.approx(w.z, abs=1e-4)
    finally:
        importer.close()


def test_wpl_loads_in_the_mavproxy_loader_to_the_same_items(plan, tmp_path):
    paths = export_missions(plan, tmp_path, "wpl", Autopilot.ARDUPILOT)
    missions = plan_missions(plan, Autopilot.ARDUPILOT)
    for path, m in zip(paths, missions.values(), strict=True):
        text = path.read_text()
        assert text.startswith("QGC WPL 110\n")
        assert all(len(line.split("\t")) == 12 for line in text.splitlines()[1:])
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(path))
        assert n == m.count  # home + the mission
        home = loader.wp(0)
        assert home.frame == 0 and home.z == pytest.approx(plan.scenario.origin.alt_m)
        for seq in range(1, m.count):
            w, it = loader.wp(seq), m.items[seq]
            assert (w.command, w.frame, w.autocontinue) == (it.command, 3 if it.command in POSITIONAL else 2,
                                                             it.autocontinue)
            assert (w.param1, w.param2, w.param3, w.param4) == pytest.approx(
                (it.param1, it.param2, it.param3, it.param4), abs=1e-6)
            if it.command != 178:
                assert w.x == pytest.approx(it.lat_deg, abs=1e-8) and w.y == pytest.approx(it.lon_deg, abs=1e-8)
                assert w.z == pytest.approx(it.z, abs=1e-6)


def test_px4_wpl_still_puts_home_first(plan):
    files = mission_files(plan, "wpl", Autopilot.PX4)
    m = plan_missions(plan, Autopilot.PX4)[1]
    text = next(t for name, t in files.items() if "vehicle1" in name)
    assert len(text.splitlines()) == 1 + 1 + m.count  # header, home, items


def test_export_refuses_a_file_as_directory(plan, tmp_path):
    f = tmp_path / "x"
    f.write_text("keep")
    with pytest.raises(ExportError, match="not a directory"):
        export_missions(plan, f, "plan")
    assert f.read_text() == "keep"


def test_failed_write_leaves_no_partial_file(plan, tmp_path):
    names = list(mission_files(plan, "plan"))
    (tmp_path / names[1]).mkdir()  # the rename onto this name fails
    with pytest.raises(ExportError, match="cannot write"):
        export_missions(plan, tmp_path, "plan")
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []
    first = tmp_path / names[0]
    assert first.exists() and json.loads(first.read_text())["fileType"] == "Plan"  # whole, not half


def test_export_overwrites_atomically(plan, tmp_path):
    export_missions(plan, tmp_path, "wpl")
    before = {p.name: os.stat(p).st_ino for p in tmp_path.iterdir()}
    export_missions(plan, tmp_path, "wpl")
    after = {p.name: os.stat(p).st_ino for p in tmp_path.iterdir()}
    assert before.keys() == after.keys() and all(before[k] != after[k] for k in before)  # renamed in


def test_cli_export(tmp_path):
    out = subprocess.run([sys.executable, "-m", "gcs_planner", "export", "--format", "plan", "--out",
                          str(tmp_path / "m"), "--solver", "exact"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    files = sorted((tmp_path / "m").glob("*.plan"))
    assert len(files) == 4 and out.stdout.split() == [str(p) for p in files]
    bad = gcs_plan("export", "--format", "plan", "--out", str(files[0]), "--solver", "exact")  # in-process
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "not a directory" in bad.stderr


@pytest.mark.parametrize(("name", "stem"), [("../escaped", "_escaped"), ("{tmp}/absolute", None),
                                            ("..", "scenario"), ("My Mission", "My Mission")])
def test_a_scenario_name_never_puts_files_outside_the_folder(plan, tmp_path, name, stem):
    """The files are named after the scenario: a name with a path in it (from a file someone
    else wrote) must not write beside, above or away from ``--out``. The names point into
    ``tmp_path`` only, so that a regression writes nowhere else (an absolute name such as
    ``/etc/cron.d/x`` did, before the names were made safe)."""
    out = tmp_path / "out"
    named = replace(plan, scenario=replace(plan.scenario, name=name.format(tmp=tmp_path)))
    written = export_missions(named, out, "wpl")
    assert all(p.parent == out for p in written) and len(written) == 4
    assert sorted(tmp_path.rglob("*.waypoints")) == sorted(written)
    if stem is not None:
        assert sorted(p.name for p in written) == [f"{stem}-vehicle{v}.waypoints" for v in (1, 2, 3, 4)]
