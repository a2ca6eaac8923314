"""One simulated autopilot: the vehicle that its parts act on, and the way in and out of it.

Pure apart from reading its inputs: the fleet's loop feeds it received MAVLink
messages (``handle``), advances it by fixed steps of simulated time (``step``)
and collects what it has to say (``telemetry``, ``drain``). Everything it sends
is a pymavlink message object; the fleet packs and transmits it. Protocol
timeouts of the mission transfer run on the link clock (``poll(now)``), since
the peer on the other end is a ground station on the wall clock.

:class:`MockAutopilot` owns the vehicle's state and routes each message to its part:

- :mod:`sitl_mock.guidance`: what it flies now (``Nav``) and how it steers for it;
- :mod:`sitl_mock.execution`: the stored mission's progress and what each item means;
- :mod:`sitl_mock.commands`: COMMAND_LONG / COMMAND_INT, a handler per MAV_CMD;
- :mod:`sitl_mock.parameters`: the parameter protocol;
- :mod:`sitl_mock.modes`: flight modes and PX4's mode encoding;
- :mod:`sitl_mock.telemetry`: the streamed messages, built from a snapshot;
- :mod:`sitl_mock.mission_server`: the mission transfer protocol, vehicle side.

Mode numbers are ArduPlane's; with ``VehicleIdentity.PX4`` the heartbeat reports
MAV_AUTOPILOT_PX4 with PX4's main/sub mode encoding, no home item, and
atomic uploads by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import commands, fence, telemetry
from sitl_mock.config import VehicleConfig
from sitl_mock.execution import MissionExecution
from sitl_mock.guidance import Arrival, Nav, orbit_here, progress, steer
from sitl_mock.mission_server import (
    GLOBAL_FRAMES,
    MissionServer,
    StoredItem,
    UploadMode,
    ardupilot_storage,
    px4_refusal,
    px4_storage,
)
from sitl_mock.modes import ORBIT_MODES, Mode, VehicleIdentity, decode_mode
from sitl_mock.parameters import ParameterProtocol, as_int, default_parameters
from sitl_mock.vehicle import AircraftState, eas2tas, heading_for_course, integrate

#: PX4's mission protocol timeout (MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT, 5 s): a list it
#: has begun sending keeps its mission manager busy until then, or the peer's MISSION_ACK.
PX4_MISSION_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class Snapshot:
    """A copy of one vehicle's state, safe to read from another thread."""

    system_id: int
    time_s: float
    east: float
    north: float
    alt: float
    lat: float
    lon: float
    heading_deg: float
    airspeed: float
    groundspeed: float
    airspeed_target: float
    mode: Mode
    armed: bool
    airborne: bool
    booting: bool
    current_seq: int
    odometer_m: float
    mission: tuple[StoredItem, ...]
    reached: tuple[int, ...]
    reached_at: dict[int, float]  # item -> simulated time it was last reached
    reached_odometer: dict[int, float]  # item -> ground distance flown when it was last reached


