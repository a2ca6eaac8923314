"""The mission protocol state machines against an in-memory vehicle, on a fake clock."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link.transfer import (
    ACK_MEANING,
    Clear,
    Download,
    ParamRead,
    Result,
    SetCurrent,
    Timing,
    Upload,
    ack_meaning,
    item_from_message,
    item_message,
)
from gcs_planner.mission import MissionItem

from .memory import MemoryVehicle, Wire, items, run


def upload(vehicle, its, wire=None, timing=None):
    op = Upload(its, 1, 1, timing)
    t = run(op, vehicle, wire)
    return op, t


def stored(vehicle) -> list[MissionItem]:
    return [item_from_message(m) for m in vehicle.mission]


def test_item_message_roundtrip_is_exact():
    it = items(3)[2]
    assert item_from_message(item_message(it, 1, 1)) == it


def test_upload_lossless_delivers_exact_items():
    v = MemoryVehicle()
    op, _ = upload(v, items(50))
    assert op.outcome.result is Result.SUCCESS
    assert stored(v) == items(50)
    assert op.progress == (50, 50)
    assert op.resends == 0


def test_upload_answers_legacy_mission_request_with_item_int():
    v = MemoryVehicle(legacy_requests=True)
    op, _ = upload(v, items(10))
    assert op.outcome.ok
    assert stored(v) == items(10)


@pytest.mark.parametrize("seed", range(4))
def test_upload_and_download_survive_30_percent_loss_and_reordering(seed):
    v = MemoryVehicle()
    wire = Wire(loss=0.3, latency_s=0.01, jitter_s=0.05, seed=seed)
    op, _ = upload(v, items(300), wire)
    # a lost final ACK ends UNACKNOWLEDGED; the upload layer's download then verifies
    assert op.outcome.ok or op.outcome.result is Result.UNACKNOWLEDGED, op.outcome
    assert stored(v) == items(300)
    down = Download(1, 1)
    run(down, v, Wire(loss=0.3, latency_s=0.01, jitter_s=0.05, seed=seed + 100))
    assert down.outcome.ok, down.outcome
    assert down.items == items(300)


def test_upload_to_a_vehicle_that_stops_answering_times_out_at_the_documented_limit():
    v = MemoryVehicle()
    timing = Timing()
    seen = []

    def drop(msg, direction):
        seen.append(msg)
        if len(seen) > 40:  # after ~20 items, nothing more gets through
            v.alive = False
        return False

    op = Upload(items(100), 1, 1, timing)
    t = run(op, v, Wire(drop=drop))
    assert op.outcome.result is Result.TIMEOUT
    assert "no answer" in op.outcome.message and "9 s" in op.outcome.message
    # gave up 9 s after the last answer (plus the fake clock's step), and not before
    assert timing.give_up_s == pytest.approx(9.0)
    assert 9.0 <= t <= 9.0 + 0.5
    assert op.resends == pytest.approx(9.0 / 0.25, abs=2)  # the last item re-sent every 250 ms


def test_upload_of_nothing_answered_times_out():
    v = MemoryVehicle()
    v.alive = False
    op, t = upload(v, items(5))
    assert op.outcome.result is Result.TIMEOUT
    assert op.resends == 5  # MISSION_COUNT sent 1 + 5 times
    assert t == pytest.approx(9.0, abs=0.05)


@pytest.mark.parametrize("code", [c for c in ACK_MEANING if c != mavlink.MAV_MISSION_ACCEPTED])
def test_every_ack_error_is_a_rejection_with_a_clear_message(code):
    v = MemoryVehicle(refuse_count=code, refuse_times=1)
    op, _ = upload(v, items(5))
    assert op.outcome.result is Result.REJECTED
    assert op.outcome.ack == code
    name = mavlink.enums["MAV_MISSION_RESULT"][code].name
    assert name in op.outcome.message and ACK_MEANING[code] in op.outcome.message


def test_unknown_ack_code_still_reads():
    assert "unknown result code" in ack_meaning(99)


def test_rejection_mid_upload_names_the_reason():
    v = MemoryVehicle(reject_at=(3, mavlink.MAV_MISSION_INVALID_PARAM2))
    op, _ = upload(v, items(10))
    assert op.outcome.result is Result.REJECTED
    assert "param2" in op.outcome.message
    assert op.progress[0] < 10


def test_stale_accept_before_the_last_item_is_ignored():
    op = Upload(items(5), 1, 1)
    op.start(0.0)
    op.receive(mavlink.MAVLink_mission_ack_message(255, 0, 0, 0), 0.1)
    assert not op.done


def test_requests_out_of_range_are_ignored():
    op = Upload(items(5), 1, 1)
    op.start(0.0)
    assert op.receive(mavlink.MAVLink_mission_request_int_message(255, 0, 7, 0), 0.1) == []
    out = op.receive(mavlink.MAVLink_mission_request_int_message(255, 0, 2, 0), 0.1)
    assert len(out) == 1 and out[0].seq == 2


def test_messages_of_another_mission_type_are_ignored():
    op = Upload(items(2), 1, 1)
    op.start(0.0)
    fence = mavlink.MAVLink_mission_request_int_message(255, 0, 0, mavlink.MAV_MISSION_TYPE_FENCE)
    assert op.receive(fence, 0.1) == []


def test_download_drops_out_of_sequence_items_and_re_requests():
    op = Download(1, 1)
    op.start(0.0)
    out = op.receive(mavlink.MAVLink_mission_count_message(255, 0, 2, 0), 0.01)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == 0
    it = items(2)
    assert op.receive(item_message(it[1], 255, 0), 0.02) == []  # seq 1 before seq 0: dropped
    resend = op.poll(0.02 + 0.26)
    assert resend and resend[0].seq == 0  # re-requested after the 250 ms item timeout
    op.receive(item_message(it[0], 255, 0), 0.3)
    out = op.receive(item_message(it[1], 255, 0), 0.31)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert op.outcome.ok and op.items == it


def test_download_of_empty_mission():
    v = MemoryVehicle()
    op = Download(1, 1)
    run(op, v)
    assert op.outcome.ok and op.items == []


def test_clear_and_set_current():
    v = MemoryVehicle()
    upload(v, items(4))
    sc = SetCurrent(2, 1, 1)
    run(sc, v)
    assert sc.outcome.ok and v.current == 2
    cl = Clear(1, 1)
    run(cl, v)
    assert cl.outcome.ok and v.mission == []


def test_param_read_finds_what_exists_and_reports_the_rest_missing():
    v = MemoryVehicle(params={"AIRSPEED_MIN": 22.0})
    op = ParamRead(("AIRSPEED_MIN", "AIRSPEED_MAX"), 1, 1)
    t = run(op, v, Wire(loss=0.2, seed=3))
    assert op.outcome.ok
    assert op.values == {"AIRSPEED_MIN": 22.0}
    assert "AIRSPEED_MAX" in op.outcome.message
    assert t == pytest.approx(op.timing.give_up_s, abs=0.1)


def test_lost_final_ack_without_re_ack_times_out_with_every_item_sent():
    """The upload layer then verifies by download (see test_upload.py)."""
    v = MemoryVehicle(reack=False)
    acks = []

    def drop(msg, direction):
        if msg.get_type() == "MISSION_ACK":
            acks.append(msg)
            return True
        return False

    op, t = upload(v, items(5), Wire(drop=drop))
    assert acks and op.outcome.result is Result.UNACKNOWLEDGED
    assert op.all_sent and stored(v) == items(5)
    assert t == pytest.approx(3.0, abs=0.15)  # two answer timeouts after the last request


def test_an_error_for_the_last_item_sent_again_ends_unacknowledged_at_once():
    """ArduPilot, its final ACCEPTED lost, answers the re-sent last item with MAV_MISSION_ERROR
    (it is no longer receiving): not a refusal of the upload, which the download then decides,
    and no wait for the ACK timeout. An ERROR before any re-send stays a refusal."""
    v = MemoryVehicle(reack=False, nack_late=True)
    dropped = []

    def drop(msg, direction):
        if msg.get_type() == "MISSION_ACK" and msg.type == mavlink.MAV_MISSION_ACCEPTED and not dropped:
            dropped.append(msg)
            return True
        return False

    op, t = upload(v, items(5), Wire(drop=drop))
    assert dropped and op.outcome.result is Result.UNACKNOWLEDGED, op.outcome
    assert "sent again" in op.outcome.message and "MAV_MISSION_ERROR" in op.outcome.message
    assert stored(v) == items(5)
    assert t < 1.0  # one item timeout (0.25 s) and the answer, not two answer timeouts (3 s)

    refusing = MemoryVehicle(reject_at=(2, mavlink.MAV_MISSION_ERROR))
    op, _ = upload(refusing, items(5), Wire())
    assert op.outcome.result is Result.REJECTED and op.outcome.ack == mavlink.MAV_MISSION_ERROR


@pytest.mark.parametrize("latency_s", [0.005, 0.5])
def test_items_wait_for_twice_the_round_trip_on_a_slow_link_and_250_ms_on_a_fast_one(latency_s):
    """At 0.5 s each way a fixed 250 ms item timeout sends every item and request four times;
    timed against the round trip, only the first item goes twice."""
    v = MemoryVehicle()
    op, _ = upload(v, items(10), Wire(latency_s=latency_s))
    assert op.outcome.ok and stored(v) == items(10)
    down = Download(1, 1)
    run(down, v, Wire(latency_s=latency_s))
    assert down.outcome.ok and down.items == items(10)
    if latency_s < 0.1:
        assert op.resends == down.resends == 0
        assert op.timer.timeout_s == down.timer.timeout_s == Timing().item_timeout_s
    else:
        assert op.timer.round_trip_s == pytest.approx(1.0, abs=0.05)
        assert op.timer.timeout_s == down.timer.timeout_s == Timing().answer_timeout_s  # 2 s, capped
        assert op.resends <= 1 and down.resends <= 3  # was 9 x 3 and 10 x 3


def test_the_item_timeout_does_not_grow_with_losses():
    """A round trip timed across a lost message holds the wait for its re-send; the least of
    the recent ones stays the link's (a mean would lengthen every wait after each loss)."""
    v = MemoryVehicle()
    op, _ = upload(v, items(300), Wire(loss=0.3, latency_s=0.01, jitter_s=0.02, seed=5))
    assert op.outcome.ok or op.outcome.result is Result.UNACKNOWLEDGED
    assert op.resends > 50 and op.timer.timeout_s == Timing().item_timeout_s


