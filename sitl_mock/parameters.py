"""The parameter protocol of one vehicle: its store, PX4's names and bytewise encoding, limits.

The store maps the mock's own (ArduPilot) names to ``(value, MAV_PARAM_TYPE)``, in the
order PARAM_VALUE indexes them. :class:`ParameterProtocol` answers PARAM_REQUEST_READ,
PARAM_REQUEST_LIST and PARAM_SET over it, as ArduPilot does or, for a PX4 vehicle, with
PX4's names of the airspeed parameters and the integer types' bytes in the float field.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import fence
from sitl_mock.config import VehicleConfig
from sitl_mock.modes import VehicleIdentity

#: A vehicle's parameters: the mock's name -> (value, MAV_PARAM_TYPE).
Store = dict[str, tuple[float, int]]

_PARAM_INT16 = mavlink.MAV_PARAM_TYPE_INT16
_PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
_PARAM_INT8 = mavlink.MAV_PARAM_TYPE_INT8
_PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
#: struct codes of the integer parameter types (PX4's bytewise encoding)
_INT_CODES = {mavlink.MAV_PARAM_TYPE_INT8: "<b", mavlink.MAV_PARAM_TYPE_UINT8: "<B",
              mavlink.MAV_PARAM_TYPE_INT16: "<h", mavlink.MAV_PARAM_TYPE_UINT16: "<H",
              mavlink.MAV_PARAM_TYPE_INT32: "<i", mavlink.MAV_PARAM_TYPE_UINT32: "<I"}
#: PX4's names of the airspeed parameters (the mock keeps ArduPilot's inside).
_PX4_NAMES = {"FW_AIRSPD_MIN": "AIRSPEED_MIN", "FW_AIRSPD_MAX": "AIRSPEED_MAX",
              "FW_AIRSPD_TRIM": "AIRSPEED_CRUISE"}
#: PX4's MIS_TKO_LAND_REQ: which of takeoff / landing a mission must hold to be started.
PX4_LANDING_PARAM = "MIS_TKO_LAND_REQ"
#: Accepted ranges for PARAM_SET (a value outside is refused and the old one reported).
_PARAM_RANGES = {
    "AIRSPEED_MIN": (1.0, 200.0), "AIRSPEED_MAX": (1.0, 200.0), "AIRSPEED_CRUISE": (1.0, 200.0),
    "WP_RADIUS": (1.0, 32767.0), "WP_LOITER_RAD": (1.0, 32767.0),
    "RTL_ALTITUDE": (-1.0, 10000.0), "TKOFF_ALT": (0.0, 10000.0), PX4_LANDING_PARAM: (0.0, 5.0),
}  # fmt: skip


def as_int(x: float, default: int = -1) -> int:
    """A float parameter as an integer; NaN, infinities and absurd magnitudes give ``default``."""
    if not math.isfinite(x) or abs(x) > 2**31:
        return default
    return int(x)


def default_parameters(cfg: VehicleConfig) -> Store:
    """The parameters of a freshly booted vehicle of ``cfg``, in PARAM_VALUE's index order."""
    params: Store = {
        "AIRSPEED_MIN": (cfg.airframe.v_min, _PARAM_REAL32),
        "AIRSPEED_MAX": (cfg.airframe.v_max, _PARAM_REAL32),
        "AIRSPEED_CRUISE": (cfg.airframe.cruise_speed, _PARAM_REAL32),
        "WP_RADIUS": (float(cfg.wp_radius_m), _PARAM_INT16),
        "WP_LOITER_RAD": (float(cfg.loiter_radius_m), _PARAM_INT16),
        "RTL_ALTITUDE": (float(cfg.rtl_altitude_m), _PARAM_REAL32),
        "TKOFF_ALT": (float(cfg.takeoff_alt_m), _PARAM_REAL32),
        "SYSID_THISMAV": (float(cfg.system_id), _PARAM_INT8),
    }
    if cfg.identity is VehicleIdentity.ARDUPILOT:  # ArduPlane's fence parameters and defaults
        params.update({
            "FENCE_ENABLE": (0.0, _PARAM_INT8), "FENCE_TYPE": (float(fence.FENCE_TYPE_POLYGON), _PARAM_INT8),
            "FENCE_ACTION": (float(fence.ACTION_RTL), _PARAM_INT8), "FENCE_RET_RALLY": (0.0, _PARAM_INT8),
        })  # fmt: skip
    else:  # PX4's geofence action (2: hold)
        params["GF_ACTION"] = (2.0, mavlink.MAV_PARAM_TYPE_INT32)
    if cfg.identity is VehicleIdentity.PX4:
        params[PX4_LANDING_PARAM] = (float(cfg.px4_landing_required), _PARAM_INT32)
    return params


