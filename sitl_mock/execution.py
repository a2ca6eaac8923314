"""Mission execution: which stored item the vehicle flies, what each one means, when it is done.

:class:`MissionExecution` keeps the mission's progress (the current item, the items reached
and when, DO_JUMP counts) and turns stored items into :class:`~sitl_mock.guidance.Nav` s for
its vehicle, running DO items at once. It acts on the vehicle through :class:`MissionHost`,
the few things of an autopilot it needs, so it imports no autopilot.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.geo import LocalFrame
from sitl_mock.guidance import Nav
from sitl_mock.mission_server import GLOBAL_FRAMES, MissionServer, StoredItem
from sitl_mock.modes import Mode, VehicleIdentity
from sitl_mock.parameters import PX4_LANDING_PARAM, Store, as_int
from sitl_mock.vehicle import AircraftState

MAV_CMD_NAV_LAST = 95  # commands below this are NAV commands (mavlink.io convention)


@runtime_checkable
class MissionHost(Protocol):
    """What mission execution reads of and does to its vehicle."""

    server: MissionServer
    state: AircraftState
    time: float
    mode: Mode
    armed: bool
    nav: Nav
    params: Store
    frame: LocalFrame
    home_alt_amsl: float

    @property
    def wp_radius(self) -> float: ...
    @property
    def loiter_radius(self) -> float: ...
    def say(self, text: str, severity: int = ...) -> None: ...
    def send(self, msg: mavlink.MAVLink_message) -> None: ...
    def set_mode(self, mode: Mode) -> None: ...
    def change_speed(self, speed_type: float, speed: float) -> bool: ...
    def rtl_point(self) -> tuple[float, float]: ...


class MissionExecution:
    """The progress of one vehicle through its stored mission (ArduPlane's or PX4's rules)."""

    def __init__(self, host: MissionHost, identity: VehicleIdentity) -> None:
        self.host = host
        self.identity = identity
        #: ArduPilot keeps home as item 0 and flies from 1; PX4 from 0
        self.first_seq = 1 if identity is VehicleIdentity.ARDUPILOT else 0
        self.current_seq = self.first_seq
        self.mission_revision = host.server.revision
        self.mission_started = False
        self.mission_complete = False
        self.jump_counts: dict[int, int] = {}
        self.reached: list[int] = []
        self.reached_at: dict[int, float] = {}  # item -> simulated time it was last reached
        self.reached_odometer: dict[int, float] = {}  # item -> ground distance flown then
        self._mission_check: tuple[int, str | None] | None = None  # PX4: (revision, refusal)

    @property
    def items(self) -> list[StoredItem]:
        return self.host.server.items

    def flagged_seq(self) -> int:
        """The item a download marks ``current = 1``: ArduPilot marks the nav command it is
        executing (none before the mission runs), PX4 its current index."""
        if self.identity is VehicleIdentity.PX4:
            return self.current_seq
        running = self.host.mode is Mode.AUTO and self.mission_started and not self.mission_complete
        return self.current_seq if running else -1

    def px4_mission_refusal(self) -> str | None:
        """PX4 only: why the stored mission may not be started under MIS_TKO_LAND_REQ (None:
        it may). As PX4 v1.15, the mission is judged when it changes, with the parameter as it
        is then (a later parameter change does not re-judge it), and the verdict is said once."""
        if self.identity is not VehicleIdentity.PX4:
            return None
        host = self.host
        if self._mission_check is None or self._mission_check[0] != host.server.revision:
            items = self.items
            takeoff = any(it.command == mavlink.MAV_CMD_NAV_TAKEOFF for it in items)
            landing = any(it.command == mavlink.MAV_CMD_NAV_LAND for it in items)
            rule = as_int(host.params[PX4_LANDING_PARAM][0], 0)
            if rule == 5:
                rule = 4 if not host.state.airborne else 2
            why = None
            if items and rule in (1, 3) and not takeoff:
                why = "Mission rejected: Takeoff waypoint required."
            elif items and rule in (2, 3) and not landing:
                why = "Mission rejected: Landing waypoint/pattern required."
            elif items and rule == 4 and takeoff != landing:
                why = "Mission rejected: Add Landing item or remove Takeoff."
            self._mission_check = (host.server.revision, why)
            if why:
                host.say(why, mavlink.MAV_SEVERITY_CRITICAL)
        return self._mission_check[1]

    def follow_uploads(self) -> None:
        """After a step: take up a mission the ground station has changed meanwhile."""
        if self.host.server.revision != self.mission_revision:
            self._mission_changed()

    def _mission_changed(self) -> None:
        host = self.host
        self.mission_revision = host.server.revision
        self.px4_mission_refusal()
        self.jump_counts.clear()
        n = len(self.items)
        if host.mode is Mode.AUTO and host.nav.seq is not None:
            if self.current_seq < n:
                self.activate(self.current_seq, prev=host.nav.prev)
            else:
                self._mission_done()
        else:
            self.current_seq = self.first_seq
            self.mission_started = False
            self.mission_complete = False

    def _item_point(self, item: StoredItem) -> tuple[float, float] | None:
        if item.frame in GLOBAL_FRAMES:
            if item.x == 0 and item.y == 0:
                return None
            return self.host.frame.to_local(item.x / 1e7, item.y / 1e7)
        return None

    def _item_alt(self, item: StoredItem) -> float:
        if item.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            return item.z - self.host.home_alt_amsl
        return item.z

    def _note_reached(self, seq: int) -> None:
        self.reached.append(seq)
        self.reached_at[seq] = self.host.time
        self.reached_odometer[seq] = self.host.state.odometer
        self.host.send(mavlink.MAVLink_mission_item_reached_message(seq))

    def reached_item(self, seq: int) -> None:
        """The nav item ``seq`` is done: say so and go on to the next."""
        self._note_reached(seq)
        s, point = self.host.state, self.host.nav.point
        self.activate(seq + 1, prev=point if point is not None else (s.east, s.north))

    def activate(self, seq: int, prev: tuple[float, float] | None) -> None:
        """Make ``seq`` the current item: run DO items at once, stop at the next NAV item."""
        host = self.host
        items = self.items
        self.mission_started = True
        self.mission_complete = False
        guard = 0
        while guard < 4 * len(items) + 4:
            guard += 1
            if seq >= len(items):
                self._mission_done()
                return
            item = items[seq]
            if item.command < MAV_CMD_NAV_LAST and seq >= self.first_seq:
                nav = self._nav_for(item, prev)
                if nav is not None:
                    self.current_seq = seq
                    host.nav = nav
                    host.send(self.mission_current())
                    return
                host.send(mavlink.MAVLink_mission_item_reached_message(seq))
                seq += 1
                continue
            if seq < self.first_seq:
                seq = self.first_seq
                continue
            jump = self._run_do_item(seq, item)
            self._note_reached(seq)
            seq = jump if jump is not None else seq + 1
        self._mission_done()

    def _run_do_item(self, seq: int, item: StoredItem) -> int | None:
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.host.change_speed(item.param1, item.param2)
        elif item.command == mavlink.MAV_CMD_DO_JUMP:
            target, repeat = as_int(item.param1), as_int(item.param2)
            done = self.jump_counts.get(seq, 0)
            if 0 <= target < len(self.items) and (repeat < 0 or done < repeat):
                self.jump_counts[seq] = done + 1
                return target
        return None

    def _nav_for(self, item: StoredItem, prev: tuple[float, float] | None) -> Nav | None:
        host = self.host
        s = host.state
        here = (s.east, s.north)
        point = self._item_point(item)
        alt = self._item_alt(item)
        cmd = item.command
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            return Nav("takeoff", alt=max(alt, 1.0), seq=item.seq)
        if cmd in (mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TIME,
                   mavlink.MAV_CMD_NAV_LOITER_TURNS, mavlink.MAV_CMD_NAV_LOITER_TO_ALT):  # fmt: skip
            radius_param = item.param2 if cmd == mavlink.MAV_CMD_NAV_LOITER_TO_ALT else item.param3
            radius = (
                abs(radius_param)
                if radius_param and math.isfinite(radius_param)
                else host.loiter_radius
            )
            clockwise = not (radius_param < 0)
            nav = Nav("loiter", point=point or here, alt=alt, radius=max(radius, 1.0),
                      clockwise=clockwise, seq=item.seq)  # fmt: skip
            if cmd == mavlink.MAV_CMD_NAV_LOITER_TIME:
                nav.loiter_seconds = max(0.0, item.param1)
            elif cmd == mavlink.MAV_CMD_NAV_LOITER_TURNS:
                nav.loiter_turns = max(0.0, item.param1)
            elif cmd == mavlink.MAV_CMD_NAV_LOITER_TO_ALT:
                nav.loiter_seconds = 0.0
            return nav
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Nav("waypoint", point=host.rtl_point(), prev=here,
                       alt=host.params["RTL_ALTITUDE"][0], radius=host.wp_radius, seq=item.seq)  # fmt: skip
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return Nav("land", point=point or here, prev=prev or here, alt=alt,
                       radius=host.wp_radius, seq=item.seq)  # fmt: skip
        if point is None:
            return None
        radius = (
            item.param2
            if cmd == mavlink.MAV_CMD_NAV_WAYPOINT and item.param2 > 0
            else host.wp_radius
        )
        return Nav("waypoint", point=point, prev=prev or here, alt=alt, radius=radius, seq=item.seq)

    def _mission_done(self) -> None:
        host = self.host
        self.mission_complete = True
        if host.mode is Mode.AUTO:
            if self.identity is VehicleIdentity.ARDUPILOT:
                host.say("Mission complete, changing mode to RTL")
                host.set_mode(Mode.RTL)
            else:
                host.set_mode(Mode.LOITER)
        host.send(self.mission_current())

    def enter_auto(self) -> None:
        """The vehicle switched to AUTO: resume the mission (from its start once it is done)."""
        s = self.host.state
        if self.mission_complete or not self.mission_started:
            self.current_seq = self.first_seq
        self.activate(self.current_seq, prev=(s.east, s.north))

    def jump_to(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: in AUTO, fly ``seq`` now; otherwise start there later."""
        host = self.host
        n = len(self.items)
        if seq == 0 and self.first_seq == 1:
            seq = 1
        if not 0 <= seq < n:
            return False
        if host.mode is Mode.AUTO and host.armed:
            items = self.items
            prev_nav = max((i for i in range(self.first_seq, seq) if items[i].command < MAV_CMD_NAV_LAST),
                           default=None)  # fmt: skip
            here = (host.state.east, host.state.north)
            prev = host.nav.point if prev_nav is not None and host.nav.seq == prev_nav else here
            self.activate(seq, prev=prev)
        else:
            self.current_seq = seq
            self.mission_started = True
            self.mission_complete = False
        return True

    def status(self, seq: int | None = None) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's fields (seq, total, mission_state, mission_mode) for the current
        item (or, echoing a MISSION_SET_CURRENT, ``seq``)."""
        n = len(self.items)
        total = max(0, n - self.first_seq)
        auto = self.host.mode is Mode.AUTO
        if total == 0:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            state = mavlink.MISSION_STATE_COMPLETE
        elif auto:
            state = mavlink.MISSION_STATE_ACTIVE
        elif self.mission_started:
            state = mavlink.MISSION_STATE_PAUSED
        else:
            state = mavlink.MISSION_STATE_NOT_STARTED
        return self.current_seq if seq is None else seq, total if n else 65535, state, 1 if auto else 2

    def mission_current(self, seq: int | None = None) -> mavlink.MAVLink_message:
        """MISSION_CURRENT for the current item (or, echoing a MISSION_SET_CURRENT, ``seq``)."""
        return mavlink.MAVLink_mission_current_message(*self.status(seq))