def test_a_late_refusal_from_before_the_download_is_asked_again_and_a_second_is_final():
    v = MemoryVehicle()
    upload(v, items(4))
    down = Download(1, 1)
    down.start(0.0)
    stale = mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_ERROR, 0)
    again = down.receive(stale, 0.1)
    assert [m.get_type() for m in again] == ["MISSION_REQUEST_LIST"] and not down.done
    assert down.receive(mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_INVALID_SEQUENCE, 0),
                        0.2) == [] and not down.done  # about items sent: never a download's
    down.receive(stale, 0.3)
    assert down.outcome.result is Result.REJECTED and down.outcome.ack == mavlink.MAV_MISSION_ERROR


def _ack(cmd, result):
    return mavlink.MAVLink_command_ack_message(cmd, result)


def test_command_resends_with_confirmation_then_accepts():
    from gcs_planner.link.transfer import Command

    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    op = Command(cmd, [33, 100000], 1, 1)
    first = op.start(0.0)
    assert first[0].get_type() == "COMMAND_LONG" and first[0].confirmation == 0 and first[0].param1 == 33
    again = op.poll(1.6)
    assert again and again[0].confirmation == 1
    assert op.receive(_ack(mavlink.MAV_CMD_NAV_LOITER_UNLIM, 0), 1.7) == [] and not op.done  # another command
    op.receive(_ack(cmd, mavlink.MAV_RESULT_ACCEPTED), 1.8)
    assert op.outcome.ok and op.outcome.ack == mavlink.MAV_RESULT_ACCEPTED


