"""One vehicle's telemetry folded into state, for the flight machine (pure: fed, no I/O).

:class:`VehicleTracker` takes every message from its vehicle with the ground time it came
(``on_message(msg, now)``) and keeps what the flight needs: position (local metres of the
scenario's origin), ground velocity, the latest HEARTBEAT / VFR_HUD / EXTENDED_SYS_STATE,
the current mission item, STATUSTEXTs, the wind estimate, the vehicle's clock
(:class:`~.clock.VehicleClock`), and once the synchronised start has given it a time
origin ``t0`` (vehicle clock), its progress along the planned path and its arrival.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pymap3d.ellipsoid import Ellipsoid

from .clock import VehicleClock
from .coordination import AirspeedReach, ArrivalDetector, PathTrack, RateLimiter
from .hold import HoldProgress, HoldState
from .link.connection import Identity, StatusTextJoiner, statustext_of, vehicle_on_ground
from .link.transfer import Message
from .mission import VehicleMission
from .plan import Plan

#: Vehicle-clock seconds between speed re-commands, and the least change worth sending.
CORRECTION_INTERVAL_S = 1.0
CORRECTION_MIN_CHANGE_MPS = 0.05
#: How close to its hold circle a vehicle on the hold item must be (in turn radii) to count as holding.
HOLD_RADII = 2.5
#: Weight of a new wind estimate in its running mean (per position fix).
WIND_SMOOTHING = 0.1


#: How far from the hold's altitude (m) a vehicle still counts as holding.
HOLD_ALT_TOL_M = 15.0
_WGS84 = Ellipsoid.from_name("wgs84")


def _ecef(lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
    """``pymap3d.geodetic2ecef(lat, lon, 0, wgs84)`` in scalars (its formulas: a fix a second
    per vehicle pays no numpy overhead)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    a, b = _WGS84.semimajor_axis, _WGS84.semiminor_axis
    n = a**2 / math.hypot(a * math.cos(lat), b * math.sin(lat))
    return n * math.cos(lat) * math.cos(lon), n * math.cos(lat) * math.sin(lon), n * (b / a) ** 2 * math.sin(lat)


