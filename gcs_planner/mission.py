"""Plan -> MAVLink mission items (pure: no sockets, no clock, no files).

The mission contract of docs/design.md, per vehicle, mission_type 0, frame
``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (altitude = the vehicle's altitude layer above home,
``VehiclePlan.altitude_m``, held from takeoff to the target; the scenario's ``altitude_m``
when the plan carries none):

====================  =====================================================================
[home]                ArduPilot only: item 0 is home (the autopilot keeps its own)
takeoff               when the vehicle is on the ground
start waypoint        the first point of the planned path
loiter (unlimited)    the hold before the synchronised start: clockwise, its circle passing
                      through the start point along the start heading (see :func:`hold_centre`)
DO_CHANGE_SPEED       the planned speed as airspeed (param1 = 0); the synchronised start
                      sets the current item here
path waypoints        the smoothed path from its start point, see :func:`path_waypoints`
(DO_CHANGE_SPEED)     with a wind estimate: one per leg, right after the waypoint that starts it
target waypoint       the coalition's target
over the target       a waypoint one loiter radius on along the path's final heading
loiter (unlimited)    at the target
====================  =====================================================================

Exactly one item (the first) has ``current = 1``. Float fields are rounded to float32
here, as they travel on the wire, so a download compares exactly with what was sent.

Why the spacing and acceptance radius keep the flown length within 0.5 % of the plan:
the vehicle flies the chords between waypoints and rounds each waypoint with a turn of
radius R (its minimum turn radius). On an arc of radius R sampled every ``s``, the heading
changes by ``theta = s / R`` per waypoint; the chord is shorter than the arc by
``theta**2 / 24`` and the rounded corner by a further ``theta**2 / 12``, so the flown
length falls short by about ``theta**2 / 8`` of the curved length, and not at all on the
straight parts (where collinear samples are dropped). With ``s = R / 6`` that is at most
0.35 % even for a path made only of arcs. :func:`flown_length_m` computes this estimate
and the tests hold it to 0.5 %.

The acceptance radius is ``3 s / 4`` (rounded to a whole metre, as ArduPilot stores it):
turn anticipation. A line-following autopilot on a polyline arc turns only once it is on
the next leg, so it settles outside the arc and falls behind; switching legs three
quarters of a spacing early starts each turn sooner. Measured on the mock
(``bench/flight.py``), spacing ``R / 6`` with this anticipation roughly halved the
uncorrected arrival spread against ``R / 8`` with ``s / 2``; another autopilot may want
other values, and the in-flight correction covers the rest.
A vehicle switching at ``3 s / 4`` before one waypoint is still more than ``s`` from the
next, outside its acceptance circle, so no waypoint is skipped.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from .hold import HOLD_RADIUS_FACTOR, hold_centre, hold_radius, loiter_radius  # noqa: F401 - HOLD_RADIUS_FACTOR: mission.X as before
from .plan import Plan, VehiclePlan
from .scenario import Origin

FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: The frame of a command without a position (DO_CHANGE_SPEED), as MAVLink specifies it;
#: PX4 refuses such an item in a global frame (MAV_MISSION_UNSUPPORTED).
FRAME_NONE = mavlink.MAV_FRAME_MISSION
CMD_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
CMD_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
CMD_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
CMD_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED

#: The keep-outs (:mod:`.fence`): their plan types, commands and frames.
MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY = mavlink.MAV_MISSION_TYPE_RALLY
CMD_FENCE_POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
CMD_FENCE_CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
CMD_RALLY_POINT = mavlink.MAV_CMD_NAV_RALLY_POINT
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT

#: Commands whose x, y, z carry a position (the others' frame and position are ignored
#: when comparing a download with what was sent: autopilots rewrite them).
POSITIONAL = frozenset({CMD_WAYPOINT, CMD_TAKEOFF, CMD_LOITER_UNLIM})

#: Files (.plan, WPL) carry degrees: the wire's integer frames become their float twins.
FILE_FRAME = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
              mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
              mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT}
#: How a fence item or a rally point is named in a verification failure.
ITEM_KIND = {mavlink.MAV_MISSION_TYPE_FENCE: "fence item", mavlink.MAV_MISSION_TYPE_RALLY: "rally item"}
FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # home in a WPL file: altitude above mean sea level
MAV_TYPE_FIXED_WING = mavlink.MAV_TYPE_FIXED_WING

#: Minimum climb pitch of the fixed-wing takeoff item (degrees, param1).
TAKEOFF_PITCH_DEG = 15.0
#: Altitude of the takeoff item (m above home; ArduPlane's TKOFF_ALT default): the vehicle
#: climbs the rest towards its start and round its hold loiter there.
TAKEOFF_ALT_M = 50.0
#: Airspeeds of successive legs closer than this share one DO_CHANGE_SPEED (m/s).
SPEED_STEP_MPS = 0.1


def f32(value: float) -> float:
    """``value`` as the float32 it becomes on the wire."""
    return float(np.float32(value))


class Autopilot(Enum):
    """Mission conventions of a flight stack, chosen from HEARTBEAT's ``autopilot`` field."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"
    GENERIC = "generic"

    @classmethod
    def from_heartbeat(cls, autopilot: int) -> Autopilot:
        if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return cls.ARDUPILOT
        if autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return cls.PX4
        return cls.GENERIC

    @property
    def mav_autopilot(self) -> int:
        """The MAV_AUTOPILOT value (QGroundControl's ``firmwareType``)."""
        return {Autopilot.ARDUPILOT: mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                Autopilot.PX4: mavlink.MAV_AUTOPILOT_PX4}.get(self, mavlink.MAV_AUTOPILOT_GENERIC)

    @property
    def home_item(self) -> bool:
        """Item 0 is home (ArduPilot): uploaded as a placeholder, never compared."""
        return self is Autopilot.ARDUPILOT

    @property
    def in_place(self) -> bool:
        """Upload overwrites the stored mission item by item (ArduPilot), not atomically."""
        return self is Autopilot.ARDUPILOT

    def stored(self, item: MissionItem) -> MissionItem:
        """``item`` as this autopilot hands it back once stored exactly (what a download of a
        faithfully stored mission holds).

        Only encodings that fly the same are absorbed; anything that would change the flight
        (a radius cut to whole metres, a position moved) still differs. ArduPilot keeps
        positions in degE7 whatever the frame and returns an integer frame as its float twin
        (6 -> 3, 5 -> 0), and a command without a position in frame 0
        (``../shared/ardupilot/README.md``, measured on ArduPlane 4.7). PX4: see
        :func:`_px4_stored`.
        """
        if self is Autopilot.PX4:
            return _px4_stored(item)
        if self is not Autopilot.ARDUPILOT:
            return item
        if item.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            # MissionItemProtocol_Fence: frame 0, z 0, only param1 (vertex count, radius) kept
            return replace(item, frame=mavlink.MAV_FRAME_GLOBAL, z=0.0, autocontinue=0,
                           param2=0.0, param3=0.0, param4=0.0)
        if item.mission_type == mavlink.MAV_MISSION_TYPE_RALLY:
            # MissionItemProtocol_Rally: frame 3, the altitude in whole metres (int16), no params
            return replace(item, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, z=float(int(item.z)),
                           autocontinue=0, param1=0.0, param2=0.0, param3=0.0, param4=0.0)
        if item.command in POSITIONAL:
            return replace(item, frame=FILE_FRAME.get(item.frame, item.frame))
        return replace(item, frame=mavlink.MAV_FRAME_GLOBAL)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, without its addressing (the link adds target ids)."""

    seq: int
    command: int
    frame: int = FRAME
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    def difference(self, other: MissionItem) -> str | None:
        """Why ``other`` (as downloaded) is not this item, or ``None`` when it is.

        ``current`` is vehicle state, not mission data, and is not compared; nor are the
        frame and position of non-positional commands (every fence item and rally point
        is positional). Floats compare to float32 precision, altitude to 1 cm (ArduPilot
        stores centimetres).
        """
        what = f"{ITEM_KIND.get(self.mission_type, 'item')} {self.seq}"
        if other.command != self.command:
            return f"{what}: command {other.command}, expected {self.command}"
        if other.autocontinue != self.autocontinue:
            return f"{what}: autocontinue {other.autocontinue}, expected {self.autocontinue}"
        for name in ("param1", "param2", "param3", "param4"):
            a, b = getattr(self, name), getattr(other, name)
            if not _close(a, b, 1e-6 * max(1.0, abs(a))):
                return f"{what}: {name} {b:g}, expected {a:g}"
        if self.command in POSITIONAL or self.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            if other.frame != self.frame:
                return f"{what}: frame {other.frame}, expected {self.frame}"
            if (other.x, other.y) != (self.x, self.y):
                return (f"{what}: position {other.lat_deg:.7f},{other.lon_deg:.7f}, "
                        f"expected {self.lat_deg:.7f},{self.lon_deg:.7f}")
            if not _close(self.z, other.z, 0.01):
                return f"{what}: altitude {other.z:g}, expected {self.z:g}"
        return None


#: The parameters PX4 keeps of each positional command (1-based), as its mission manager
#: stores and formats them (``mavlink_mission.cpp``, v1.15); the others come back 0.
_PX4_KEPT_PARAMS = {CMD_WAYPOINT: (1, 2, 4), CMD_LOITER_UNLIM: (3, 4), CMD_TAKEOFF: (4,)}


def _px4_stored(item: MissionItem) -> MissionItem:
    """What PX4 hands back of ``item``: a positional command keeps only the parameters it
    uses (a waypoint's hold time, acceptance radius and yaw; a loiter's radius and yaw; a
    takeoff's yaw: the fixed-wing takeoff pitch is PX4's own ``FW_TKO_PITCH_MIN``), its yaw as
    degrees in [0, 360); a command in ``MAV_FRAME_MISSION`` keeps all seven, as sent (measured
    on PX4 v1.15 SITL)."""
    kept = _PX4_KEPT_PARAMS.get(item.command)
    if kept is None or item.frame == FRAME_NONE:
        return item
    params = {f"param{k}": (getattr(item, f"param{k}") if k in kept else 0.0) for k in (1, 2, 3, 4)}
    if math.isfinite(params["param4"]):
        params["param4"] = f32(params["param4"] % 360.0)
    return replace(item, **params)


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol


@dataclass(frozen=True)
class VehicleMission:
    """The mission of one vehicle and where its landmarks sit in it."""

    vehicle_id: int
    target_id: int
    autopilot: Autopilot
    items: tuple[MissionItem, ...]
    speed_mps: float  # planned (ground) speed
    airspeeds_mps: tuple[float, ...]  # every DO_CHANGE_SPEED's airspeed, in order
    tot_s: float
    hold_seq: int  # the loiter at the start
    hold_centre_en: tuple[float, float]  # its centre, local metres (clockwise, through the start)
    hold_radius_m: float
    speed_seq: int  # the first DO_CHANGE_SPEED: the synchronised start jumps here
    target_seq: int
    path_length_m: float
    flown_length_m: float  # estimate of what the vehicle flies from start to target

    @property
    def count(self) -> int:
        return len(self.items)

    @functools.cached_property
    def speed_seqs(self) -> tuple[int, ...]:
        """Every DO_CHANGE_SPEED item (one per leg where the airspeed changes, in wind); read
        on every MISSION_CURRENT in flight, so computed once."""
        return tuple(it.seq for it in self.items if it.command == CMD_CHANGE_SPEED)


# ------------------------------------------------------------------ geometry


def waypoint_spacing(turn_radius_m: float) -> float:
    """Sample spacing on curved parts of the path: R / 6 (module docstring)."""
    return turn_radius_m / 6.0


def acceptance_radius(turn_radius_m: float) -> float:
    """Waypoint acceptance radius: three quarters of the spacing (turn anticipation, module
    docstring), whole metres in [1, 255]."""
    return float(min(255, max(1, round(0.75 * waypoint_spacing(turn_radius_m)))))


def exit_acceptance_radius(hold_radius_m: float) -> float:
    """Acceptance radius of the start point after the hold: half the hold radius (whole
    metres, at most 255), half a radian of the circle either side of the start. A vehicle
    whose push came late (PX4 SITL at 4x under load: 4 vehicle seconds, some 50 m) is still
    inside it and goes on, where with a quarter of the radius PX4 turned back for the point."""
    return float(min(255, max(1, round(hold_radius_m / 2.0))))


def simplify_collinear(points: np.ndarray, tol_rad: float = 1e-4) -> np.ndarray:
    """Drop interior points where the polyline goes straight on (heading change < tol)."""
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts
    keep = [0]
    for i in range(1, len(pts) - 1):
        a = pts[i] - pts[keep[-1]]
        b = pts[i + 1] - pts[i]
        na, nb = np.hypot(*a), np.hypot(*b)
        if na < 1e-9 or nb < 1e-9:
            continue
        turn = math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b))
        if abs(turn) >= tol_rad:
            keep.append(i)
    keep.append(len(pts) - 1)
    return pts[keep]


def path_waypoints(path, turn_radius_m: float) -> np.ndarray:
    """The path as waypoints (local east/north metres), start and target included.

    Sampled every :func:`waypoint_spacing` and thinned where it runs straight.
    """
    return simplify_collinear(path.sample(waypoint_spacing(turn_radius_m)))


def flown_length_m(waypoints: np.ndarray, turn_radius_m: float) -> float:
    """Estimate of the length flown through ``waypoints``: the chords, each corner rounded
    by a turn of radius R (saving ``2 R tan(t/2) - R t`` for a heading change ``t``)."""
    pts = np.asarray(waypoints, dtype=float)
    seg = np.diff(pts, axis=0)
    length = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
    for a, b in zip(seg[:-1], seg[1:], strict=True):
        t = abs(math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)))
        if t < math.pi * 0.999:
            length -= 2 * turn_radius_m * math.tan(t / 2) - turn_radius_m * t
    return length


def airspeed_for(ground_speed: float, direction: np.ndarray, wind_en: Sequence[float] | None) -> float:
    """Airspeed that gives ``ground_speed`` along ``direction`` in wind ``wind_en``.

    ``wind_en`` is the air mass's velocity (east, north, m/s: where it blows to). The
    aircraft crabs so its track follows the leg: air velocity = ground velocity - wind.
    """
    if wind_en is None:
        return ground_speed
    from .coordination import wind_triangle_airspeed  # the in-flight module: only for a wind

    d = np.asarray(direction, dtype=float)
    return wind_triangle_airspeed(ground_speed, d / np.hypot(*d), np.asarray(wind_en, dtype=float))


def to_global(origin: Origin, east: float, north: float) -> tuple[int, int]:
    """Local metres east/north of the origin -> (lat, lon) in degE7 (pymap3d ENU)."""
    lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, origin.lat, origin.lon, origin.alt_m)
    return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))


# ------------------------------------------------------------------ items


def vehicle_mission(
    plan: Plan,
    vehicle_id: int,
    autopilot: Autopilot = Autopilot.ARDUPILOT,
    *,
    on_ground: bool = True,
    wind_en: Sequence[float] | None = None,
) -> VehicleMission:
    """The mission items of one assigned vehicle of ``plan`` (docs/design.md's mission contract).

    ``wind_en`` overrides the wind the plan was made for (``plan.wind_en``); in any wind
    but still air every leg gets the airspeed that holds the planned ground speed along it.
    """
    if wind_en is None and any(plan.wind_en):
        wind_en = plan.wind_en
    vp: VehiclePlan = plan.vehicle(vehicle_id)
    if vp.target_id is None or vp.path is None or vp.speed_mps is None:
        raise ValueError(f"vehicle {vehicle_id} has no target in this plan")
    sc = plan.scenario
    radius = vp.vehicle.turn_radius()
    alt = f32(vp.altitude_m if vp.altitude_m is not None else sc.altitude_m)
    wps = path_waypoints(vp.path, radius)
    accept = acceptance_radius(radius)
    loiter = loiter_radius(radius)

    items: list[MissionItem] = []

    def add(command: int, en: np.ndarray | None = None, z: float = alt, **params: float) -> int:
        x = y = 0
        if en is not None:
            x, y = to_global(sc.origin, float(en[0]), float(en[1]))
        frame = FRAME if en is not None else FRAME_NONE
        items.append(MissionItem(seq=len(items), command=command, frame=frame, x=x, y=y,
                                 z=f32(z) if en is not None else 0.0,
                                 **{k: f32(v) for k, v in params.items()}))
        return len(items) - 1

    start, target = wps[0], wps[-1]
    if autopilot.home_item:
        add(CMD_WAYPOINT, vp.vehicle.position, z=0.0)
    if on_ground:
        # climb out only to TAKEOFF_ALT_M: the rest of the climb is flown on the way to the start
        # and round the hold at the start, not straight out along the runway heading for
        # kilometres (through a keep-out disc, and the fence, on a high mission)
        add(CMD_TAKEOFF, vp.vehicle.position, z=min(alt, f32(TAKEOFF_ALT_M)), param1=TAKEOFF_PITCH_DEG)
    add(CMD_WAYPOINT, start, param2=accept)
    hold_r = hold_radius(radius)
    centre = hold_centre(start, float(vp.path.heading_at(0.0)), hold_r)
    hold = add(CMD_LOITER_UNLIM, centre, param3=hold_r)

    def speed_item(airspeed: float) -> int:
        return add(CMD_CHANGE_SPEED, param1=0.0, param2=airspeed, param3=-1.0, param4=0.0)

    airspeeds = [airspeed_for(vp.speed_mps, wps[1] - wps[0], wind_en)]
    speed_seq = speed_item(airspeeds[0])
    # the start point again: leaving the hold, ArduPlane tracks from the loiter's centre to
    # the next waypoint; that leg ends here, where the vehicle is at the push, and the first
    # leg of the path then runs from the start point itself. Its acceptance radius is wide,
    # so that a vehicle a little past its start point at the push does not turn back for it.
    add(CMD_WAYPOINT, start, param2=exit_acceptance_radius(hold_r))
    for i in range(1, len(wps) - 1):
        add(CMD_WAYPOINT, wps[i], param2=accept)
        if wind_en is not None:
            a = airspeed_for(vp.speed_mps, wps[i + 1] - wps[i], wind_en)
            if abs(a - airspeeds[-1]) >= SPEED_STEP_MPS:
                airspeeds.append(a)
                speed_item(a)
    target_seq = add(CMD_WAYPOINT, target, param2=accept)
    # straight on over the target, to its loiter circle along the path's final heading: an
    # autopilot that switches legs before a waypoint (PX4 turned for a loiter centred on the
    # target some 0.4-0.9 s early) still passes over the target on its planned track
    h = float(vp.path.heading_at(vp.path.length_m))
    add(CMD_WAYPOINT, target + loiter * np.array([math.cos(h), math.sin(h)]), param2=accept)
    add(CMD_LOITER_UNLIM, target, param3=loiter)
    items[0] = replace(items[0], current=1)
    return VehicleMission(
        vehicle_id=vehicle_id,
        target_id=vp.target_id,
        autopilot=autopilot,
        items=tuple(items),
        speed_mps=float(vp.speed_mps),
        airspeeds_mps=tuple(f32(a) for a in airspeeds),
        tot_s=float(vp.arrival_s),
        hold_seq=hold,
        hold_centre_en=(float(centre[0]), float(centre[1])),
        hold_radius_m=hold_r,
        speed_seq=speed_seq,
        target_seq=target_seq,
        path_length_m=vp.path.length_m,
        flown_length_m=flown_length_m(wps, radius),
    )


def plan_missions(
    plan: Plan,
    autopilot: Autopilot | dict[int, Autopilot] = Autopilot.ARDUPILOT,
    *,
    on_ground: bool | dict[int, bool] = True,
    wind_en: Sequence[float] | None = None,
) -> dict[int, VehicleMission]:
    """The missions of every assigned vehicle of ``plan``, by vehicle id."""
    out = {}
    for vp in plan.assigned:
        ap = autopilot[vp.id] if isinstance(autopilot, dict) else autopilot
        og = on_ground[vp.id] if isinstance(on_ground, dict) else on_ground
        out[vp.id] = vehicle_mission(plan, vp.id, ap, on_ground=og, wind_en=wind_en)
    return out


def mission_differences(
    sent: Sequence[MissionItem], received: Sequence[MissionItem], autopilot: Autopilot
) -> list[str]:
    """How a downloaded mission differs from the one sent (empty: verified).

    Each item sent is compared with what the autopilot stores of it
    (:meth:`Autopilot.stored`); ArduPilot's item 0 is its own home position and is not compared.
    """
    if len(received) != len(sent):
        kind = ITEM_KIND.get(sent[0].mission_type, "item") if sent else "item"
        return [f"the vehicle holds {len(received)} {kind}s, {len(sent)} were sent"]
    out = []
    for a, b in zip(sent, received, strict=True):
        if autopilot.home_item and a.seq == 0 and a.mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            continue
        why = autopilot.stored(a).difference(b)
        if why:
            out.append(why)
    return out


def speeds_outside(mission: VehicleMission, lo: float | None, hi: float | None) -> list[float]:
    """The commanded airspeeds of ``mission`` outside ``[lo, hi]`` (a bound may be unknown)."""
    return [a for a in mission.airspeeds_mps
            if (lo is not None and a < lo - 1e-3) or (hi is not None and a > hi + 1e-3)]
