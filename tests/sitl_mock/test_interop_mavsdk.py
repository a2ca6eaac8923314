"""Interop with MAVSDK (the native 4.x binding of the C++ core) over UDP 127.0.0.1."""

from __future__ import annotations

import math
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import Telemetry  # noqa: E402

from sitl_mock.modes import Mode  # noqa: E402

pytestmark = pytest.mark.interop

REL_INT = 6
FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
          "x", "y", "z", "mission_type")  # fmt: skip


def raw_mission(lat: float, lon: float, home_first: bool) -> list[MissionItem]:
    def it(seq, cmd, la, lo, alt, p2=0.0, p3=0.0):
        return MissionItem(seq=seq, frame=REL_INT, command=cmd, current=int(seq == 0), autocontinue=1,
                           param2=p2, param3=p3, x=round(la * 1e7), y=round(lo * 1e7), z=alt)  # fmt: skip

    rows = [(22, 0.0, 0.0, 60.0), (16, lat + 0.008, lon, 100.0, 25.0), (16, lat + 0.008, lon + 0.008, 110.0),
            (17, lat, lon + 0.008, 120.0, 0.0, 150.0)]  # fmt: skip
    if home_first:
        rows.insert(0, (16, lat, lon, 0.0))
    return [it(seq, *row) for seq, row in enumerate(rows)]


@pytest.fixture
def sdk():
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    instance = Mavsdk(cfg)
    yield instance
    instance.destroy()


@pytest.mark.parametrize(
    ("identity", "legacy"), [("ardupilot", False), ("ardupilot", True), ("px4", False)]
)
def test_mavsdk_mission_raw_round_trip_arm_start_and_move(make_fleet, sdk, identity, legacy):
    fleet = make_fleet(1, speedup=20, identity=identity, legacy_requests=legacy)
    sdk.add_any_connection(f"udpout://127.0.0.1:{fleet.port(1)}")
    system = sdk.first_autopilot(10.0)
    assert system is not None, "MAVSDK did not discover the mock"
    s = fleet.vehicle(1)
    ardupilot = identity == "ardupilot"
    items = raw_mission(s.lat, s.lon, home_first=ardupilot)
    mr = MissionRaw(system)
    mr.upload_mission(items)
    assert len(fleet.vehicle(1).mission) == len(items)
    back = mr.download_mission()
    assert len(back) == len(items)
    first = 1 if ardupilot else 0
    # ArduPlane hands integer frames back as their float twins (6 -> 3); PX4 as sent
    frame = 3 if ardupilot else REL_INT
    for mine, theirs in zip(items[first:], back[first:], strict=True):
        want = {f: getattr(mine, f) for f in FIELDS} | {"frame": frame}
        assert [getattr(theirs, f) for f in FIELDS] == pytest.approx([want[f] for f in FIELDS])
    if ardupilot:  # item 0 is home: where the vehicle stands, altitude above mean sea level
        assert (back[0].frame, back[0].command, back[0].z) == (0, 16, pytest.approx(584.0))
        assert (back[0].x, back[0].y) == (round(s.lat * 1e7), round(s.lon * 1e7))
    Action(system).arm()
    mr.start_mission()
    assert fleet.wait_for(lambda f: f.vehicle(1).mode is Mode.AUTO and f.vehicle(1).armed, 5.0)
    tel = Telemetry(system)
    deadline = time.monotonic() + 10.0
    start = tel.position()
    while (
        math.isnan(start.latitude_deg) or not start.latitude_deg
    ) and time.monotonic() < deadline:  # NaN or 0: nothing heard yet
        time.sleep(0.05)
        start = tel.position()
    assert start.latitude_deg == pytest.approx(s.lat, abs=0.01)
    moved = False
    while time.monotonic() < deadline and not moved:
        time.sleep(0.1)
        p = tel.position()
        moved = p.latitude_deg - start.latitude_deg > 0.003 and p.relative_altitude_m > 30
    assert moved, "MAVSDK did not see the vehicle fly north and climb"
    assert fleet.wait_for(lambda f: 2 in f.vehicle(1).reached or 1 in f.vehicle(1).reached, 10.0)


def test_mavsdk_set_current_item_jumps_in_auto(make_fleet, sdk):
    fleet = make_fleet(1, speedup=20, airborne=True)
    sdk.add_any_connection(f"udpout://127.0.0.1:{fleet.port(1)}")
    system = sdk.first_autopilot(10.0)
    assert system is not None
    s = fleet.vehicle(1)
    mr = MissionRaw(system)
    mr.upload_mission(raw_mission(s.lat, s.lon, home_first=True))
    mr.start_mission()
    assert fleet.wait_for(lambda f: f.vehicle(1).current_seq == 2, 10.0)
    mr.set_current_mission_item(4)
    assert fleet.wait_for(lambda f: f.vehicle(1).current_seq == 4, 5.0)
