"""State and kinematics of one simulated fixed-wing aircraft, and its guidance laws.

The airframe is the unicycle of the paper's Eq. 6 flying through the air mass:

    x' = V cos(psi) + w_e,   y' = V sin(psi) + w_n,   psi' = u,   |u| <= c

with ``psi`` the heading as a math angle (radians from east, counter-clockwise),
``V`` the true airspeed: the autopilot holds its *equivalent* airspeed (what it commands and
reports, as real autopilots do) at the commanded value with a first-order lag, and the
aircraft moves through the air at that times EAS2TAS (:func:`eas2tas`, 1 at sea level),
and ``w`` the wind (ground velocity = air velocity + wind). Altitude follows
its target at a bounded climb rate. Positions are metres east/north of the
vehicle's local origin.

Guidance is pure functions from geometry to a desired ground course: a
line-following pursuit (the course aims at a point a lookahead distance down
the track, which makes the flown path hug the straight segment between
waypoints) and a vector-field orbit for loiters; a wind-triangle correction
turns the course into the heading to fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def compass_deg(psi: float) -> float:
    """Math angle (radians from east, CCW) to compass degrees (0 = north, clockwise)."""
    return (90.0 - math.degrees(psi)) % 360.0


def math_angle(compass: float) -> float:
    """Compass degrees to a math angle in radians."""
    return math.radians(90.0 - compass)


#: Sea-level density of the standard atmosphere (kg/m^3) and the dry-air gas constant.
_RHO0, _R_AIR = 1.225, 287.26


def eas2tas(alt_amsl_m: float, temperature_c: float) -> float:
    """True over equivalent airspeed at ``alt_amsl_m``: sqrt(rho0 / rho), the pressure of
    the standard atmosphere at that altitude, the air at ``temperature_c`` (ArduPilot's
    ``AP_Baro::get_EAS2TAS`` from its barometer)."""
    p = 101325.0 * (1.0 - 2.25577e-5 * max(-500.0, alt_amsl_m)) ** 5.25588
    return math.sqrt(_RHO0 / (p / (_R_AIR * (temperature_c + 273.15))))


@dataclass(frozen=True)
class Airframe:
    """Performance limits of one aircraft (speeds m/s, turn rate deg/s)."""

    v_min: float = 10.0
    v_max: float = 60.0
    max_turn_rate_deg_s: float = 15.0
    cruise: float | None = None
    airspeed_tau_s: float = 2.0
    climb_rate_mps: float = 5.0
    heading_gain: float = 1.0
    #: The most airspeed it flies whatever is commanded (``None``: ``v_max``): PX4's SIH
    #: airplane tops out near 13.7 m/s in level flight.
    top_airspeed: float | None = None
    #: On a loiter circle it flies ``centre + gain * (commanded - centre)``, not the command:
    #: PX4's SIH airplane on its hold, commanded 10.55 / 12 / 13 m/s, flew about 10.7 / 11.7
    #: / 12.4 (docs/px4.md): gain 0.7 about 11.3. ``None``: it flies the command.
    orbit_airspeed_centre: float | None = None
    orbit_airspeed_gain: float = 1.0
    #: Off a loiter circle it flies ``commanded + airspeed_bias``: PX4's SIH airplane en route
    #: flew 0.2-0.5 m/s short of its commands (docs/px4.md).
    airspeed_bias: float = 0.0

    def flown_airspeed(self, commanded: float, orbiting: bool) -> float:
        """The airspeed it settles at when commanded ``commanded``."""
        if orbiting and self.orbit_airspeed_centre is not None:
            c = self.orbit_airspeed_centre
            commanded = c + self.orbit_airspeed_gain * (commanded - c)
        elif not orbiting:
            commanded += self.airspeed_bias
        top = self.v_max if self.top_airspeed is None else min(self.v_max, self.top_airspeed)
        return max(self.v_min, min(top, commanded))

    @property
    def cruise_speed(self) -> float:
        return self.cruise if self.cruise is not None else 0.5 * (self.v_min + self.v_max)

    @property
    def max_turn_rate(self) -> float:
        return math.radians(self.max_turn_rate_deg_s)

    def turn_radius(self, speed: float) -> float:
        return speed / self.max_turn_rate


@dataclass
class AircraftState:
    """Where the aircraft is and how it moves; mutated by :func:`integrate`."""

    east: float = 0.0
    north: float = 0.0
    alt: float = 0.0  # metres above home
    psi: float = 0.0  # heading, radians from east, counter-clockwise
    airspeed: float = 0.0
    turn_rate: float = 0.0
    climb: float = 0.0
    ground_e: float = 0.0
    ground_n: float = 0.0
    airborne: bool = False
    odometer: float = 0.0  # ground distance flown, metres

    @property
    def groundspeed(self) -> float:
        return math.hypot(self.ground_e, self.ground_n)

    @property
    def heading_deg(self) -> float:
        return compass_deg(self.psi)


def integrate(
    s: AircraftState,
    frame: Airframe,
    psi_cmd: float,
    airspeed_cmd: float,
    alt_cmd: float,
    wind: tuple[float, float],
    dt: float,
    turn_ff: float = 0.0,
    tas_ratio: float = 1.0,
) -> None:
    """Advance the unicycle (Eq. 6) by one fixed step ``dt`` seconds.

    The turn rate is a proportional heading controller plus an optional
    feed-forward rate (``turn_ff``, rad/s: an orbit's V/r), saturated at c.
    ``s.airspeed`` is the equivalent airspeed; the air velocity is ``tas_ratio`` times it.
    """
    c = frame.max_turn_rate
    u = max(-c, min(c, turn_ff + frame.heading_gain * wrap_pi(psi_cmd - s.psi)))
    s.turn_rate = u
    s.psi = wrap_pi(s.psi + u * dt)
    target_v = frame.flown_airspeed(airspeed_cmd, orbiting=turn_ff != 0.0)
    s.airspeed += (target_v - s.airspeed) * (1.0 - math.exp(-dt / frame.airspeed_tau_s))
    tas = s.airspeed * tas_ratio
    s.ground_e = tas * math.cos(s.psi) + wind[0]
    s.ground_n = tas * math.sin(s.psi) + wind[1]
    s.east += s.ground_e * dt
    s.north += s.ground_n * dt
    s.odometer += math.hypot(s.ground_e, s.ground_n) * dt
    dz = alt_cmd - s.alt
    step = max(-frame.climb_rate_mps * dt, min(frame.climb_rate_mps * dt, dz))
    s.alt += step
    s.climb = step / dt
    s.airborne = True


def heading_for_course(course: float, airspeed: float, wind: tuple[float, float]) -> float:
    """The heading whose air velocity plus the wind points along ``course`` (wind triangle)."""
    de, dn = math.cos(course), math.sin(course)
    along = wind[0] * de + wind[1] * dn
    pe, pn = wind[0] - along * de, wind[1] - along * dn  # crosswind part of the wind
    cross2 = pe * pe + pn * pn
    if airspeed <= 0.0 or cross2 >= airspeed * airspeed:
        return course  # cannot hold the course: point into it and drift
    head = math.sqrt(airspeed * airspeed - cross2)
    return math.atan2(head * dn - pn, head * de - pe)


def groundspeed_on_course(course: float, airspeed: float, wind: tuple[float, float]) -> float:
    """Ground speed along ``course`` for a given airspeed and wind (wind triangle)."""
    de, dn = math.cos(course), math.sin(course)
    along = wind[0] * de + wind[1] * dn
    cross2 = wind[0] ** 2 + wind[1] ** 2 - along * along
    return along + math.sqrt(max(0.0, airspeed * airspeed - cross2))


class LegProgress(NamedTuple):
    """Where the aircraft is relative to a straight leg a -> b (a named tuple: made every step)."""

    along: float  # metres from a, measured along the leg
    cross: float  # metres left of the leg (positive to the left)
    length: float
    course: float  # direction of the leg (math angle)


def leg_progress(e: float, n: float, a: tuple[float, float], b: tuple[float, float]) -> LegProgress:
    de, dn = b[0] - a[0], b[1] - a[1]
    length = math.hypot(de, dn)
    if length < 1e-6:
        return LegProgress(0.0, 0.0, 0.0, math.atan2(b[1] - n, b[0] - e))
    ue, un = de / length, dn / length
    re, rn = e - a[0], n - a[1]
    return LegProgress(re * ue + rn * un, ue * rn - un * re, length, math.atan2(un, ue))


def track_line(
    e: float, n: float, a: tuple[float, float], b: tuple[float, float], lookahead: float
) -> float:
    """Course that pursues the point ``lookahead`` metres down the line a -> b.

    Equivalent to aiming at the track with angle atan(cross / lookahead), so the
    path converges onto the segment and then flies it straight.
    """
    p = leg_progress(e, n, a, b)
    if p.length < 1e-6:
        return p.course
    return wrap_pi(p.course - math.atan2(p.cross, lookahead))


def orbit_course(
    e: float,
    n: float,
    centre: tuple[float, float],
    radius: float,
    clockwise: bool,
    gain: float = 2.0,
) -> float:
    """Vector-field course for a circular orbit (Nelson et al.): tangent plus radial correction."""
    re, rn = e - centre[0], n - centre[1]
    d = math.hypot(re, rn)
    gamma = math.atan2(rn, re)
    lam = -1.0 if clockwise else 1.0
    return wrap_pi(gamma + lam * (math.pi / 2 + math.atan(gain * (d - radius) / max(radius, 1.0))))