def _param_id(msg) -> str:
    raw = msg.param_id
    return raw.rstrip("\x00") if isinstance(raw, str) else raw.decode(errors="replace").rstrip("\x00")


class ParameterProtocol:
    """PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET over one vehicle's ``params``.

    ``say(text, severity)`` reports a refused setting as STATUSTEXT.
    """

    def __init__(self, params: Store, identity: VehicleIdentity, say: Callable[[str, int], None]) -> None:
        self.params = params
        self.px4 = identity is VehicleIdentity.PX4
        self._say = say

    def _own_name(self, wire_name: str) -> str:
        """The mock's own name of a parameter as the ground station names it (PX4's names in
        PX4 mode); unknown names come back unchanged."""
        if self.px4:
            return _PX4_NAMES.get(wire_name, wire_name)
        return wire_name

    def _wire_name(self, name: str) -> str:
        if self.px4:
            return next((w for w, n in _PX4_NAMES.items() if n == name), name)
        return name

    def value_message(self, name: str) -> mavlink.MAVLink_message:
        """PARAM_VALUE of ``name`` (the mock's name)."""
        names = list(self.params)
        value, ptype = self.params[name]
        return mavlink.MAVLink_param_value_message(
            self._wire_name(name).encode(), self._to_wire(value, ptype), ptype, len(names), names.index(name)
        )

    def _to_wire(self, value: float, ptype: int) -> float:
        """PX4 sends an integer parameter's bytes in the float field (the parameter protocol's
        bytewise encoding); ArduPilot casts it to a float."""
        code = _INT_CODES.get(ptype)
        if not self.px4 or code is None:
            return float(value)
        return struct.unpack("<f", struct.pack(code, int(value)).ljust(4, b"\x00"))[0]

    def _from_wire(self, raw: float, ptype: int) -> float:
        code = _INT_CODES.get(ptype)
        if not self.px4 or code is None:
            return float(raw)
        return float(struct.unpack(code, struct.pack("<f", raw)[: struct.calcsize(code)])[0])

    def read(self, msg) -> list[mavlink.MAVLink_message]:
        """PARAM_REQUEST_READ: the value by name, or by index when no name is given."""
        names = list(self.params)
        name = self._own_name(_param_id(msg))
        if name in self.params and msg.param_index == -1:
            return [self.value_message(name)]
        if msg.param_index >= 0 and msg.param_index < len(names) and not name:
            return [self.value_message(names[msg.param_index])]
        if name in self.params:
            return [self.value_message(name)]
        return []

    def list_all(self) -> list[mavlink.MAVLink_message]:
        """PARAM_REQUEST_LIST: every value, in index order."""
        return [self.value_message(name) for name in self.params]

    def set(self, msg) -> tuple[list[mavlink.MAVLink_message], str | None]:
        """PARAM_SET: the PARAM_VALUE reply (the new value, or the kept one when refused) and
        the name of the parameter changed (None when nothing changed)."""
        name = self._own_name(_param_id(msg))
        if name not in self.params:
            return [], None
        _, ptype = self.params[name]
        value = self._from_wire(msg.param_value, ptype)
        if not math.isfinite(value):
            return [], None
        if ptype != _PARAM_REAL32:
            value = float(max(-32768, min(32767, round(value))))
        lo, hi = _PARAM_RANGES.get(name, (-math.inf, math.inf))
        if not lo <= value <= hi or name == "SYSID_THISMAV":  # SYSID: the port encodes the id
            return [self.value_message(name)], None  # refused: report the value kept
        v_min, v_max = self.params["AIRSPEED_MIN"][0], self.params["AIRSPEED_MAX"][0]
        if (name == "AIRSPEED_MIN" and value > v_max) or (name == "AIRSPEED_MAX" and value < v_min):
            self._say(f"{name} {value:g} would leave AIRSPEED_MIN > AIRSPEED_MAX: refused",
                      mavlink.MAV_SEVERITY_WARNING)  # fmt: skip
            return [self.value_message(name)], None
        self.params[name] = (value, ptype)
        return [self.value_message(name)], name
