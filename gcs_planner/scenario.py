"""The scenario model: threats, vehicles and targets, loaded and validated.

This is the only module that parses files. A scenario file (JSON, or YAML) is
validated field by field with pydantic and turned into frozen dataclasses; any
mistake becomes a :class:`ScenarioError` that names the field, which the CLI
prints as one line with exit status 2.

Coordinates are local metres east (``x``) and north (``y``) of ``origin``;
headings are compass degrees (0 = north, 90 = east); speeds are m/s.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import ScenarioError

#: Default weights of the edge cost, Eq. 2 (lambda_1 exposure, lambda_2 length).
DEFAULT_WEIGHTS = (1.0, 1.0)

#: The area's longest side: local east/north metres of one origin, sampled along every path,
#: stop meaning a flat plane long before the planner's memory runs out (a 30,000 km area
#: plans in about 1 GB; 3e16 m asked for petabytes).
MAX_AREA_M = 2_000_000.0
#: How near a pole the area may reach (its corners' distance from the origin, as degrees of
#: latitude, added to the origin's): on the pole a tangent plane's north is undefined, past it
#: its points fold back onto the other side's longitudes.
MAX_ABS_LATITUDE_DEG = 89.0
METRES_PER_DEGREE = 111_320.0  # of latitude, near enough for that bound
#: The highest altitude above home a plan may give a vehicle, its top layer included: above
#: any fixed-wing UAV of this class, and inside ArduPilot's rally points (int16 metres).
MAX_ALTITUDE_M = 20_000.0
#: A scenario file is read up to this size (a 4000-threat scenario is about 0.5 MB).
MAX_SCENARIO_BYTES = 64 << 20

BUNDLED_DIR = Path(__file__).resolve().parent / "missions"
DEFAULT_SCENARIO = BUNDLED_DIR / "paper-4v2t.json"


# --------------------------------------------------------------------------- model


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local ENU frame (degrees, metres above mean sea level)."""

    lat: float
    lon: float
    alt_m: float


@dataclass(frozen=True)
class Weights:
    """Edge-cost weights of Eq. 2: ``exposure`` is lambda_1, ``length`` is lambda_2."""

    exposure: float = DEFAULT_WEIGHTS[0]
    length: float = DEFAULT_WEIGHTS[1]


@dataclass(frozen=True)
class Threat:
    """A threat site with its power (Eq. 3) and an optional hard keep-out disc."""

    id: str
    x: float
    y: float
    power: float
    radius_m: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class Vehicle:
    """A fixed-wing UAV; ``id`` is its MAVLink system id."""

    id: int
    x: float
    y: float
    heading_deg: float
    v_min: float
    v_max: float
    max_turn_rate_deg_s: float

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def turn_radius(self, speed: float | None = None) -> float:
        """Minimum turn radius R = v / c (Eq. 6, |u| <= c), at ``speed`` or at v_max.

        The planner smooths every path for R at v_max: a path flyable at the
        fastest speed of the window is flyable at any slower one.
        """
        v = self.v_max if speed is None else speed
        return v / math.radians(self.max_turn_rate_deg_s)


@dataclass(frozen=True)
class Target:
    """A target that needs a coalition of ``uavs_required`` vehicles arriving together."""

    id: int
    x: float
    y: float
    uavs_required: int

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])


#: Default separation minima (m): the fail thresholds of ArduPilot's ADS-B avoidance
#: (``AVD_F_DIST_XY`` 300 m, ``AVD_F_DIST_Z`` 100 m), a common floor for small fixed-wing UAVs.
DEFAULT_HORIZONTAL_M = 300.0
DEFAULT_VERTICAL_M = 100.0
#: Altitude layers are this much further apart than the vertical minimum: the altitude a
#: fixed-wing autopilot holds in cruise (±10 m) taken twice, once per vehicle of a pair.
LAYER_MARGIN_M = 20.0
DEFAULT_MAX_LAYERS = 8


@dataclass(frozen=True)
class Separation:
    """The separation every pair of vehicles keeps at every instant (issue 15).

    A pair is separated when it is at least ``horizontal_m`` apart horizontally **or**
    ``vertical_m`` apart vertically. The planner may put vehicles on up to ``max_layers``
    altitude layers, ``layer_step_m`` apart from the scenario's ``altitude_m`` upwards.
    """

    horizontal_m: float = DEFAULT_HORIZONTAL_M
    vertical_m: float = DEFAULT_VERTICAL_M
    layer_step_m: float = DEFAULT_VERTICAL_M + LAYER_MARGIN_M
    max_layers: int = DEFAULT_MAX_LAYERS