class VehicleTracker:
    """Telemetry of one vehicle as it arrives (see the module docstring)."""

    def __init__(self, plan: Plan, mission: VehicleMission, identity: Identity) -> None:
        vp = plan.vehicle(mission.vehicle_id)
        assert vp.path is not None
        self.vehicle = vp.vehicle
        self.mission = mission
        self.identity = identity
        self.origin = plan.scenario.origin
        self._origin_ecef = _ecef(self.origin.lat, self.origin.lon)
        lat0, lon0 = math.radians(self.origin.lat), math.radians(self.origin.lon)
        self._origin_trig = (math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0))
        self.altitude_m = plan.scenario.altitude_m
        self.track = PathTrack.from_points(vp.path.sample(10.0))
        target = plan.scenario.target(mission.target_id)
        self.detector = ArrivalDetector(target.position, capture_m=max(300.0, vp.vehicle.turn_radius()))
        self.clock = VehicleClock()
        self.pos: np.ndarray | None = None
        self.relative_alt_m: float | None = None
        self.ground_vel = np.zeros(2)
        self.heartbeat: Message | None = None
        self.hud: Message | None = None
        self.ext_state: Message | None = None
        self.last_heard: float | None = None  # ground time of the latest message
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=20)
        self.t0: float | None = None  # vehicle clock at the synchronised start
        self.push_s: float | None = None  # vehicle clock the push is planned for
        self.seen: set[str] = set()  # the message types heard from the vehicle
        self.alt_amsl_m: float | None = None
        self.flown: list[tuple[float, float, float, float]] = []  # (ground t, e, n, alt AMSL) since the push
        self._texts = StatusTextJoiner()
        self.progress_s = 0.0
        self.cross_track = 0.0
        self.current_seq: int | None = None
        self.commanded: float | None = mission.speed_mps
        self.limiter = RateLimiter(CORRECTION_INTERVAL_S, CORRECTION_MIN_CHANGE_MPS)
        self.hold_limiter = RateLimiter(CORRECTION_INTERVAL_S, CORRECTION_MIN_CHANGE_MPS)
        self.hold_progress: HoldProgress | None = None
        #: the airspeeds it is seen to reach under our commands (hold trims, then the
        #: correction): learnt afresh on the hold circle and from the push
        self.airspeed_reach = AirspeedReach(self.vehicle.v_min, self.vehicle.v_max)
        self.airspeed_reach_changed = False
        self.wind: np.ndarray | None = None  # running mean of :meth:`wind_estimate`
        self.distance_log: list[tuple[float, float]] = []
        self.fixes = 0  # position fixes seen
        self._hold_offset_fix = -1  # the fix _hold_offset was computed for
        self._hold_offset = 0.0

    @property
    def id(self) -> int:
        return self.vehicle.id

    # ------------------------------------------------------------------ feeding

    def on_message(self, msg: Message, now: float) -> None:
        """Fold in one message from the vehicle's system."""
        self.last_heard = now
        kind = msg.get_type()
        self.seen.add(kind)
        if kind == "STATUSTEXT":
            whole = self._texts.add(statustext_of(msg), getattr(msg, "id", 0))
            if whole is not None:  # PX4 sends its longer texts in chunks
                self.statustext.append((now, msg.severity, whole))
            return
        if msg.get_srcComponent() != self.identity.component_id:
            return
        if kind == "GLOBAL_POSITION_INT":
            self._position(msg, now)
        elif kind == "HEARTBEAT":
            self.heartbeat = msg
        elif kind == "VFR_HUD":
            self.hud = msg
            # only while our commands are in force: before the push is chosen the vehicle flies
            # its own takeoff and hold speeds, whatever ``commanded`` says
            t = self.clock.vehicle_s
            if t is not None and (self.hold_progress is not None or self.t0 is not None):
                self.airspeed_reach_changed |= self.airspeed_reach.update(t, self.commanded, float(msg.airspeed))
        elif kind == "EXTENDED_SYS_STATE":
            self.ext_state = msg
        elif kind == "MISSION_CURRENT":
            self._mission_current(msg.seq)

    def _position(self, msg: Message, now: float) -> None:
        # pymap3d.geodetic2enu at height 0 (its formulas in scalars), the origin's ECEF and
        # trigonometry computed once
        x, y, z = _ecef(msg.lat * 1e-7, msg.lon * 1e-7)
        x0, y0, z0 = self._origin_ecef
        u, v, w = x - x0, y - y0, z - z0
        slat, clat, slon, clon = self._origin_trig
        e = -slon * u + clon * v
        n = -slat * (clon * u + slon * v) + clat * w
        pos = np.array([e, n])
        self.clock.update(msg.time_boot_ms, now)
        self.fixes += 1
        self.pos = pos
        self.relative_alt_m = msg.relative_alt / 1000.0
        self.alt_amsl_m = msg.alt / 1000.0
        self.ground_vel = np.array([msg.vy, msg.vx]) / 100.0  # east, north
        w = self.wind_estimate()
        self.wind = w if self.wind is None else self.wind + WIND_SMOOTHING * (w - self.wind)
        if self.hold_progress is not None:
            self.hold_progress.update(pos)
        if self.t0 is not None:
            t = msg.time_boot_ms / 1000.0 - self.t0
            self.progress_s, self.cross_track = self.track.project(pos, self.progress_s)
            self.detector.update(t, pos)
            target = self.detector.target
            self.distance_log.append((t, math.hypot(e - target[0], n - target[1])))
            # where it flew, on the ground's clock (one clock for every vehicle): east, north,
            # altitude above mean sea level, for the separation actually flown
            self.flown.append((now, e, n, msg.alt / 1000.0))

    def _mission_current(self, seq: int) -> None:
        previous, self.current_seq = self.current_seq, seq
        if self.t0 is None or previous is None:
            return
        if any(previous < q < seq for q in self.mission.speed_seqs):
            # the mission's per-leg speed item just replaced the corrected airspeed
            self.limiter.reset()
        if seq > self.mission.target_seq:
            # past its target waypoint (switched a little early, by the acceptance radius):
            # the closest approach is the arrival once it moves away, even if wind or a
            # wide turn kept it outside the detector's capture radius
            self.detector.passed = True

    # ------------------------------------------------------------------ reading

    @property
    def on_ground(self) -> bool:
        return vehicle_on_ground(self.ext_state, self.heartbeat)

    def now_s(self, now: float) -> float | None:
        """Vehicle-clock seconds since the synchronised start, at ground time ``now``."""
        if self.t0 is None:
            return None
        t = self.clock.vehicle_at(now)
        return None if t is None else t - self.t0

    def fix(self) -> tuple[float, float, float] | None:
        """The latest position fix: (seconds since the start, distance to go, progress)."""
        if self.t0 is None or self.clock.vehicle_s is None:
            return None
        return self.clock.vehicle_s - self.t0, self.to_go, self.progress_s

    @property
    def to_go(self) -> float:
        return max(self.track.length_m - self.progress_s, 0.0)

    def hold_offset_m(self) -> float | None:
        """Horizontal distance from the hold circle (m)."""
        if self.pos is None:
            return None
        if self._hold_offset_fix != self.fixes:  # once per fix: the phases ask several times
            self._hold_offset_fix = self.fixes
            centre = np.array(self.mission.hold_centre_en)
            self._hold_offset = abs(float(np.linalg.norm(self.pos - centre)) - self.mission.hold_radius_m)
        return self._hold_offset

    def to_hold_m(self) -> tuple[float, float] | None:
        """What is left to reach the hold: (horizontal m to the circle, climb m)."""
        off = self.hold_offset_m()
        if off is None:
            return None
        climb = abs(self.altitude_m - (self.relative_alt_m or 0.0))
        return off, climb

    def holding(self) -> bool:
        """On its hold item, near the hold circle, and at the hold's altitude (the climb after a
        low takeoff is finished round the hold)."""
        off = self.hold_offset_m()
        if off is None or self.current_seq != self.mission.hold_seq:
            return False
        alt = self.mission.items[self.mission.hold_seq].z
        if self.relative_alt_m is not None and abs(self.relative_alt_m - alt) > max(HOLD_ALT_TOL_M, 0.05 * alt):
            return False
        return off <= HOLD_RADII * self.vehicle.turn_radius() + 50

    def hold_state(self) -> HoldState | None:
        """This vehicle on its hold loiter at its latest fix (for :mod:`.hold`), with its whole
        airspeed window: the push is planned on part of it (``hold.PLANNING_AUTHORITY``)."""
        if self.pos is None:
            return None
        return HoldState(centre=np.array(self.mission.hold_centre_en), radius=self.mission.hold_radius_m,
                         exit=self.track.points[0],
                         pos=self.pos.copy(), wind=np.zeros(2) if self.wind is None else self.wind.copy(),
                         final_airspeed=self.mission.airspeeds_mps[0],
                         lo=self.vehicle.v_min, hi=self.vehicle.v_max,
                         airspeed=float(self.hud.airspeed) if self.hud is not None else None,
                         velocity=self.ground_vel.copy(), seen=self.airspeed_reach.window)

    def wind_estimate(self) -> np.ndarray:
        """Wind = ground velocity - air velocity (VFR_HUD airspeed along the heading)."""
        if self.hud is None:
            return np.zeros(2)
        h, a = math.radians(self.hud.heading), self.hud.airspeed
        w = np.array([self.ground_vel[0] - a * math.sin(h), self.ground_vel[1] - a * math.cos(h)])
        return w if math.hypot(w[0], w[1]) < 40 else np.zeros(2)