def test_command_in_progress_waits_and_denied_is_a_rejection():
    from gcs_planner.link.transfer import Command

    cmd = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    op = Command(cmd, [1], 1, 1)
    op.start(0.0)
    op.receive(_ack(cmd, mavlink.MAV_RESULT_IN_PROGRESS), 0.1)
    assert op.poll(2.0) == [] and not op.done  # no re-send while in progress
    op.receive(_ack(cmd, mavlink.MAV_RESULT_TEMPORARILY_REJECTED), 2.1)
    assert op.outcome.result is Result.REJECTED
    assert "MAV_CMD_COMPONENT_ARM_DISARM temporarily rejected" in op.outcome.message


def test_command_without_answer_times_out():
    from gcs_planner.link.transfer import Command

    op = Command(mavlink.MAV_CMD_DO_SET_MODE, [1, 10], 1, 1)
    op.start(0.0)
    t = 0.0
    while not op.done:
        t += 0.05
        op.poll(t)
    assert op.outcome.result is Result.TIMEOUT and t == pytest.approx(9.0, abs=0.06)


# ------------------------------------------------------------ parameter encodings and PARAM_SET

class BytewiseParams:
    """PX4's parameter server in memory: integers travel bytewise in the float field; a PARAM_SET
    outside ``limits`` keeps the old value (and reports it); answers the first ``mute`` sets never."""

    def __init__(self, params: dict[str, tuple[float, int]], limits: dict[str, tuple[float, float]] | None = None,
                 mute: int = 0):
        self.params = dict(params)
        self.limits = limits or {}
        self.mute = mute

    def _value(self, name):
        from gcs_planner.link.transfer import encode_param

        v, t = self.params[name]
        return mavlink.MAVLink_param_value_message(name.encode(), encode_param(v, t, True), t, len(self.params), 0)

    def receive(self, msg, now):
        from gcs_planner.link.transfer import decode_param

        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if name not in self.params:
            return []
        if msg.get_type() == "PARAM_SET":
            if self.mute > 0:
                self.mute -= 1
                return []
            v = decode_param(msg.param_value, msg.param_type, True)
            lo, hi = self.limits.get(name, (-1e9, 1e9))
            if lo <= v <= hi:
                self.params[name] = (v, self.params[name][1])
        return [self._value(name)]

    def poll(self, now):
        return []


