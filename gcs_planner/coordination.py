"""In-flight timing: progress along the planned path, coalition arrival, speed correction.

Pure, no I/O: the flight loop feeds positions and times in and sends the speeds out.

The correction follows McLain & Beard's coordination variables: each member's state is
its distance to go along its planned path, d_k; with the remaining time to the coalition's
arrival T_c, the ground speed that arrives on time is ``d_k / (T_c - t)``. The coalition's
arrival (the coordination variable) stays at the planned TOT while every member can still
make it inside its speed window, and otherwise moves to the time the members' remaining
windows (``t + d_k / v_max``, ``t + d_k / v_min``) still share — or, when they share none,
the middle of the gap, which halves the worst spread. The commanded value is an airspeed:
the ground speed needed along the path's track is turned into an airspeed with the wind
estimate (the wind triangle), then clipped to the vehicle's airspeed window.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PathTrack:
    """A planned path as a polyline with cumulative distance, for along-track progress."""

    points: np.ndarray  # (N, 2) local metres east/north
    s: np.ndarray  # (N,) cumulative length, s[0] = 0
    #: per segment: start east, north, direction east, north (unnormalised), squared length
    _segments: tuple[np.ndarray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
        cols = (a[:, 0], a[:, 1], ab[:, 0], ab[:, 1])
        object.__setattr__(self, "_segments", (*(np.ascontiguousarray(c) for c in cols), denom))

    @classmethod
    def from_points(cls, points: np.ndarray) -> PathTrack:
        points = np.asarray(points, dtype=float)
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
        return cls(points, np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    def project(self, pos: np.ndarray, near_s: float | None = None,
                window_m: float = 3000.0) -> tuple[float, float]:
        """Along-track distance flown and cross-track error of ``pos`` (vectorised over segments).

        With ``near_s``, only segments within ``window_m`` of it are searched, so that a path
        that passes near itself (an orbit, a crossing) does not make the progress jump.
        """
        ax, ay, abx, aby, denom = self._segments
        lo, hi = 0, len(ax)
        if near_s is not None:
            lo = max(0, int(np.searchsorted(self.s, near_s - window_m)) - 1)
            hi = min(len(ax), int(np.searchsorted(self.s, near_s + window_m)) + 1)
        ax, ay, abx, aby, denom = ax[lo:hi], ay[lo:hi], abx[lo:hi], aby[lo:hi], denom[lo:hi]
        px, py = float(pos[0]), float(pos[1])
        t = np.minimum(np.maximum(((px - ax) * abx + (py - ay) * aby) / denom, 0.0), 1.0)
        dx, dy = px - (ax + t * abx), py - (ay + t * aby)  # from the foot of the perpendicular
        d = np.sqrt(dx * dx + dy * dy)
        i = int(np.argmin(d))
        s = self.s[lo + i] + t[i] * np.sqrt(denom[i])
        return float(s), float(d[i])

    def tangent(self, s: float) -> np.ndarray:
        """Unit direction of travel at along-track distance ``s``."""
        i = min(max(int(np.searchsorted(self.s, s, side="right")) - 1, 0), len(self.points) - 2)
        d = self.points[i + 1] - self.points[i]
        return d / max(math.hypot(d[0], d[1]), 1e-12)


def coalition_arrival(
    t: float | np.ndarray, planned_tot: float, to_go: np.ndarray, v_min: np.ndarray,
    v_max: np.ndarray,
) -> float:
    """The coalition's arrival time (the coordination variable) at time ``t``.

    The planned TOT while all members can still meet it, else the earliest time their
    remaining windows share, else the middle of the gap between them. ``t`` may be one time
    per member (each member's latest fix).
    """
    to_go = np.maximum(np.asarray(to_go, dtype=float), 0.0)
    earliest = float((t + to_go / v_max).max())
    latest = float((t + to_go / v_min).min())
    if earliest <= latest:
        return min(max(planned_tot, earliest), latest)
    return 0.5 * (earliest + latest)


def wind_triangle_airspeed(ground_speed: float, track: np.ndarray, wind: np.ndarray) -> float:
    """Airspeed that gives ``ground_speed`` along the unit ``track`` in ``wind`` (m/s, ENU).

    The wind triangle with the aircraft crabbing to hold its track: air velocity =
    ground velocity - wind, so ``|g t - w|`` (in scalars: it runs for every member each second).
    """
    return math.hypot(ground_speed * float(track[0]) - float(wind[0]), ground_speed * float(track[1]) - float(wind[1]))


def ground_speed_for(airspeed: float, track: np.ndarray, wind: np.ndarray) -> float:
    """Ground speed along the unit ``track`` when flying ``airspeed`` in ``wind``, crabbing to
    hold the track: ``w·t + sqrt(a² - (w×t)²)`` (the inverse of :func:`wind_triangle_airspeed`)."""
    t0, t1, w0, w1 = float(track[0]), float(track[1]), float(wind[0]), float(wind[1])
    along = w0 * t0 + w1 * t1
    cross = w0 * t1 - w1 * t0
    return along + math.sqrt(max(airspeed**2 - cross**2, 0.0))


def speed_command(
    t: float, arrival: float, to_go: float, track: np.ndarray, wind: np.ndarray,
    v_min: float, v_max: float,
) -> float:
    """The airspeed to command now so that the vehicle reaches its target at ``arrival``."""
    remaining = max(arrival - t, 1e-3)
    ground = max(to_go, 0.0) / remaining
    return float(min(max(wind_triangle_airspeed(ground, track, wind), v_min), v_max))


@dataclass
class RateLimiter:
    """Re-command only on a real change, and not more often than ``min_interval_s``."""

    min_interval_s: float = 2.0
    min_change_mps: float = 0.2
    last_t: float = -np.inf
    last_value: float = np.nan

    def due(self, t: float) -> bool:
        """Whether a value at time ``t`` may be sent at all (checked before computing it)."""
        return t - self.last_t >= self.min_interval_s

    def should_send(self, t: float, value: float) -> bool:
        if not self.due(t):
            return False
        if np.isfinite(self.last_value) and abs(value - self.last_value) < self.min_change_mps:
            return False
        self.last_t, self.last_value = t, value
        return True

    def reset(self) -> None:
        """Send the next value whatever it is: the vehicle's own target has changed (a
        mission speed item overrides the last commanded airspeed)."""
        self.last_t, self.last_value = -np.inf, np.nan


#: A vehicle short of (or above) its commanded airspeed by more than this (m/s) ...
REACH_GAP_MPS = 0.5
#: ... for this long (vehicle seconds: several airspeed time constants) cannot fly it: it
#: reaches what it flew over the last REACH_WINDOW_S of that stretch.
REACH_SETTLE_S = 15.0
REACH_WINDOW_S = 5.0
#: Inside the gap, the mean of (flown - commanded) is its airspeed bias: learnt once a command
#: has stood BIAS_SETTLE_S (the response has settled), averaged over about BIAS_TAU_S.
BIAS_SETTLE_S = 6.0
BIAS_TAU_S = 20.0
BIAS_CHANGE_MPS = 0.3  # a command moved by this much is a new command
#: En route the correction re-commands every second or so, by a few tenths on a noisy
#: autopilot (PX4's SIH), so a command rarely stands BIAS_SETTLE_S: there the bias is flown
#: minus the command as the vehicle's airspeed follows it (a first-order lag of this time
#: constant, seconds: a few for the SIH airplane and the mock), learnt from every reading.
EN_ROUTE_RESPONSE_TAU_S = 3.0
#: ... from every reading within this of what the lagged command and the bias predict: wider
#: than REACH_GAP_MPS, so that a bias near or past that gap is learnt (it would otherwise read
#: as a ceiling at what was flown, and the coalition's timing would stop there).
EN_ROUTE_BIAS_GAP_MPS = 1.0


@dataclass
class AirspeedReach:
    """The airspeeds a vehicle is *seen* to fly under our commands, inside ``[v_min, v_max]``.

    An autopilot may not fly every airspeed it accepts, nor exactly the one commanded. PX4's
    SIH airplane on its hold circle, commanded 13 m/s, flies about 11.3 (a ceiling), and
    commanded 10.55 it flies about 10.7 (a bias). Two things are learnt from ``(t,
    commanded, airspeed)`` (vehicle seconds):

    - a ceiling ``hi`` (floor ``lo``): a vehicle more than :data:`REACH_GAP_MPS` short of
      (above) its command for :data:`REACH_SETTLE_S` reaches only the most (least) it flew over
      the last :data:`REACH_WINDOW_S`; flying past that later moves it back;
    - a ``bias``: the mean of flown minus commanded airspeed, inside the gap, once a command
      has stood :data:`BIAS_SETTLE_S`; or, with ``response_tau_s`` (en route, where the
      command moves every second), of flown minus the command passed through a first-order
      lag of that time constant (what a vehicle without bias would fly by now), from
      :data:`BIAS_SETTLE_S` after the first command on, within :data:`EN_ROUTE_BIAS_GAP_MPS`;
      en route the ceiling and floor are then what it stays short of beyond its bias.

    :attr:`window` is what the timing (the push, the coalition's arrival) may plan on, and
    :meth:`command_for` the command that flies a wanted airspeed. Pure.
    """

    v_min: float
    v_max: float
    lo: float = np.nan
    hi: float = np.nan
    bias: float = 0.0
    response_tau_s: float | None = None
    _side: int = 0  # the current stretch: +1 short of the command, -1 above it, 0 on it
    _since: float = 0.0
    _recent: deque = field(default_factory=deque)  # (t, airspeed) of the stretch's last seconds
    _cmd: float = np.nan  # the standing command and since when
    _cmd_since: float = 0.0
    _last_t: float | None = None
    _lagged: float = np.nan  # the command through the response lag (with response_tau_s)
    _first_cmd_t: float | None = None

    def __post_init__(self) -> None:
        self.lo = self.v_min if np.isnan(self.lo) else self.lo
        self.hi = self.v_max if np.isnan(self.hi) else self.hi

    @property
    def window(self) -> tuple[float, float]:
        """The airspeeds it flies when commanded anything in ``[v_min, v_max]``."""
        lo = max(self.lo, min(self.v_min + self.bias, self.hi))
        hi = min(self.hi, max(self.v_max + self.bias, lo))
        return lo, max(lo, hi)

    def command_for(self, airspeed: float) -> float:
        """The command (inside ``[v_min, v_max]``) that flies ``airspeed``, bias taken off."""
        return float(np.clip(airspeed - self.bias, self.v_min, self.v_max))

    def update(self, t: float, commanded: float | None, airspeed: float) -> bool:
        """Fold in one airspeed reading; True when the window changed."""
        before = self.window
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        if commanded is None:
            return False
        if airspeed > self.hi:  # flown faster than it was thought to reach
            self.hi = min(airspeed, self.v_max)
        if airspeed < self.lo:
            self.lo = max(airspeed, self.v_min)
        # what it would fly now if it flew its commands: the command itself, or en route (where
        # the bias is learnt against a moving command) the lagged command and the bias
        expected = commanded if self.response_tau_s is None else self._follow(t, dt, commanded, airspeed)
        side = 1 if airspeed < expected - REACH_GAP_MPS else (-1 if airspeed > expected + REACH_GAP_MPS else 0)
        if side != self._side:
            self._side, self._since = side, t
            self._recent.clear()
        self._recent.append((t, airspeed))
        while self._recent[0][0] < t - REACH_WINDOW_S:
            self._recent.popleft()
        if side and t - self._since >= REACH_SETTLE_S:
            flown = [a for _, a in self._recent]
            if side == 1:
                self.hi = float(np.clip(max(flown), self.lo, self.hi))
            else:
                self.lo = float(np.clip(min(flown), self.lo, self.hi))
        if self.response_tau_s is not None:
            assert self._first_cmd_t is not None
            if abs(airspeed - expected) < EN_ROUTE_BIAS_GAP_MPS and t - self._first_cmd_t >= BIAS_SETTLE_S:
                self.bias += min(dt / BIAS_TAU_S, 1.0) * ((airspeed - self._lagged) - self.bias)
        elif not abs(commanded - self._cmd) < BIAS_CHANGE_MPS:
            self._cmd, self._cmd_since = commanded, t
        elif side == 0 and t - self._cmd_since >= BIAS_SETTLE_S:
            self.bias += min(dt / BIAS_TAU_S, 1.0) * ((airspeed - commanded) - self.bias)
        return self.window != before

    def _follow(self, t: float, dt: float, commanded: float, airspeed: float) -> float:
        """The command through the response lag (``response_tau_s``), plus the bias: what the
        vehicle flies now if it flies its commands, biased."""
        assert self.response_tau_s is not None
        if self._first_cmd_t is None:  # it flies whatever it flew before: the lag starts there
            self._first_cmd_t, self._lagged = t, airspeed - self.bias
        self._lagged += (1.0 - math.exp(-dt / self.response_tau_s)) * (commanded - self._lagged)
        return self._lagged + self.bias


@dataclass
class ArrivalDetector:
    """A vehicle's arrival time: its closest approach to the target.

    Between two position fixes the vehicle is taken to move in a straight line at constant
    velocity, so the closest approach is found to better than the telemetry interval.
    Arrival is declared once the vehicle has come within ``capture_m`` (or has been told it
    passed its target waypoint: ``passed``, as wind or a wide turn can keep it outside) and
    is moving away.
    """

    target: np.ndarray
    capture_m: float = 300.0
    best_d: float = np.inf
    best_t: float = np.nan
    arrived: bool = False
    passed: bool = False
    _prev: tuple[float, np.ndarray] | None = None

    def update(self, t: float, pos: np.ndarray) -> bool:
        """Feed a fix; True once the arrival time is known."""
        pos = np.asarray(pos, dtype=float)
        if self.arrived:
            return True
        if self._prev is not None:
            t0, p0 = self._prev
            dt = t - t0
            if dt > 0:
                v = (pos - p0) / dt
                vv = float(v @ v)
                tau = 0.0 if vv == 0 else min(max(float(-((p0 - self.target) @ v) / vv), 0.0), dt)
                d = float(np.linalg.norm(p0 + v * tau - self.target))
                if d < self.best_d:
                    self.best_d, self.best_t = d, t0 + tau
        d_now = float(np.linalg.norm(pos - self.target))
        if d_now < self.best_d:
            self.best_d, self.best_t = d_now, t
        self._prev = (t, pos)
        if (self.best_d <= self.capture_m or self.passed) and d_now > self.best_d + 1.0:
            self.arrived = True
        return self.arrived


# ------------------------------------------------------------------ snapshots


@dataclass(frozen=True)
class VehicleStatus:
    """One vehicle as the flight loop sees it at one instant (what the dashboard shows)."""

    id: int
    target_id: int | None
    mode: str = "?"
    armed: bool = False
    commanded_mps: float | None = None
    airspeed_mps: float | None = None
    groundspeed_mps: float | None = None
    flown_m: float = 0.0
    to_go_m: float | None = None
    eta_s: float | None = None
    eta_error_s: float | None = None
    cross_track_m: float | None = None
    link_age_s: float | None = None
    stale: bool = False
    arrival_s: float | None = None
    status_text: str = ""
    #: what the flight has learnt it flies (AirspeedReach): the airspeed window and the bias
    #: between flown and commanded airspeed
    reach_mps: tuple[float, float] | None = None
    bias_mps: float | None = None


@dataclass(frozen=True)
class CoalitionStatus:
    """A coalition's planned TOT, its current arrival estimate and the predicted spread."""

    target_id: int
    vehicle_ids: tuple[int, ...]
    tot_s: float
    arrival_s: float | None = None
    predicted_spread_s: float | None = None
    measured_spread_s: float | None = None


@dataclass(frozen=True)
class FlightSnapshot:
    """Everything the dashboard renders: a pure value the flight loop produces."""

    t_s: float
    phase: str
    vehicles: tuple[VehicleStatus, ...]
    coalitions: tuple[CoalitionStatus, ...]
    correcting: bool = True
    message: str = ""
    elapsed_s: float = 0.0  # ground seconds since the flight began (t_s counts only from the push)
    #: the closest pair now (``separation.Closest``: horizontal, vertical, margin to the minimum)
    closest: Any = None
