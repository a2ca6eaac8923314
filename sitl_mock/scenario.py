"""Where the mock's vehicles stand, read from a scenario file (the mock's own small reader).

A vehicle knows only where it stands: the scenario's geodetic origin and altitude, and per
vehicle its system id, its start (local metres east/north of the origin), its heading,
its airspeed limits and its turn rate. Nothing else of the file (threats, targets,
weights) is read, and nothing is borrowed from the ground station: the mock is an
independent peer of it. A file that does not give these is refused with a
:class:`StartsError` naming the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class StartsError(ValueError):
    """A scenario file the mock cannot place its vehicles from (one line: file, field, why)."""


@dataclass(frozen=True)
class StartsOrigin:
    lat: float
    lon: float
    alt_m: float


@dataclass(frozen=True)
class VehicleStart:
    """One vehicle of the fleet: where it stands and how it flies."""

    id: int
    x: float  # metres east of the origin
    y: float  # metres north of the origin
    heading_deg: float
    v_min: float
    v_max: float
    max_turn_rate_deg_s: float


@dataclass(frozen=True)
class Starts:
    """What the mock reads of a scenario: the origin, the altitude, the vehicles."""

    origin: StartsOrigin
    altitude_m: float
    vehicles: tuple[VehicleStart, ...]


def _number(data: dict, key: str, where: str, source: str, *, default: float | None = None,
            positive: bool = False) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StartsError(f"{source}: {where}{key}: needs a finite number, got {value!r}")
    if positive and value <= 0:
        raise StartsError(f"{source}: {where}{key}: must be positive, got {value!r}")
    return float(value)


def parse_starts(data: Any, source: str = "scenario") -> Starts:
    """The vehicles' starts from a parsed scenario document."""
    if not isinstance(data, dict):
        raise StartsError(f"{source}: not a scenario (expected an object at the top level)")
    origin = data.get("origin")
    if not isinstance(origin, dict):
        raise StartsError(f"{source}: origin: missing (lat, lon, alt_m)")
    o = StartsOrigin(_number(origin, "lat", "origin.", source), _number(origin, "lon", "origin.", source),
               _number(origin, "alt_m", "origin.", source, default=0.0))
    if not (-90.0 <= o.lat <= 90.0 and -180.0 <= o.lon <= 180.0):
        raise StartsError(f"{source}: origin: ({o.lat}, {o.lon}) is not a latitude and longitude")
    altitude = _number(data, "altitude_m", "", source, positive=True)
    raw = data.get("vehicles")
    if not isinstance(raw, list) or not raw:
        raise StartsError(f"{source}: vehicles: needs a non-empty list")
    vehicles = []
    for i, v in enumerate(raw):
        where = f"vehicles[{i}]."
        if not isinstance(v, dict):
            raise StartsError(f"{source}: vehicles[{i}]: needs an object")
        vid = v.get("id")
        if isinstance(vid, bool) or not isinstance(vid, int) or not 1 <= vid <= 255:
            raise StartsError(f"{source}: {where}id: a system id is 1-255, got {vid!r}")
        vehicles.append(VehicleStart(
            vid, _number(v, "x", where, source), _number(v, "y", where, source),
            _number(v, "heading_deg", where, source, default=0.0),
            _number(v, "v_min", where, source, positive=True), _number(v, "v_max", where, source, positive=True),
            _number(v, "max_turn_rate_deg_s", where, source, positive=True)))
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise StartsError(f"{source}: vehicles: system ids repeat ({ids})")
    return Starts(o, altitude, tuple(vehicles))


def load_starts(path: str | Path) -> Starts:
    """Read a scenario file (``.json``, ``.yaml``, ``.yml``) for the vehicles' starts."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        why = "no such file" if isinstance(err, FileNotFoundError) else f"cannot read: {err}"
        raise StartsError(f"{p}: {why}") from None
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError:
            raise StartsError(f"{p}: not valid YAML") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise StartsError(f"{p}: not valid JSON: {err.msg} at line {err.lineno}") from None
    return parse_starts(data, str(p))