class MockAutopilot:
    """The simulated autopilot of one vehicle (see the module docstring)."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.sysid = cfg.system_id
        self.compid = cfg.component_id
        self.frame = cfg.frame
        self.airframe = cfg.airframe
        self.wind = cfg.wind
        self.time = 0.0
        self.boot_done = cfg.boot_s <= 0.0
        home_alt = cfg.frame.alt0
        self.home_local = cfg.start
        self.home_lat, self.home_lon = cfg.frame.to_global(*cfg.start)
        self.home_alt_amsl = home_alt
        self.state = AircraftState(
            east=cfg.start[0], north=cfg.start[1], psi=math.radians(90.0 - cfg.heading_deg)
        )
        self.armed = False
        self.params = default_parameters(cfg)
        self._param_protocol = ParameterProtocol(self.params, cfg.identity, self.say)
        self.fence_shapes = fence.Shapes()
        self.fence_breached = False
        self.fence_recovery = False  # a breach action is under way (mode changes refused)
        self._fence_revision = -1
        self._rally_local: list[tuple[float, float]] = []
        self.airspeed_target = self.airframe.cruise_speed
        if cfg.airborne:
            self.state.alt = cfg.altitude_m
            self.state.airspeed = self.airspeed_target
            self.state.airborne = True
            self.armed = True
        ardupilot = cfg.identity is VehicleIdentity.ARDUPILOT
        upload_mode = cfg.upload_mode or (UploadMode.IN_PLACE if ardupilot else UploadMode.ATOMIC)
        self.server = MissionServer(
            self.sysid,
            self.compid,
            upload_mode=upload_mode,
            home=self._home_item if ardupilot else None,
            legacy_requests=cfg.legacy_requests,
            may_clear=lambda: self.mode is not Mode.AUTO,
            current=lambda: self.mission.flagged_seq(),
            storage=ardupilot_storage if ardupilot else px4_storage,
            refuse=None if ardupilot else px4_refusal,
            busy_after_list_s=None if ardupilot else PX4_MISSION_TIMEOUT_S,
        )
        self.mode = Mode.INITIALISING
        self.mission = MissionExecution(self, cfg.identity)
        self.nav = Nav("straight" if cfg.airborne else "stand", alt=self.state.alt)
        self._outbox: list[mavlink.MAVLink_message] = []
        if self.boot_done:
            self._finish_boot()
        else:
            self.server.refuse_uploads_with = mavlink.MAV_MISSION_NO_SPACE
        self.intervals = dict(telemetry.DEFAULT_INTERVALS)
        self.next_due = dict.fromkeys(self.intervals, 0.0)
        self.signing_rejections = 0
        self._last_signing_text = -math.inf
        self.errors = 0

    # =============================================================== state

    @property
    def booting(self) -> bool:
        return not self.boot_done

    @property
    def wp_radius(self) -> float:
        return self.params["WP_RADIUS"][0]

    @property
    def loiter_radius(self) -> float:
        return self.params["WP_LOITER_RAD"][0]

    @property
    def current_seq(self) -> int:
        """The mission item flown (or to be flown) now."""
        return self.mission.current_seq

    @property
    def tas_ratio(self) -> float:
        """True over equivalent airspeed where the vehicle flies now (1 without a temperature)."""
        temp = self.cfg.air_temperature_c
        return 1.0 if temp is None else eas2tas(self.home_alt_amsl + self.state.alt, temp)

    def snapshot(self) -> Snapshot:
        s, m = self.state, self.mission
        lat, lon = self.frame.to_global(s.east, s.north)
        return Snapshot(
            system_id=self.sysid, time_s=self.time, east=s.east, north=s.north, alt=s.alt,
            lat=lat, lon=lon, heading_deg=s.heading_deg, airspeed=s.airspeed,
            groundspeed=s.groundspeed, airspeed_target=self.airspeed_target, mode=self.mode,
            armed=self.armed, airborne=s.airborne, booting=self.booting,
            current_seq=m.current_seq, odometer_m=s.odometer, mission=tuple(self.server.items),
            reached=tuple(m.reached), reached_at=dict(m.reached_at),
            reached_odometer=dict(m.reached_odometer),
        )  # fmt: skip

    def _home_item(self) -> StoredItem:
        return StoredItem(
            seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT,
            current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
            x=round(self.home_lat * 1e7), y=round(self.home_lon * 1e7),
            z=float(self.home_alt_amsl),
        )  # fmt: skip

    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT."""
        self._outbox.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Queue a message produced by an event (sent with the next ``drain``)."""
        self._outbox.append(msg)

    def drain(self) -> list[mavlink.MAVLink_message]:
        """Messages produced by events (acks excluded) since the last drain."""
        for t in self.server.statustexts:
            self.say(t, mavlink.MAV_SEVERITY_INFO)
        self.server.statustexts.clear()
        out, self._outbox = self._outbox, []
        return out

    # =============================================================== boot

    def _finish_boot(self) -> None:
        self.boot_done = True
        self.server.refuse_uploads_with = None
        if self.cfg.airborne:
            self.set_mode(Mode.CRUISE if self.cfg.identity is VehicleIdentity.ARDUPILOT else Mode.FBWB)
        else:
            self.set_mode(Mode.MANUAL)

    # =============================================================== simulation

    def step(self, dt: float) -> None:
        """Advance the simulated aircraft by one fixed step of ``dt`` seconds."""
        self.time += dt
        if not self.boot_done and self.time >= self.cfg.boot_s:
            self._finish_boot()
            self.say(
                "ArduPlane V4.5.7 (sitl_mock)"
                if self.cfg.identity is VehicleIdentity.ARDUPILOT
                else "PX4 v1.15 (sitl_mock)"
            )
        self.mission.follow_uploads()
        s = self.state
        flying = s.airborne or (self.armed and self.nav.kind not in ("stand",))
        if not flying:
            s.airspeed = 0.0
            s.ground_e = s.ground_n = 0.0
            s.turn_rate = s.climb = 0.0
            return
        ratio = self.tas_ratio
        course, alt_cmd, turn_ff = steer(s, self.nav, self.airframe, self.airspeed_target, ratio)
        psi_cmd = heading_for_course(course, ratio * max(s.airspeed, self.airframe.v_min), self.wind)
        integrate(s, self.airframe, psi_cmd, self.airspeed_target, alt_cmd, self.wind, dt, turn_ff,
                  tas_ratio=ratio)
        self._check_progress(dt)
        self._check_fence()

    def _check_progress(self, dt: float) -> None:
        nav = self.nav
        what = progress(self.state, nav, dt, self.airspeed_target, self.airframe, self.loiter_radius)
        if what is Arrival.REACHED:
            self.mission.reached_item(nav.seq)
        elif what is Arrival.LANDED:
            self._landed()
        elif what is not None:
            self.nav = what

    def _landed(self) -> None:
        s = self.state
        s.airborne = False
        s.airspeed = 0.0
        s.alt = 0.0
        self.armed = False
        seq = self.nav.seq
        self.nav = Nav("stand")
        if seq is not None:
            self.mission.reached_item(seq)
        self.say("Landed, disarmed")

    # =============================================================== geofence

    def fence_enabled(self) -> bool:
        """Whether ArduPlane's polygon fence is on (refreshing the shapes after an upload)."""
        if self.cfg.identity is not VehicleIdentity.ARDUPILOT:
            return False
        if self.server.plan_revision != self._fence_revision:
            self._fence_revision = self.server.plan_revision
            self.fence_shapes = fence.shapes(self.server.fence, self.frame)
            self._rally_local = [self.frame.to_local(r.x / 1e7, r.y / 1e7) for r in self.server.rally]
        return (self.params["FENCE_ENABLE"][0] == 1.0
                and as_int(self.params["FENCE_TYPE"][0], 0) & fence.FENCE_TYPE_POLYGON != 0
                and not self.fence_shapes.empty)

    def _check_fence(self) -> None:
        """ArduPlane's fence_check: on a new breach while armed and flying, say so and take
        FENCE_ACTION (RTL; or GUIDED to the nearest rally point with FENCE_RET_RALLY, else
        to the fence return point); say when the breach clears."""
        s = self.state
        if not self.fence_enabled():
            self.fence_breached = self.fence_recovery = False
            return
        breached = self.fence_shapes.breached((s.east, s.north))
        if breached and not self.fence_breached and self.armed and s.airborne:
            self.fence_breached = True
            self.say(f"{fence.POLYGON_NAME} fence breached", mavlink.MAV_SEVERITY_NOTICE)
            action = as_int(self.params["FENCE_ACTION"][0], 0)
            if action == fence.ACTION_RTL:
                self.set_mode(Mode.RTL)
                self.fence_recovery = True
            elif action in (fence.ACTION_GUIDED, fence.ACTION_GUIDED_THROTTLE_PASS):
                here = (s.east, s.north)
                target = (fence.nearest(self._rally_local, here)
                          if self.params["FENCE_RET_RALLY"][0] == 1.0 and self._rally_local else None)
                self.set_mode(Mode.GUIDED)
                self.nav = Nav("loiter", point=target or self.fence_shapes.fence_return_point(self.home_local),
                               alt=self.params["RTL_ALTITUDE"][0], radius=self.loiter_radius)  # fmt: skip
                self.fence_recovery = True
        elif not breached and self.fence_breached:
            self.fence_breached = self.fence_recovery = False
            self.say("Fence breach cleared", mavlink.MAV_SEVERITY_NOTICE)

    def rtl_point(self) -> tuple[float, float]:
        """Where RTL flies: ArduPlane takes the nearest rally point over home."""
        if self.cfg.identity is VehicleIdentity.ARDUPILOT:
            self.fence_enabled()  # refresh the rally points
            return fence.nearest(self._rally_local, (self.state.east, self.state.north)) or self.home_local
        return self.home_local

    # =============================================================== modes and speed

    def set_mode(self, mode: Mode) -> None:
        """Switch to ``mode`` and fly what it means from here."""
        s = self.state
        self.mode = mode
        if mode is Mode.AUTO:
            self.mission.enter_auto()
        elif mode is Mode.RTL:
            self.nav = Nav("waypoint", point=self.rtl_point(), prev=(s.east, s.north),
                           alt=self.params["RTL_ALTITUDE"][0], radius=self.wp_radius)  # fmt: skip
        elif mode in ORBIT_MODES:
            self.nav = (
                orbit_here(s, self.loiter_radius)
                if s.airborne
                else Nav("takeoff", alt=self.params["TKOFF_ALT"][0])
            )
        elif mode is Mode.TAKEOFF:
            self.nav = Nav("takeoff", alt=max(s.alt, self.params["TKOFF_ALT"][0]))
        else:
            self.nav = Nav("straight" if s.airborne else "stand", alt=s.alt)

    def request_mode(self, mode_number: int) -> int:
        """A mode change asked for by the ground station: the MAV_RESULT."""
        try:
            mode = Mode(mode_number)
        except ValueError:
            return mavlink.MAV_RESULT_FAILED
        if mode is Mode.INITIALISING or self.booting:
            return mavlink.MAV_RESULT_FAILED
        if self.fence_recovery and self.fence_breached and mode is not self.mode:
            # ArduPlane's FENCE_OPTIONS default (bit 0): no mode change while recovering
            self.say(f"Mode change to {mode.name} denied, in fence recovery", mavlink.MAV_SEVERITY_NOTICE)
            return mavlink.MAV_RESULT_FAILED
        if mode is not self.mode:
            self.set_mode(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def change_speed(self, speed_type: float, speed: float) -> bool:
        """DO_CHANGE_SPEED (command or mission item): a new airspeed target within the limits."""
        if not (math.isfinite(speed_type) and math.isfinite(speed)):
            return False
        if as_int(speed_type) == 0:
            if speed == -2.0:
                self.airspeed_target = self.params["AIRSPEED_CRUISE"][0]
                return True
            if speed == -1.0:
                return True
            lo, hi = self.params["AIRSPEED_MIN"][0], self.params["AIRSPEED_MAX"][0]
            if lo <= speed <= hi:
                self.airspeed_target = float(speed)
                self.say(f"Set airspeed {speed:.1f} m/s")
                return True
            self.say(f"Airspeed {speed:g} m/s outside [{lo:g}, {hi:g}]: ignored",
                     mavlink.MAV_SEVERITY_WARNING)  # fmt: skip
            return False
        if as_int(speed_type) == 1:
            self.say(f"Set groundspeed {speed:g}")
            return True
        return False

    # =============================================================== inputs

    def handle(self, msg: mavlink.MAVLink_message, now: float) -> list[mavlink.MAVLink_message]:
        """React to one received message; return the direct replies."""
        kind = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            return []
        tcomp = getattr(msg, "target_component", None)
        if tcomp is not None and kind != "SET_MODE" and tcomp not in (0, self.compid):
            return []
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind.startswith("MISSION_") and kind not in ("MISSION_SET_CURRENT", "MISSION_CURRENT"):
            return self.server.receive(msg, now)
        if kind == "MISSION_SET_CURRENT":
            # Like ArduPilot, echo the very seq asked for as the acknowledgement (even a DO
            # item that is run at once); the streamed MISSION_CURRENT then shows the nav item.
            if self.mission.jump_to(int(msg.seq)):
                return [self.mission.mission_current(int(msg.seq))]
            self.say(f"Mission item {msg.seq} does not exist", mavlink.MAV_SEVERITY_WARNING)
            return [self.mission.mission_current()]
        if kind == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            return commands.run(self, commands.Command(msg.command, params), peer)
        if kind == "COMMAND_INT":
            glob = msg.frame in GLOBAL_FRAMES
            params = (msg.param1, msg.param2, msg.param3, msg.param4,
                      msg.x / 1e7 if glob else float(msg.x), msg.y / 1e7 if glob else float(msg.y), msg.z)  # fmt: skip
            amsl = msg.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
            return commands.run(self, commands.Command(msg.command, params, alt_amsl=amsl), peer)
        if kind == "SET_MODE":
            return [self._set_mode_message(msg, peer)]
        if kind == "PARAM_REQUEST_READ":
            return self._param_protocol.read(msg)
        if kind == "PARAM_REQUEST_LIST":
            return self._param_protocol.list_all()
        if kind == "PARAM_SET":
            replies, changed = self._param_protocol.set(msg)
            if changed == "AIRSPEED_MIN":
                self.airframe = replace(self.airframe, v_min=self.params[changed][0])
            elif changed == "AIRSPEED_MAX":
                self.airframe = replace(self.airframe, v_max=self.params[changed][0])
            return replies
        return []

    def _set_mode_message(self, msg, peer: tuple[int, int]) -> mavlink.MAVLink_message:
        """SET_MODE (the deprecated message): answered with a COMMAND_ACK, as ArduPilot does."""
        cm = int(msg.custom_mode)
        if self.cfg.identity is VehicleIdentity.PX4:
            main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
        else:
            main, sub = cm, 0
        mode = decode_mode(self.cfg.identity, as_int(msg.base_mode, 0), as_int(main), as_int(sub))
        result = mavlink.MAV_RESULT_UNSUPPORTED if mode is None else self.request_mode(mode)
        return mavlink.MAVLink_command_ack_message(mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, *peer)

    def note_unsigned(self, msg_id: int, now: float) -> None:
        """A message dropped for a missing or wrong signature: count it, say so (at most 1/s)."""
        self.signing_rejections += 1
        if now - self._last_signing_text >= 1.0:
            self._last_signing_text = now
            name = (
                mavlink.mavlink_map[msg_id].msgname
                if msg_id in mavlink.mavlink_map
                else str(msg_id)
            )
            self.say(f"Rejected unsigned/badly signed {name}", mavlink.MAV_SEVERITY_WARNING)

    def note_error(self, err: Exception) -> None:
        """A message that made the handler fail: count it, say so once, keep serving."""
        self.errors += 1
        if self.errors == 1:
            self.say(
                f"Ignored a malformed message ({type(err).__name__})", mavlink.MAV_SEVERITY_WARNING
            )

    def poll(self, now: float) -> list[mavlink.MAVLink_message]:
        """Mission transfer re-requests and give-up, on the link clock."""
        return self.server.poll(now)

    # =============================================================== telemetry

    def telemetry(self) -> list[mavlink.MAVLink_message]:
        """Stream messages due at the current simulated time."""
        t = self.time
        due = []
        for name, interval in self.intervals.items():
            at = self.next_due.get(name, t)
            if t + 1e-9 >= at:
                due.append(name)
                # keep the schedule on the grid, but never try to catch up a backlog
                self.next_due[name] = max(at + interval, t)
        if not due:
            return []
        snap = self.telemetry_snapshot(positioned=not telemetry.POSITIONED.isdisjoint(due))
        return [telemetry.MESSAGES[name](snap) for name in due]

    def telemetry_snapshot(self, positioned: bool = True) -> telemetry.TelemetrySnapshot:
        """What the telemetry shows now; latitude and longitude (the one costly conversion)
        left NaN unless ``positioned`` (for messages that do not show them)."""
        s, nav = self.state, self.nav
        lat, lon = self.frame.to_global(s.east, s.north) if positioned else (math.nan, math.nan)
        return telemetry.TelemetrySnapshot(
            system_id=self.sysid, identity=self.cfg.identity, time_s=self.time, booting=self.booting,
            armed=self.armed, mode=self.mode, lat=lat, lon=lon, alt=s.alt, ground_e=s.ground_e,
            ground_n=s.ground_n, groundspeed=s.groundspeed, airspeed=s.airspeed, climb=s.climb,
            turn_rate=s.turn_rate, psi=s.psi, heading_deg=s.heading_deg, airborne=s.airborne,
            v_max=self.airframe.v_max, nav_kind=nav.kind, nav_alt=nav.alt, home_lat=self.home_lat,
            home_lon=self.home_lon, home_alt_amsl=self.home_alt_amsl, home_local=self.home_local,
            mission_current=self.mission.status(),
        )  # fmt: skip

    def message(self, name: str) -> mavlink.MAVLink_message:
        """The named telemetry message for the current state (see :mod:`sitl_mock.telemetry`)."""
        return telemetry.MESSAGES[name](self.telemetry_snapshot())
