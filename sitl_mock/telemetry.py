"""Telemetry messages built from a snapshot of one vehicle: pure functions, snapshot in, message out.

The autopilot copies what the wire shows into a :class:`TelemetrySnapshot` (time stamps
from the simulated clock); each builder turns one into a pymavlink message. ``MESSAGES``
maps the message names the streams and MAV_CMD_REQUEST_MESSAGE use to their builders;
``DEFAULT_INTERVALS`` are the stream rates, in simulated seconds, of a freshly booted
vehicle (ArduPilot-like).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.modes import Mode, VehicleIdentity, custom_mode
from sitl_mock.vehicle import compass_deg, wrap_pi

GRAVITY = 9.80665


class TelemetrySnapshot(NamedTuple):
    """What one vehicle's telemetry shows at one simulated instant (a named tuple: immutable,
    and cheap to take a few times a second for hundreds of vehicles)."""

    system_id: int
    identity: VehicleIdentity
    time_s: float
    booting: bool
    armed: bool
    mode: Mode
    # the aircraft (local metres, m/s, radians as in vehicle.AircraftState)
    lat: float  # NaN in a snapshot taken only for messages not in POSITIONED
    lon: float
    alt: float  # above home
    ground_e: float
    ground_n: float
    groundspeed: float
    airspeed: float
    climb: float
    turn_rate: float
    psi: float
    heading_deg: float
    airborne: bool
    v_max: float
    nav_kind: str
    nav_alt: float
    # home
    home_lat: float
    home_lon: float
    home_alt_amsl: float
    home_local: tuple[float, float]
    #: MISSION_CURRENT's fields: (seq, total, mission_state, mission_mode)
    mission_current: tuple[int, int, int, int]


DEFAULT_INTERVALS: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "GLOBAL_POSITION_INT": 0.25,
    "VFR_HUD": 0.25,
    "ATTITUDE": 0.25,
    "MISSION_CURRENT": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
}

_AUTO_LIKE = {"AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "TAKEOFF"}


def base_mode(ap: TelemetrySnapshot) -> int:
    """HEARTBEAT base_mode flags as ArduPilot sets them: custom mode, armed, and the mode's kind."""
    F = mavlink
    flags = F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if ap.armed:
        flags |= F.MAV_MODE_FLAG_SAFETY_ARMED
    name = ap.mode.name
    if name == "MANUAL":
        flags |= F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif name in _AUTO_LIKE:
        flags |= F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_GUIDED_ENABLED
        flags |= F.MAV_MODE_FLAG_AUTO_ENABLED
    elif name != "INITIALISING":
        flags |= F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    return flags


def time_boot_ms(ap: TelemetrySnapshot) -> int:
    return int(ap.time_s * 1000.0) & 0xFFFFFFFF


