"""The mock stores fences and rally points by the mission protocol, as ArduPilot and PX4 do."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.mission_server import (
    MissionServer,
    ServerOutcome,
    StoredItem,
    UploadMode,
    ardupilot_storage,
)

GCS = (255, 190)
VEHICLE = 7
FENCE, RALLY = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
VERTEX = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
CIRCLE = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = mavlink.MAV_CMD_NAV_RALLY_POINT
HOME = StoredItem(0, mavlink.MAV_FRAME_GLOBAL, 16, 0, 1, 0, 0, 0, 0, -353632620, 1491652370, 584.0)


def gcs(msg):
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=GCS[0], srcComponent=GCS[1])
    return msg


def item(seq, command, mission_type, param1=0.0, frame=mavlink.MAV_FRAME_GLOBAL_INT, z=0.0):
    return gcs(mavlink.MAVLink_mission_item_int_message(
        VEHICLE, 1, seq, frame, command, 0, 1, param1, 0, 0, 0, 340000000 + 1000 * seq, 1080000000, z,
        mission_type))


def fence_items(n_vertices=4, circles=1, count_param=None):
    items = [item(i, VERTEX, FENCE, float(count_param or n_vertices)) for i in range(n_vertices)]
    items += [item(n_vertices + j, CIRCLE, FENCE, 990.0) for j in range(circles)]
    return items


def upload(s, items, mission_type, t=0.0):
    """Answer every request; return the final MISSION_ACK (or the first ACK that ends it)."""
    out = s.receive(gcs(mavlink.MAVLink_mission_count_message(VEHICLE, 1, len(items), mission_type)), t)
    while out and out[0].get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        assert out[0].mission_type == mission_type
        out = s.receive(items[out[0].seq], t)
    assert [m.get_type() for m in out] == ["MISSION_ACK"] and out[0].mission_type == mission_type
    return out[0]


def download(s, mission_type):
    out = s.receive(gcs(mavlink.MAVLink_mission_request_list_message(VEHICLE, 1, mission_type)), 1.0)
    assert out[0].get_type() == "MISSION_COUNT" and out[0].mission_type == mission_type
    got = []
    for seq in range(out[0].count):
        reply = s.receive(gcs(mavlink.MAVLink_mission_request_int_message(VEHICLE, 1, seq, mission_type)), 1.0)
        assert reply[0].get_type() == "MISSION_ITEM_INT" and reply[0].mission_type == mission_type
        got.append(reply[0])
    return got


def ardupilot():
    return MissionServer(VEHICLE, 1, upload_mode=UploadMode.IN_PLACE, home=lambda: HOME, storage=ardupilot_storage)


def px4():
    return MissionServer(VEHICLE, 1, upload_mode=UploadMode.ATOMIC)


@pytest.mark.parametrize("make", [ardupilot, px4])
def test_fence_and_rally_are_stored_apart_from_the_mission(make):
    s = make()
    assert upload(s, fence_items(), FENCE).type == mavlink.MAV_MISSION_ACCEPTED
    rally = [item(i, RALLY_POINT, RALLY, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=1000.6)
             for i in range(2)]
    assert upload(s, rally, RALLY).type == mavlink.MAV_MISSION_ACCEPTED
    assert s.items == [] and len(s.fence) == 5 and len(s.rally) == 2
    fence = download(s, FENCE)
    assert [m.command for m in fence] == [VERTEX] * 4 + [CIRCLE]
    assert [m.param1 for m in fence] == [4.0] * 4 + [990.0]
    points = download(s, RALLY)
    if make is ardupilot:  # MissionItemProtocol_Fence / _Rally's download forms
        assert {m.frame for m in fence} == {mavlink.MAV_FRAME_GLOBAL} and {m.z for m in fence} == {0.0}
        assert [(m.frame, m.z) for m in points] == [(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 1000.0)] * 2
    else:
        assert {m.frame for m in fence} == {mavlink.MAV_FRAME_GLOBAL_INT}
        assert [(m.frame, round(m.z, 1)) for m in points] == [(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 1000.6)] * 2


def test_ardupilot_refuses_a_polygon_whose_vertex_count_does_not_match_and_keeps_the_old_fence():
    s = ardupilot()
    upload(s, fence_items(), FENCE)
    ack = upload(s, fence_items(n_vertices=3, count_param=4), FENCE)
    assert ack.type == mavlink.MAV_MISSION_ERROR and "Fence validation failed" in s.statustexts
    assert len(s.fence) == 5  # a fence is written only once complete and valid


@pytest.mark.parametrize(("bad", "result"), [
    (item(0, mavlink.MAV_CMD_NAV_WAYPOINT, FENCE), mavlink.MAV_MISSION_UNSUPPORTED),
    (item(0, CIRCLE, FENCE, param1=-5.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (item(0, VERTEX, FENCE, param1=300.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (item(0, CIRCLE, FENCE, 5.0, frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
])
def test_a_fence_item_ardupilot_does_not_take_is_refused(bad, result):
    s = ardupilot()
    assert upload(s, [bad], FENCE).type == result and s.fence == []


def test_more_fence_items_than_the_vehicle_holds_is_no_space():
    s = ardupilot()
    s.max_fence_items = 4
    assert upload(s, fence_items(), FENCE).type == mavlink.MAV_MISSION_NO_SPACE
    assert s.last_outcome is ServerOutcome.UPLOAD_REFUSED


def test_clearing_the_fence_leaves_the_mission_and_rally_points():
    s = ardupilot()
    upload(s, fence_items(), FENCE)
    upload(s, [item(0, RALLY_POINT, RALLY, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)], RALLY)
    out = s.receive(gcs(mavlink.MAVLink_mission_clear_all_message(VEHICLE, 1, FENCE)), 2.0)
    assert out[0].type == mavlink.MAV_MISSION_ACCEPTED and out[0].mission_type == FENCE
    assert s.fence == [] and len(s.rally) == 1
