"""COMMAND_LONG / COMMAND_INT: one handler per MAV_CMD, looked up in a table.

Each handler takes the vehicle (through :class:`CommandHost`, the few things of an autopilot
commands touch) and the :class:`Command`, acts, and returns the MAV_RESULT with any replies
sent before the COMMAND_ACK (a MESSAGE_INTERVAL, a requested message, MISSION_CURRENT).
A command without a handler is MAV_RESULT_UNSUPPORTED, as ArduPilot answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import fence, telemetry
from sitl_mock.config import ARDUPLANE_PREARM_TEXTS, VehicleConfig
from sitl_mock.execution import MissionExecution
from sitl_mock.geo import LocalFrame
from sitl_mock.guidance import Nav
from sitl_mock.modes import Mode, VehicleIdentity, decode_mode
from sitl_mock.parameters import as_int
from sitl_mock.vehicle import AircraftState

R = mavlink


@runtime_checkable
class CommandHost(Protocol):
    """What the command handlers read of and do to their vehicle."""

    cfg: VehicleConfig
    state: AircraftState
    time: float
    mode: Mode
    armed: bool
    nav: Nav
    frame: LocalFrame
    home_alt_amsl: float
    mission: MissionExecution
    fence_shapes: fence.Shapes
    intervals: dict[str, float]
    next_due: dict[str, float]

    @property
    def booting(self) -> bool: ...
    @property
    def loiter_radius(self) -> float: ...
    def say(self, text: str, severity: int = ...) -> None: ...
    def fence_enabled(self) -> bool: ...
    def set_mode(self, mode: Mode) -> None: ...
    def request_mode(self, mode_number: int) -> int: ...
    def change_speed(self, speed_type: float, speed: float) -> bool: ...
    def message(self, name: str) -> mavlink.MAVLink_message: ...


@dataclass(frozen=True)
class Command:
    """One received command: its MAV_CMD and seven parameters (for COMMAND_INT, x and y as
    degrees in a global frame; ``alt_amsl`` when z is above mean sea level)."""

    id: int
    params: tuple[float, ...]
    alt_amsl: bool = False


#: A handler's answer: the MAV_RESULT and the messages to send before the COMMAND_ACK.
Reply = tuple[int, list[mavlink.MAVLink_message]]
Handler = Callable[[CommandHost, Command], Reply]

#: Commands whose first parameter must be a number (NaN or an infinity: MAV_RESULT_DENIED).
_NEED_PARAM1 = frozenset({R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_SET_MESSAGE_INTERVAL,
                          R.MAV_CMD_GET_MESSAGE_INTERVAL, R.MAV_CMD_DO_SET_MODE,
                          R.MAV_CMD_DO_SET_MISSION_CURRENT, R.MAV_CMD_DO_CHANGE_SPEED,
                          R.MAV_CMD_COMPONENT_ARM_DISARM, R.MAV_CMD_MISSION_START})  # fmt: skip


def run(v: CommandHost, cmd: Command, peer: tuple[int, int]) -> list[mavlink.MAVLink_message]:
    """Do ``cmd`` and return the replies, ending with the COMMAND_ACK to ``peer``."""
    if cmd.id in _NEED_PARAM1 and not math.isfinite(cmd.params[0]):
        result, extra = R.MAV_RESULT_DENIED, []
    else:
        handler = HANDLERS.get(cmd.id)
        result, extra = (R.MAV_RESULT_UNSUPPORTED, []) if handler is None else handler(v, cmd)
    return [*extra, R.MAVLink_command_ack_message(cmd.id, result, 0, 0, peer[0], peer[1])]


def _arm_disarm(v: CommandHost, cmd: Command) -> Reply:
    """Arm (refused while booting, before the EKF settles, breaching the fence, or with a
    mission PX4 will not start) or disarm (refused in flight unless forced with 21196)."""
    p = cmd.params
    if p[0] == 1.0:
        if v.armed:
            return R.MAV_RESULT_ACCEPTED, []
        if v.booting:
            v.say("PreArm: AHRS not healthy", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_FAILED, []
        if v.time < v.cfg.prearm_s:
            texts = ARDUPLANE_PREARM_TEXTS if v.cfg.identity is VehicleIdentity.ARDUPILOT else (
                "Preflight Fail: ekf2 not ready",)
            v.say(texts[int(v.time) % len(texts)], R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_FAILED, []
        if v.fence_enabled() and v.fence_shapes.breached((v.state.east, v.state.north)):
            v.say(f"PreArm: Vehicle breaching {fence.POLYGON_NAME} fence", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_FAILED, []
        if v.mode is Mode.AUTO and v.mission.px4_mission_refusal() is not None:
            v.say("Arming denied: Resolve system health failures first", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_TEMPORARILY_REJECTED, []
        v.armed = True
        v.say("Arming motors")
        return R.MAV_RESULT_ACCEPTED, []
    if p[0] == 0.0:
        if v.state.airborne and as_int(p[1]) != 21196:
            v.say("Disarm refused: flying", R.MAV_SEVERITY_WARNING)
            return R.MAV_RESULT_FAILED, []
        v.armed = False
        if v.state.airborne:
            v.state.airborne = False
            v.state.alt = 0.0
            v.nav = Nav("stand")
        return R.MAV_RESULT_ACCEPTED, []
    return R.MAV_RESULT_DENIED, []


def _set_mode(v: CommandHost, cmd: Command) -> Reply:
    p = cmd.params
    sub = p[2] if math.isfinite(p[2]) else 0.0
    mode = decode_mode(v.cfg.identity, as_int(p[0], 0), as_int(p[1]), as_int(sub))
    if mode is None:
        return R.MAV_RESULT_UNSUPPORTED, []
    return v.request_mode(mode), []


def _mission_start(v: CommandHost, cmd: Command) -> Reply:
    """Fly the mission from item param1 (or its first item) in AUTO."""
    p, mission = cmd.params, v.mission
    n = len(mission.items)
    if n <= mission.first_seq:
        return R.MAV_RESULT_FAILED, []
    if mission.px4_mission_refusal() is not None:
        return R.MAV_RESULT_DENIED, []
    if v.booting:
        return R.MAV_RESULT_FAILED, []
    first = as_int(p[0]) if p[0] > 0 else mission.first_seq
    if not mission.first_seq <= first < n:
        return R.MAV_RESULT_DENIED, []
    v.mode = Mode.AUTO
    mission.activate(first, prev=(v.state.east, v.state.north))
    return R.MAV_RESULT_ACCEPTED, []


def _set_mission_current(v: CommandHost, cmd: Command) -> Reply:
    p = cmd.params
    ok = v.mission.jump_to(as_int(p[0])) if p[0] >= 0 else False
    return (R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED), [v.mission.mission_current()]


def _change_speed(v: CommandHost, cmd: Command) -> Reply:
    ok = v.change_speed(cmd.params[0], cmd.params[1])
    return (R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_FAILED), []


def _reposition(v: CommandHost, cmd: Command) -> Reply:
    """MAV_CMD_DO_REPOSITION (ArduPlane): in GUIDED, or with the change-mode flag, loiter there.

    param2 bit 0 asks for GUIDED; param3 is the loiter radius (negative: counter-clockwise);
    x/y latitude/longitude, z altitude (relative unless the frame is MAV_FRAME_GLOBAL[_INT]).
    """
    p = cmd.params
    lat, lon, alt = p[4], p[5], p[6]
    if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
        return R.MAV_RESULT_DENIED, []
    if v.booting or not v.state.airborne:
        return R.MAV_RESULT_FAILED, []
    if v.mode is not Mode.GUIDED and not as_int(p[1], 0) & 1:
        return R.MAV_RESULT_FAILED, []
    if v.fence_enabled() and v.fence_shapes.breached(v.frame.to_local(lat, lon)):
        return R.MAV_RESULT_DENIED, []  # ArduPlane 4.7: a destination outside the fence
    if v.mode is not Mode.GUIDED:
        v.set_mode(Mode.GUIDED)
    if not math.isfinite(alt):
        alt = v.state.alt
    elif cmd.alt_amsl:
        alt -= v.home_alt_amsl
    radius = p[2] if math.isfinite(p[2]) and p[2] != 0 else v.loiter_radius
    v.nav = Nav("loiter", point=v.frame.to_local(lat, lon), alt=alt, radius=abs(radius),
                clockwise=radius > 0)  # fmt: skip
    return R.MAV_RESULT_ACCEPTED, []


def _return_to_launch(v: CommandHost, cmd: Command) -> Reply:
    return v.request_mode(Mode.RTL), []


def _set_message_interval(v: CommandHost, cmd: Command) -> Reply:
    """Stream a message every param2 µs (0: its default rate, negative: stop it)."""
    p = cmd.params
    name = telemetry.NAME_OF_ID.get(as_int(p[0]))
    if name is None or name not in telemetry.STREAMABLE or not math.isfinite(p[1]):
        return R.MAV_RESULT_DENIED, []
    if p[1] < 0:
        v.intervals.pop(name, None)
    elif p[1] == 0:
        if name in telemetry.DEFAULT_INTERVALS:
            v.intervals[name] = telemetry.DEFAULT_INTERVALS[name]
        else:
            v.intervals.pop(name, None)
    else:
        v.intervals[name] = max(p[1] / 1e6, 0.01)
        v.next_due[name] = v.time
    return R.MAV_RESULT_ACCEPTED, []


def _get_message_interval(v: CommandHost, cmd: Command) -> Reply:
    p = cmd.params
    name = telemetry.NAME_OF_ID.get(as_int(p[0]))
    if name is None:
        return R.MAV_RESULT_DENIED, []
    iv = v.intervals.get(name)
    return R.MAV_RESULT_ACCEPTED, [
        R.MAVLink_message_interval_message(int(p[0]), -1 if iv is None else int(iv * 1e6))
    ]


#: The message each request command asks for (MAV_CMD_REQUEST_MESSAGE: the id in param1).
_REQUESTED = {R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: R.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
              R.MAV_CMD_GET_HOME_POSITION: R.MAVLINK_MSG_ID_HOME_POSITION}  # fmt: skip


def _request_message(v: CommandHost, cmd: Command) -> Reply:
    name = telemetry.NAME_OF_ID.get(_REQUESTED.get(cmd.id, as_int(cmd.params[0])))
    if name is None:
        return R.MAV_RESULT_DENIED, []
    return R.MAV_RESULT_ACCEPTED, [v.message(name)]


HANDLERS: dict[int, Handler] = {
    R.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    R.MAV_CMD_DO_SET_MODE: _set_mode,
    R.MAV_CMD_MISSION_START: _mission_start,
    R.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    R.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    R.MAV_CMD_DO_REPOSITION: _reposition,
    R.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
    R.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    R.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    R.MAV_CMD_REQUEST_MESSAGE: _request_message,
    R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_message,
    R.MAV_CMD_GET_HOME_POSITION: _request_message,
}
