"""Which autopilot the mock presents itself as, its flight modes, and PX4's mode encoding.

Mode numbers are ArduPlane's custom_mode; a vehicle with ``VehicleIdentity.PX4`` reports
and accepts them in PX4's main/sub mode encoding (main mode in bits 16-23, sub mode in
bits 24-31 of custom_mode).
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class VehicleIdentity(enum.Enum):
    """Which autopilot the mock vehicle presents itself as."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class Mode(enum.IntEnum):
    """Flight modes, numbered as ArduPlane numbers its custom_mode."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    FBWA = 5
    FBWB = 6
    CRUISE = 7
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15
    INITIALISING = 16


#: Modes that orbit where the vehicle is (or climb out first, on the ground).
ORBIT_MODES = frozenset({Mode.CIRCLE, Mode.LOITER, Mode.GUIDED})

# PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31.
_PX4_MAIN_MANUAL, _PX4_MAIN_POSCTL, _PX4_MAIN_AUTO, _PX4_MAIN_STABILIZED = 1, 3, 4, 7
_PX4_SUB = {"TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5}
_PX4_OF_MODE = {
    Mode.MANUAL: (_PX4_MAIN_MANUAL, 0),
    Mode.STABILIZE: (_PX4_MAIN_STABILIZED, 0),
    Mode.FBWA: (_PX4_MAIN_STABILIZED, 0),
    Mode.FBWB: (_PX4_MAIN_POSCTL, 0),
    Mode.CRUISE: (_PX4_MAIN_POSCTL, 0),
    Mode.AUTO: (_PX4_MAIN_AUTO, _PX4_SUB["MISSION"]),
    Mode.RTL: (_PX4_MAIN_AUTO, _PX4_SUB["RTL"]),
    Mode.LOITER: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.CIRCLE: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.GUIDED: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.TAKEOFF: (_PX4_MAIN_AUTO, _PX4_SUB["TAKEOFF"]),
    Mode.INITIALISING: (0, 0),
}
_MODE_OF_PX4 = {v: k for k, v in reversed(list(_PX4_OF_MODE.items()))}


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4's custom_mode of a main and a sub mode."""
    return (main << 16) | (sub << 24)


def custom_mode(identity: VehicleIdentity, mode: Mode) -> int:
    """HEARTBEAT custom_mode: ArduPlane's mode number, or PX4's main/sub mode encoding."""
    if identity is VehicleIdentity.PX4:
        return px4_custom_mode(*_PX4_OF_MODE[mode])
    return int(mode)


def decode_mode(identity: VehicleIdentity, base_mode: int, custom_main: int, custom_sub: int = 0) -> int | None:
    """ArduPlane custom mode number from SET_MODE / DO_SET_MODE fields (as integers), or None
    when the custom-mode flag is clear or PX4's main/sub pair names no mode."""
    if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    if identity is VehicleIdentity.PX4:
        mode = _MODE_OF_PX4.get((custom_main, custom_sub))
        if mode is None and custom_main in (_PX4_MAIN_POSCTL, _PX4_MAIN_STABILIZED):
            mode = Mode.CRUISE
        return None if mode is None else int(mode)
    return custom_main
