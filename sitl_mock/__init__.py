"""A pure-Python mock fleet of fixed-wing MAVLink 2 autopilots on UDP 127.0.0.1 (see docs/sitl-mock.md)."""

from sitl_mock.autopilot import Identity, Mode, Snapshot
from sitl_mock.fleet import DEFAULT_HOME, Fleet
from sitl_mock.link import FaultModel, PortInUseError
from sitl_mock.mission_server import MissionItem, Outcome, UploadMode

__all__ = [
    "DEFAULT_HOME",
    "FaultModel",
    "Fleet",
    "Identity",
    "MissionItem",
    "Mode",
    "Outcome",
    "PortInUseError",
    "Snapshot",
    "UploadMode",
]