INT32, REAL32, INT8, UINT16 = (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32,
                               mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT16)


@pytest.mark.parametrize("ptype, value", [(INT32, 2), (INT32, -5), (INT32, 474040376), (INT8, -3),
                                          (UINT16, 65000), (REAL32, 17.5)])
def test_bytewise_encoding_roundtrips_and_differs_from_c_cast(ptype, value):
    from gcs_planner.link.transfer import decode_param, encode_param

    wire = encode_param(value, ptype, bytewise=True)
    assert decode_param(wire, ptype, bytewise=True) == value
    assert decode_param(float(value), ptype, bytewise=False) == value  # ArduPilot: the value itself
    if ptype != REAL32:
        assert wire != float(value)  # PX4's 2 arrives as 2.8e-45, not 2.0


def test_param_read_decodes_px4_integers_bytewise_and_keeps_the_types():
    v = BytewiseParams({"MIS_TKO_LAND_REQ": (2, INT32), "FW_AIRSPD_MIN": (10.0, REAL32)})
    op = ParamRead(("MIS_TKO_LAND_REQ", "FW_AIRSPD_MIN"), 1, 1, bytewise=True)
    run(op, v, Wire(loss=0.2, seed=1))
    assert op.values == {"MIS_TKO_LAND_REQ": 2.0, "FW_AIRSPD_MIN": 10.0}
    assert op.types == {"MIS_TKO_LAND_REQ": INT32, "FW_AIRSPD_MIN": REAL32}
    naive = ParamRead(("MIS_TKO_LAND_REQ",), 1, 1)  # read as ArduPilot encodes: a denormal, not 2
    run(naive, v)
    assert naive.values["MIS_TKO_LAND_REQ"] < 1e-40


def test_param_set_is_resent_until_the_vehicle_reports_the_new_value():
    from gcs_planner.link.transfer import ParamSet

    v = BytewiseParams({"MIS_TKO_LAND_REQ": (2, INT32)}, mute=2)  # the first two sets unanswered
    op = ParamSet("MIS_TKO_LAND_REQ", 0, 1, 1, param_type=INT32, bytewise=True)
    t = run(op, v)
    assert op.outcome.ok and op.kept == 0 and v.params["MIS_TKO_LAND_REQ"] == (0, INT32)
    assert op.resends == 2 and t == pytest.approx(2 * op.timing.answer_timeout_s, abs=0.1)


def test_param_set_refused_value_is_rejected_naming_what_the_vehicle_kept():
    from gcs_planner.link.transfer import ParamSet

    v = BytewiseParams({"MIS_TKO_LAND_REQ": (2, INT32)}, limits={"MIS_TKO_LAND_REQ": (0, 5)})
    op = ParamSet("MIS_TKO_LAND_REQ", 9, 1, 1, param_type=INT32, bytewise=True)
    run(op, v)
    assert op.outcome.result is Result.REJECTED
    assert op.kept == 2 and v.params["MIS_TKO_LAND_REQ"] == (2, INT32)


def test_param_set_to_a_silent_vehicle_times_out():
    from gcs_planner.link.transfer import ParamSet

    op = ParamSet("MIS_TKO_LAND_REQ", 0, 1, 1, param_type=INT32, bytewise=True)
    t = run(op, BytewiseParams({"MIS_TKO_LAND_REQ": (2, INT32)}, mute=99))
    assert op.outcome.result is Result.TIMEOUT
    assert t == pytest.approx(op.timing.give_up_s, abs=0.1)
