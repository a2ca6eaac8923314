"""The synchronised start: every vehicle leaves its hold at its start point, at one instant.

Each mission's hold loiter (:func:`hold_centre`) is a clockwise circle through the
vehicle's start point along its start heading. A vehicle that leaves the circle there, its
*exit*, is already on its planned path with the planned heading: leaving costs no turn,
where leaving a loiter centred on the start costs up to half a lap, and a different amount
for every vehicle.

Vehicles reach their holds at any phase, so the ground station

1. picks one push instant that every vehicle can make (:func:`push_delay`): each can be at
   its exit then, some whole number of laps on, flying an airspeed inside its window;
2. while they hold, re-commands each vehicle's airspeed (:func:`hold_airspeed`) so that it
   flies the last :data:`FINAL_S` seconds before the push at its mission's first airspeed
   and passes its exit at the push;
3. at the push sets every vehicle's current item to its speed command in one burst
   (:mod:`.flight`): each is then at its start point, on its heading, at its speed.

Times come from the wind triangle around the circle (ground speed varies around a lap in
wind), with the wind estimated from each vehicle's telemetry. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Hold loiter radius in minimum turn radii: a circle flown at the full turn rate has no
#: rate left to hold it in wind or in a gust, and drifts outward (so would the push timing).
HOLD_RADIUS_FACTOR = 1.35


def loiter_radius(turn_radius_m: float) -> float:
    """Loiter radius no tighter than R, rounded up so ArduPilot stores it exactly.

    ArduPilot keeps a loiter radius above 255 m in units of 10 m.
    """
    r = math.ceil(turn_radius_m)
    return float(r if r <= 255 else 10 * math.ceil(r / 10))


def hold_radius(turn_radius_m: float) -> float:
    """The hold loiter's radius for a vehicle of minimum turn radius ``turn_radius_m``."""
    return loiter_radius(HOLD_RADIUS_FACTOR * turn_radius_m)


def hold_centre(start: np.ndarray, heading_rad: float, radius_m: float) -> np.ndarray:
    """Centre of the clockwise hold loiter that passes through ``start`` along ``heading_rad``.

    The centre lies one loiter radius to the right of the start heading, so a vehicle on the
    circle crosses its start point once a lap flying exactly the planned path's first
    heading: leaving the loiter there costs no turn at all (the synchronised start of
    this module pushes every vehicle at that point).
    """
    right = np.array([math.sin(heading_rad), -math.cos(heading_rad)])
    return np.asarray(start, dtype=float) + radius_m * right

TWO_PI = 2.0 * math.pi
#: Seconds before the push flown at the mission's first airspeed (the airspeed has settled).
FINAL_S = 15.0
#: How far from its first airspeed a vehicle may trim in those final seconds (m/s).
FINAL_TRIM_MPS = 3.0
#: Nominal time constant of an aircraft's airspeed response (s). A first-order lag from
#: airspeed a0 to a1 covers ``(a0 - a1) * lag`` metres more than an instant change would,
#: whatever the path between: that much is taken off the arc still to fly, and the
#: feedback trims what the nominal value gets wrong.
AIRSPEED_LAG_S = 2.0
#: Share of each vehicle's airspeed authority the push time may plan on; the rest is left
#: for the feedback of :func:`hold_airspeed`.
PLANNING_AUTHORITY = 0.7
#: Arc samples per radian for the timing integrals.
SAMPLES_PER_RAD = 16


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
class HoldState:
    """One vehicle on its hold loiter at one position fix."""

    centre: np.ndarray  # (2,) loiter centre, local metres east/north
    radius: float  # the loiter's radius: the circle its timing is planned on
    exit: np.ndarray  # (2,) the start point, where it leaves the circle
    pos: np.ndarray  # (2,) where it is
    wind: np.ndarray  # (2,) estimated wind, m/s east/north (where the air moves to)
    final_airspeed: float  # the mission's first airspeed
    lo: float  # airspeed window for holding, m/s
    hi: float
    airspeed: float | None = None  # the airspeed flown now (VFR_HUD), for the lag
    velocity: np.ndarray | None = None  # (2,) ground velocity now, m/s east/north
    #: the airspeeds the vehicle is seen to fly on its circle when commanded ``[lo, hi]``
    #: (``coordination.AirspeedReach.window``): the push is planned on these
    seen: tuple[float, float] | None = None

    @property
    def reach(self) -> tuple[float, float]:
        """The airspeeds it can be planned to fly: ``[lo, hi]``, or what it is seen to fly."""
        return (self.lo, self.hi) if self.seen is None else self.seen

    @property
    def final_flown(self) -> float:
        """The airspeed it will fly when commanded its first one: that, if it reaches it."""
        return float(np.clip(self.final_airspeed, *self.reach))

    @property
    def on_circle(self) -> bool:
        """Flying the loiter: within a tenth of the radius (and 30 m) of the circle and, when
        the velocity is known, on course within 25 degrees of its clockwise tangent (a
        vehicle that has just reached the circle may still be crossing it)."""
        rel = self.pos - self.centre
        if abs(float(np.hypot(*rel)) - self.radius) > 0.1 * self.radius + 30.0:
            return False
        if self.velocity is None:
            return True
        tangent = np.array([rel[1], -rel[0]])
        cos = float(tangent @ self.velocity) / max(float(np.hypot(*tangent) * np.hypot(*self.velocity)), 1e-9)
        return cos >= math.cos(math.radians(25.0))

    @property
    def angle_to_exit(self) -> float:
        """Clockwise angle (rad, in [0, 2 pi)) from the vehicle to its exit, seen from the centre."""
        here = self.pos - self.centre
        there = self.exit - self.centre
        return (math.atan2(here[1], here[0]) - math.atan2(there[1], there[0])) % TWO_PI


