"""The MAVLink side of the ground station: links to vehicles and the mission protocol.

- :mod:`.transfer`: the mission and parameter protocols as I/O-free state machines
  (``Upload``, ``Download``, ``Clear``, ``SetCurrent``, ``ParamRead``, ``ParamSet``,
  ``Command``).
- :mod:`.connection`: :class:`Link`, one vehicle over a pymavlink ``mavutil`` connection,
  with the ground station's 1 Hz HEARTBEAT and a reader thread that drives the machines.
- :mod:`.signing`: the MAVLink 2 signing key (parsed, never shown) and its wiring.
"""

from .connection import (
    GCS_SYSTEM_ID,
    ConnectionSpecError,
    Identity,
    Link,
    LinkError,
    check_url,
    open_links,
    sitl_url,
)
from .signing import SigningKey, SigningKeyError, parse_signing_key
from .transfer import (
    Clear,
    Command,
    Download,
    Operation,
    Outcome,
    ParamRead,
    ParamSet,
    Result,
    SetCurrent,
    Timing,
    Upload,
    ack_meaning,
)

__all__ = [
    "GCS_SYSTEM_ID",
    "Clear",
    "Command",
    "ConnectionSpecError",
    "Download",
    "Identity",
    "Link",
    "LinkError",
    "Operation",
    "Outcome",
    "ParamRead",
    "ParamSet",
    "Result",
    "SetCurrent",
    "SigningKey",
    "SigningKeyError",
    "Timing",
    "Upload",
    "ack_meaning",
    "check_url",
    "open_links",
    "parse_signing_key",
    "sitl_url",
]
