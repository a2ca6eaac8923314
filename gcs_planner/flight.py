"""Fly a plan, as a state machine: streams, arming, the synchronised start, correction, arrivals.

:class:`Flight` holds no socket, no thread and reads no clock: the I/O loop
(:mod:`.link.loop`, run by :func:`.runner.fly`) feeds it every message from every vehicle
(``on_message(vehicle, msg, now)``) and polls it (``poll(now)``); both return the
``(vehicle, message)`` pairs to send. ``now`` is the loop's clock; each vehicle's own
clock (``time_boot_ms``, simulated seconds on a mock at ``--speedup``) is mapped to it by
its :class:`~.clock.VehicleClock`. The phases (:class:`Phase`) are states:

1. ``streams``: ask for position, VFR_HUD and mission progress at :data:`STREAM_HZ`
   (real ArduPlane sends about 1 Hz unasked), and turn off what the flight does not read
   (``FLIGHT_QUIET_STREAMS``: ATTITUDE);
2. ``arming``: AUTO and arm a vehicle on the ground (its mission takes off), retrying while
   it reports prearm failures, whose STATUSTEXT is shown; AUTO for one already flying;
3. ``holding``: until every vehicle loiters at its start (the mission's hold item). There
   is no fixed limit: each vehicle has the time its distance and climb take at its
   slowest airspeed (:func:`reach_budget_s`, vehicle seconds, so right at any speedup),
   and one still closing on its start is not failed;
4. ``aligning``: pick one push instant every vehicle can make, fix it in each vehicle's own
   clock, and trim each one's hold airspeed so that it passes its start point then, at its
   planned airspeed (:mod:`.hold`); when a vehicle's clock reaches its push it gets
   MISSION_SET_CURRENT to its DO_CHANGE_SPEED item. Timed per vehicle on its own clock, not
   as one burst on ours: a simulator whose rate drifts against the ground's (SITL on a
   loaded machine ran 3.5-13.5x at ``--speedup 10``) is still pushed on its start point;
5. ``start``: the push re-sent to any vehicle still holding; arrival times count from each
   vehicle's push, in its own clock;
6. ``enroute``: progress along the planned path, ETAs, and (unless ``correct=False``)
   re-commanded airspeeds so that each coalition arrives together (:mod:`.coordination`);
7. ``done``: every vehicle has passed its closest approach to its target.

A failure ends the machine in ``failed`` with :attr:`Flight.error` (a :class:`FlightError`);
:meth:`Flight.interrupt` (the operator's Ctrl-C) returns LOITER for every vehicle.
The dashboard and the report read immutable values: :meth:`Flight.snapshot`,
:meth:`Flight.report`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .coordination import (
    EN_ROUTE_RESPONSE_TAU_S,
    AirspeedReach,
    CoalitionStatus,
    FlightSnapshot,
    VehicleStatus,
    coalition_arrival,
    ground_speed_for,
    speed_command,
)
from .hold import FINAL_S, HoldProgress, arc_time, hold_airspeed, push_delay
from .link.commands import (
    FLIGHT_QUIET_STREAMS,
    FLIGHT_STREAMS,
    CommandSpec,
    arm,
    change_speed,
    message_interval,
    mode_name,
    set_current_message,
    set_mode,
)
from .link.connection import GCS_SYSTEM_ID, Identity, LinkError
from .link.transfer import Command, Message, Timing
from .mission import VehicleMission
from .plan import Plan
from .separation import current as current_separation
from .separation import flown_minimum
from .tracker import CORRECTION_INTERVAL_S, VehicleTracker

Out = list[tuple[int, Message]]

#: Telemetry rate asked for (per second of the vehicle's clock).
STREAM_HZ = 5.0
#: How long to wait for a message whose stream request was refused (ground seconds).
UNASKED_STREAM_WAIT_S = 3.0
STREAM_NAMES = {msg_id: name for name, msg_id in (FLIGHT_STREAMS | FLIGHT_QUIET_STREAMS).items()}
#: Ground seconds without any message after which a vehicle's row is marked stale ...
STALE_AFTER_S = 2.0
#: ... and after which the flight gives it up (a vehicle clock that stops cannot time out).
SILENT_LIMIT_S = 60.0
#: Arming: retried for this many vehicle seconds (prearm checks clear), every RETRY_S ground s.
ARM_RETRY_LIMIT_S = 60.0
ARM_RETRY_S = 0.5
#: Reaching the start loiter: slack (vehicle s) on top of the distance at the slowest
#: airspeed, the climb rate assumed, and what counts as still closing on the start.
REACH_SLACK_S = 120.0
REACH_CLIMB_MPS = 2.0
REACH_FACTOR = 1.5
PROGRESS_WINDOW_S = 60.0
PROGRESS_MIN_M = 20.0
#: Bounds of the push instant after the hold is reached (vehicle seconds): room for the
#: final part at the planned airspeed, and a limit on how long the fleet may circle.
PUSH_LEAD_S = FINAL_S + 10.0
PUSH_HORIZON_S = 900.0
#: The push is chosen again (at most PUSH_REPLANS times) when a vehicle is seen unable to
#: fly the airspeeds it needs to make it (``AirspeedReach``) by more than this (vehicle s).
PUSH_REPLAN_SLACK_S = 1.0
PUSH_REPLANS = 3
#: The synchronised start: re-sent to a vehicle still on its hold item every RESEND_S,
#: given up after CONFIRM_S (ground seconds).
START_RESEND_S = 0.3
START_CONFIRM_S = 10.0
#: Telemetry rates are asked for patiently: on a lossy link, four lost answers in a row are
#: not rare among a fleet's sixteen requests, and the flight cannot start without them.
STREAM_TIMING = Timing(answer_timeout_s=1.0, retries=14)
#: Airspeed commands: re-sent after this many ground seconds without their COMMAND_ACK, a few
#: times (a newer command replaces one still unanswered).
AIRSPEED_TIMING = Timing(answer_timeout_s=0.5, retries=8)
#: Ground seconds between evaluations of the phase (holds, alignment, correction): the
#: loop polls as often as input arrives, and a fast mock sends hundreds of messages a second.
WORK_PERIOD_S = 0.05
#: Attaching (monitor): ground seconds to wait for every vehicle's first position.
ATTACH_WAIT_S = 10.0


class FlightError(LinkError):
    """A vehicle that could not be armed, started or followed."""


class FlightInterrupted(RuntimeError):
    """The operator stopped the flight; the vehicles were told to loiter."""


class Phase(Enum):
    STREAMS = "streams"
    ARMING = "arming"
    HOLDING = "holding"
    ALIGNING = "aligning"
    START = "start"
    ENROUTE = "enroute"
    DONE = "done"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class ArrivalReport:
    """Measured arrival times (s since the synchronised start) and per-coalition spreads."""

    arrival_s: dict[int, float | None]
    coalitions: tuple[tuple[int, tuple[int, ...], float, float | None], ...]  # target, ids, tot, spread
    correcting: bool
    distance_log: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    #: the closest pair actually flown from the push on (``separation.Closest.to_dict``), and the
    #: plan's own closest pair, so the plan's promise can be checked against the flight
    separation_flown: dict | None = None
    separation_planned: dict | None = None
    #: each vehicle's time origin (its push) in its own clock (``time_boot_ms`` seconds): its
    #: arrival there is ``origin_s + arrival_s``, comparable with the vehicle's own record
    origin_s: dict[int, float | None] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "correction": self.correcting,
            "separation": {"flown": self.separation_flown, "planned": self.separation_planned},
            "vehicles": [{"id": vid, "arrival_s": None if a is None else round(a, 3)}
                         for vid, a in sorted(self.arrival_s.items())],
            "targets": [{"id": tid, "vehicles": list(ids), "tot_s": round(tot, 3),
                         "spread_s": None if spread is None else round(spread, 3)}
                        for tid, ids, tot, spread in self.coalitions],
        }


def reach_budget_s(to_go_m: float, climb_m: float, v_min: float) -> float:
    """Vehicle seconds a vehicle may take to reach its start loiter from where it is: its
    distance at its slowest airspeed and its climb at :data:`REACH_CLIMB_MPS`, with a
    margin (:data:`REACH_FACTOR`) and :data:`REACH_SLACK_S` for the takeoff and turns."""
    return REACH_SLACK_S + REACH_FACTOR * (to_go_m / max(v_min, 1.0) + climb_m / REACH_CLIMB_MPS)


class _Commands:
    """One vehicle's acknowledged commands, run one at a time (COMMAND_LONG until COMMAND_ACK)."""

    def __init__(self, vid: int, ident: Identity) -> None:
        self.vid = vid
        self.ident = ident
        self.op: Command | None = None
        self.what = ""

    def start(self, spec: CommandSpec, what: str, now: float, timing: Timing | None = None) -> Out:
        self.op = spec.operation(self.ident.system_id, self.ident.component_id)
        if timing is not None:
            self.op.timing = timing
        self.what = what
        return [(self.vid, m) for m in self.op.start(now)]

    def on_message(self, msg: Message, now: float) -> Out:
        if self.op is None or self.op.done:
            return []
        return [(self.vid, m) for m in self.op.receive(msg, now)]

    def poll(self, now: float) -> Out:
        if self.op is None or self.op.done:
            return []
        return [(self.vid, m) for m in self.op.poll(now)]

    @property
    def idle(self) -> bool:
        return self.op is None or self.op.done


