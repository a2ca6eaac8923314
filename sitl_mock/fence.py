"""The mock's geofence: the stored fence items as shapes, and ArduPlane's breach rules.

Pure: the autopilot hands in its stored fence and rally items and its local frame, and asks
whether a position breaches. As ArduPlane (``AC_Fence``, ``AC_PolyFence_loader``,
``ArduPlane/fence.cpp``) has it, with ``FENCE_TYPE`` bit 2 (inclusion/exclusion polygons
and circles) enabled, a position breaches when it lies outside any inclusion polygon or
circle, or inside any exclusion polygon or circle; the fence type is then reported as
"Polygon" (the message reads "Polygon fence breached"). With no fence return point
uploaded the return point is the inclusion polygon's centroid (home without one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.geo import LocalFrame
from sitl_mock.mission_server import StoredItem

#: ``FENCE_TYPE`` bit of the polygon and circle fences, and ``AC_Fence::get_fence_names``'s name.
FENCE_TYPE_POLYGON = 4
POLYGON_NAME = "Polygon"
#: ``FENCE_ACTION`` values of ArduPlane (AC_Fence.cpp parameter table, Plane).
ACTION_REPORT, ACTION_RTL, ACTION_GUIDED, ACTION_GUIDED_THROTTLE_PASS = 0, 1, 6, 7

Point = tuple[float, float]


@dataclass(frozen=True)
class Shapes:
    """A stored fence in local metres."""

    inclusion_polygons: tuple[tuple[Point, ...], ...] = ()
    exclusion_polygons: tuple[tuple[Point, ...], ...] = ()
    inclusion_circles: tuple[tuple[Point, float], ...] = ()
    exclusion_circles: tuple[tuple[Point, float], ...] = ()
    return_point: Point | None = None

    @property
    def empty(self) -> bool:
        return not (self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
                    or self.exclusion_circles)

    def breached(self, p: Point) -> bool:
        """Outside an inclusion or inside an exclusion."""
        if any(not _inside(p, poly) for poly in self.inclusion_polygons):
            return True
        if any(math.dist(p, c) > r for c, r in self.inclusion_circles):
            return True
        if any(_inside(p, poly) for poly in self.exclusion_polygons):
            return True
        return any(math.dist(p, c) < r for c, r in self.exclusion_circles)

    def fence_return_point(self, home: Point) -> Point:
        """The uploaded return point, else the first inclusion polygon's centroid, else home."""
        if self.return_point is not None:
            return self.return_point
        if self.inclusion_polygons:
            poly = self.inclusion_polygons[0]
            return (sum(x for x, _ in poly) / len(poly), sum(y for _, y in poly) / len(poly))
        return home


def shapes(items: list[StoredItem], frame: LocalFrame) -> Shapes:
    """The stored fence items (runs of polygon vertices, circles, a return point) as shapes."""
    inc_p: list[tuple[Point, ...]] = []
    exc_p: list[tuple[Point, ...]] = []
    inc_c: list[tuple[Point, float]] = []
    exc_c: list[tuple[Point, float]] = []
    ret = None
    i = 0
    while i < len(items):
        it = items[i]
        p = frame.to_local(it.x / 1e7, it.y / 1e7)
        if it.command in (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                          mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = max(1, int(it.param1))
            poly = tuple(frame.to_local(v.x / 1e7, v.y / 1e7) for v in items[i:i + n])
            (inc_p if it.command == mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION else exc_p).append(poly)
            i += n
            continue
        if it.command == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION:
            inc_c.append((p, float(it.param1)))
        elif it.command == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION:
            exc_c.append((p, float(it.param1)))
        elif it.command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT:
            ret = p
        i += 1
    return Shapes(tuple(inc_p), tuple(exc_p), tuple(inc_c), tuple(exc_c), ret)


def nearest(points: list[Point], p: Point) -> Point | None:
    """The point of ``points`` closest to ``p`` (None when there is none)."""
    return min(points, key=lambda q: math.dist(p, q), default=None)


def _inside(p: Point, poly: tuple[Point, ...]) -> bool:
    """Ray casting: ``p`` inside the polygon ``poly``."""
    x, y = p
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, poly[1:] + poly[:1], strict=True):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
