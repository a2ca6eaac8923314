"""What the aircraft flies now (:class:`Nav`), how it steers for it, and when it has got there.

Pure functions over the aircraft's state (:class:`~sitl_mock.vehicle.AircraftState`) and the
current :class:`Nav`: :func:`steer` gives the ground course, altitude and feed-forward turn
rate the dynamics integrate; :func:`progress` advances a Nav's own progress (time and turns
on a loiter circle) and says when its goal is met.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from sitl_mock.vehicle import (
    AircraftState,
    Airframe,
    leg_progress,
    orbit_course,
    track_line,
    wrap_pi,
)


@dataclass
class Nav:
    """What the guidance flies right now: a leg, an orbit, a climb or a landing."""

    kind: str  # "waypoint", "loiter", "takeoff", "land", "straight", "stand"
    point: tuple[float, float] | None = None
    prev: tuple[float, float] | None = None
    alt: float = 0.0
    radius: float = 0.0
    clockwise: bool = True
    seq: int | None = None  # mission item being flown, when in AUTO
    loiter_seconds: float | None = None
    loiter_turns: float | None = None
    arrived: bool = False
    on_circle_time: float = 0.0
    turned: float = 0.0
    last_gamma: float | None = None


class Arrival(enum.Enum):
    """What :func:`progress` found: the Nav's goal met, or a touchdown."""

    REACHED = "reached"  # the mission item ``nav.seq`` is done
    LANDED = "landed"  # on the ground at the end of a landing


def orbit_here(s: AircraftState, radius: float, alt: float | None = None) -> Nav:
    """A clockwise orbit of ``radius`` around where the aircraft is (at ``alt``, or its own)."""
    return Nav("loiter", point=(s.east, s.north), alt=s.alt if alt is None else alt,
               radius=radius, clockwise=True)  # fmt: skip


def orbit_radius(nav: Nav, s: AircraftState, airspeed_target: float, airframe: Airframe) -> float:
    """The loiter radius flown: as asked, but never tighter than the turn rate allows."""
    v = max(s.airspeed, airspeed_target, airframe.v_min)
    return max(nav.radius, 1.15 * airframe.turn_radius(v))


def steer(
    s: AircraftState, nav: Nav, airframe: Airframe, airspeed_target: float, tas_ratio: float
) -> tuple[float, float, float]:
    """Desired ground course, altitude and feed-forward turn rate for ``nav``."""
    lookahead = max(100.0, 3.0 * max(s.airspeed, airframe.v_min))
    if nav.kind in ("waypoint", "land") and nav.point is not None:
        prev = nav.prev if nav.prev is not None else (s.east, s.north)
        return track_line(s.east, s.north, prev, nav.point, lookahead), nav.alt, 0.0
    if nav.kind == "loiter" and nav.point is not None:
        radius = orbit_radius(nav, s, airspeed_target, airframe)
        course = orbit_course(s.east, s.north, nav.point, radius, nav.clockwise)
        d = math.hypot(s.east - nav.point[0], s.north - nav.point[1])
        ff = tas_ratio * s.airspeed / radius if d < 2 * radius else 0.0
        return course, nav.alt, -ff if nav.clockwise else ff
    ground_course = math.atan2(s.ground_n, s.ground_e) if s.groundspeed > 0.1 else s.psi
    return ground_course, nav.alt, 0.0  # straight (and climbing, for a takeoff)


def progress(
    s: AircraftState, nav: Nav, dt: float, airspeed_target: float, airframe: Airframe, loiter_radius: float
) -> Arrival | Nav | None:
    """After a step of ``dt``: count ``nav``'s time and turns on its circle, and say what is next.

    Returns :attr:`Arrival.REACHED` when the mission item ``nav.seq`` is done,
    :attr:`Arrival.LANDED` on touchdown, a new Nav where a mode's own goal is met (TAKEOFF
    mode at altitude: orbit there; RTL at home: circle it), or None to fly on.
    """
    if nav.kind == "takeoff":
        if s.alt >= nav.alt - 1.0:
            if nav.seq is not None:
                return Arrival.REACHED
            return orbit_here(s, loiter_radius, nav.alt)  # TAKEOFF mode: loiter once at altitude
        return None
    if nav.kind in ("waypoint", "land") and nav.point is not None:
        prev = nav.prev if nav.prev is not None else nav.point
        p = leg_progress(s.east, s.north, prev, nav.point)
        dist = math.hypot(nav.point[0] - s.east, nav.point[1] - s.north)
        if nav.kind == "land":
            if dist <= nav.radius or nav.alt == 0.0:
                nav.alt = 0.0
                if s.alt <= 0.5:
                    return Arrival.LANDED
            return None
        if dist <= nav.radius or (p.length > 0 and p.along >= p.length):
            if nav.seq is not None:
                return Arrival.REACHED
            return Nav("loiter", point=nav.point, alt=nav.alt, radius=loiter_radius, clockwise=True)  # RTL: circle home
        return None
    if nav.kind == "loiter" and nav.point is not None:
        d = math.hypot(s.east - nav.point[0], s.north - nav.point[1])
        gamma = math.atan2(s.north - nav.point[1], s.east - nav.point[0])
        if nav.arrived or d <= orbit_radius(nav, s, airspeed_target, airframe) * 1.1 + 5.0:
            nav.arrived = True  # like ArduPlane, time and turns count from first arrival
            nav.on_circle_time += dt
            if nav.last_gamma is not None:
                nav.turned += abs(wrap_pi(gamma - nav.last_gamma))
            nav.last_gamma = gamma
        if nav.seq is None:
            return None
        timed_out = nav.loiter_seconds is not None and nav.on_circle_time >= nav.loiter_seconds
        turned = nav.loiter_turns is not None and nav.turned >= 2 * math.pi * nav.loiter_turns
        if timed_out or turned:
            return Arrival.REACHED
    return None
