"""Fly a plan: streams, arming, the synchronised start, monitoring, speed correction, arrivals.

The I/O shell around :mod:`.coordination`. It drives one :class:`~gcs_planner.link.Link`
per vehicle (already holding a verified mission) through these phases:

1. ``streams``: ask for position, VFR_HUD, attitude and mission progress at
   :data:`STREAM_HZ` (real ArduPlane sends about 1 Hz unasked);
2. ``arming``: AUTO and arm a vehicle on the ground (its mission takes off), retrying while
   it reports prearm failures, whose STATUSTEXT is shown; AUTO for one already flying;
3. ``holding``: wait until every vehicle loiters at its start (the mission's hold item);
4. ``aligning``: pick one push instant every vehicle can make and trim each one's hold
   airspeed so that it passes its start point then, at its planned airspeed (:mod:`.hold`);
5. ``start``: at the push, MISSION_SET_CURRENT to each vehicle's DO_CHANGE_SPEED item, all
   sent in one burst; arrival times count from that instant, in each vehicle's own clock
   (``time_boot_ms``, so a mock at ``--speedup`` reports simulated seconds);
6. ``enroute``: progress along the planned path, ETAs, and (unless ``correct=False``)
   re-commanded airspeeds so that each coalition arrives together (coordination module);
7. ``done``: every vehicle has passed its closest approach to its target.

Ctrl-C (KeyboardInterrupt) puts every vehicle in LOITER and re-raises as
:class:`FlightInterrupted`. Every wait is bounded.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from .coordination import (
    ArrivalDetector,
    CoalitionStatus,
    FlightSnapshot,
    PathTrack,
    RateLimiter,
    VehicleStatus,
    coalition_arrival,
    ground_speed_for,
    speed_command,
)
from .hold import FINAL_S, HoldProgress, HoldState, hold_airspeed, push_delay
from .link import Link, LinkError
from .link.commands import (
    FLIGHT_STREAMS,
    arm,
    change_speed,
    command_long,
    message_interval,
    mode_name,
    set_current_message,
    set_mode,
)
from .mission import Autopilot, VehicleMission
from .plan import Plan

#: Telemetry rate asked for (per second of the vehicle's clock).
STREAM_HZ = 5.0
#: Wall seconds without any message after which a vehicle's row is marked stale.
STALE_AFTER_S = 2.0
#: How long to wait for a message whose stream request was refused (wall seconds).
UNASKED_STREAM_WAIT_S = 3.0
#: How often the loop re-evaluates and redraws (wall seconds).
LOOP_PERIOD_S = 0.05
#: Vehicle-clock seconds between speed re-commands, and the least change worth sending.
CORRECTION_INTERVAL_S = 1.0
CORRECTION_MIN_CHANGE_MPS = 0.05
#: How close to its hold circle a vehicle on the hold item must be (in turn radii) to count as holding.
HOLD_RADII = 2.5
#: Bounds of the push instant after the hold is reached (vehicle seconds): room for the
#: final part at the planned airspeed, and a limit on how long the fleet may circle.
PUSH_LEAD_S = FINAL_S + 10.0
PUSH_HORIZON_S = 900.0
#: Weight of a new wind estimate in its running mean (per position fix).
WIND_SMOOTHING = 0.1


class FlightError(LinkError):
    """A vehicle that could not be armed, started or followed."""


class FlightInterrupted(RuntimeError):
    """The operator stopped the flight; the vehicles were told to loiter."""


@dataclass(frozen=True)
class ArrivalReport:
    """Measured arrival times (s since the synchronised start) and per-coalition spreads."""

    arrival_s: dict[int, float | None]
    coalitions: tuple[tuple[int, tuple[int, ...], float, float | None], ...]  # target, ids, tot, spread
    correcting: bool
    distance_log: dict[int, list[tuple[float, float]]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "correction": self.correcting,
            "vehicles": [{"id": vid, "arrival_s": None if a is None else round(a, 3)}
                         for vid, a in sorted(self.arrival_s.items())],
            "targets": [{"id": tid, "vehicles": list(ids), "tot_s": round(tot, 3),
                         "spread_s": None if spread is None else round(spread, 3)}
                        for tid, ids, tot, spread in self.coalitions],
        }


class _Tracker:
    """Telemetry of one vehicle as it arrives (updated in the link's reader thread)."""

    def __init__(self, plan: Plan, mission: VehicleMission, link: Link) -> None:
        vp = plan.vehicle(mission.vehicle_id)
        assert vp.path is not None
        self.vehicle = vp.vehicle
        self.mission = mission
        self.link = link
        self.origin = plan.scenario.origin
        self.track = PathTrack.from_points(vp.path.sample(10.0))
        target = plan.scenario.target(mission.target_id)
        self.detector = ArrivalDetector(target.position, capture_m=max(300.0, vp.vehicle.turn_radius()))
        self.lock = threading.RLock()
        self.pos: np.ndarray | None = None
        self.ground_vel = np.zeros(2)
        self.vehicle_time_s: float | None = None
        self.wall_at_time: float = 0.0
        self.rate: float = 1.0  # vehicle seconds per wall second
        self._rate_ref: tuple[float, float] | None = None
        self.t0: float | None = None  # vehicle clock at the synchronised start
        self.progress_s = 0.0
        self.cross_track = 0.0
        self.current_seq: int | None = None
        self.commanded: float | None = mission.speed_mps
        self.limiter = RateLimiter(CORRECTION_INTERVAL_S, CORRECTION_MIN_CHANGE_MPS)
        self.hold_limiter = RateLimiter(CORRECTION_INTERVAL_S, CORRECTION_MIN_CHANGE_MPS)
        self.hold_progress: HoldProgress | None = None
        self.wind: np.ndarray | None = None  # running mean of :meth:`wind_estimate`
        self.distance_log: list[tuple[float, float]] = []
        link.add_listener(self.on_message)

    # -- reader thread
    def on_message(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            e, n, _ = pymap3d.geodetic2enu(msg.lat * 1e-7, msg.lon * 1e-7, 0.0,
                                           self.origin.lat, self.origin.lon, 0.0)
            pos = np.array([float(e), float(n)])
            tb = msg.time_boot_ms / 1000.0
            with self.lock:
                if self._rate_ref is None or now - self._rate_ref[0] > 20.0:
                    self._rate_ref = (now, tb)
                elif now - self._rate_ref[0] > 0.5 and tb > self._rate_ref[1]:
                    self.rate = (tb - self._rate_ref[1]) / (now - self._rate_ref[0])
                self.pos = pos
                self.ground_vel = np.array([msg.vy, msg.vx]) / 100.0  # east, north
                self.vehicle_time_s, self.wall_at_time = tb, now
                w = self.wind_estimate()
                self.wind = w if self.wind is None else self.wind + WIND_SMOOTHING * (w - self.wind)
                if self.hold_progress is not None:
                    self.hold_progress.update(pos)
                if self.t0 is not None:
                    t = tb - self.t0
                    self.progress_s, self.cross_track = self.track.project(pos, self.progress_s)
                    self.detector.update(t, pos)
                    self.distance_log.append((t, float(np.linalg.norm(pos - self.detector.target))))
        elif kind == "MISSION_CURRENT":
            previous, self.current_seq = self.current_seq, msg.seq
            with self.lock:
                if (self.t0 is not None and previous is not None
                        and any(previous < q < msg.seq for q in self.mission.speed_seqs)):
                    # the mission's per-leg speed item just replaced the corrected airspeed
                    self.limiter.reset()
                if self.t0 is not None and msg.seq > self.mission.target_seq:
                    # past its target waypoint (switched a little early, by the acceptance
                    # radius): the closest approach is the arrival once it moves away, even if
                    # wind or a wide turn kept it outside the detector's capture radius
                    self.detector.passed = True

    # -- flight loop
    def vehicle_clock_at(self, wall: float) -> float | None:
        with self.lock:
            if self.vehicle_time_s is None:
                return None
            return self.vehicle_time_s + (wall - self.wall_at_time) * self.rate

    def now_s(self) -> float | None:
        """Vehicle-clock seconds since the synchronised start."""
        if self.t0 is None:
            return None
        t = self.vehicle_clock_at(time.monotonic())
        return None if t is None else t - self.t0

    def fix(self) -> tuple[float, float, float] | None:
        """The latest position fix: (seconds since the start, distance to go, progress)."""
        with self.lock:
            if self.t0 is None or self.vehicle_time_s is None:
                return None
            return self.vehicle_time_s - self.t0, self.to_go, self.progress_s

    @property
    def to_go(self) -> float:
        return max(self.track.length_m - self.progress_s, 0.0)

    def holding(self) -> bool:
        if self.pos is None or self.current_seq != self.mission.hold_seq:
            return False
        off = abs(float(np.linalg.norm(self.pos - np.array(self.mission.hold_centre_en))) - self.mission.hold_radius_m)
        return off <= HOLD_RADII * self.vehicle.turn_radius() + 50

    def hold_state(self) -> HoldState | None:
        """This vehicle on its hold loiter at its latest fix (for :mod:`.hold`), with its whole
        airspeed window: the push is planned on part of it (``hold.PLANNING_AUTHORITY``)."""
        with self.lock:
            if self.pos is None:
                return None
            hud = self.link.latest("VFR_HUD")
            return HoldState(centre=np.array(self.mission.hold_centre_en), radius=self.mission.hold_radius_m,
                             exit=self.track.points[0],
                             pos=self.pos.copy(), wind=np.zeros(2) if self.wind is None else self.wind.copy(),
                             final_airspeed=self.mission.airspeeds_mps[0],
                             lo=self.vehicle.v_min, hi=self.vehicle.v_max,
                             airspeed=float(hud[0].airspeed) if hud else None,
                             velocity=self.ground_vel.copy())

    def wind_estimate(self) -> np.ndarray:
        """Wind = ground velocity - air velocity (VFR_HUD airspeed along the heading)."""
        hud = self.link.latest("VFR_HUD")
        if hud is None:
            return np.zeros(2)
        h = np.radians(hud[0].heading)
        air = hud[0].airspeed * np.array([np.sin(h), np.cos(h)])
        w = self.ground_vel - air
        return w if np.linalg.norm(w) < 40 else np.zeros(2)


def _autopilot(link: Link) -> Autopilot:
    return link.identity.autopilot if link.identity else Autopilot.ARDUPILOT


class Flight:
    """One flight of a plan over its links; :meth:`run` blocks until arrival (bounded)."""

    def __init__(
        self,
        plan: Plan,
        links: Mapping[int, Link],
        missions: Mapping[int, VehicleMission],
        *,
        correct: bool = True,
        on_snapshot: Callable[[FlightSnapshot], None] | None = None,
        hold_timeout_s: float = 120.0,
        flight_timeout_s: float | None = None,
        attach: bool = False,
        start_delay_s: float = 0.0,
        align: bool = True,
    ) -> None:
        self.plan = plan
        self.links = dict(links)
        self.missions = dict(missions)
        self.correct = correct
        self.on_snapshot = on_snapshot or (lambda snap: None)
        self.hold_timeout_s = hold_timeout_s
        self.flight_timeout_s = flight_timeout_s
        self.attach = attach
        self.start_delay_s = start_delay_s
        self.align = align
        self.phase = "streams"
        self.message = ""
        self.trackers = {vid: _Tracker(plan, missions[vid], links[vid]) for vid in missions}

    # ------------------------------------------------------------------ phases

    def run(self) -> ArrivalReport:
        try:
            self._each(self._streams)
            if not self.attach:
                self.phase = "arming"
                self._each(self._arm_and_auto)
                self.phase = "holding"
                self._wait(lambda: all(t.holding() for t in self.trackers.values()),
                           self.hold_timeout_s, "did not reach its start loiter")
                if self.start_delay_s > 0:  # hold on for a while (vehicle clock), e.g. to vary the phase
                    first = next(iter(self.trackers.values()))
                    until = (first.vehicle_clock_at(time.monotonic()) or 0.0) + self.start_delay_s
                    self._wait(lambda: (first.vehicle_clock_at(time.monotonic()) or 0.0) >= until,
                               self.hold_timeout_s, "stopped sending telemetry while holding")
                self._start(self._align() if self.align else None)
            else:
                self._attach()
            self.phase = "enroute"
            self._follow()
            self.phase = "done"
            self._emit()
            return self.report()
        except KeyboardInterrupt:
            self._loiter_all()
            raise FlightInterrupted("interrupted: every vehicle was told to LOITER") from None

    def _each(self, fn: Callable[[int, Link], None]) -> None:
        """Run ``fn`` for every vehicle concurrently; the first failure is raised."""
        with ThreadPoolExecutor(max_workers=len(self.trackers)) as pool:
            futures = [pool.submit(fn, vid, self.links[vid]) for vid in self.trackers]
            deadline = time.monotonic() + 300.0
            while not all(f.done() for f in futures):
                self._emit()
                if time.monotonic() > deadline:
                    raise FlightError(None, f"{self.phase} did not finish within 300 s")
                time.sleep(LOOP_PERIOD_S)
            for f in futures:
                f.result()

    def _command(self, vid: int, link: Link, spec, what: str) -> None:
        ident = link.identity
        assert ident is not None
        out = link.run(spec.operation(ident.system_id, ident.component_id), timeout_s=10.0)
        if not out.ok:
            raise FlightError(vid, f"{what}: {out.message}")

    def _streams(self, vid: int, link: Link) -> None:
        """Ask for each flight stream; a refusal is fine for a message the vehicle sends unasked
        (PX4 answers FAILED for MISSION_CURRENT, which its mission manager sends on every change
        and about once a second, outside its configurable streams): it is awaited, bounded."""
        for name, msg_id in FLIGHT_STREAMS.items():
            try:
                self._command(vid, link, message_interval(msg_id, STREAM_HZ), f"telemetry rate of {name}")
            except FlightError:
                deadline = time.monotonic() + UNASKED_STREAM_WAIT_S
                while link.latest(name) is None:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(LOOP_PERIOD_S)

    def _arm_and_auto(self, vid: int, link: Link, timeout_s: float = 60.0) -> None:
        ap = _autopilot(link)
        deadline = time.monotonic() + timeout_s
        while True:  # prearm failures and booting refusals clear after a while: retry, bounded
            try:
                self._command(vid, link, set_mode(ap, "AUTO"), "mode AUTO")
                if link.on_ground:
                    self._command(vid, link, arm(), "arming")
                return
            except FlightError as err:
                if time.monotonic() > deadline:
                    texts = [t for _, _, t in link.statustext][-1:]
                    raise FlightError(vid, f"{err.reason}; {texts[0] if texts else ''}".rstrip("; ")) from None
                time.sleep(0.5)

    def _align(self) -> float | None:
        """Choose the push (a wall-clock instant) and trim hold airspeeds until it comes.

        Returns the push instant, or ``None`` (start now, unaligned) when no push within
        :data:`PUSH_HORIZON_S` suits every vehicle.
        """
        self.phase = "aligning"
        trackers = list(self.trackers.values())
        self._wait(lambda: all((st := tr.hold_state()) is not None and st.on_circle
                               for tr in trackers), self.hold_timeout_s, "did not settle on its hold circle")
        states = [tr.hold_state() for tr in trackers]
        rates = [max(tr.rate, 1e-3) for tr in trackers]
        choice = push_delay(states, rates, PUSH_LEAD_S / min(rates), PUSH_HORIZON_S / max(rates))
        if choice is None:
            self.message = "no common push within the hold horizon: starting unaligned"
            return None
        delay, laps = choice
        push = time.monotonic() + delay
        for tr, st, n in zip(trackers, states, laps, strict=True):
            with tr.lock:  # counted from the fix the push was chosen on, and every fix since
                tr.hold_progress = HoldProgress.from_state(st, n)
                tr.hold_progress.update(tr.pos)
        while (left := push - time.monotonic()) > 0:
            self.message = f"aligning the start loiters: push in {left * rates[0]:.0f} s"
            for tr in trackers:
                self._trim_hold(tr, push)
            self._emit()
            time.sleep(min(LOOP_PERIOD_S, max(left - 0.002, 0.0)))
        self.message = ""
        return push

    def _trim_hold(self, tr: _Tracker, push: float) -> None:
        """Re-command one vehicle's hold airspeed from its latest fix (rate-limited)."""
        with tr.lock:
            progress, t_fix = tr.hold_progress, tr.vehicle_time_s
            state = tr.hold_state()
        t_push = tr.vehicle_clock_at(push)
        if progress is None or state is None or t_fix is None or t_push is None:
            return
        cmd = hold_airspeed(state, progress.to_go, t_push - t_fix)
        if tr.hold_limiter.should_send(t_fix, cmd):
            ident = tr.link.identity
            assert ident is not None
            tr.link.send(command_long(change_speed(cmd), ident.system_id, ident.component_id))
            tr.commanded = cmd

    def _start(self, push: float | None = None) -> None:
        """The synchronised start: MISSION_SET_CURRENT(speed item) to all, in one burst,
        at the wall-clock instant ``push`` (or now)."""
        self.phase = "start"
        if push is not None:
            while (left := push - time.monotonic()) > 0:
                time.sleep(left)
        wall0 = time.monotonic()
        for vid, tr in self.trackers.items():
            ident = self.links[vid].identity
            assert ident is not None
            self.links[vid].send(set_current_message(tr.mission.speed_seq, ident.system_id,
                                                     ident.component_id))
        for tr in self.trackers.values():
            t0 = tr.vehicle_clock_at(wall0)
            if t0 is None:
                raise FlightError(tr.vehicle.id, "no position telemetry at the start")
            with tr.lock:
                tr.t0 = t0
                tr.hold_progress = None
                tr.commanded = tr.mission.airspeeds_mps[0]
        # confirm: a vehicle still on its hold item did not get the message; send it again
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            waiting = [tr for tr in self.trackers.values() if tr.current_seq == tr.mission.hold_seq]
            if not waiting:
                return
            time.sleep(0.3)
            for tr in waiting:
                if tr.current_seq == tr.mission.hold_seq:
                    ident = self.links[tr.vehicle.id].identity
                    assert ident is not None
                    self.links[tr.vehicle.id].send(set_current_message(
                        tr.mission.speed_seq, ident.system_id, ident.component_id))
        raise FlightError(waiting[0].vehicle.id, "did not leave its start loiter")

    def _attach(self) -> None:
        """For ``monitor``: vehicles already flying; time counts from now."""
        self._wait(lambda: all(t.vehicle_time_s is not None for t in self.trackers.values()),
                   10.0, "sends no position")
        wall0 = time.monotonic()
        for tr in self.trackers.values():
            with tr.lock:
                assert tr.pos is not None
                tr.progress_s, tr.cross_track = tr.track.project(tr.pos)
                # the clock origin that puts the vehicle on schedule at its planned speed
                tr.t0 = tr.vehicle_clock_at(wall0) - tr.progress_s / tr.mission.speed_mps

    def _wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            self._emit()
            if time.monotonic() > deadline:
                late = [vid for vid, t in self.trackers.items() if not t.holding()]
                raise FlightError(late[0] if late else None, f"{what} within {timeout_s:g} s")
            time.sleep(LOOP_PERIOD_S)

    def _follow(self) -> None:
        longest = max(m.tot_s for m in self.missions.values())
        rate = max(min(t.rate for t in self.trackers.values()), 1e-3)
        limit = self.flight_timeout_s or 2.0 * longest / rate + 60.0
        deadline = time.monotonic() + limit
        while not all(t.detector.arrived for t in self.trackers.values()):
            if time.monotonic() > deadline:
                late = [vid for vid, t in self.trackers.items() if not t.detector.arrived]
                raise FlightError(late[0], f"did not reach its target within {limit:.0f} s")
            if self.correct:
                self._correct()
            self._emit()
            time.sleep(LOOP_PERIOD_S)

    def _correct(self) -> None:
        """Re-command airspeeds from the coordination variables (coordination module).

        Each member is judged at its latest position fix and that fix's own time stamp, so a
        backlog of telemetry (a loaded ground station, a fast mock) cannot pair an old
        position with a new time.
        """
        for c in self.plan.coalitions:
            members = [self.trackers[v] for v in c.vehicle_ids if v in self.trackers]
            live = [m for m in members if not m.detector.arrived]
            fixes = [m.fix() for m in live]
            if not live or any(f is None for f in fixes):
                continue
            t = np.array([f[0] for f in fixes])
            to_go = np.array([f[1] for f in fixes])
            tracks = [m.track.tangent(f[2]) for m, f in zip(live, fixes, strict=True)]
            winds = [m.wind_estimate() for m in live]
            # the ground-speed windows the airspeed limits give in this wind, along the track
            g_min = np.array([max(ground_speed_for(m.vehicle.v_min, tr, w), 1.0)
                              for m, tr, w in zip(live, tracks, winds, strict=True)])
            g_max = np.array([max(ground_speed_for(m.vehicle.v_max, tr, w), 1.0)
                              for m, tr, w in zip(live, tracks, winds, strict=True)])
            arrival = coalition_arrival(t, c.tot_s, to_go, g_min, g_max)
            for m, (tm, d, _), tr, w in zip(live, fixes, tracks, winds, strict=True):
                cmd = speed_command(tm, arrival, d, tr, w, m.vehicle.v_min, m.vehicle.v_max)
                if m.limiter.should_send(tm, cmd):
                    ident = m.link.identity
                    assert ident is not None
                    m.link.send(command_long(change_speed(cmd), ident.system_id, ident.component_id))
                    m.commanded = cmd

    def _loiter_all(self) -> None:
        for link in self.links.values():
            ident = link.identity
            if ident is None:
                continue
            for _ in range(3):  # best effort, no wait: the operator wants out
                link.send(command_long(set_mode(ident.autopilot, "LOITER"), ident.system_id,
                                       ident.component_id))
        self.message = "interrupted: vehicles told to LOITER"

    # ------------------------------------------------------------------ views

    def snapshot(self) -> FlightSnapshot:
        rows = []
        eta: dict[int, float | None] = {}
        for vid, tr in self.trackers.items():
            link = tr.link
            hb = link.latest("HEARTBEAT")
            hud = link.latest("VFR_HUD")
            age = link.heartbeat_age_s
            last_any = max((m[1] for m in (link.latest(k) for k in ("GLOBAL_POSITION_INT", "HEARTBEAT"))
                            if m is not None), default=None)
            link_age = None if last_any is None else time.monotonic() - last_any
            t = tr.now_s()
            gs = float(np.linalg.norm(tr.ground_vel)) if tr.pos is not None else None
            e = None
            if t is not None and gs and gs > 1.0 and not tr.detector.arrived:
                e = t + tr.to_go / gs
            eta[vid] = tr.detector.best_t if tr.detector.arrived else e
            texts = list(link.statustext)
            rows.append(VehicleStatus(
                id=vid, target_id=tr.mission.target_id,
                mode=mode_name(_autopilot(link), hb[0].custom_mode) if hb else "?",
                armed=bool(hb and hb[0].base_mode & 128),
                commanded_mps=tr.commanded,
                airspeed_mps=float(hud[0].airspeed) if hud else None,
                groundspeed_mps=gs,
                flown_m=tr.progress_s, to_go_m=tr.to_go if tr.t0 is not None else None,
                eta_s=eta[vid], eta_error_s=None if eta[vid] is None else eta[vid] - tr.mission.tot_s,
                cross_track_m=tr.cross_track if tr.t0 is not None else None,
                link_age_s=link_age if link_age is not None else age,
                stale=link_age is None or link_age > STALE_AFTER_S,
                arrival_s=tr.detector.best_t if tr.detector.arrived else None,
                status_text=texts[-1][2] if texts and time.monotonic() - texts[-1][0] < 10 else "",
            ))
        coalitions = []
        for c in self.plan.coalitions:
            ids = tuple(v for v in c.vehicle_ids if v in self.trackers)
            etas = [eta[v] for v in ids if eta[v] is not None]
            done = [self.trackers[v].detector.best_t for v in ids if self.trackers[v].detector.arrived]
            coalitions.append(CoalitionStatus(
                c.target.id, ids, c.tot_s,
                arrival_s=float(np.mean(etas)) if etas else None,
                predicted_spread_s=float(max(etas) - min(etas)) if len(etas) == len(ids) and etas else None,
                measured_spread_s=float(max(done) - min(done)) if len(done) == len(ids) else None,
            ))
        t_any = next((t.now_s() for t in self.trackers.values() if t.now_s() is not None), None)
        return FlightSnapshot(t_s=t_any or 0.0, phase=self.phase, vehicles=tuple(rows),
                              coalitions=tuple(coalitions), correcting=self.correct,
                              message=self.message)

    def _emit(self) -> None:
        self.on_snapshot(self.snapshot())

    def report(self) -> ArrivalReport:
        arrival = {vid: (t.detector.best_t if t.detector.arrived else None)
                   for vid, t in self.trackers.items()}
        coalitions = []
        for c in self.plan.coalitions:
            ids = tuple(v for v in c.vehicle_ids if v in self.trackers)
            times = [arrival[v] for v in ids]
            spread = (max(times) - min(times)) if times and all(x is not None for x in times) else None
            coalitions.append((c.target.id, ids, c.tot_s, spread))
        return ArrivalReport(arrival, tuple(coalitions), self.correct,
                             {vid: list(t.distance_log) for vid, t in self.trackers.items()})
