"""Local east/north metres around a geodetic origin, and back.

The forward map is the ENU tangent plane of the WGS84 ellipsoid at the
origin, evaluated at the origin's height: the same numbers as
``pymap3d.geodetic2enu(lat, lon, alt0, lat0, lon0, alt0)``, which is what the
ground station uses for its plans, so waypoints land exactly where the plan put
them. It is written out here (geodetic -> ECEF -> ENU, closed form) because the
mock converts every position it reports and pymap3d's general version costs ten
times as much. The inverse solves the forward map for latitude/longitude by
Newton steps on the horizontal components.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def _ecef(lat: float, lon: float, h: float) -> tuple[float, float, float]:
    phi, lam = math.radians(lat), math.radians(lon)
    s = math.sin(phi)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)
    c = math.cos(phi)
    return (n + h) * c * math.cos(lam), (n + h) * c * math.sin(lam), (n * (1.0 - WGS84_E2) + h) * s


@dataclass(frozen=True)
class LocalFrame:
    """A tangent-plane frame: metres east and north of (lat0, lon0), heights above MSL."""

    lat0: float
    lon0: float
    alt0: float
    _origin: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        phi, lam = math.radians(self.lat0), math.radians(self.lon0)
        s = math.sin(phi)
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        m = WGS84_A * (1.0 - WGS84_E2) / w**3  # meridional radius of curvature
        nn = WGS84_A / w  # prime-vertical radius of curvature
        origin = (
            _ecef(self.lat0, self.lon0, self.alt0),
            math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam),
            math.degrees(1.0 / (m + self.alt0)), math.degrees(1.0 / ((nn + self.alt0) * math.cos(phi))),
        )  # fmt: skip
        object.__setattr__(self, "_origin", origin)

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        """Metres (east, north) of a point at the frame's height (pymap3d's ENU, e and n)."""
        (x0, y0, z0), sp, cp, sl, cl, _, _ = self._origin
        x, y, z = _ecef(lat, lon, self.alt0)
        dx, dy, dz = x - x0, y - y0, z - z0
        east = -sl * dx + cl * dy
        north = -sp * cl * dx - sp * sl * dy + cp * dz
        return east, north

    def to_global(self, east: float, north: float) -> tuple[float, float]:
        """Latitude and longitude (degrees) whose ``to_local`` is (east, north)."""
        dlat_dn, dlon_de = self._origin[5], self._origin[6]
        lat = self.lat0 + north * dlat_dn
        lon = self.lon0 + east * dlon_de
        for _ in range(10):
            e, n = self.to_local(lat, lon)
            if abs(north - n) + abs(east - e) < 1e-7:
                break
            lat += (north - n) * dlat_dn
            lon += (east - e) * dlon_de
        return lat, lon
