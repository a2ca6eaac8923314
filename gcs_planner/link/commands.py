"""MAVLink commands (COMMAND_LONG / COMMAND_ACK) as an I/O-free state machine, and the few
commands the flight needs: modes, arming, telemetry rates, speed.

A :class:`Command` re-sends its COMMAND_LONG (with ``confirmation`` counting up, as the
command protocol asks) until a COMMAND_ACK for the same command arrives, and ends with
the MAV_RESULT it carried. ``MAV_RESULT_IN_PROGRESS`` extends the wait.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ..mission import Autopilot
from .transfer import Message, Operation, Result, Timing

#: ArduPlane's custom_mode numbers (ArduPlane/mode.h).
ARDUPLANE_MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6, "CRUISE": 7,
                   "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15,
                   "INITIALISING": 16}
#: PX4's (main mode, sub mode) pairs (px4_custom_mode.h), packed into custom_mode.
PX4_MODES = {"AUTO": (4, 4), "LOITER": (4, 3), "RTL": (4, 5), "TAKEOFF": (4, 2)}

COMMAND_TIMING = Timing(answer_timeout_s=1.0, retries=4)

#: Telemetry the flight loop needs, and the MAVLink message ids to ask for.
FLIGHT_STREAMS = {
    "GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "VFR_HUD": mavlink.MAVLINK_MSG_ID_VFR_HUD,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "MISSION_CURRENT": mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
}


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


@dataclass(frozen=True)
class CommandSpec:
    command: int
    params: tuple[float, float, float, float, float, float, float] = (0, 0, 0, 0, 0, 0, 0)


def command_long(spec: CommandSpec, target_system: int, target_component: int,
                 confirmation: int = 0) -> Message:
    return mavlink.MAVLink_command_long_message(target_system, target_component, spec.command,
                                                confirmation, *spec.params)


class Command(Operation):
    """Send one command until its COMMAND_ACK; the outcome carries the MAV_RESULT."""

    def __init__(self, spec: CommandSpec, target_system: int, target_component: int,
                 timing: Timing | None = None):
        super().__init__(target_system, target_component, timing or COMMAND_TIMING)
        self.spec = spec
        self.name = command_name(spec.command)
        self.result: int | None = None
        self._confirmation = 0

    def _first(self) -> list[Message]:
        return [command_long(self.spec, self.target_system, self.target_component)]

    def poll(self, now: float) -> list[Message]:
        out = super().poll(now)
        if out:  # a re-send: count the confirmation up
            self._confirmation = min(self._confirmation + 1, 255)
            out = [command_long(self.spec, self.target_system, self.target_component,
                                self._confirmation)]
            self._pending = out
        return out

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "COMMAND_ACK" or msg.command != self.spec.command:
            return []
        self._answered(now)
        self.result = msg.result
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._pending = []  # keep waiting for the final answer
            return []
        if msg.result == mavlink.MAV_RESULT_ACCEPTED:
            return self._finish(Result.SUCCESS, f"{self.name} accepted")
        return self._finish(Result.REJECTED, f"{self.name} refused: {result_name(msg.result)}",
                            msg.result)


# ---------------------------------------------------------------- the commands


def set_mode(autopilot: Autopilot, mode: str) -> CommandSpec:
    """MAV_CMD_DO_SET_MODE with the autopilot's custom mode numbering."""
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if autopilot is Autopilot.PX4:
        main, sub = PX4_MODES[mode]
        return CommandSpec(mavlink.MAV_CMD_DO_SET_MODE, (flag, main, sub, 0, 0, 0, 0))
    return CommandSpec(mavlink.MAV_CMD_DO_SET_MODE, (flag, ARDUPLANE_MODES[mode], 0, 0, 0, 0, 0))


def mode_name(autopilot: Autopilot, custom_mode: int) -> str:
    """A HEARTBEAT's custom_mode as a name."""
    if autopilot is Autopilot.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, pair in PX4_MODES.items():
            if pair == (main, sub):
                return name
        return f"PX4 {main}.{sub}"
    for name, number in ARDUPLANE_MODES.items():
        if number == custom_mode:
            return name
    return str(custom_mode)


def arm() -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))


def message_interval(message_id: int, rate_hz: float) -> CommandSpec:
    return CommandSpec(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       (message_id, 1e6 / rate_hz, 0, 0, 0, 0, 0))


def change_speed(airspeed_mps: float) -> CommandSpec:
    """MAV_CMD_DO_CHANGE_SPEED as airspeed (param1 = 0; DESIGN.md on why not ground speed)."""
    return CommandSpec(mavlink.MAV_CMD_DO_CHANGE_SPEED, (0, airspeed_mps, -1, 0, 0, 0, 0))


def set_current_message(seq: int, target_system: int, target_component: int) -> Message:
    """MISSION_SET_CURRENT: the synchronised start sends this to every vehicle at once."""
    return mavlink.MAVLink_mission_set_current_message(target_system, target_component, seq)
