"""A pure-Python mock fleet of fixed-wing MAVLink 2 autopilots on UDP 127.0.0.1 (see docs/sitl-mock.md)."""

from sitl_mock.autopilot import MockAutopilot, Snapshot
from sitl_mock.fleet import DEFAULT_HOME, Fleet
from sitl_mock.link import FaultModel, PortInUseError
from sitl_mock.mission_server import ServerOutcome, StoredItem, UploadMode
from sitl_mock.modes import Mode, VehicleIdentity

__all__ = [
    "DEFAULT_HOME",
    "FaultModel",
    "Fleet",
    "MockAutopilot",
    "Mode",
    "PortInUseError",
    "ServerOutcome",
    "Snapshot",
    "StoredItem",
    "UploadMode",
    "VehicleIdentity",
]
