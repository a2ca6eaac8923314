"""Interop: the uploader against vehicles played by MAVSDK's MissionRawServer.

One ``Mavsdk`` instance per vehicle, configured as an autopilot component, each on its own
127.0.0.1 UDP port; MAVSDK's C++ mission transfer is an independent implementation of the
vehicle side, so "the items it received are exactly the planned ones" is a real check.
"""

from __future__ import annotations

import socket
import threading
from contextlib import ExitStack

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw_server import MissionRawServer  # noqa: E402
from mavsdk.plugins.param_server import ParamServer  # noqa: E402

from gcs_planner.link import Link, LinkError, open_links  # noqa: E402
from gcs_planner.mission import Autopilot, MissionItem, vehicle_mission  # noqa: E402
from gcs_planner.plan import plan_mission  # noqa: E402
from gcs_planner.scenario import load_scenario  # noqa: E402
from gcs_planner.upload import UploadOptions, raise_for_failures, upload_plan  # noqa: E402

pytestmark = [pytest.mark.interop, pytest.mark.timeout(60)]

FAST = UploadOptions(check_airspeed=False)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MavsdkVehicle:
    """A vehicle played by MAVSDK: MissionRawServer (and optionally ParamServer)."""

    def __init__(self, sysid: int, params: dict[str, float] | None = None):
        self.sysid = sysid
        self.port = free_udp_port()
        self.mavsdk = Mavsdk(Configuration.create_manual(sysid, 1, True))
        result = self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        assert int(result) == 0, result
        component = self.mavsdk.server_component(0)
        if params:
            self.params = ParamServer(component)
            for k, v in params.items():
                self.params.provide_param_float(k, v)
        self.server = MissionRawServer(component)
        self.received: list[list] = []
        self.event = threading.Event()
        self.server.subscribe_incoming_mission(self._incoming)

    def _incoming(self, result, plan, _user):
        self.received.append([
            MissionItem(seq=i.seq, command=i.command, frame=i.frame, current=i.current,
                        autocontinue=i.autocontinue, param1=i.param1, param2=i.param2,
                        param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z,
                        mission_type=i.mission_type)
            for i in plan.mission_items])
        self.event.set()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.mavsdk.destroy()


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_scenario(None), solver="exact")


@pytest.fixture
def fleet():
    with ExitStack() as stack:
        vehicles = []
        for sysid in (1, 2, 3, 4):
            v = MavsdkVehicle(sysid)
            stack.callback(v.close)
            vehicles.append(v)
        yield vehicles


def test_four_mavsdk_vehicles_receive_exactly_the_planned_items(plan, fleet):
    links = open_links([v.url for v in fleet], timeout_s=10)
    try:
        assert [lk.identity.autopilot for lk in links] == [Autopilot.GENERIC] * 4
        reports = upload_plan(plan, links, options=FAST)
    finally:
        for lk in links:
            lk.close()
    raise_for_failures(reports)
    assert all(r.verified for r in reports)
    for v in fleet:
        assert v.event.wait(5)
        expected = vehicle_mission(plan, v.sysid, Autopilot.GENERIC, on_ground=True).items
        assert v.received[-1] == list(expected)


def test_airspeed_limits_read_from_the_vehicle_refuse_the_plan(plan):
    fast = max(vp.speed_mps for vp in plan.assigned)
    vid = next(vp.id for vp in plan.assigned if vp.speed_mps == fast)
    limit = float(round(fast) - 5)
    v = MavsdkVehicle(vid, params={"AIRSPEED_MIN": 20.0, "AIRSPEED_MAX": limit})
    try:
        with Link(v.url) as link:
            link.wait_vehicle(10)
            from gcs_planner.upload import upload_vehicle

            report, _ = upload_vehicle(plan, link)
        assert not report.verified
        assert report.airspeed_limits == [20.0, limit]
        assert f"[20, {limit:g}]" in report.error and "AIRSPEED_MAX" in report.error
        with pytest.raises(LinkError, match=f"^vehicle {vid}: planned airspeed"):
            raise_for_failures([report])
        assert not v.received  # nothing was uploaded
    finally:
        v.close()


def test_limits_inside_pass(plan):
    vid = plan.assigned[0].id
    v = MavsdkVehicle(vid, params={"AIRSPEED_MIN": 20.0, "AIRSPEED_MAX": 60.0})
    try:
        with Link(v.url) as link:
            link.wait_vehicle(10)
            from gcs_planner.upload import upload_vehicle

            report, mission = upload_vehicle(plan, link)
        assert report.verified, report.error
        assert report.airspeed_limits == [20.0, 60.0]
        assert v.event.wait(5) and v.received[-1] == list(mission.items)
    finally:
        v.close()


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_upload_over_tcp_as_to_an_ardupilot_sitl_port(plan):
    """SITL serves one TCP client per instance: a MAVSDK vehicle listening on TCP stands in."""
    port = free_tcp_port()
    sdk = Mavsdk(Configuration.create_manual(2, 1, True))
    try:
        assert int(sdk.add_any_connection(f"tcpin://127.0.0.1:{port}")) == 0
        server = MissionRawServer(sdk.server_component(0))
        got: list = []
        event = threading.Event()
        server.subscribe_incoming_mission(lambda r, p, u: (got.append(p.mission_items), event.set()))
        with Link(f"tcp:127.0.0.1:{port}") as link:
            assert link.wait_vehicle(10).system_id == 2
            from gcs_planner.upload import upload_vehicle

            report, mission = upload_vehicle(plan, link, options=FAST)
        assert report.verified, report.error
        assert event.wait(5)
        assert [(i.seq, i.command, i.x, i.y) for i in got[-1]] == [(i.seq, i.command, i.x, i.y) for i in mission.items]
    finally:
        sdk.destroy()
