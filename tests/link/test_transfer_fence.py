"""Fence and rally transfers (mission_type 1 and 2) and the parameter set, against the
mock's vehicle side, in memory on a fake clock."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link.transfer import (
    Clear,
    Download,
    ParamRead,
    ParamSet,
    Result,
    Upload,
    decode_param,
    encode_param,
)
from gcs_planner.mission import Autopilot, MissionItem, mission_differences
from sitl_mock.autopilot import MockAutopilot
from sitl_mock.config import VehicleConfig
from sitl_mock.geo import LocalFrame
from sitl_mock.mission_server import MissionServer, StoredItem, UploadMode, ardupilot_storage
from sitl_mock.modes import VehicleIdentity

from .memory import Wire, run

FENCE, RALLY = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
HOME = StoredItem(0, mavlink.MAV_FRAME_GLOBAL, 16, 0, 1, 0, 0, 0, 0, 342500000, 1089500000, 400.0)


def fence(n_vertices: int = 4) -> list[MissionItem]:
    out = [MissionItem(seq=i, command=mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                       frame=mavlink.MAV_FRAME_GLOBAL_INT, param1=float(n_vertices),
                       x=342500000 + 10000 * (i % 2), y=1089500000 + 10000 * (i // 2), mission_type=FENCE)
           for i in range(n_vertices)]
    out.append(MissionItem(seq=n_vertices, command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                           frame=mavlink.MAV_FRAME_GLOBAL_INT, param1=990.0, x=342600000, y=1089600000,
                           mission_type=FENCE))
    return out


def rally() -> list[MissionItem]:
    return [MissionItem(seq=i, command=mavlink.MAV_CMD_NAV_RALLY_POINT,
                        frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=342510000 + 1000 * i,
                        y=1089510000, z=1000.0, mission_type=RALLY) for i in range(3)]


class Recording:
    """The vehicle side, noting the mission_type of every mission message either way."""

    def __init__(self, server):
        self.server = server
        self.types: set[int] = set()

    def receive(self, msg, now):
        out = self.server.receive(msg, now)
        self.types |= {getattr(m, "mission_type", -1) for m in [msg, *out] if m.get_type().startswith("MISSION")}
        return out

    def poll(self, now):
        return self.server.poll(now)


def ardupilot_server() -> MissionServer:
    return MissionServer(1, 1, upload_mode=UploadMode.IN_PLACE, home=lambda: HOME, storage=ardupilot_storage)


@pytest.mark.parametrize(("items", "kind"), [(fence(), FENCE), (rally(), RALLY)])
@pytest.mark.parametrize("seed", range(3))
def test_fence_and_rally_round_trip_with_their_mission_type_through_30_percent_loss(items, kind, seed):
    vehicle = Recording(ardupilot_server())
    up = Upload(items, 1, 1)
    run(up, vehicle, Wire(loss=0.3, latency_s=0.01, jitter_s=0.05, seed=seed))
    # a lost final MISSION_ACK ends it UNACKNOWLEDGED: the download below decides
    assert up.outcome.result in (Result.SUCCESS, Result.UNACKNOWLEDGED), up.outcome.message
    assert vehicle.server.items == [] and len(vehicle.server.stored(kind)) == len(items)
    down = Download(1, 1, mission_type=kind)
    run(down, vehicle, Wire(loss=0.3, latency_s=0.01, jitter_s=0.05, seed=seed + 10))
    assert down.outcome.ok and vehicle.types == {kind}
    # ArduPilot gives them back in its own form (frame 0 / 3, z 0 / whole metres): verified
    assert [it.frame for it in down.items] != [it.frame for it in items]
    assert mission_differences(items, down.items, Autopilot.ARDUPILOT) == []


def test_a_moved_vertex_is_a_verification_failure():
    vehicle = ardupilot_server()
    items = fence()
    run(Upload(items, 1, 1), vehicle)
    vehicle.fence[2] = StoredItem(**{**vehicle.fence[2].__dict__, "x": vehicle.fence[2].x + 5})
    down = Download(1, 1, mission_type=FENCE)
    run(down, vehicle)
    diff = mission_differences(items, down.items, Autopilot.ARDUPILOT)
    assert len(diff) == 1 and diff[0].startswith("fence item 2: position")


def test_a_refused_fence_is_named_as_such_and_leaves_the_mission():
    server = ardupilot_server()
    server.max_fence_items = 3
    server.items = [HOME]
    up = Upload(fence(), 1, 1)
    run(up, server)
    assert up.outcome.result is Result.REJECTED and up.outcome.ack == mavlink.MAV_MISSION_NO_SPACE
    assert up.outcome.message.startswith("fence upload refused: MAV_MISSION_NO_SPACE")
    assert server.items == [HOME] and server.fence == []


def test_an_upload_refuses_items_of_another_mission_type():
    with pytest.raises(ValueError, match="mission_type"):
        Upload([fence()[0], rally()[1]], 1, 1)


def test_a_download_of_the_fence_ignores_answers_about_the_mission():
    op = Download(1, 1, mission_type=FENCE)
    first = op.start(0.0)
    assert first[0].mission_type == FENCE
    assert op.receive(mavlink.MAVLink_mission_count_message(255, 0, 7, 0), 0.1) == []
    out = op.receive(mavlink.MAVLink_mission_count_message(255, 0, 2, FENCE), 0.1)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].mission_type == FENCE


def test_clear_of_the_rally_points_only():
    server = ardupilot_server()
    run(Upload(fence(), 1, 1), server)
    run(Upload(rally(), 1, 1), server)
    op = Clear(1, 1, mission_type=RALLY)
    run(op, server)
    assert op.outcome.ok and op.outcome.message == "rally point cleared"
    assert server.rally == [] and len(server.fence) == 5


class Params:
    """The mock autopilot's parameter protocol as a vehicle for :func:`run`."""

    def __init__(self, identity: VehicleIdentity = VehicleIdentity.ARDUPILOT):
        self.ap = MockAutopilot(VehicleConfig(system_id=1, frame=LocalFrame(34.25, 108.95, 400.0), boot_s=0.0,
                                              identity=identity))

    def receive(self, msg, now):
        return self.ap.handle(msg, now)

    def poll(self, now):
        return []