@dataclass(frozen=True)
class Scenario:
    """A whole planning problem."""

    name: str
    origin: Origin
    area_m: tuple[float, float, float, float]
    altitude_m: float
    weights: Weights
    threats: tuple[Threat, ...]
    vehicles: tuple[Vehicle, ...]
    targets: tuple[Target, ...]
    description: str = ""
    separation: Separation = Separation()

    def vehicle(self, vehicle_id: int) -> Vehicle:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)

    def target(self, target_id: int) -> Target:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise KeyError(target_id)


# ------------------------------------------------------------------- validation


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False, allow_inf_nan=False, frozen=True)


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


class _Origin(_Strict):
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    alt_m: float = 0.0


class _Weights(_Strict):
    exposure: float = Field(DEFAULT_WEIGHTS[0], ge=0)
    length: float = Field(DEFAULT_WEIGHTS[1], ge=0)


class _Threat(_Strict):
    id: str | int
    x: float
    y: float
    power: float = Field(gt=0)
    radius_m: float = Field(0.0, ge=0)


class _Vehicle(_Strict):
    id: int = Field(ge=1, le=255)
    x: float
    y: float
    heading_deg: float = 0.0
    v_min: float = Field(gt=0)
    v_max: float = Field(gt=0)
    max_turn_rate_deg_s: float = Field(gt=0, le=180)


class _Target(_Strict):
    id: int = Field(ge=0)
    x: float
    y: float
    uavs_required: int = Field(ge=1)


class _Separation(_Strict):
    horizontal_m: float = Field(DEFAULT_HORIZONTAL_M, gt=0)
    vertical_m: float = Field(DEFAULT_VERTICAL_M, gt=0)
    layer_step_m: float | None = Field(None, gt=0)
    max_layers: int = Field(DEFAULT_MAX_LAYERS, ge=1, le=32)


