"""The mock autopilot's parts alone: telemetry from a hand-made snapshot, the mode encoding,
guidance progress and the command table, each without an autopilot around it."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as C

from sitl_mock import commands, telemetry
from sitl_mock.execution import MissionHost
from sitl_mock.guidance import Arrival, Nav, progress
from sitl_mock.modes import Mode, VehicleIdentity, custom_mode, decode_mode, px4_custom_mode
from sitl_mock.vehicle import AircraftState, Airframe

from .missions import ack_of, command
from .test_autopilot import autopilot

SNAP = telemetry.TelemetrySnapshot(
    system_id=7, identity=VehicleIdentity.PX4, time_s=12.345, booting=False, armed=True,
    mode=Mode.AUTO, lat=-35.0, lon=149.0, alt=120.0, ground_e=30.0, ground_n=-10.0,
    groundspeed=math.hypot(30.0, 10.0), airspeed=28.0, climb=-1.5, turn_rate=0.0, psi=0.3,
    heading_deg=72.0, airborne=True, v_max=40.0, nav_kind="land", nav_alt=0.0, home_lat=-35.001,
    home_lon=149.001, home_alt_amsl=584.0, home_local=(10.0, 20.0), mission_current=(3, 9, 3, 1),
)  # fmt: skip


def test_telemetry_is_built_from_a_snapshot_alone():
    hb = telemetry.MESSAGES["HEARTBEAT"](SNAP)
    assert hb.autopilot == C.MAV_AUTOPILOT_PX4 and hb.custom_mode == px4_custom_mode(4, 4)
    assert hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == C.MAV_STATE_ACTIVE
    pos = telemetry.MESSAGES["GLOBAL_POSITION_INT"](SNAP)
    assert (pos.time_boot_ms, pos.lat, pos.relative_alt, pos.alt) == (12345, -350000000, 120000, 704000)
    assert (pos.vx, pos.vy, pos.vz) == (-1000, 3000, 150)  # north, east, down in cm/s
    assert telemetry.MESSAGES["EXTENDED_SYS_STATE"](SNAP).landed_state == C.MAV_LANDED_STATE_LANDING
    cur = telemetry.MESSAGES["MISSION_CURRENT"](SNAP)
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == (3, 9, 3, 1)
    ardu = telemetry.MESSAGES["HEARTBEAT"](SNAP._replace(identity=VehicleIdentity.ARDUPILOT, armed=False))
    assert ardu.custom_mode == Mode.AUTO and not ardu.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED


def test_modes_encode_and_decode_both_ways():
    flag = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for mode in (Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.TAKEOFF, Mode.MANUAL):
        cm = custom_mode(VehicleIdentity.PX4, mode)
        assert decode_mode(VehicleIdentity.PX4, flag, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF) == mode
        assert decode_mode(VehicleIdentity.ARDUPILOT, flag, custom_mode(VehicleIdentity.ARDUPILOT, mode)) == mode
    assert decode_mode(VehicleIdentity.PX4, flag, 3, 0) == Mode.FBWB  # POSCTL: the first mode shown as it
    assert decode_mode(VehicleIdentity.PX4, flag, 3, 1) == Mode.CRUISE  # a POSCTL sub mode the mock lacks
    assert decode_mode(VehicleIdentity.PX4, flag, 9, 9) is None
    assert decode_mode(VehicleIdentity.ARDUPILOT, 0, int(Mode.AUTO)) is None  # no custom-mode flag


def test_progress_says_when_a_nav_is_done():
    frame = Airframe(v_min=20, v_max=50, max_turn_rate_deg_s=12)
    up = AircraftState(east=5.0, north=6.0, alt=99.5, airspeed=25.0, airborne=True)
    assert progress(up, Nav("takeoff", alt=100.0, seq=2), 0.05, 25.0, frame, 80.0) is Arrival.REACHED
    orbit = progress(up, Nav("takeoff", alt=100.0), 0.05, 25.0, frame, 80.0)  # TAKEOFF mode
    assert isinstance(orbit, Nav) and orbit.kind == "loiter" and orbit.point == (5.0, 6.0)
    assert progress(up, Nav("takeoff", alt=150.0, seq=2), 0.05, 25.0, frame, 80.0) is None
    r = 1.15 * frame.turn_radius(25.0)
    on = AircraftState(east=r, north=0.0, alt=100.0, airspeed=25.0, airborne=True)
    loiter = Nav("loiter", point=(0.0, 0.0), alt=100.0, radius=50.0, seq=4, loiter_seconds=1.0)
    results = [progress(on, loiter, 0.25, 25.0, frame, 80.0) for _ in range(4)]
    assert results == [None, None, None, Arrival.REACHED] and loiter.on_circle_time == 1.0
    ground = AircraftState(alt=0.2, airborne=True)
    assert progress(ground, Nav("land", point=(0.0, 0.0), alt=0.0, seq=5), 0.05, 25.0, frame, 80.0) \
        is Arrival.LANDED


def test_the_command_table_answers_what_it_does_not_hold_as_unsupported():
    ap = autopilot()
    assert C.MAV_CMD_DO_REPOSITION in commands.HANDLERS and C.MAV_CMD_DO_FLIGHTTERMINATION not in commands.HANDLERS
    assert ack_of(command(ap, C.MAV_CMD_DO_FLIGHTTERMINATION, 1)) == C.MAV_RESULT_UNSUPPORTED
    assert ack_of(command(ap, C.MAV_CMD_DO_CHANGE_SPEED, math.nan, 30)) == C.MAV_RESULT_DENIED  # param1 NaN
    replies = command(ap, C.MAV_CMD_GET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_VFR_HUD)
    assert [m.get_type() for m in replies] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
    assert replies[0].interval_us == 250000


def test_the_autopilot_is_what_its_parts_act_on():
    ap = autopilot()
    assert isinstance(ap, MissionHost) and isinstance(ap, commands.CommandHost)
    assert not isinstance(object(), MissionHost)
