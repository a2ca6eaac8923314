"""Plan -> the keep-outs the autopilot enforces: a geofence and rally points (pure).

The scenario's limits, as the autopilot's own mission-protocol items, the same for every
vehicle of the plan:

==============================================  ============================================
``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION``  the area, inset by :func:`turn_back_m`: four
                                                vertices, param1 = 4 (vertex count)
``MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION``          each keep-out disc, param1 = its radius
                                                (whole metres, rounded up)
``MAV_CMD_NAV_RALLY_POINT``                     each assigned vehicle's start, at the
                                                mission altitude (whole metres)
==============================================  ============================================

Fence items go with ``mission_type = MAV_MISSION_TYPE_FENCE`` in ``MAV_FRAME_GLOBAL_INT``
(their altitude is unused: z = 0), rally points with ``MAV_MISSION_TYPE_RALLY`` in
``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``, all with autocontinue 0 (it means nothing for them,
and ArduPlane and PX4 both give it back as 0). What each autopilot gives back of them when
downloaded is :meth:`.mission.Autopilot.stored` (ArduPilot: a fence item in frame 0 with
z = 0, a rally point in frame 3 with its altitude in whole metres), so the mission's
:func:`.mission.mission_differences` verifies them too.

Why the inset: a vehicle that crosses the inclusion fence turns back; a fixed-wing U-turn
needs two turn radii across, plus a margin (:func:`turn_back_m`: ``2 R + 50 m``, R the
largest turn radius of the fleet). So the fence sits that far inside the area's edge, and a
vehicle that breaches it turns back still inside the area. But the plan itself must never
touch the fence (else the fence, not the plan, would steer the vehicle), and the planner
keeps routes only R clear of the edge: the inset is therefore the smaller of the turn-back
room and what the plan leaves (its flown geometry's closest approach to the edge, less
``PLAN_MARGIN_M``), and :attr:`Geofence.turn_back_short_m` says by how much the room falls
short. :func:`plan_violations` holds every vehicle's flown geometry (start, path, hold
loiter, loiter at the target) inside the inclusion fence and out of every exclusion circle,
and names each vehicle whose plan is not (it gets no fence: see :mod:`.keepouts`).

Autopilot settings (:func:`fence_parameters`): ArduPlane enables the fence and its action
through ``FENCE_ENABLE``, ``FENCE_TYPE`` (bit 2: inclusion/exclusion polygons and circles),
``FENCE_ACTION`` (0 report only, 1 RTL, 6 guided to the return point) and
``FENCE_RET_RALLY`` (return to the nearest rally point); PX4 through ``GF_ACTION``
(1 warning, 2 hold, 3 return).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
import pymap3d

from .errors import PlanningError
from .hold import hold_centre, hold_radius
from .mission import (
    CMD_FENCE_CIRCLE_EXCLUSION,
    CMD_FENCE_POLYGON_INCLUSION,
    CMD_RALLY_POINT,
    FRAME,
    FRAME_GLOBAL_INT,
    MISSION_TYPE_FENCE,
    MISSION_TYPE_RALLY,
    Autopilot,
    MissionItem,
    f32,
    loiter_radius,
    to_global,
    waypoint_spacing,
)
from .plan import Plan
from .scenario import Origin, Scenario

FENCE_FRAME = FRAME_GLOBAL_INT
RALLY_FRAME = FRAME  # GLOBAL_RELATIVE_ALT_INT: altitude above home

#: Added to the two turn radii of a U-turn: ArduPlane's FENCE_MARGIN default is 2 m; the
#: rest covers the roll-in to the turn and a little wind.
TURN_BACK_MARGIN_M = 50.0
#: How far the fence keeps from the plan's flown geometry where the turn-back room is
#: more than the plan leaves: a vehicle overshoots a turn or drifts a little in wind.
PLAN_MARGIN_M = 100.0
#: ArduPilot keeps a polygon's vertex count in a byte (MissionItemProtocol_Fence).
MAX_POLYGON_VERTICES = 255


class FenceError(PlanningError):
    """A plan the fence would interfere with, or a fence that cannot be built (exit status 2)."""


class FenceAction(Enum):
    """What the autopilot does on a breach (``--fence-action``)."""

    REPORT = "report"
    RTL = "rtl"
    GUIDED = "guided"

    def parameter(self, autopilot: Autopilot) -> tuple[str, float] | None:
        """The autopilot parameter and value selecting this action (None: no such parameter)."""
        if autopilot is Autopilot.ARDUPILOT:
            return "FENCE_ACTION", {"report": 0.0, "rtl": 1.0, "guided": 6.0}[self.value]
        if autopilot is Autopilot.PX4:
            return "GF_ACTION", {"report": 1.0, "rtl": 3.0, "guided": 2.0}[self.value]
        return None


@dataclass(frozen=True)
class Circle:
    """A circle in local metres east/north of the scenario origin."""

    x: float
    y: float
    radius_m: float
    label: str = ""


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
class Geofence:
    """The keep-outs of a plan, in local metres, and the turn-back inset that shaped them."""

    inclusion: np.ndarray  # (n, 2) polygon vertices, counter-clockwise
    exclusions: tuple[Circle, ...]
    rally: np.ndarray  # (m, 2) rally points
    rally_vehicle_ids: tuple[int, ...]
    inset_m: float  # how far inside the area's edge the inclusion fence lies
    turn_back_m: float  # the room a vehicle needs to turn back (:func:`turn_back_m`)
    altitude_m: float  # of the rally points, above home

    @property
    def turn_back_short_m(self) -> float:
        """How much less room than a U-turn needs the plan leaves inside the fence (0: none)."""
        return max(0.0, self.turn_back_m - self.inset_m)

    def to_dict(self) -> dict:
        """The plan JSON's ``fence`` and ``rally`` keys (local metres)."""
        return {
            "fence": {
                "inset_m": round(self.inset_m, 2),
                "turn_back_m": round(self.turn_back_m, 2),
                "inclusion": np.round(self.inclusion, 2).tolist(),
                "exclusions": [{"threat": c.label, "x": c.x, "y": c.y, "radius_m": c.radius_m}
                               for c in self.exclusions],
            },
            "rally": [{"vehicle": vid, "x": round(float(p[0]), 2), "y": round(float(p[1]), 2),
                       "alt_m": self.altitude_m}
                      for vid, p in zip(self.rally_vehicle_ids, self.rally, strict=True)],
        }