class _Scenario(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    origin: _Origin
    area_m: tuple[float, float, float, float]
    altitude_m: float = Field(gt=0)
    weights: _Weights = _Weights()
    separation: _Separation = _Separation()
    threats: list[_Threat] = []
    vehicles: list[_Vehicle] = Field(min_length=1)
    targets: list[_Target] = Field(min_length=1)

    @field_validator("area_m")
    @classmethod
    def _area_ordered(cls, v: tuple[float, float, float, float]) -> tuple:
        xmin, ymin, xmax, ymax = v
        if not (xmax > xmin and ymax > ymin):
            raise ValueError("must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin")
        if max(xmax - xmin, ymax - ymin) > MAX_AREA_M:
            raise ValueError(f"spans {max(xmax - xmin, ymax - ymin):g} m, more than the {MAX_AREA_M / 1000:g} km "
                             "a local east/north plane of the origin is planned on")
        return v


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _first_error(err: ValidationError) -> tuple[str, str]:
    e = err.errors()[0]
    msg = e["msg"]
    if e["type"] == "missing":
        msg = "required field is missing"
    elif e["type"] == "extra_forbidden":
        msg = "unknown field"
    elif e["type"] == "finite_number":
        msg = "must be a finite number (not NaN or infinity)"
    msg = msg.removeprefix("Value error, ")
    more = len(err.errors()) - 1
    if more:
        msg += f" (and {more} more error{'s' if more > 1 else ''})"
    return _field_path(e["loc"]), msg


def parse_scenario(data: Any, source: str | None = None) -> Scenario:
    """Validate a decoded scenario document and return the frozen model.

    Raises :class:`ScenarioError` naming the first bad field.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError("", "a scenario must be a JSON/YAML object", source)
    try:
        m = _Scenario.model_validate(data)
    except ValidationError as err:
        field, msg = _first_error(err)
        raise ScenarioError(field, msg, source) from None
    xmin, ymin, xmax, ymax = m.area_m

    def inside(kind: str, i: int, x: float, y: float) -> None:
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise ScenarioError(
                f"{kind}[{i}]", f"point ({x:g}, {y:g}) lies outside area_m {list(m.area_m)}", source
            )

    for kind, items in (("threats", m.threats), ("vehicles", m.vehicles), ("targets", m.targets)):
        seen: set = set()
        for i, item in enumerate(items):
            inside(kind, i, item.x, item.y)
            key = str(item.id)
            if key in seen:
                raise ScenarioError(f"{kind}[{i}].id", f"duplicate id {item.id!r}", source)
            seen.add(key)
    for i, v in enumerate(m.vehicles):
        if v.v_min > v.v_max:
            raise ScenarioError(
                f"vehicles[{i}].v_min", f"v_min {v.v_min:g} exceeds v_max {v.v_max:g}", source
            )
    for kind, items in (("vehicles", m.vehicles), ("targets", m.targets)):
        for i, item in enumerate(items):
            for t in m.threats:
                if t.radius_m > 0 and math.hypot(item.x - t.x, item.y - t.y) <= t.radius_m:
                    raise ScenarioError(
                        f"{kind}[{i}]",
                        f"({item.x:g}, {item.y:g}) lies inside the keep-out disc of threat {t.id!r}",
                        source,
                    )
    sep = m.separation
    step = sep.layer_step_m if sep.layer_step_m is not None else sep.vertical_m + LAYER_MARGIN_M
    if step < sep.vertical_m:
        raise ScenarioError("separation.layer_step_m",
                            f"{step:g} m is less than the vertical minimum {sep.vertical_m:g} m: "
                            "layers that close would not separate anyone", source)
    reach_deg = max(math.hypot(x, y) for x in (xmin, xmax) for y in (ymin, ymax)) / METRES_PER_DEGREE
    if abs(m.origin.lat) + reach_deg > MAX_ABS_LATITUDE_DEG:
        raise ScenarioError("area_m", f"reaches {reach_deg:.3g}° of latitude from origin.lat {m.origin.lat:g}, "
                            f"past {MAX_ABS_LATITUDE_DEG:g}°: a local east/north plane does not hold "
                            "near a pole", source)
    top = m.altitude_m + (sep.max_layers - 1) * step
    if top > MAX_ALTITUDE_M:
        raise ScenarioError("altitude_m", f"{m.altitude_m:g} m with {sep.max_layers} layers {step:g} m apart "
                            f"reaches {top:g} m, above the {MAX_ALTITUDE_M:g} m ceiling (lower "
                            "separation.max_layers or layer_step_m)", source)
    need = sum(t.uavs_required for t in m.targets)
    if need > len(m.vehicles):
        raise ScenarioError(
            "targets",
            f"the targets require {need} vehicles but the scenario has {len(m.vehicles)}",
            source,
        )
    return Scenario(
        name=m.name,
        description=m.description,
        origin=Origin(m.origin.lat, m.origin.lon, m.origin.alt_m),
        area_m=tuple(float(a) for a in m.area_m),
        altitude_m=m.altitude_m,
        weights=Weights(m.weights.exposure, m.weights.length),
        threats=tuple(Threat(str(t.id), t.x, t.y, t.power, t.radius_m) for t in m.threats),
        vehicles=tuple(
            Vehicle(v.id, v.x, v.y, v.heading_deg, v.v_min, v.v_max, v.max_turn_rate_deg_s)
            for v in m.vehicles
        ),
        targets=tuple(Target(t.id, t.x, t.y, t.uavs_required) for t in m.targets),
        separation=Separation(sep.horizontal_m, sep.vertical_m, step, sep.max_layers),
    )


def _reject_constant(value: str) -> float:
    raise ValueError(f"{value} is not a number")


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (``.json``, ``.yaml`` or ``.yml``).

    ``None`` loads the bundled paper scenario. A bare name such as
    ``"dense-200"`` is looked up among the bundled files in ``missions/``.
    """
    p = DEFAULT_SCENARIO if path is None else Path(path)
    # os.path.exists, not Path.exists: that raises on a name too long to stat (ENAMETOOLONG)
    if not os.path.exists(p) and not p.suffix and os.path.exists(BUNDLED_DIR / f"{p.name}.json"):
        p = BUNDLED_DIR / f"{p.name}.json"
    source = str(p)
    try:
        with p.open("rb") as f:  # bounded: a device such as /dev/zero never ends
            raw = f.read(MAX_SCENARIO_BYTES + 1)
        if len(raw) > MAX_SCENARIO_BYTES:
            raise ScenarioError("", f"larger than {MAX_SCENARIO_BYTES >> 20} MiB: not a scenario file", source)
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError("", "no such scenario file", source) from None
    except IsADirectoryError:
        raise ScenarioError("", "is a directory, not a scenario file", source) from None
    except OSError as err:  # the path is the message's own prefix: strerror alone after it
        raise ScenarioError("", f"cannot read: {err.strerror or err}", source) from None
    except UnicodeDecodeError as err:
        raise ScenarioError("", f"cannot read: {err}", source) from None
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark else ""
            raise ScenarioError("", f"not valid YAML{where}", source) from None
    else:
        try:
            data = json.loads(text, parse_constant=_reject_constant)
        except json.JSONDecodeError as err:
            raise ScenarioError(
                "", f"not valid JSON: {err.msg} at line {err.lineno} column {err.colno}", source
            ) from None
        except ValueError as err:
            raise ScenarioError("", f"not valid JSON: {err}", source) from None
    return parse_scenario(data, source)


def bundled_scenarios() -> list[Path]:
    """The scenario files shipped in ``missions/``."""
    return sorted(BUNDLED_DIR.glob("*.json"))
