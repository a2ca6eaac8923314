"""The few MAVLink commands the flight needs: modes, arming, telemetry rates, speed.

Each is a :class:`CommandSpec`; ``spec.operation(...)`` gives the command protocol's state
machine (:class:`~gcs_planner.link.transfer.Command`: COMMAND_LONG until COMMAND_ACK), and
:func:`command_long` a lone message for commands that are not waited on.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ..mission import Autopilot
from .transfer import Command, Message, Timing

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
    "MISSION_CURRENT": mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
}
#: Streams the flight reads nothing from that autopilots send fast unasked (ArduPilot's
#: ATTITUDE, 4 Hz on SITL's link): turned off on the flight's link (the interval is per link
#: on ArduPilot and PX4), a refusal accepted.
FLIGHT_QUIET_STREAMS = {
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
}


@dataclass(frozen=True)
class CommandSpec:
    """A MAV_CMD and its seven parameters."""

    command: int
    params: tuple[float, float, float, float, float, float, float] = (0, 0, 0, 0, 0, 0, 0)

    def operation(self, target_system: int, target_component: int) -> Command:
        """The command protocol's state machine for this command (waits for COMMAND_ACK)."""
        return Command(self.command, self.params, target_system, target_component, COMMAND_TIMING)


def command_long(spec: CommandSpec, target_system: int, target_component: int) -> Message:
    """A lone COMMAND_LONG, for commands sent without waiting (speed re-commands, Ctrl-C)."""
    return mavlink.MAVLink_command_long_message(target_system, target_component, spec.command, 0,
                                                *spec.params)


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
    """MAV_CMD_SET_MESSAGE_INTERVAL: ``rate_hz`` a second, or none (interval -1) at 0."""
    return CommandSpec(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       (message_id, 1e6 / rate_hz if rate_hz > 0 else -1, 0, 0, 0, 0, 0))


def change_speed(airspeed_mps: float) -> CommandSpec:
    """MAV_CMD_DO_CHANGE_SPEED as airspeed (param1 = 0; docs/design.md on why not ground speed)."""
    return CommandSpec(mavlink.MAV_CMD_DO_CHANGE_SPEED, (0, airspeed_mps, -1, 0, 0, 0, 0))


def set_current_message(seq: int, target_system: int, target_component: int) -> Message:
    """MISSION_SET_CURRENT: the synchronised start sends this to every vehicle at once."""
    return mavlink.MAVLink_mission_set_current_message(target_system, target_component, seq)