def _arc(state: HoldState, angle: float) -> tuple[np.ndarray, float]:
    """Unit tracks at the midpoints of equal pieces of the clockwise arc of ``angle`` radians
    from the vehicle's bearing from the centre, and each piece's length."""
    rel = state.pos - state.centre
    n = max(8, math.ceil(angle * SAMPLES_PER_RAD))
    mid = math.atan2(rel[1], rel[0]) - (np.arange(n) + 0.5) * (angle / n)
    return np.stack([np.sin(mid), -np.cos(mid)], axis=1), state.radius * angle / n


def _piece_times(tracks: np.ndarray, ds: float, airspeed: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """Seconds per arc piece, shape ``(len(airspeed), len(tracks))``: the wind triangle
    ``g = w.t + sqrt(a^2 - (w x t)^2)`` with the aircraft crabbing to hold the circle."""
    along = tracks @ wind
    cross = tracks[:, 1] * wind[0] - tracks[:, 0] * wind[1]
    a = np.atleast_1d(np.asarray(airspeed, dtype=float))[:, None]
    g = along[None, :] + np.sqrt(np.maximum(a * a - cross[None, :] ** 2, 0.0))
    return ds / np.maximum(g, 0.5)


def arc_time(state: HoldState, angle: float, airspeed: float | np.ndarray) -> np.ndarray:
    """Seconds to fly ``angle`` radians clockwise round the hold from the vehicle's position."""
    if angle <= 0:
        return np.zeros(np.shape(np.atleast_1d(airspeed)))
    tracks, ds = _arc(state, angle)
    return _piece_times(tracks, ds, np.asarray(airspeed), state.wind).sum(axis=1)


def push_delay(
    states: Sequence[HoldState], rates: Sequence[float], lead_s: float, horizon_s: float,
) -> tuple[float, tuple[int, ...]] | None:
    """The earliest push, in wall seconds from now, that every vehicle can make.

    Vehicle k can be at its exit ``n`` laps on at any time between flying there at the top
    and at the bottom of its window (only :data:`PLANNING_AUTHORITY` of the way from its
    first airspeed to either edge is planned on, and no further than the airspeeds it is
    seen to reach, :attr:`HoldState.reach`). ``rates`` are each vehicle's clock rate
    (vehicle seconds per wall second: a mock at ``--speedup``). Returns ``(delay, laps)``
    with ``delay >= lead_s`` (wall seconds), or ``None`` if no push within ``horizon_s``
    suits every vehicle.
    """
    intervals = []  # per vehicle: (n_laps, 2) wall-second windows
    for st, rate in zip(states, rates, strict=True):
        reach_lo, reach_hi = st.reach
        a = st.final_airspeed
        lo = max(a - PLANNING_AUTHORITY * max(a - reach_lo, 0.0), reach_lo)
        hi = min(a + PLANNING_AUTHORITY * max(reach_hi - a, 0.0), reach_hi)
        speeds = np.array([hi, lo])
        first = arc_time(st, st.angle_to_exit, speeds)  # (2,): fast, slow
        lap = arc_time(st, TWO_PI, speeds)
        laps = np.arange(int(horizon_s * rate / max(lap[0], 1e-3)) + 2)
        intervals.append((first[None, :] + laps[:, None] * lap[None, :]) / rate)
    candidates = np.unique(np.concatenate([[lead_s]] + [w[:, 0] for w in intervals]))
    for t in candidates[(candidates >= lead_s) & (candidates <= horizon_s)]:
        chosen = []
        for w in intervals:
            ok = np.flatnonzero((w[:, 0] <= t + 1e-9) & (t <= w[:, 1] + 1e-9))
            if len(ok) == 0:
                break
            chosen.append(int(ok[0]))
        else:
            return float(t), tuple(chosen)
    return None


def hold_airspeed(state: HoldState, angle_to_go: float, remaining_s: float) -> float:
    """The airspeed that brings the vehicle to its exit in ``remaining_s`` vehicle seconds.

    ``angle_to_go`` is the clockwise angle still to fly, laps included. Flown as two parts:
    the last :data:`FINAL_S` seconds at the mission's first airspeed, the rest at the
    constant airspeed that makes the total come out (solved by bisection on the wind
    triangle's times). Inside the final part only a trim of :data:`FINAL_TRIM_MPS` is
    allowed, so the vehicle leaves at its planned airspeed. Clipped to ``[lo, hi]``.
    The lag of going from the airspeed flown now to the first airspeed
    (:data:`AIRSPEED_LAG_S`) is taken off the arc first.
    """
    a_final = state.final_airspeed
    flown = state.final_flown  # what it flies when commanded a_final (short of it, if out of reach)
    if state.airspeed is not None:
        angle_to_go -= (state.airspeed - flown) * AIRSPEED_LAG_S / state.radius
    if angle_to_go <= 0 or remaining_s <= 0:
        return float(np.clip(a_final, state.lo, state.hi))
    tracks, ds = _arc(state, angle_to_go)
    final_times = _piece_times(tracks, ds, np.array([flown]), state.wind)[0]
    from_end = np.cumsum(final_times[::-1])[::-1]  # seconds from each piece to the exit
    head = from_end > FINAL_S
    lo, hi = state.lo, state.hi
    if head.any() and remaining_s > FINAL_S:
        target = remaining_s - final_times[~head].sum()
        pieces = tracks[head]
    else:
        target = remaining_s
        pieces = tracks
        lo, hi = max(lo, a_final - FINAL_TRIM_MPS), min(hi, a_final + FINAL_TRIM_MPS)
    # time over the pieces falls as the airspeed grows: bisect for the one that takes `target`
    grid = np.linspace(lo, hi, 33)
    for _ in range(3):
        times = _piece_times(pieces, ds, grid, state.wind).sum(axis=1)
        i = int(np.searchsorted(-times, -target))  # first airspeed whose time <= target
        if i == 0:
            return float(grid[0])
        if i == len(grid):
            return float(grid[-1])
        grid = np.linspace(grid[i - 1], grid[i], 33)
    return float(grid[-1])


@dataclass
class HoldProgress:
    """Clockwise angle a vehicle has flown round its hold since the push was chosen (unwrapped)."""

    centre: np.ndarray
    angle_total: float  # to fly from the start of tracking to the exit at the push, laps included
    flown: float = 0.0
    _last: float | None = None

    @classmethod
    def from_state(cls, state: HoldState, laps: int) -> HoldProgress:
        """Tracking from ``state``'s fix, ``laps`` whole laps before the exit at the push."""
        progress = cls(np.asarray(state.centre, dtype=float), state.angle_to_exit + TWO_PI * laps)
        progress.update(state.pos)
        return progress

    def update(self, pos: np.ndarray) -> None:
        rel = np.asarray(pos, dtype=float) - self.centre
        gamma = math.atan2(rel[1], rel[0])
        if self._last is not None:
            step = (self._last - gamma + math.pi) % TWO_PI - math.pi  # clockwise positive
            self.flown += step
        self._last = gamma

    @property
    def to_go(self) -> float:
        return self.angle_total - self.flown