class _AirspeedCommand(_Commands):
    """One vehicle's latest airspeed command (hold trims, corrections): COMMAND_LONG re-sent
    until its COMMAND_ACK, a newer command replacing it. A lost one would leave the vehicle
    flying the old airspeed while the flight thinks it commanded the new, and the flight
    would learn from that gap (``AirspeedReach``) that it cannot fly the new one. ArduPlane
    and PX4 (its navigator) acknowledge DO_CHANGE_SPEED; one that never did would cost a
    few re-sends per command, as a duplicate is harmless."""

    def send(self, airspeed_mps: float, now: float) -> Out:
        return self.start(change_speed(airspeed_mps), "airspeed", now, AIRSPEED_TIMING)

    def cancel(self) -> None:
        self.op = None


class _Arming:
    """AUTO, then (on the ground) arm; the whole sequence retried while it is refused."""

    def __init__(self, tracker: VehicleTracker, cmds: _Commands, now: float) -> None:
        self.tr = tracker
        self.cmds = cmds
        self.step = "idle"
        self.retry_at = now
        self.started_ground = now
        self.started_vehicle = tracker.clock.vehicle_at(now)
        self.done = False

    def poll(self, now: float) -> Out:
        ap = self.tr.identity.autopilot
        if self.done:
            return []
        if self.step == "idle":
            if now < self.retry_at:
                return []
            self.step = "mode"
            return self.cmds.start(set_mode(ap, "AUTO"), "mode AUTO", now)
        out = self.cmds.poll(now)
        op = self.cmds.op
        if op is None or not op.done:
            return out
        assert op.outcome is not None
        if not op.outcome.ok:
            if self._given_up(now):
                texts = [t for _, _, t in self.tr.statustext][-1:]
                why = f"{self.cmds.what}: {op.outcome.message}"
                raise FlightError(self.tr.id, f"{why}; {texts[0] if texts else ''}".rstrip("; "))
            self.step, self.retry_at = "idle", now + ARM_RETRY_S
            return out
        if self.step == "mode" and self.tr.on_ground:
            self.step = "arm"
            return out + self.cmds.start(arm(), "arming", now)
        self.done = True
        return out

    def _given_up(self, now: float) -> bool:
        """Past the retry limit in the vehicle's time (prearm checks run on its clock), and
        some ground seconds too (each try is a round trip)."""
        ground = now - self.started_ground
        t = self.tr.clock.vehicle_at(now)
        if self.started_vehicle is None or t is None:
            return ground > ARM_RETRY_LIMIT_S
        return t - self.started_vehicle > ARM_RETRY_LIMIT_S and ground > 5.0


