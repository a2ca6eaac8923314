"""Local east/north metres around a geodetic origin, and back.

The forward map is pymap3d's ENU (``geodetic2enu``) at the origin's height, the
same map the ground station uses for its plans, so waypoints land exactly
where the plan put them. The inverse solves that map for latitude/longitude
by Newton steps on the horizontal components (pymap3d's own ``enu2geodetic``
would also move the point off the origin's height, and is ten times slower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class LocalFrame:
    """A tangent-plane frame: metres east and north of (lat0, lon0), heights above MSL."""

    lat0: float
    lon0: float
    alt0: float

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        e, n, _ = pymap3d.geodetic2enu(lat, lon, self.alt0, self.lat0, self.lon0, self.alt0)
        return float(e), float(n)

    def to_global(self, east: float, north: float) -> tuple[float, float]:
        """Latitude and longitude (degrees) whose ``to_local`` is (east, north)."""
        phi = math.radians(self.lat0)
        s = math.sin(phi)
        w = math.sqrt(1.0 - _WGS84_E2 * s * s)
        m = _WGS84_A * (1.0 - _WGS84_E2) / w**3  # meridional radius of curvature
        nn = _WGS84_A / w  # prime-vertical radius of curvature
        dlat_dn = math.degrees(1.0 / m)
        dlon_de = math.degrees(1.0 / (nn * math.cos(phi)))
        lat = self.lat0 + north * dlat_dn
        lon = self.lon0 + east * dlon_de
        for _ in range(2):
            e, n = self.to_local(lat, lon)
            lat += (north - n) * dlat_dn
            lon += (east - e) * dlon_de
        return lat, lon