def test_param_set_is_checked_back():
    v = Params()
    op = ParamSet("FENCE_ENABLE", 1, 1, 1, mavlink.MAV_PARAM_TYPE_INT8)
    run(op, v, Wire(loss=0.3, seed=1))
    assert op.outcome.ok and v.ap.params["FENCE_ENABLE"][0] == 1.0


def test_a_value_the_vehicle_does_not_take_is_a_rejection_naming_what_it_kept():
    op = ParamSet("WP_RADIUS", 0, 1, 1, mavlink.MAV_PARAM_TYPE_INT16)  # the mock's range is 1..32767
    run(op, Params())
    assert op.outcome.result is Result.REJECTED and op.kept == 90.0
    assert op.outcome.message == "WP_RADIUS set to 0 but the vehicle kept 90"


def test_a_parameter_the_vehicle_lacks_times_out():
    op = ParamSet("NO_SUCH_PARAM", 1, 1, 1)
    run(op, Params())
    assert op.outcome.result is Result.TIMEOUT


@pytest.mark.parametrize("value", [0, 1, 3, 6])
def test_param_set_in_the_bytewise_encoding_px4_uses(value):
    """PX4 carries an integer parameter's bytes in PARAM_SET / PARAM_VALUE's float field."""
    v = Params(identity=VehicleIdentity.PX4)
    op = ParamSet("GF_ACTION", value, 1, 1, mavlink.MAV_PARAM_TYPE_INT32, bytewise=True)
    sent = op.start(0.0)[0]
    assert sent.param_value == struct.unpack("<f", struct.pack("<i", value))[0]
    run(op, v)
    assert op.outcome.ok and op.kept == value and v.ap.params["GF_ACTION"][0] == value
    read = ParamRead(("GF_ACTION",), 1, 1, bytewise=True)
    run(read, v)
    assert read.values == {"GF_ACTION": float(value)}
    assert decode_param(encode_param(-1, mavlink.MAV_PARAM_TYPE_INT32, True), mavlink.MAV_PARAM_TYPE_INT32, True) == -1