class _Reach:
    """Watches one vehicle close on its start loiter (issue 11: no fixed wall-clock limit)."""

    def __init__(self) -> None:
        self.deadline: float | None = None  # vehicle seconds
        self.budget_s = 0.0
        self.best = math.inf
        self.best_at: float | None = None

    def update(self, tr: VehicleTracker) -> None:
        left = tr.to_hold_m()
        t = tr.clock.vehicle_s
        if left is None or t is None:
            return
        total = left[0] + left[1]
        if self.deadline is None:
            self.budget_s = reach_budget_s(left[0], left[1], tr.vehicle.v_min)
            self.deadline = t + self.budget_s
        if total < self.best - PROGRESS_MIN_M:
            self.best, self.best_at = total, t

    def late(self, tr: VehicleTracker) -> bool:
        """Past its budget and no longer closing on its start."""
        t = tr.clock.vehicle_s
        if self.deadline is None or t is None or t < self.deadline:
            return False
        return self.best_at is None or t - self.best_at > PROGRESS_WINDOW_S


class Flight:
    """One flight of a plan over its vehicles (see the module docstring)."""

    def __init__(
        self,
        plan: Plan,
        vehicles: Mapping[int, Identity],
        missions: Mapping[int, VehicleMission],
        *,
        correct: bool = True,
        attach: bool = False,
        start_delay_s: float = 0.0,
        align: bool = True,
        flight_timeout_s: float | None = None,
        gcs_system_id: int = GCS_SYSTEM_ID,
        stream_hz: float = STREAM_HZ,
    ) -> None:
        self.plan = plan
        self.missions = dict(missions)
        self.correct = correct
        self.attach = attach
        self.start_delay_s = start_delay_s
        self.align = align
        self.flight_timeout_s = flight_timeout_s
        self.gcs_system_id = gcs_system_id
        self.stream_hz = stream_hz
        self.trackers = {vid: VehicleTracker(plan, missions[vid], vehicles[vid]) for vid in missions}
        self.commands = {vid: _Commands(vid, vehicles[vid]) for vid in missions}
        self.airspeeds = {vid: _AirspeedCommand(vid, vehicles[vid]) for vid in missions}
        self.phase = Phase.STREAMS
        self.message = ""
        self.error: FlightError | None = None
        self.began: float | None = None  # ground time of the first poll
        self._phase_at = 0.0
        self._streams: dict[int, list[tuple[int, float]]] = {}  # per vehicle: (message id, Hz) to ask
        self._refused: dict[tuple[int, str], float] = {}  # (vehicle, stream) -> when refused
        self._arming: dict[int, _Arming] = {}
        self._reach = {vid: _Reach() for vid in missions}
        self._hold_until: float | None = None  # vehicle time of the first tracker (start delay)
        self._settle_deadline: float | None = None
        self._push: float | None = None  # ground time of the push
        self._push_replans = 0
        self._last_start_send = 0.0
        self._attach_pending = False
        self._worked_at = -math.inf
        self._corrected_at: dict[int, float] = {}  # per coalition: the newest fix last judged

    # ------------------------------------------------------------------ the machine

    @property
    def done(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED, Phase.INTERRUPTED)

    def on_message(self, vehicle_id: int, msg: Message, now: float) -> Out:
        """Fold in one message from vehicle ``vehicle_id``; returns what to send."""
        tr = self.trackers.get(vehicle_id)
        if tr is None or self.phase in (Phase.DONE, Phase.FAILED):
            return []
        tr.on_message(msg, now)
        if (msg.get_srcComponent() == tr.identity.component_id
                and getattr(msg, "target_system", 0) in (0, self.gcs_system_id)):
            return self.commands[vehicle_id].on_message(msg, now) + self.airspeeds[vehicle_id].on_message(msg, now)
        return []

    def poll(self, now: float) -> Out:
        """Advance the phase; returns what to send (commands, re-sends, airspeeds)."""
        if self.phase is Phase.INTERRUPTED:
            return self._poll_interrupted(now)
        if self.done:
            return []
        if self.began is None:
            self.began = self._phase_at = now
        try:
            if self.phase in (Phase.STREAMS, Phase.ARMING):  # command round trips: every poll
                return self._poll_phase(now)
            if now - self._worked_at < WORK_PERIOD_S:
                return []
            self._worked_at = now
            self._check_silence(now)
            out = self._poll_phase(now)
            for airspeed in self.airspeeds.values():  # re-sends of unacknowledged airspeeds
                out += airspeed.poll(now)
            return out
        except FlightError as err:
            self.error = err
            self._enter(Phase.FAILED, now)
            self.message = str(err)
            return []

    def interrupt(self, now: float) -> Out:
        """The operator wants out: LOITER to every vehicle (the command protocol's own
        re-sends until each acknowledges; :attr:`loitering` says when all have)."""
        self._enter(Phase.INTERRUPTED, now)
        self.message = "interrupted: vehicles told to LOITER"
        out: Out = []
        for vid, tr in self.trackers.items():
            self.airspeeds[vid].cancel()
            out += self.commands[vid].start(set_mode(tr.identity.autopilot, "LOITER"), "mode LOITER", now)
        return out

    def _in_loiter(self, tr: VehicleTracker) -> bool:
        hb = tr.heartbeat
        return hb is not None and mode_name(tr.identity.autopilot, hb.custom_mode) == "LOITER"

    @property
    def loitering(self) -> list[int]:
        """After :meth:`interrupt`: the vehicles that acknowledged LOITER or report it."""
        ok = []
        for vid, tr in self.trackers.items():
            op = self.commands[vid].op
            if (op is not None and op.done and op.outcome is not None and op.outcome.ok) or self._in_loiter(tr):
                ok.append(vid)
        return ok

    def _poll_interrupted(self, now: float) -> Out:
        out: Out = []
        for vid, tr in self.trackers.items():
            cmds = self.commands[vid]
            out += cmds.poll(now)
            op = cmds.op
            if op is not None and op.done and not (op.outcome and op.outcome.ok) and not self._in_loiter(tr):
                out += cmds.start(set_mode(tr.identity.autopilot, "LOITER"), "mode LOITER", now)  # again
        return out

    def _enter(self, phase: Phase, now: float) -> None:
        self.phase, self._phase_at = phase, now

    def _check_silence(self, now: float) -> None:
        for vid, tr in self.trackers.items():
            heard = tr.last_heard if tr.last_heard is not None else self.began
            if heard is not None and now - heard > SILENT_LIMIT_S:
                raise FlightError(vid, f"sent nothing for {SILENT_LIMIT_S:g} s ({self.phase.value})")

    def _poll_phase(self, now: float) -> Out:
        handler = {
            Phase.STREAMS: self._poll_streams,
            Phase.ARMING: self._poll_arming,
            Phase.HOLDING: self._poll_holding,
            Phase.ALIGNING: self._poll_aligning,
            Phase.START: self._poll_start,
            Phase.ENROUTE: self._poll_enroute,
        }[self.phase]
        return handler(now)

    # ------------------------------------------------------------------ phases

    def _poll_streams(self, now: float) -> Out:
        out: Out = []
        if not self._streams:
            asked = [(m, self.stream_hz) for m in FLIGHT_STREAMS.values()]
            asked += [(m, 0.0) for m in FLIGHT_QUIET_STREAMS.values()]  # off
            self._streams = {vid: list(asked) for vid in self.trackers}
        for vid, pending in self._streams.items():
            cmds = self.commands[vid]
            out += cmds.poll(now)
            if cmds.op is not None and cmds.op.done:
                assert cmds.op.outcome is not None
                if not cmds.op.outcome.ok and pending[0][1] > 0:  # one not turned off is no matter
                    # a refusal is fine for a message the vehicle sends unasked (PX4 answers
                    # FAILED for MISSION_CURRENT, which its mission manager sends on every change
                    # and about once a second): it is awaited, bounded
                    name = STREAM_NAMES[pending[0][0]]
                    since = self._refused.setdefault((vid, name), now)
                    if name not in self.trackers[vid].seen:
                        if now - since > UNASKED_STREAM_WAIT_S:
                            raise FlightError(vid, f"telemetry rate of {name}: {cmds.op.outcome.message}")
                        continue
                cmds.op = None
                pending.pop(0)
            if cmds.op is None and pending:
                out += cmds.start(message_interval(*pending[0]), "telemetry rate", now, STREAM_TIMING)
        if all(not p for p in self._streams.values()):
            if self.attach:
                self._enter(Phase.ENROUTE, now)
                self._attach_pending = True
            else:
                self._enter(Phase.ARMING, now)
                self._arming = {vid: _Arming(tr, self.commands[vid], now) for vid, tr in self.trackers.items()}
        return out

    def _poll_arming(self, now: float) -> Out:
        out: Out = []
        for arming in self._arming.values():
            out += arming.poll(now)
        if all(a.done for a in self._arming.values()):
            self._enter(Phase.HOLDING, now)
        return out

    def _poll_holding(self, now: float) -> Out:
        for vid, tr in self.trackers.items():
            reach = self._reach[vid]
            reach.update(tr)
            if not tr.holding() and reach.late(tr):
                left = tr.to_hold_m()
                where = "" if left is None else f"; {left[0]:.0f} m from it"
                raise FlightError(vid, f"did not reach its start loiter: past the {reach.budget_s:.0f} s "
                                       f"its distance and climb take at {tr.vehicle.v_min:g} m/s, and no "
                                       f"closer for {PROGRESS_WINDOW_S:g} s{where}")
        if not all(tr.holding() for tr in self.trackers.values()):
            left = [tr.to_hold_m() for tr in self.trackers.values() if not tr.holding()]
            far = max((a + b for a, b in (x for x in left if x is not None)), default=None)
            self.message = "" if far is None else f"flying to the start loiters: {far / 1000:.1f} km to go"
            return []
        if self.start_delay_s > 0:  # hold on for a while (vehicle clock), e.g. to vary the phase
            first = next(iter(self.trackers.values()))
            t = first.clock.vehicle_at(now) or 0.0
            if self._hold_until is None:
                self._hold_until = t + self.start_delay_s
            if t < self._hold_until:
                return []
        self.message = ""
        if not self.align:
            return self._start_now(now)
        self._enter(Phase.ALIGNING, now)
        laps = max(2 * math.pi * tr.mission.hold_radius_m / tr.vehicle.v_min for tr in self.trackers.values())
        self._settle_deadline = now + min(tr.clock.ground_span(2 * laps + 60.0) for tr in self.trackers.values())
        return []

    def _poll_aligning(self, now: float) -> Out:
        trackers = list(self.trackers.values())
        if self._push is None:
            states = [tr.hold_state() for tr in trackers]
            if not all(st is not None and st.on_circle for st in states):
                assert self._settle_deadline is not None
                if now > self._settle_deadline:
                    late = next(tr for tr, st in zip(trackers, states, strict=True)
                                if st is None or not st.on_circle)
                    raise FlightError(late.id, "did not settle on its hold circle")
                return []
            rates = [max(tr.clock.rate, 1e-3) for tr in trackers]
            choice = push_delay(states, rates, PUSH_LEAD_S / min(rates), PUSH_HORIZON_S / max(rates))
            if choice is None:
                self.message = "no common push within the hold horizon: starting unaligned"
                return self._start_now(now)
            delay, laps = choice
            self._push = now + delay
            for tr, st, n in zip(trackers, states, laps, strict=True):
                # counted from the fix the push was chosen on, and every fix since
                tr.hold_progress = HoldProgress.from_state(st, n)
                # the push in the vehicle's own clock: trimmed for and sent on that clock, so a
                # simulator whose rate drifts against ours (SITL under load) is still pushed
                # where its hold brought it, on its start point
                tr.push_s = tr.clock.vehicle_at(self._push)
        out: Out = []
        for tr in trackers:
            if tr.t0 is None and self._push_due(tr, now):
                out += self._push_one(tr)
        if self._push_replans < PUSH_REPLANS and all(tr.t0 is None for tr in trackers):
            late = next((tr for tr in trackers if self._cannot_make_push(tr)), None)
            if late is not None:
                self._push_replans += 1
                self._push = None
                for tr in trackers:
                    tr.push_s, tr.hold_progress = None, None
                self._settle_deadline = now + min(tr.clock.ground_span(60.0) for tr in trackers)
                lo, hi = late.airspeed_reach.window
                self.message = (f"vehicle {late.id} flies its hold at {lo:.1f}-{hi:.1f} m/s only: "
                                f"choosing the push again")
                return []
        if all(tr.t0 is not None for tr in trackers):
            self.message = ""
            self._enter(Phase.START, now)
            self._last_start_send = now
            return out
        left = max((tr.push_s or 0.0) - (tr.clock.vehicle_at(now) or 0.0) for tr in trackers if tr.t0 is None)
        self.message = f"aligning the start loiters: push in {left:.0f} s"
        for tr in trackers:
            if tr.t0 is None:
                out += self._trim_hold(tr, now)
        return out

    def _cannot_make_push(self, tr: VehicleTracker) -> bool:
        """Whether a vehicle not yet pushed, flying the airspeeds it is seen to reach, would be
        at its exit more than :data:`PUSH_REPLAN_SLACK_S` off its push (checked when what it
        reaches changes)."""
        if tr.t0 is not None or not tr.airspeed_reach_changed:
            return False
        tr.airspeed_reach_changed = False
        state, progress, t_fix = tr.hold_state(), tr.hold_progress, tr.clock.vehicle_s
        if state is None or progress is None or t_fix is None or tr.push_s is None:
            return False
        remaining = tr.push_s - t_fix
        lo, hi = state.reach
        fastest, slowest = arc_time(state, max(progress.to_go, 0.0), np.array([hi, lo]))
        return bool(fastest > remaining + PUSH_REPLAN_SLACK_S or slowest < remaining - PUSH_REPLAN_SLACK_S)

    def _push_due(self, tr: VehicleTracker, now: float) -> bool:
        """Whether this vehicle's own clock has reached its push (extrapolated from its latest
        fix over a fraction of a fix interval, the only place a rate is used)."""
        t = tr.clock.vehicle_at(now)
        return t is not None and tr.push_s is not None and t >= tr.push_s

    def _push_one(self, tr: VehicleTracker) -> Out:
        """MISSION_SET_CURRENT(speed item) to one vehicle; its arrival counts from its push."""
        tr.t0 = tr.push_s
        tr.hold_progress = None
        tr.commanded = tr.mission.airspeeds_mps[0]
        self.airspeeds[tr.id].cancel()  # a hold trim re-sent now would replace the mission's airspeed
        # learnt afresh en route: a bank-limited top speed on the hold circle is no limit on the
        # path; the bias against commands that move every second (coordination.EN_ROUTE_RESPONSE_TAU_S)
        tr.airspeed_reach = AirspeedReach(tr.vehicle.v_min, tr.vehicle.v_max,
                                          response_tau_s=EN_ROUTE_RESPONSE_TAU_S)
        return [(tr.id, set_current_message(tr.mission.speed_seq, tr.identity.system_id,
                                            tr.identity.component_id))]

    def _trim_hold(self, tr: VehicleTracker, now: float) -> Out:
        """Re-command one vehicle's hold airspeed from its latest fix (rate-limited)."""
        progress, t_fix, t_push = tr.hold_progress, tr.clock.vehicle_s, tr.push_s
        if progress is None or t_fix is None or t_push is None or not tr.hold_limiter.due(t_fix):
            return []
        state = tr.hold_state()
        if state is None:
            return []
        cmd = tr.airspeed_reach.command_for(hold_airspeed(state, progress.to_go, t_push - t_fix))
        if not tr.hold_limiter.should_send(t_fix, cmd):
            return []
        tr.commanded = cmd
        return self.airspeeds[tr.id].send(cmd, now)

    def _start_now(self, now: float) -> Out:
        """The unaligned start: MISSION_SET_CURRENT(speed item) to all, in one burst."""
        out: Out = []
        for vid, tr in self.trackers.items():
            t0 = tr.clock.vehicle_at(now)
            if t0 is None:
                raise FlightError(vid, "no position telemetry at the start")
            tr.push_s = t0
            out += self._push_one(tr)
        self._enter(Phase.START, now)
        self._last_start_send = now
        return out

    def _poll_start(self, now: float) -> Out:
        """Confirm: a vehicle still on its hold item did not get the message; send it again."""
        waiting = [tr for tr in self.trackers.values() if tr.current_seq == tr.mission.hold_seq]
        if not waiting:
            self._enter(Phase.ENROUTE, now)
            return []
        if now - self._phase_at > START_CONFIRM_S:
            raise FlightError(waiting[0].id, "did not leave its start loiter")
        if now - self._last_start_send < START_RESEND_S:
            return []
        self._last_start_send = now
        return [(tr.id, set_current_message(tr.mission.speed_seq, tr.identity.system_id,
                                            tr.identity.component_id)) for tr in waiting]

    def _attach_now(self, now: float) -> bool:
        """For ``monitor``: vehicles already flying; time counts from now."""
        if not all(tr.clock.known and tr.pos is not None for tr in self.trackers.values()):
            if now - self._phase_at > ATTACH_WAIT_S:
                late = next(vid for vid, tr in self.trackers.items() if not tr.clock.known)
                raise FlightError(late, f"sends no position within {ATTACH_WAIT_S:g} s")
            return False
        for tr in self.trackers.values():
            assert tr.pos is not None
            tr.progress_s, tr.cross_track = tr.track.project(tr.pos)
            t = tr.clock.vehicle_at(now)
            assert t is not None
            # the clock origin that puts the vehicle on schedule at its planned speed
            tr.t0 = t - tr.progress_s / tr.mission.speed_mps
        return True

    def _poll_enroute(self, now: float) -> Out:
        if self._attach_pending:
            if not self._attach_now(now):
                return []
            self._attach_pending = False
        if all(tr.detector.arrived for tr in self.trackers.values()):
            self._enter(Phase.DONE, now)
            return []
        for vid, tr in self.trackers.items():
            if tr.detector.arrived:
                continue
            t = tr.now_s(now)
            limit = self.flight_timeout_s or 2.0 * tr.mission.tot_s + 60.0
            if t is not None and t > limit:
                raise FlightError(vid, f"did not reach its target within {limit:.0f} s")
        return self._correct(now) if self.correct else []

    def _correct(self, now: float) -> Out:
        """Re-command airspeeds from the coordination variables (coordination module).

        Each member is judged at its latest position fix and that fix's own time stamp, so a
        backlog of telemetry cannot pair an old position with a new time.
        """
        out: Out = []
        for c in self.plan.coalitions:
            live = [self.trackers[v] for v in c.vehicle_ids
                    if v in self.trackers and not self.trackers[v].detector.arrived]
            fixes = [m.fix() for m in live]
            if not live or any(f is None for f in fixes):
                continue
            newest = max(f[0] for f in fixes)
            if newest < self._corrected_at.get(c.target.id, -math.inf) + CORRECTION_INTERVAL_S:
                continue  # judged less than a correction interval ago (vehicle time)
            self._corrected_at[c.target.id] = newest
            t = np.array([f[0] for f in fixes])
            to_go = np.array([f[1] for f in fixes])
            tracks = [m.track.tangent(f[2]) for m, f in zip(live, fixes, strict=True)]
            winds = [m.wind_estimate() for m in live]
            # the ground-speed windows the airspeed limits give in this wind, along the track
            # the ground-speed windows of the airspeeds each is seen to reach (AirspeedReach):
            # a member that cannot fly its top speed moves the coalition's arrival, not its partners
            seen = [m.airspeed_reach.window for m in live]
            g_min = np.array([max(ground_speed_for(a[0], tr, w), 1.0)
                              for a, tr, w in zip(seen, tracks, winds, strict=True)])
            g_max = np.array([max(ground_speed_for(a[1], tr, w), 1.0)
                              for a, tr, w in zip(seen, tracks, winds, strict=True)])
            arrival = coalition_arrival(t, c.tot_s, to_go, g_min, g_max)
            for m, (tm, d, _), tr, w in zip(live, fixes, tracks, winds, strict=True):
                # the airspeed to fly, commanded with its bias off (inside its window: past a
                # ceiling it was thought to have, so that flying faster can raise it again)
                cmd = m.airspeed_reach.command_for(speed_command(tm, arrival, d, tr, w, 0.0, math.inf))
                if m.limiter.should_send(tm, cmd):
                    out += self.airspeeds[m.id].send(cmd, now)
                    m.commanded = cmd
        return out

    # ------------------------------------------------------------------ views

    def snapshot(self, now: float) -> FlightSnapshot:
        """What the dashboard renders, at ground time ``now`` (an immutable value)."""
        rows = []
        eta: dict[int, float | None] = {}
        for vid, tr in self.trackers.items():
            hb = tr.heartbeat
            link_age = None if tr.last_heard is None else now - tr.last_heard
            t = tr.now_s(now)
            gs = float(np.linalg.norm(tr.ground_vel)) if tr.pos is not None else None
            e = None
            if t is not None and gs and gs > 1.0 and not tr.detector.arrived:
                e = t + tr.to_go / gs
            eta[vid] = tr.detector.best_t if tr.detector.arrived else e
            texts = tr.statustext
            rows.append(VehicleStatus(
                id=vid, target_id=tr.mission.target_id,
                mode=mode_name(tr.identity.autopilot, hb.custom_mode) if hb is not None else "?",
                armed=bool(hb is not None and hb.base_mode & 128),
                commanded_mps=tr.commanded,
                airspeed_mps=float(tr.hud.airspeed) if tr.hud is not None else None,
                groundspeed_mps=gs,
                flown_m=tr.progress_s, to_go_m=tr.to_go if tr.t0 is not None else None,
                eta_s=eta[vid], eta_error_s=None if eta[vid] is None else eta[vid] - tr.mission.tot_s,
                cross_track_m=tr.cross_track if tr.t0 is not None else None,
                link_age_s=link_age,
                stale=link_age is None or link_age > STALE_AFTER_S,
                arrival_s=tr.detector.best_t if tr.detector.arrived else None,
                status_text=texts[-1][2] if texts and now - texts[-1][0] < 10 else "",
                reach_mps=tr.airspeed_reach.window, bias_mps=tr.airspeed_reach.bias,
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
        t_any = next((t for t in (tr.now_s(now) for tr in self.trackers.values()) if t is not None), None)
        here = {vid: (float(tr.pos[0]), float(tr.pos[1]), tr.alt_amsl_m) for vid, tr in self.trackers.items()
                if tr.pos is not None and tr.alt_amsl_m is not None and tr.last_heard is not None
                and now - tr.last_heard <= STALE_AFTER_S}
        return FlightSnapshot(t_s=t_any or 0.0, phase=self.phase.value, vehicles=tuple(rows),
                              coalitions=tuple(coalitions), correcting=self.correct,
                              message=self.message,
                              elapsed_s=0.0 if self.began is None else now - self.began,
                              closest=current_separation(here, self.plan.scenario.separation))

    def report(self) -> ArrivalReport:
        arrival = {vid: (t.detector.best_t if t.detector.arrived else None)
                   for vid, t in self.trackers.items()}
        coalitions = []
        for c in self.plan.coalitions:
            ids = tuple(v for v in c.vehicle_ids if v in self.trackers)
            times = [arrival[v] for v in ids]
            spread = (max(times) - min(times)) if times and all(x is not None for x in times) else None
            coalitions.append((c.target.id, ids, c.tot_s, spread))
        base = min((t.flown[0][0] for t in self.trackers.values() if t.flown), default=0.0)
        tracks = {vid: ([f[0] - base for f in t.flown], [f[1:] for f in t.flown])  # s since the push
                  for vid, t in self.trackers.items() if t.flown}
        flown = flown_minimum(tracks, self.plan.scenario.separation)
        planned = self.plan.separation.worst if self.plan.separation is not None else None
        return ArrivalReport(arrival, tuple(coalitions), self.correct,
                             {vid: list(t.distance_log) for vid, t in self.trackers.items()},
                             separation_flown=None if flown is None else flown.to_dict(),
                             separation_planned=None if planned is None else planned.to_dict(),
                             origin_s={vid: t.t0 for vid, t in self.trackers.items()})