def heartbeat(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    F = mavlink
    if ap.booting:
        status = F.MAV_STATE_BOOT
    else:
        status = F.MAV_STATE_ACTIVE if ap.armed else F.MAV_STATE_STANDBY
    autopilot = (
        F.MAV_AUTOPILOT_PX4 if ap.identity is VehicleIdentity.PX4 else F.MAV_AUTOPILOT_ARDUPILOTMEGA
    )
    return F.MAVLink_heartbeat_message(
        F.MAV_TYPE_FIXED_WING, autopilot, base_mode(ap), custom_mode(ap.identity, ap.mode), status, 3
    )


def sys_status(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    sensors = 0b1111111  # gyro, accel, mag, static and differential pressure, GPS, optical flow
    health = 0 if ap.booting else sensors
    return mavlink.MAVLink_sys_status_message(
        sensors, sensors, health, 200, 12600, 500, 90, 0, 0, 0, 0, 0, 0
    )


def global_position_int(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    s, lat, lon = ap, ap.lat, ap.lon
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms(ap),
        round(lat * 1e7),
        round(lon * 1e7),
        round((ap.home_alt_amsl + s.alt) * 1000),
        round(s.alt * 1000),
        round(s.ground_n * 100),  # vx: north, cm/s
        round(s.ground_e * 100),  # vy: east
        round(-s.climb * 100),  # vz: down
        round(s.heading_deg * 100) % 36000,
    )


def vfr_hud(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    s = ap
    throttle = int(min(100, 100 * s.airspeed / max(ap.v_max, 1.0))) if ap.armed else 0
    return mavlink.MAVLink_vfr_hud_message(
        s.airspeed,
        s.groundspeed,
        int(s.heading_deg) % 360,
        throttle,
        ap.home_alt_amsl + s.alt,
        s.climb,
    )


def attitude(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    """Bank from the coordinated-turn relation tan(roll) = V * turn rate / g."""
    s = ap
    roll = math.atan(s.airspeed * -s.turn_rate / GRAVITY)
    yaw = wrap_pi(math.radians(compass_deg(s.psi)))
    pitch = math.atan2(s.climb, max(s.airspeed, 1.0))
    return mavlink.MAVLink_attitude_message(
        time_boot_ms(ap), roll, pitch, yaw, 0.0, 0.0, -s.turn_rate
    )


def extended_sys_state(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    """Landed state: on the ground, taking off (climbing out), landing, or in the air."""
    F = mavlink
    s = ap
    if not s.airborne:
        landed = F.MAV_LANDED_STATE_ON_GROUND
    elif ap.nav_kind == "takeoff" and s.alt < 10.0:
        landed = F.MAV_LANDED_STATE_TAKEOFF
    elif ap.nav_kind == "land" and ap.nav_alt == 0.0:
        landed = F.MAV_LANDED_STATE_LANDING
    else:
        landed = F.MAV_LANDED_STATE_IN_AIR
    return F.MAVLink_extended_sys_state_message(F.MAV_VTOL_STATE_UNDEFINED, landed)


def home_position(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    east, north = ap.home_local
    return mavlink.MAVLink_home_position_message(
        round(ap.home_lat * 1e7), round(ap.home_lon * 1e7), round(ap.home_alt_amsl * 1000),
        north, east, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(ap.time_s * 1e6),
    )  # fmt: skip


def gps_raw_int(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    s, lat, lon = ap, ap.lat, ap.lon
    fix = 0 if ap.booting else 3
    cog = round(compass_deg(math.atan2(s.ground_n, s.ground_e)) * 100) % 36000
    return mavlink.MAVLink_gps_raw_int_message(
        int(ap.time_s * 1e6), fix, round(lat * 1e7), round(lon * 1e7),
        round((ap.home_alt_amsl + s.alt) * 1000), 121, 65535, round(s.groundspeed * 100), cog, 10,
    )  # fmt: skip


def autopilot_version(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    F = mavlink
    caps = (
        F.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | F.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | F.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | F.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | F.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    version = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7, official release
    return F.MAVLink_autopilot_version_message(
        caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, ap.system_id
    )


def mission_current(ap: TelemetrySnapshot) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_mission_current_message(*ap.mission_current)


MESSAGES: dict[str, Callable[[TelemetrySnapshot], mavlink.MAVLink_message]] = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "GLOBAL_POSITION_INT": global_position_int,
    "VFR_HUD": vfr_hud,
    "ATTITUDE": attitude,
    "MISSION_CURRENT": mission_current,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "HOME_POSITION": home_position,
    "GPS_RAW_INT": gps_raw_int,
    "AUTOPILOT_VERSION": autopilot_version,
}
#: Messages that can be streamed with MAV_CMD_SET_MESSAGE_INTERVAL (the others only on request).
STREAMABLE = frozenset(MESSAGES) - {"AUTOPILOT_VERSION"}
#: The messages that show latitude and longitude (a snapshot for the others leaves them NaN).
POSITIONED = frozenset({"GLOBAL_POSITION_INT", "GPS_RAW_INT"})
#: MAVLink message id -> name, for the interval and request commands.
NAME_OF_ID = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in MESSAGES}
