"""The vehicle side of the mission protocol, in memory with a fake clock."""

from __future__ import annotations

import random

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


def from_gcs(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=GCS[0], srcComponent=GCS[1])
    return msg


def item_msg(
    seq: int, lat: float = 10.0, command: int = mavlink.MAV_CMD_NAV_WAYPOINT, legacy=False
):
    frame = (
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        if not legacy
        else mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    )
    if legacy:
        return from_gcs(mavlink.MAVLink_mission_item_message(
            VEHICLE, 1, seq, frame, command, 0, 1, 0, 0, 0, 0, lat + seq * 1e-3, 20.0, 100.0 + seq))  # fmt: skip
    return from_gcs(mavlink.MAVLink_mission_item_int_message(
        VEHICLE, 1, seq, frame, command, 0, 1, 0, 0, 0, 0, round((lat + seq * 1e-3) * 1e7), 200000000,
        100.0 + seq))  # fmt: skip


def count_msg(n: int, mission_type: int = 0):
    return from_gcs(mavlink.MAVLink_mission_count_message(VEHICLE, 1, n, mission_type))


def kinds(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def upload(server: MissionServer, n: int, lat: float = 10.0, t: float = 0.0) -> None:
    out = server.receive(count_msg(n), t)
    for seq in range(n):
        assert kinds(out) == ["MISSION_REQUEST_INT"] and out[0].seq == seq
        out = server.receive(item_msg(seq, lat), t)
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_ACCEPTED


def server(mode=UploadMode.ATOMIC, **kw) -> MissionServer:
    return MissionServer(VEHICLE, 1, upload_mode=mode, **kw)


@pytest.mark.parametrize("mode", list(UploadMode))
def test_upload_then_download_round_trip(mode):
    s = server(mode)
    upload(s, 5)
    assert [i.seq for i in s.items] == list(range(5))
    out = s.receive(from_gcs(mavlink.MAVLink_mission_request_list_message(VEHICLE, 1, 0)), 1.0)
    assert kinds(out) == ["MISSION_COUNT"] and out[0].count == 5
    assert (out[0].target_system, out[0].target_component) == GCS
    for seq in range(5):
        got = s.receive(
            from_gcs(mavlink.MAVLink_mission_request_int_message(VEHICLE, 1, seq, 0)), 1.0
        )
        assert kinds(got) == ["MISSION_ITEM_INT"]
        sent = item_msg(seq)
        assert (got[0].seq, got[0].x, got[0].y, got[0].z, got[0].command) == (
            seq, sent.x, sent.y, sent.z, sent.command)  # fmt: skip
    assert s.receive(from_gcs(mavlink.MAVLink_mission_ack_message(VEHICLE, 1, 0, 0)), 1.0) == []
    assert s.last_outcome is ServerOutcome.DOWNLOAD_ACKED


def test_rerequests_a_lost_item_then_gives_up_with_operation_cancelled():
    s = server()
    s.receive(count_msg(3), 0.0)
    s.receive(item_msg(0), 0.1)  # request for 1 goes out at 0.1 and the item is "lost"
    assert s.poll(0.5) == []
    again = s.poll(1.2)
    assert kinds(again) == ["MISSION_REQUEST_INT"] and again[0].seq == 1
    assert s.poll(1.5) == []  # not before another full second
    assert kinds(s.poll(2.3)) == ["MISSION_REQUEST_INT"]
    out = s.poll(0.1 + s.upload_timeout_s + 0.01)
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert s.last_outcome is ServerOutcome.UPLOAD_TIMED_OUT and not s.uploading
    assert s.poll(100.0) == []


def test_repeated_count_restarts_the_transfer_from_item_zero():
    s = server()
    s.receive(count_msg(4), 0.0)
    s.receive(item_msg(0), 0.0)
    s.receive(item_msg(1), 0.0)
    out = s.receive(count_msg(2), 0.5)
    assert kinds(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    assert ServerOutcome.UPLOAD_RESTARTED in s.outcomes
    s.receive(item_msg(0, lat=30.0), 0.6)
    out = s.receive(item_msg(1, lat=30.0), 0.7)
    assert out[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert len(s.items) == 2 and s.items[0].x == round(30.0 * 1e7)


HOME = StoredItem(0, mavlink.MAV_FRAME_GLOBAL, 16, 0, 1, 0, 0, 0, 0, -353632620, 1491652370, 584.0)


@pytest.mark.parametrize("ardupilot", [True, False])
def test_an_item_out_of_sequence_is_nacked_by_ardupilot_ignored_by_px4_and_the_transfer_continues(ardupilot):
    s = server(home=(lambda: HOME) if ardupilot else None)
    s.receive(count_msg(3), 0.0)
    s.receive(item_msg(0), 0.0)
    nack = [mavlink.MAV_MISSION_INVALID_SEQUENCE] if ardupilot else []
    for seq in (2, 0):  # ahead, and a duplicate of a stored item
        out = s.receive(item_msg(seq), 0.0)
        assert [m.type for m in out if m.get_type() == "MISSION_ACK"] == nack and len(out) == len(nack)
    assert s.uploading
    assert s.poll(0.5) == []  # the request stands until the vehicle's own timer re-asks
    assert kinds(s.poll(1.0)) == ["MISSION_REQUEST_INT"] and s.poll(1.0) == []
    assert s.receive(item_msg(1), 1.1)[0].seq == 2
    assert s.receive(item_msg(2), 1.1)[0].type == mavlink.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("ardupilot", [True, False])
def test_an_item_after_the_upload_is_refused_but_px4_repeats_its_accept_for_the_last(ardupilot):
    """The ground station re-sends the last item when the final ACK is lost: ArduPilot, no
    longer receiving, answers MAV_MISSION_ERROR; PX4 repeats ACCEPTED for that item only."""
    s = server(home=(lambda: HOME) if ardupilot else None)
    upload(s, 3)
    out = s.receive(item_msg(2), 1.0)
    assert kinds(out) == ["MISSION_ACK"]
    assert out[0].type == (mavlink.MAV_MISSION_ERROR if ardupilot else mavlink.MAV_MISSION_ACCEPTED)
    out = s.receive(item_msg(1), 1.0)
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_ERROR
    assert ("IGN MISSION_ITEM: No transfer" in s.statustexts) is not ardupilot
    assert len(s.items) == 3 and not s.uploading


def test_abandoned_upload_keeps_old_mission_in_atomic_mode():
    s = server(UploadMode.ATOMIC)
    upload(s, 5, lat=10.0)
    s.receive(count_msg(3), 10.0)
    s.receive(item_msg(0, lat=50.0), 10.0)
    s.poll(30.0)  # silence past the upload timeout
    assert s.last_outcome is ServerOutcome.UPLOAD_TIMED_OUT
    assert len(s.items) == 5 and all(i.x == round((10.0 + i.seq * 1e-3) * 1e7) for i in s.items)


def test_abandoned_upload_leaves_truncated_mixture_in_place_mode():
    s = server(UploadMode.IN_PLACE)
    upload(s, 5, lat=10.0)
    s.receive(count_msg(3), 10.0)
    assert len(s.items) == 3  # MISSION_COUNT truncates at once (ArduPilot)
    s.receive(item_msg(0, lat=50.0), 10.0)
    s.poll(30.0)
    assert [i.x for i in s.items] == [round((50.0) * 1e7), round(10.001 * 1e7), round(10.002 * 1e7)]


def test_ground_station_cancel_by_mission_ack_stops_the_upload():
    s = server()
    s.receive(count_msg(3), 0.0)
    assert s.receive(from_gcs(mavlink.MAVLink_mission_ack_message(VEHICLE, 1,
                     mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)), 0.1) == []  # fmt: skip
    assert not s.uploading and s.last_outcome is ServerOutcome.UPLOAD_CANCELLED


@pytest.mark.parametrize(
    "mission_type", [mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY, 7]
)
def test_other_mission_types_are_refused_unsupported(mission_type):
    s = server(mission_types=frozenset({0}))  # a vehicle that stores no fence or rally points
    upload(s, 2)
    for msg in (count_msg(3, mission_type),
                from_gcs(mavlink.MAVLink_mission_request_list_message(VEHICLE, 1, mission_type)),
                from_gcs(mavlink.MAVLink_mission_clear_all_message(VEHICLE, 1, mission_type))):  # fmt: skip
        out = s.receive(msg, 0.0)
        assert kinds(out) == ["MISSION_ACK"]
        assert (
            out[0].type == mavlink.MAV_MISSION_UNSUPPORTED and out[0].mission_type == mission_type
        )
    assert len(s.items) == 2 and not s.uploading


def test_home_convention_item_zero_reads_back_as_home():
    home = StoredItem(
        0, mavlink.MAV_FRAME_GLOBAL, 16, 0, 1, 0, 0, 0, 0, -353632620, 1491652370, 584.0
    )
    s = server(UploadMode.IN_PLACE, home=lambda: home)
    upload(s, 3)
    assert s.items[0].x == item_msg(0).x  # stored as uploaded ...
    got = s.receive(from_gcs(mavlink.MAVLink_mission_request_int_message(VEHICLE, 1, 0, 0)), 0.0)[0]
    assert (got.frame, got.x, got.y, got.z) == (
        0,
        home.x,
        home.y,
        584.0,
    )  # ... but read back as home


def test_legacy_requests_and_legacy_items():
    s = server(legacy_requests=True)
    out = s.receive(count_msg(2), 0.0)
    assert kinds(out) == ["MISSION_REQUEST"]
    s.receive(item_msg(0, legacy=True), 0.0)
    assert kinds(s.receive(item_msg(1, legacy=True), 0.0)) == ["MISSION_ACK"]
    assert s.items[1].x == round(10.001 * 1e7) and s.items[1].y == 200000000
    got = s.receive(from_gcs(mavlink.MAVLink_mission_request_message(VEHICLE, 1, 1, 0)), 0.0)[0]
    assert got.get_type() == "MISSION_ITEM" and got.x == pytest.approx(10.001, abs=1e-7)


def test_clear_all_and_refusals():
    s = server(may_clear=lambda: allowed)
    upload(s, 3)
    allowed = False
    out = s.receive(from_gcs(mavlink.MAVLink_mission_clear_all_message(VEHICLE, 1, 0)), 0.0)
    assert out[0].type == mavlink.MAV_MISSION_ERROR and len(s.items) == 3
    allowed = True
    out = s.receive(from_gcs(mavlink.MAVLink_mission_clear_all_message(VEHICLE, 1, 0)), 0.0)
    assert out[0].type == mavlink.MAV_MISSION_ACCEPTED and s.items == []
    s.refuse_uploads_with = mavlink.MAV_MISSION_NO_SPACE
    assert s.receive(count_msg(3), 0.0)[0].type == mavlink.MAV_MISSION_NO_SPACE
    s.refuse_uploads_with = None
    assert s.receive(count_msg(10_000), 0.0)[0].type == mavlink.MAV_MISSION_NO_SPACE


def test_requests_out_of_range_and_a_second_uploader():
    s = server()
    upload(s, 2)
    out = s.receive(from_gcs(mavlink.MAVLink_mission_request_int_message(VEHICLE, 1, 9, 0)), 0.0)
    assert kinds(out) == ["MISSION_COUNT", "MISSION_ACK"]
    assert out[1].type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    s.receive(count_msg(2), 0.0)
    other = mavlink.MAVLink_mission_count_message(VEHICLE, 1, 2, 0)
    other._header = mavlink.MAVLink_header(other.id, srcSystem=200, srcComponent=1)
    assert s.receive(other, 0.0)[0].type == mavlink.MAV_MISSION_DENIED


class LossyUploader:
    """A minimal ground-side uploader with its own retries, for lossy-channel tests."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.done = None
        self.last_sent = -1.0

    def start(self, now):
        self.last_sent = now
        return [count_msg(self.n)]

    def receive(self, msg, now):
        if msg.get_type() == "MISSION_REQUEST_INT":
            self.last_sent = now
            return [item_msg(msg.seq)]
        if msg.get_type() == "MISSION_ACK":
            self.done = msg.type
        return []

    def poll(self, now):
        if self.done is None and now - self.last_sent > 2.5:
            return self.start(now)  # nothing heard: start over
        return []


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mode", list(UploadMode))
def test_upload_completes_over_a_lossy_reordering_channel(seed, mode):
    rng = random.Random(seed)
    s = server(mode)
    gcs = LossyUploader(12)
    in_flight: list[tuple[float, str, object]] = []

    def send(msgs, to, now):
        for m in msgs:
            if rng.random() < 0.25:
                continue  # lost
            delay = 0.01 + (rng.random() * 0.3 if rng.random() < 0.3 else 0.0)  # some overtake
            in_flight.append((now + delay, to, m))

    now = 0.0
    send(gcs.start(now), "vehicle", now)
    while gcs.done is None and now < 120.0:
        now += 0.01
        in_flight.sort(key=lambda e: e[0])
        while in_flight and in_flight[0][0] <= now:
            _, to, m = in_flight.pop(0)
            if to == "vehicle":
                send(s.receive(m, now), "gcs", now)
            else:
                send(gcs.receive(m, now), "vehicle", now)
        send(s.poll(now), "gcs", now)
        send(gcs.poll(now), "vehicle", now)
    assert gcs.done == mavlink.MAV_MISSION_ACCEPTED
    assert [i.x for i in s.items] == [item_msg(k).x for k in range(12)]


def test_items_with_impossible_fields_are_refused_with_the_matching_result():
    for field, value, result in (("x", 91 * 10**7, mavlink.MAV_MISSION_INVALID_PARAM5_X),
                                 ("y", -181 * 10**7, mavlink.MAV_MISSION_INVALID_PARAM6_Y),
                                 ("z", float("nan"), mavlink.MAV_MISSION_INVALID_PARAM7)):  # fmt: skip
        s = server()
        upload(s, 2)
        s.receive(count_msg(2), 1.0)
        bad = item_msg(0)
        setattr(bad, field, value)
        out = s.receive(bad, 1.0)
        assert kinds(out) == ["MISSION_ACK"] and out[0].type == result
        assert not s.uploading and len(s.items) == 2
    s = server()
    s.receive(count_msg(1), 0.0)
    nan_params = item_msg(0)
    nan_params.param4 = float("nan")  # "default yaw": allowed
    assert s.receive(nan_params, 0.0)[0].type == mavlink.MAV_MISSION_ACCEPTED


def test_ardupilot_storage_hands_back_what_arduplane_stores():
    """The table measured on ArduPlane 4.7 SITL (shared/ardupilot/README.md), item by item."""
    s = server(UploadMode.IN_PLACE, storage=ardupilot_storage)
    rel_int, mission = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_MISSION
    sent = [  # (frame, command, param1..4)
        (rel_int, mavlink.MAV_CMD_NAV_WAYPOINT, 1.5, 36.4, 10.7, 0.0),
        (rel_int, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 300.0, 0.0, 0.0),
        (rel_int, mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0.0, 0.0, 390.0, 0.0),
        (rel_int, mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0.0, 0.0, -1250.6, 0.0),
        (mission, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, 17.173, -1.0, 0.0),
        (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 5.0, 0.0, 0.0),
    ]
    out = s.receive(count_msg(len(sent)), 0.0)
    for seq, (frame, cmd, *params) in enumerate(sent):
        assert out[0].seq == seq
        out = s.receive(from_gcs(mavlink.MAVLink_mission_item_int_message(
            VEHICLE, 1, seq, frame, cmd, 0, 1, *params, 350000000 + seq, 1490000000, 100.0)), 0.0)  # fmt: skip
    assert out[0].type == mavlink.MAV_MISSION_ACCEPTED
    got = [(it.frame, it.param1, it.param2, it.param3) for it in s.items]
    assert got == [
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 36.0, 10.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 255.0, 0.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0, 390.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0, -1250.0),
        (mavlink.MAV_FRAME_GLOBAL, 0.0, pytest.approx(17.173, abs=1e-5), -1.0),
        (mavlink.MAV_FRAME_GLOBAL, 0.0, 5.0, 0.0),
    ]
    assert [(it.x, it.y) for it in s.items] == [(350000000 + i, 1490000000) for i in range(len(sent))]
