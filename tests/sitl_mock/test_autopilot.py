"""The simulated autopilot in memory: boot, commands, parameters, streams, mission execution."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import MockAutopilot
from sitl_mock.config import ARDUPLANE_PREARM_S, ARDUPLANE_SITL_AIR_C, VehicleConfig
from sitl_mock.geo import LocalFrame
from sitl_mock.mission_server import UploadMode
from sitl_mock.modes import Mode, VehicleIdentity, px4_custom_mode
from sitl_mock.vehicle import Airframe

from .missions import (
    CHANGE_SPEED,
    LOITER_TIME,
    LOITER_TURNS,
    LOITER_UNLIM,
    WAYPOINT,
    ack_of,
    arm_and_auto,
    command,
    from_gcs,
    item,
    load,
    run_until,
    sync_mission,
)  # fmt: skip

FRAME = LocalFrame(34.25, 108.95, 400.0)
C = mavlink


def autopilot(**kw) -> MockAutopilot:
    kw.setdefault("boot_s", 0.0)
    kw.setdefault("airframe", Airframe(v_min=20, v_max=50, max_turn_rate_deg_s=12))
    return MockAutopilot(VehicleConfig(system_id=kw.pop("system_id", 1), frame=FRAME, **kw))


def texts(msgs) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def test_boot_phase_refuses_arming_and_uploads_then_becomes_ready():
    ap = autopilot(boot_s=2.0, prearm_s=2.0)  # settled at boot (ArduPlane's own settling: below)
    count = ap.handle(from_gcs(C.MAVLink_mission_count_message(1, 1, 3, 0)), 0.0)
    assert count[0].type == C.MAV_MISSION_NO_SPACE  # from the very start
    ap.step(0.05)
    hb = ap.message("HEARTBEAT")
    assert hb.custom_mode == Mode.INITIALISING and hb.system_status == C.MAV_STATE_BOOT
    out = command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_of(out) == C.MAV_RESULT_FAILED
    assert any(t.startswith("PreArm: ") for t in texts(ap.drain()))
    count = ap.handle(from_gcs(C.MAVLink_mission_count_message(1, 1, 3, 0)), 0.0)
    assert count[0].get_type() == "MISSION_ACK" and count[0].type == C.MAV_MISSION_NO_SPACE
    assert ack_of(command(ap, C.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)) == C.MAV_RESULT_FAILED
    run_until(ap, lambda a: not a.booting, 3.0)
    assert ap.mode is Mode.MANUAL and 1.95 <= ap.time <= 2.1
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == C.MAV_RESULT_ACCEPTED
    hb = ap.message("HEARTBEAT")
    assert (
        hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
        and hb.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    )
    assert (hb.type, hb.autopilot) == (C.MAV_TYPE_FIXED_WING, C.MAV_AUTOPILOT_ARDUPILOTMEGA)


def test_command_results_unsupported_malformed_denied():
    ap = autopilot()
    assert ack_of(command(ap, C.MAV_CMD_DO_FLIGHTTERMINATION, 1)) == C.MAV_RESULT_UNSUPPORTED
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, math.nan)) == C.MAV_RESULT_DENIED
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 3)) == C.MAV_RESULT_DENIED
    assert ack_of(command(ap, C.MAV_CMD_DO_SET_MODE, 1, 99)) == C.MAV_RESULT_FAILED
    assert (
        ack_of(command(ap, C.MAV_CMD_DO_SET_MODE, 0, 10)) == C.MAV_RESULT_UNSUPPORTED
    )  # no custom flag
    assert ack_of(command(ap, C.MAV_CMD_MISSION_START)) == C.MAV_RESULT_FAILED  # no mission
    assert ack_of(command(ap, C.MAV_CMD_DO_SET_MISSION_CURRENT, 5)) == C.MAV_RESULT_DENIED
    assert ack_of(command(ap, C.MAV_CMD_REQUEST_MESSAGE, 9999)) == C.MAV_RESULT_DENIED
    acks = ap.handle(from_gcs(C.MAVLink_set_mode_message(1, 1, 12)), 0.0)
    assert acks[0].command == C.MAVLINK_MSG_ID_SET_MODE and acks[0].result == C.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.LOITER


def test_messages_for_another_system_are_ignored():
    ap = autopilot(system_id=3)
    assert (
        ap.handle(from_gcs(C.MAVLink_command_long_message(4, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)), 0.0)
        == []
    )
    assert not ap.armed


def test_change_speed_outside_limits_is_ignored_with_statustext():
    ap = autopilot()
    assert ack_of(command(ap, C.MAV_CMD_DO_CHANGE_SPEED, 0, 33.0)) == C.MAV_RESULT_ACCEPTED
    assert ap.airspeed_target == 33.0
    assert ack_of(command(ap, C.MAV_CMD_DO_CHANGE_SPEED, 0, 70.0)) == C.MAV_RESULT_FAILED
    assert ap.airspeed_target == 33.0
    assert any("outside [20, 50]" in t for t in texts(ap.drain()))


def test_parameters_read_list_and_set():
    ap = autopilot()
    one = ap.handle(from_gcs(C.MAVLink_param_request_read_message(1, 1, b"AIRSPEED_MAX", -1)), 0.0)
    assert one[0].param_id == "AIRSPEED_MAX" and one[0].param_value == 50.0
    listing = ap.handle(from_gcs(C.MAVLink_param_request_list_message(1, 1)), 0.0)
    names = {m.param_id for m in listing}
    assert {"AIRSPEED_MIN", "AIRSPEED_MAX", "WP_RADIUS"} <= names
    assert all(m.param_count == len(listing) for m in listing)
    set_ = ap.handle(
        from_gcs(C.MAVLink_param_set_message(1, 1, b"AIRSPEED_MAX", 45.0, C.MAV_PARAM_TYPE_REAL32)),
        0.0,
    )
    assert set_[0].param_value == 45.0
    assert ack_of(command(ap, C.MAV_CMD_DO_CHANGE_SPEED, 0, 48.0)) == C.MAV_RESULT_FAILED
    assert (
        ap.handle(from_gcs(C.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)), 0.0) == []
    )


def test_message_interval_sets_stream_rate_in_simulated_time():
    ap = autopilot()
    gpi = C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert (
        ack_of(command(ap, C.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000)) == C.MAV_RESULT_ACCEPTED
    )
    assert (
        ack_of(command(ap, C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, -1))
        == C.MAV_RESULT_ACCEPTED
    )
    seen = []
    for _ in range(200):  # 10 simulated seconds
        ap.step(0.05)
        seen += ap.telemetry()
    names = [m.get_type() for m in seen]
    assert 99 <= names.count("GLOBAL_POSITION_INT") <= 101
    assert names.count("ATTITUDE") == 0 and 10 <= names.count("HEARTBEAT") <= 11
    stamps = [m.time_boot_ms for m in seen if m.get_type() == "GLOBAL_POSITION_INT"]
    assert stamps[-1] == pytest.approx(10_000, abs=60) and stamps == sorted(stamps)
    assert 10 <= names.count("EXTENDED_SYS_STATE") <= 11
    assert ap.message("EXTENDED_SYS_STATE").landed_state == C.MAV_LANDED_STATE_ON_GROUND
    got = command(ap, C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
    assert [m.get_type() for m in got] == ["HOME_POSITION", "COMMAND_ACK"]


def test_synchronised_start_jumps_to_the_speed_item_from_the_hold():
    ap = autopilot()
    path = [(2000.0, 1000.0), (4000.0, 1000.0)]
    items = sync_mission(FRAME, (1000.0, 1000.0), path, speed=30.0)
    load(ap, items)
    arm_and_auto(ap)
    said = run_until(ap, lambda a: a.current_seq == 3 and a.nav.on_circle_time > 20, 300)
    reached = [m.seq for m in said if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2]  # takeoff and the start point; now holding in the loiter
    assert ap.mode is Mode.AUTO and ap.airspeed_target == ap.airframe.cruise_speed
    out = ap.handle(from_gcs(C.MAVLink_mission_set_current_message(1, 1, 4)), 0.0)
    assert out[-1].get_type() == "MISSION_CURRENT" and out[-1].seq == 4  # the echo, as ArduPilot
    said = ap.drain()
    assert [m.seq for m in said if m.get_type() == "MISSION_ITEM_REACHED"] == [4]
    assert [m.seq for m in said if m.get_type() == "MISSION_CURRENT"] == [5]  # now flying 5
    assert ap.airspeed_target == 30.0 and ap.current_seq == 5
    said = run_until(ap, lambda a: a.current_seq == 7, 300)
    assert [m.seq for m in said if m.get_type() == "MISSION_ITEM_REACHED"] == [5, 6]
    assert ap.message("MISSION_CURRENT").mission_state == C.MISSION_STATE_ACTIVE


def test_do_set_mission_current_command_does_the_same_jump():
    ap = autopilot(airborne=True, altitude_m=100)
    items = sync_mission(FRAME, (500.0, 0.0), [(3000.0, 0.0)], speed=25.0, takeoff=False)
    load(ap, items)
    arm_and_auto(ap)
    run_until(ap, lambda a: a.current_seq == 2, 100)
    out = command(ap, C.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    assert (
        ack_of(out) == C.MAV_RESULT_ACCEPTED and ap.current_seq == 4 and ap.airspeed_target == 25.0
    )


def test_loiter_turns_and_time_complete_then_mission_end_means_rtl():
    ap = autopilot(airborne=True, altitude_m=100)
    items = [item(FRAME, 0, WAYPOINT), item(FRAME, 1, LOITER_TURNS, 0, 800, p1=2, p3=150),
             item(FRAME, 2, LOITER_TIME, 0, 800, p1=60, p3=-150)]  # fmt: skip
    load(ap, items)
    arm_and_auto(ap)
    said = run_until(ap, lambda a: a.current_seq == 2, 200)
    circle_s = 2 * math.pi * 150 / ap.airframe.cruise_speed
    assert ap.time == pytest.approx(2 * circle_s + 800 / 35, rel=0.25)
    t0 = ap.time
    said = run_until(ap, lambda a: a.mode is Mode.RTL, 200)
    assert ap.time - t0 == pytest.approx(60, abs=15)
    assert "Mission complete, changing mode to RTL" in texts(said)
    run_until(ap, lambda a: math.hypot(a.state.east, a.state.north) < 150, 200)


def test_loiter_keeps_its_radius_and_direction():
    ap = autopilot(airborne=True, altitude_m=100)
    load(ap, [item(FRAME, 0, WAYPOINT), item(FRAME, 1, LOITER_UNLIM, 0, 0, p3=-200)])
    arm_and_auto(ap)
    run_until(ap, lambda a: a.nav.on_circle_time > 60, 400)
    dists, rates = [], []
    for _ in range(600):
        ap.step(0.05)
        dists.append(math.hypot(ap.state.east, ap.state.north))
        rates.append(ap.state.turn_rate)
    assert max(dists) < 215 and min(dists) > 185
    assert sum(rates) > 0  # negative radius: counter-clockwise (turning left)


def test_mission_start_command_restarts_from_the_first_item():
    ap = autopilot(airborne=True, altitude_m=100)
    load(
        ap,
        [
            item(FRAME, 0, WAYPOINT),
            item(FRAME, 1, WAYPOINT, 0, 3000),
            item(FRAME, 2, WAYPOINT, 3000, 3000),
        ],
    )
    assert ack_of(command(ap, C.MAV_CMD_MISSION_START)) == C.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.AUTO and ap.current_seq == 1


def test_change_speed_item_outside_limits_is_skipped_with_statustext():
    ap = autopilot(airborne=True, altitude_m=100)
    load(ap, [item(FRAME, 0, WAYPOINT), item(FRAME, 1, CHANGE_SPEED, p1=0, p2=90, at_origin_zero=True),
              item(FRAME, 2, WAYPOINT, 0, 5000)])  # fmt: skip
    arm_and_auto(ap)
    assert ap.current_seq == 2 and ap.airspeed_target == ap.airframe.cruise_speed
    assert any("ignored" in t for t in texts(ap.drain()))


def test_px4_identity_modes_no_home_item_and_atomic_upload():
    ap = autopilot(identity=VehicleIdentity.PX4)
    assert ap.server.upload_mode is UploadMode.ATOMIC and ap.server.home is None
    load(ap, [item(FRAME, 0, WAYPOINT, 100, 100), item(FRAME, 1, WAYPOINT, 200, 200)])
    got = ap.handle(from_gcs(C.MAVLink_mission_request_int_message(1, 1, 0, 0)), 0.0)[0]
    assert (got.x, got.frame) == (
        item(FRAME, 0, WAYPOINT, 100, 100).x,
        C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    )
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == C.MAV_RESULT_ACCEPTED
    assert ack_of(command(ap, C.MAV_CMD_DO_SET_MODE, 1, 4, 4)) == C.MAV_RESULT_ACCEPTED
    hb = ap.message("HEARTBEAT")
    assert hb.autopilot == C.MAV_AUTOPILOT_PX4 and hb.custom_mode == px4_custom_mode(4, 4)
    assert ap.mode is Mode.AUTO and ap.current_seq == 0


def test_ardupilot_download_reports_home_and_current_flag():
    ap = autopilot()
    load(ap, sync_mission(FRAME, (100.0, 100.0), [(900.0, 900.0)], speed=30))
    home = ap.handle(from_gcs(C.MAVLink_mission_request_int_message(1, 1, 0, 0)), 0.0)[0]
    assert home.frame == C.MAV_FRAME_GLOBAL and home.z == pytest.approx(400.0)
    lat, lon = FRAME.to_global(0.0, 0.0)
    assert (home.x, home.y) == (round(lat * 1e7), round(lon * 1e7))
    first = ap.handle(from_gcs(C.MAVLink_mission_request_int_message(1, 1, 1, 0)), 0.0)[0]
    assert first.current == 0  # nothing is executing yet
    arm_and_auto(ap)
    first = ap.handle(from_gcs(C.MAVLink_mission_request_int_message(1, 1, 1, 0)), 0.0)[0]
    assert first.current == 1  # the nav command being flown


def test_disarm_in_flight_refused_unless_forced():
    ap = autopilot(airborne=True, altitude_m=100)
    assert ap.message("EXTENDED_SYS_STATE").landed_state == C.MAV_LANDED_STATE_IN_AIR
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == C.MAV_RESULT_FAILED
    assert ap.armed
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)) == C.MAV_RESULT_ACCEPTED
    assert not ap.armed


def test_reposition_in_guided_flies_to_the_point_and_circles_it():
    ap = autopilot(airborne=True, altitude_m=100)
    lat, lon = FRAME.to_global(3000.0, 1000.0)
    msg = C.MAVLink_command_int_message(1, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        C.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 250, 0,
                                        round(lat * 1e7), round(lon * 1e7), 150.0)  # fmt: skip
    assert ap.handle(from_gcs(msg), 0.0)[-1].result == C.MAV_RESULT_FAILED  # not in GUIDED, no flag
    msg.param2 = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    assert ap.handle(from_gcs(msg), 0.0)[-1].result == C.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.GUIDED
    run_until(ap, lambda a: a.nav.on_circle_time > 60, 400)
    d = math.hypot(ap.state.east - 3000.0, ap.state.north - 1000.0)
    assert abs(d - 250.0) < 15 and ap.state.alt == pytest.approx(150.0)
    bad = C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_REPOSITION, 0, 0, 1, 0, 0, 95.0, 0, 100)
    assert ap.handle(from_gcs(bad), 0.0)[-1].result == C.MAV_RESULT_DENIED


def _px4_param(ap, name):
    import struct

    reply = ap.handle(from_gcs(C.MAVLink_param_request_read_message(1, 1, name.encode(), -1)), 0.0)[0]
    assert reply.param_id == name
    if reply.param_type == C.MAV_PARAM_TYPE_REAL32:
        return reply.param_value
    return struct.unpack("<i", struct.pack("<f", reply.param_value))[0]  # PX4 sends integers bytewise


def test_px4_mode_refuses_a_speed_item_in_a_global_frame_and_stores_as_px4():
    ap = autopilot(identity=VehicleIdentity.PX4)
    takeoff = item(FRAME, 0, C.MAV_CMD_NAV_TAKEOFF, 100, 100, p1=15.0)
    speed = item(FRAME, 1, CHANGE_SPEED, p1=0.0, p2=25.0, p3=-1.0, at_origin_zero=True)  # frame 6
    ap.handle(from_gcs(C.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    ap.handle(takeoff, 0.0)
    refused = ap.handle(speed, 0.0)[-1]
    assert refused.get_type() == "MISSION_ACK" and refused.type == C.MAV_MISSION_UNSUPPORTED
    speed.frame = C.MAV_FRAME_MISSION
    load(ap, [takeoff, speed])
    got = [ap.handle(from_gcs(C.MAVLink_mission_request_int_message(1, 1, s, 0)), 0.0)[0] for s in (0, 1)]
    assert got[0].command == C.MAV_CMD_NAV_TAKEOFF and got[0].param1 == 0.0  # no takeoff pitch kept
    assert (got[1].frame, got[1].param2) == (C.MAV_FRAME_MISSION, 25.0)
    assert _px4_param(ap, "FW_AIRSPD_MIN") == 20.0 and _px4_param(ap, "FW_AIRSPD_MAX") == 50.0


def test_px4_mode_will_not_start_a_mission_without_a_landing_until_allowed_and_rejudged():
    ap = autopilot(identity=VehicleIdentity.PX4)
    assert _px4_param(ap, "MIS_TKO_LAND_REQ") == 2  # PX4's fixed-wing default: a landing required
    mission = [item(FRAME, 0, C.MAV_CMD_NAV_TAKEOFF, 100, 100), item(FRAME, 1, WAYPOINT, 900, 900),
               item(FRAME, 2, LOITER_UNLIM, 900, 900)]
    load(ap, mission)
    ap.step(0.05)
    assert any("Landing waypoint/pattern" in t for t in texts(ap.drain()))
    assert ack_of(command(ap, C.MAV_CMD_DO_SET_MODE, 1, 4, 4)) == C.MAV_RESULT_ACCEPTED
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert any(t.startswith("Arming denied") for t in texts(ap.drain())) and not ap.armed
    import struct

    zero = struct.unpack("<f", struct.pack("<i", 0))[0]
    set_ = ap.handle(from_gcs(C.MAVLink_param_set_message(1, 1, b"MIS_TKO_LAND_REQ", zero,
                                                          C.MAV_PARAM_TYPE_INT32)), 0.0)
    assert set_ and _px4_param(ap, "MIS_TKO_LAND_REQ") == 0
    # as PX4: the stored mission keeps the verdict it got when it changed
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == C.MAV_RESULT_TEMPORARILY_REJECTED
    ap.handle(from_gcs(C.MAVLink_mission_clear_all_message(1, 1, 0)), 0.0)
    load(ap, mission)
    ap.step(0.05)
    assert ack_of(command(ap, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == C.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize(("air_c", "ratio"), [(ARDUPLANE_SITL_AIR_C, 1.0695), (None, 1.0)])
def test_with_a_temperature_the_mock_flies_true_airspeed_as_arduplane_does(air_c, ratio):
    """ArduPlane SITL at 704 m AMSL in still air: 21.57 m/s indicated, 23.07 m/s over the ground
    (EAS2TAS 1.0695): it commands and reports equivalent airspeed. So does the mock, given the air's
    temperature."""
    frame = LocalFrame(-35.36, 149.17, 584.0)
    ap = MockAutopilot(VehicleConfig(system_id=1, frame=frame, boot_s=0.0, airborne=True, altitude_m=120.0,
                                 air_temperature_c=air_c, airframe=Airframe(v_min=10, v_max=30, cruise=21.57)))
    load(ap, [item(frame, 0, WAYPOINT), item(frame, 1, LOITER_UNLIM, 0, 0, p3=-300)])
    arm_and_auto(ap)
    run_until(ap, lambda a: a.nav.on_circle_time > 60, 400)
    hud = ap.message("VFR_HUD")
    assert hud.airspeed == pytest.approx(21.57, abs=0.05)
    assert hud.groundspeed == pytest.approx(21.57 * ratio, abs=0.06)


def test_ardupilot_takes_uploads_after_boot_but_refuses_to_arm_until_its_ekf_settles():
    """As ArduPlane 4.7 SITL: uploads after 1-2 s, arming refused (with "Arm: ..." texts) for
    about 20 s, MISSION_REQUEST (legacy) for every item."""
    ap = autopilot(boot_s=1.5)
    arm = from_gcs(C.MAVLink_command_long_message(1, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    run_until(ap, lambda a: a.time > 2.0, 100)
    req = ap.handle(from_gcs(C.MAVLink_mission_count_message(1, 1, 2, 0)), ap.time)
    assert [m.get_type() for m in req] == ["MISSION_REQUEST"]
    run_until(ap, lambda a: a.time > 10.0, 400)
    out = ap.handle(arm, ap.time)
    assert ack_of(out) == C.MAV_RESULT_FAILED and any(t.startswith("Arm: ") for t in texts(ap.drain()))
    assert not ap.armed
    run_until(ap, lambda a: a.time > ARDUPLANE_PREARM_S + 0.1, 800)
    assert ack_of(ap.handle(arm, ap.time)) == C.MAV_RESULT_ACCEPTED and ap.armed