def turn_back_m(scenario: Scenario) -> float:
    """Room a vehicle needs to turn back: a U-turn (2 R at v_max, Eq. 6) plus the margin."""
    return 2.0 * max(v.turn_radius() for v in scenario.vehicles) + TURN_BACK_MARGIN_M


def flown_parts(plan: Plan) -> list[tuple[int, str, np.ndarray, float]]:
    """What each assigned vehicle flies, as (vehicle id, part, points, radius around them):
    its start, its sampled path, and the loiter circles at the start (the hold, clockwise
    through the start point, as :mod:`.mission` builds it) and at the target."""
    out = []
    for vp in plan.assigned:
        assert vp.path is not None
        radius = vp.vehicle.turn_radius()
        hold_r = hold_radius(radius)
        path = vp.path.sample(waypoint_spacing(radius))
        hold_c = hold_centre(path[0], float(vp.path.heading_at(0.0)), hold_r)
        out += [(vp.id, "start", vp.vehicle.position[None, :], 0.0),
                (vp.id, "path", path, 0.0),
                (vp.id, "hold loiter", hold_c[None, :], hold_r),
                (vp.id, "loiter at the target", path[-1:], loiter_radius(radius))]
    return out


def _area_polygon(area: Sequence[float], inset: float) -> np.ndarray:
    xmin, ymin, xmax, ymax = area
    return np.array([[xmin + inset, ymin + inset], [xmax - inset, ymin + inset],
                     [xmax - inset, ymax - inset], [xmin + inset, ymax - inset]])


def _distance_inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Signed distance of each point to the convex counter-clockwise polygon's boundary
    (positive inside)."""
    a = polygon
    edge = np.roll(polygon, -1, axis=0) - a
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.hypot(edge[:, 0], edge[:, 1])[:, None]
    return np.min(((points[:, None, :] - a[None, :, :]) * normal[None, :, :]).sum(axis=2), axis=1)


def geofence(plan: Plan, inset_m: float | None = None) -> Geofence:
    """The plan's geofence: the area inset by the turn-back room or what the plan leaves
    (module docstring; or exactly ``inset_m``), each keep-out disc, and a rally point at
    every assigned vehicle's start."""
    sc = plan.scenario
    room = turn_back_m(sc)
    if inset_m is None:
        edge = _area_polygon(sc.area_m, 0.0)
        leaves = min((float(np.min(_distance_inside(pts, edge) - r))
                      for _, _, pts, r in flown_parts(plan)), default=room)
        inset_m = max(0.0, min(room, leaves - PLAN_MARGIN_M))
    xmin, ymin, xmax, ymax = sc.area_m
    if xmax - xmin <= 2 * inset_m or ymax - ymin <= 2 * inset_m:
        raise FenceError(f"the area {list(sc.area_m)} is too small for an inclusion fence "
                         f"{inset_m:.0f} m inside its edge")
    exclusions = tuple(Circle(t.x, t.y, float(math.ceil(t.radius_m)), t.id)
                       for t in sc.threats if t.radius_m > 0)
    starts = [vp.vehicle for vp in plan.assigned]
    rally = np.array([[v.x, v.y] for v in starts], dtype=float).reshape(-1, 2)
    return Geofence(_area_polygon(sc.area_m, float(inset_m)), exclusions, rally,
                    tuple(v.id for v in starts), float(inset_m), room, float(round(sc.altitude_m)))


def plan_violations(plan: Plan, fence: Geofence) -> dict[int, str]:
    """Per assigned vehicle, the first part of its flown geometry (:func:`flown_parts`) that
    touches the fence, and how (vehicles whose plan keeps clear are absent). A start outside
    it would also keep ArduPlane from arming ("Vehicle breaching Polygon fence")."""
    out: dict[int, str] = {}
    for vid, name, pts, r in flown_parts(plan):
        if vid in out:
            continue
        clear = _distance_inside(pts, fence.inclusion) - r
        if clear.min() < 0:
            out[vid] = (f"its {name} reaches {-clear.min():.0f} m beyond the inclusion fence "
                        f"({fence.inset_m:.0f} m inside the area)")
            continue
        for c in fence.exclusions:
            gap = np.hypot(pts[:, 0] - c.x, pts[:, 1] - c.y) - c.radius_m - r
            if gap.min() < 0:
                out[vid] = f"its {name} enters the keep-out disc of threat {c.label!r} (an exclusion fence)"
                break
    return out


def check_plan_inside(plan: Plan, fence: Geofence) -> None:
    """Refuse a plan whose flown geometry touches the fence, naming the first vehicle and
    the part (:func:`plan_violations`)."""
    for vid, why in plan_violations(plan, fence).items():
        raise FenceError(f"vehicle {vid}: {why}")


def breach_at(fence: Geofence, origin: Origin, lat_deg: float, lon_deg: float) -> str | None:
    """Why a vehicle at ``lat_deg, lon_deg`` would breach ``fence`` (None: it would not).

    ArduPlane refuses to arm there ("Vehicle breaching Polygon fence"), and a flying vehicle
    would take the fence action at once: the fence is not enabled for such a vehicle.
    """
    e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, origin.alt_m, origin.lat, origin.lon, origin.alt_m)
    p = np.array([[float(e), float(n)]])
    out = -float(_distance_inside(p, fence.inclusion)[0])
    if out > 0:
        return f"it is {out:.0f} m outside the inclusion fence"
    for c in fence.exclusions:
        if math.hypot(p[0, 0] - c.x, p[0, 1] - c.y) < c.radius_m:
            return f"it is inside the keep-out disc of threat {c.label!r}"
    return None


# ------------------------------------------------------------------ items


def fence_items(plan: Plan, fence: Geofence) -> tuple[MissionItem, ...]:
    """The fence as mission items (``MAV_MISSION_TYPE_FENCE``): the inclusion polygon's
    vertices, then one exclusion circle per keep-out disc."""
    if len(fence.inclusion) > MAX_POLYGON_VERTICES:
        raise FenceError(f"an inclusion polygon of {len(fence.inclusion)} vertices; "
                         f"the fence protocol carries at most {MAX_POLYGON_VERTICES}")
    origin = plan.scenario.origin
    items: list[MissionItem] = []
    n = len(fence.inclusion)
    for e, nn in fence.inclusion:
        x, y = to_global(origin, float(e), float(nn))
        items.append(MissionItem(seq=len(items), command=CMD_FENCE_POLYGON_INCLUSION, frame=FENCE_FRAME,
                                 autocontinue=0, param1=float(n), x=x, y=y, mission_type=MISSION_TYPE_FENCE))
    for c in fence.exclusions:
        x, y = to_global(origin, c.x, c.y)
        items.append(MissionItem(seq=len(items), command=CMD_FENCE_CIRCLE_EXCLUSION, frame=FENCE_FRAME,
                                 autocontinue=0, param1=f32(c.radius_m), x=x, y=y, mission_type=MISSION_TYPE_FENCE))
    return tuple(items)


def rally_items(plan: Plan, fence: Geofence) -> tuple[MissionItem, ...]:
    """The rally points as mission items (``MAV_MISSION_TYPE_RALLY``), altitude above home."""
    origin = plan.scenario.origin
    items = []
    for e, n in fence.rally:
        x, y = to_global(origin, float(e), float(n))
        items.append(MissionItem(seq=len(items), command=CMD_RALLY_POINT, frame=RALLY_FRAME, autocontinue=0,
                                 x=x, y=y, z=f32(fence.altitude_m), mission_type=MISSION_TYPE_RALLY))
    return tuple(items)


# ------------------------------------------------------------------ parameters


def fence_parameters(autopilot: Autopilot, action: FenceAction, *, enable: bool = True,
                     rally: bool = True) -> dict[str, float]:
    """The parameters that enable the uploaded fence with ``action``, in the order to set
    them (ArduPlane: enable last, once type and action are what they should be)."""
    act = action.parameter(autopilot)
    if autopilot is Autopilot.ARDUPILOT:
        assert act is not None
        return {"FENCE_TYPE": 4.0, act[0]: act[1], "FENCE_RET_RALLY": 1.0 if rally else 0.0,
                "FENCE_ENABLE": 1.0 if enable else 0.0}
    if autopilot is Autopilot.PX4 and act is not None:
        return {act[0]: act[1]}
    return {}


def plan_json(plan: Plan, fence: Geofence | None = None) -> dict:
    """The plan JSON (:meth:`.plan.Plan.to_dict`) with its ``fence`` and ``rally`` keys."""
    d = plan.to_dict()
    d.update((fence if fence is not None else geofence(plan)).to_dict())
    return d
