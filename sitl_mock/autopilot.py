"""One simulated autopilot: modes, commands, parameters, mission execution, telemetry.

Pure apart from reading its inputs: the fleet's loop feeds it received MAVLink
messages (``handle``), advances it by fixed steps of simulated time (``step``)
and collects what it has to say (``telemetry``, ``drain``). Everything it sends
is a pymavlink message object; the fleet packs and transmits it. Protocol
timeouts of the mission transfer run on the link clock (``poll(now)``), since
the peer on the other end is a ground station on the wall clock.

Mode numbers are ArduPlane's; with ``Identity.PX4`` the heartbeat reports
MAV_AUTOPILOT_PX4 with PX4's main/sub mode encoding, no home item, and
atomic uploads by default.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import fence, telemetry
from sitl_mock.geo import LocalFrame
from sitl_mock.mission_server import (
    GLOBAL_FRAMES,
    MissionItem,
    MissionServer,
    UploadMode,
    ardupilot_storage,
    px4_refusal,
    px4_storage,
)
from sitl_mock.vehicle import (
    AircraftState,
    Airframe,
    eas2tas,
    heading_for_course,
    integrate,
    leg_progress,
    orbit_course,
    track_line,
    wrap_pi,
)

MAV_CMD_NAV_LAST = 95  # commands below this are NAV commands (mavlink.io convention)


class Identity(enum.Enum):
    """Which autopilot the mock presents itself as."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class Mode(enum.IntEnum):
    """Flight modes, numbered as ArduPlane numbers its custom_mode."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    FBWA = 5
    FBWB = 6
    CRUISE = 7
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15
    INITIALISING = 16


_ORBIT_MODES = {Mode.CIRCLE, Mode.LOITER, Mode.GUIDED}

# PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31.
_PX4_MAIN_MANUAL, _PX4_MAIN_POSCTL, _PX4_MAIN_AUTO, _PX4_MAIN_STABILIZED = 1, 3, 4, 7
_PX4_SUB = {"TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5}
_PX4_OF_MODE = {
    Mode.MANUAL: (_PX4_MAIN_MANUAL, 0),
    Mode.STABILIZE: (_PX4_MAIN_STABILIZED, 0),
    Mode.FBWA: (_PX4_MAIN_STABILIZED, 0),
    Mode.FBWB: (_PX4_MAIN_POSCTL, 0),
    Mode.CRUISE: (_PX4_MAIN_POSCTL, 0),
    Mode.AUTO: (_PX4_MAIN_AUTO, _PX4_SUB["MISSION"]),
    Mode.RTL: (_PX4_MAIN_AUTO, _PX4_SUB["RTL"]),
    Mode.LOITER: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.CIRCLE: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.GUIDED: (_PX4_MAIN_AUTO, _PX4_SUB["LOITER"]),
    Mode.TAKEOFF: (_PX4_MAIN_AUTO, _PX4_SUB["TAKEOFF"]),
    Mode.INITIALISING: (0, 0),
}
_MODE_OF_PX4 = {v: k for k, v in reversed(list(_PX4_OF_MODE.items()))}


def as_int(x: float, default: int = -1) -> int:
    """A float parameter as an integer; NaN, infinities and absurd magnitudes give ``default``."""
    if not math.isfinite(x) or abs(x) > 2**31:
        return default
    return int(x)


def px4_custom_mode(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


_PARAM_INT16 = mavlink.MAV_PARAM_TYPE_INT16
_PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
_PARAM_INT8 = mavlink.MAV_PARAM_TYPE_INT8
#: struct codes of the integer parameter types (PX4's bytewise encoding)
_INT_CODES = {mavlink.MAV_PARAM_TYPE_INT8: "<b", mavlink.MAV_PARAM_TYPE_UINT8: "<B",
              mavlink.MAV_PARAM_TYPE_INT16: "<h", mavlink.MAV_PARAM_TYPE_UINT16: "<H",
              mavlink.MAV_PARAM_TYPE_INT32: "<i", mavlink.MAV_PARAM_TYPE_UINT32: "<I"}
_PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
#: PX4's names of the airspeed parameters (the mock keeps ArduPilot's inside).
_PX4_NAMES = {"FW_AIRSPD_MIN": "AIRSPEED_MIN", "FW_AIRSPD_MAX": "AIRSPEED_MAX",
              "FW_AIRSPD_TRIM": "AIRSPEED_CRUISE"}
#: PX4's MIS_TKO_LAND_REQ: which of takeoff / landing a mission must hold to be started.
PX4_LANDING_PARAM = "MIS_TKO_LAND_REQ"
#: Accepted ranges for PARAM_SET (a value outside is refused and the old one reported).
_PARAM_RANGES = {
    "AIRSPEED_MIN": (1.0, 200.0), "AIRSPEED_MAX": (1.0, 200.0), "AIRSPEED_CRUISE": (1.0, 200.0),
    "WP_RADIUS": (1.0, 32767.0), "WP_LOITER_RAD": (1.0, 32767.0),
    "RTL_ALTITUDE": (-1.0, 10000.0), "TKOFF_ALT": (0.0, 10000.0), PX4_LANDING_PARAM: (0.0, 5.0),
}  # fmt: skip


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


@dataclass
class VehicleConfig:
    """Everything fixed about one simulated vehicle at start-up."""

    system_id: int
    frame: LocalFrame
    start: tuple[float, float] = (0.0, 0.0)  # metres east/north of the frame origin
    heading_deg: float = 0.0  # compass
    airframe: Airframe = field(default_factory=Airframe)
    airborne: bool = False
    altitude_m: float = 100.0  # above home, for an airborne start
    identity: Identity = Identity.ARDUPILOT
    upload_mode: UploadMode | None = None  # None: follow the identity
    #: request items with the legacy MISSION_REQUEST; None: as the autopilot does (ArduPlane 4.x
    #: always does, PX4 asks with MISSION_REQUEST_INT)
    legacy_requests: bool | None = None
    boot_s: float = 3.0
    wind: tuple[float, float] = (0.0, 0.0)  # east, north m/s
    wp_radius_m: float = 90.0
    loiter_radius_m: float = 80.0
    rtl_altitude_m: float = 100.0
    takeoff_alt_m: float = 50.0
    component_id: int = 1
    #: the air's temperature for EAS2TAS (vehicle.eas2tas); None: true airspeed = commanded.
    #: ARDUPLANE_SITL_AIR_C is what ArduPlane SITL's barometer shows.
    air_temperature_c: float | None = None
    #: seconds from power-on until arming is allowed (the EKF settling after boot). None: as
    #: the identity's autopilot (ArduPilot: ARDUPLANE_PREARM_S), or at once for a vehicle that
    #: boots at once (``boot_s`` 0, as tests use) or starts airborne
    prearm_s: float | None = None
    #: PX4 only: MIS_TKO_LAND_REQ at boot (2, "require a landing", as PX4's fixed-wing defaults)
    px4_landing_required: int = 2

    def __post_init__(self) -> None:
        self.identity = Identity(self.identity)  # also accepts "ardupilot" / "px4"
        if self.legacy_requests is None:
            self.legacy_requests = self.identity is Identity.ARDUPILOT
        if self.prearm_s is None:
            settles = self.identity is Identity.ARDUPILOT and self.boot_s > 0 and not self.airborne
            self.prearm_s = max(self.boot_s, ARDUPLANE_PREARM_S) if settles else self.boot_s
        if self.upload_mode is not None:
            self.upload_mode = UploadMode(self.upload_mode)


#: ArduPlane 4.7 SITL refuses to arm for about 22 s after power-on (measured at speedup 1:
#: "Arm: GPS 1: Bad fix", "Arm: AHRS: waiting for home", ... until "AHRS: EKF3 active" at 20 s),
#: while it takes uploads after 1-2 s.
ARDUPLANE_PREARM_S = 20.0
#: What it says meanwhile, in turn.
ARDUPLANE_PREARM_TEXTS = ("Arm: AHRS: waiting for home", "Arm: GPS 1: Bad fix", "Arm: Gyros inconsistent")

#: ArduPlane SITL's air (measured: in still air at 704 m AMSL it flies 23.07 m/s over the ground
#: at 21.57 m/s indicated, EAS2TAS 1.0695, which the standard atmosphere's pressure there gives
#: at 29.7 degC). ArduPlane commands and reports equivalent airspeed; so does the mock.
ARDUPLANE_SITL_AIR_C = 29.7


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
    mission: tuple[MissionItem, ...]
    reached: tuple[int, ...]
    reached_at: dict[int, float]  # item -> simulated time it was last reached
    reached_odometer: dict[int, float]  # item -> ground distance flown when it was last reached


class Autopilot:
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
        self.params: dict[str, tuple[float, int]] = {
            "AIRSPEED_MIN": (self.airframe.v_min, _PARAM_REAL32),
            "AIRSPEED_MAX": (self.airframe.v_max, _PARAM_REAL32),
            "AIRSPEED_CRUISE": (self.airframe.cruise_speed, _PARAM_REAL32),
            "WP_RADIUS": (float(cfg.wp_radius_m), _PARAM_INT16),
            "WP_LOITER_RAD": (float(cfg.loiter_radius_m), _PARAM_INT16),
            "RTL_ALTITUDE": (float(cfg.rtl_altitude_m), _PARAM_REAL32),
            "TKOFF_ALT": (float(cfg.takeoff_alt_m), _PARAM_REAL32),
            "SYSID_THISMAV": (float(cfg.system_id), _PARAM_INT8),
        }
        if cfg.identity is Identity.ARDUPILOT:  # ArduPlane's fence parameters and defaults
            self.params.update({
                "FENCE_ENABLE": (0.0, _PARAM_INT8), "FENCE_TYPE": (float(fence.FENCE_TYPE_POLYGON), _PARAM_INT8),
                "FENCE_ACTION": (float(fence.ACTION_RTL), _PARAM_INT8), "FENCE_RET_RALLY": (0.0, _PARAM_INT8),
            })  # fmt: skip
        else:  # PX4's geofence action (2: hold)
            self.params["GF_ACTION"] = (2.0, mavlink.MAV_PARAM_TYPE_INT32)
        self.fence_shapes = fence.Shapes()
        self.fence_breached = False
        self.fence_recovery = False  # a breach action is under way (mode changes refused)
        self._fence_revision = -1
        self._rally_local: list[tuple[float, float]] = []
        if cfg.identity is Identity.PX4:
            self.params[PX4_LANDING_PARAM] = (float(cfg.px4_landing_required), _PARAM_INT32)
        self._mission_check: tuple[int, str | None] | None = None  # PX4: (revision, refusal)
        self.airspeed_target = self.airframe.cruise_speed
        if cfg.airborne:
            self.state.alt = cfg.altitude_m
            self.state.airspeed = self.airspeed_target
            self.state.airborne = True
            self.armed = True
        upload_mode = cfg.upload_mode or (
            UploadMode.ATOMIC if cfg.identity is Identity.PX4 else UploadMode.IN_PLACE
        )
        self.server = MissionServer(
            self.sysid,
            self.compid,
            upload_mode=upload_mode,
            home=self._home_item if cfg.identity is Identity.ARDUPILOT else None,
            legacy_requests=cfg.legacy_requests,
            may_clear=lambda: self.mode is not Mode.AUTO,
            current=self._flagged_seq,
            storage=ardupilot_storage if cfg.identity is Identity.ARDUPILOT else px4_storage,
            refuse=px4_refusal if cfg.identity is Identity.PX4 else None,
        )
        self.first_seq = 1 if cfg.identity is Identity.ARDUPILOT else 0
        self.current_seq = self.first_seq
        self.mission_revision = self.server.revision
        self.mission_started = False
        self.mission_complete = False
        self.jump_counts: dict[int, int] = {}
        self.reached: list[int] = []
        self.reached_at: dict[int, float] = {}
        self.reached_odometer: dict[int, float] = {}
        self.mode = Mode.INITIALISING
        self.nav = Nav("straight" if cfg.airborne else "stand", alt=self.state.alt)
        if self.boot_done:
            self._finish_boot()
        else:
            self.server.refuse_uploads_with = mavlink.MAV_MISSION_NO_SPACE
        self.intervals = dict(telemetry.DEFAULT_INTERVALS)
        self.next_due = dict.fromkeys(self.intervals, 0.0)
        self._outbox: list[mavlink.MAVLink_message] = []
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

    def snapshot(self) -> Snapshot:
        s = self.state
        lat, lon = self.frame.to_global(s.east, s.north)
        return Snapshot(
            system_id=self.sysid, time_s=self.time, east=s.east, north=s.north, alt=s.alt,
            lat=lat, lon=lon, heading_deg=s.heading_deg, airspeed=s.airspeed,
            groundspeed=s.groundspeed, airspeed_target=self.airspeed_target, mode=self.mode,
            armed=self.armed, airborne=s.airborne, booting=self.booting,
            current_seq=self.current_seq, odometer_m=s.odometer, mission=tuple(self.server.items),
            reached=tuple(self.reached), reached_at=dict(self.reached_at),
            reached_odometer=dict(self.reached_odometer),
        )  # fmt: skip

    def _flagged_seq(self) -> int:
        """The item a download marks ``current = 1``: ArduPilot marks the nav command it is
        executing (none before the mission runs), PX4 its current index."""
        if self.cfg.identity is Identity.PX4:
            return self.current_seq
        running = self.mode is Mode.AUTO and self.mission_started and not self.mission_complete
        return self.current_seq if running else -1

    def _home_item(self) -> MissionItem:
        return MissionItem(
            seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT,
            current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
            x=round(self.home_lat * 1e7), y=round(self.home_lon * 1e7),
            z=float(self.home_alt_amsl),
        )  # fmt: skip

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self._outbox.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def drain(self) -> list[mavlink.MAVLink_message]:
        """Messages produced by events (acks excluded) since the last drain."""
        for t in self.server.statustexts:
            self._text(t, mavlink.MAV_SEVERITY_INFO)
        self.server.statustexts.clear()
        out, self._outbox = self._outbox, []
        return out

    # =============================================================== boot

    def _finish_boot(self) -> None:
        self.boot_done = True
        self.server.refuse_uploads_with = None
        if self.cfg.airborne:
            self._set_mode(Mode.CRUISE if self.cfg.identity is Identity.ARDUPILOT else Mode.FBWB)
        else:
            self._set_mode(Mode.MANUAL)

    # =============================================================== simulation

    def step(self, dt: float) -> None:
        """Advance the simulated aircraft by one fixed step of ``dt`` seconds."""
        self.time += dt
        if not self.boot_done and self.time >= self.cfg.boot_s:
            self._finish_boot()
            self._text(
                "ArduPlane V4.5.7 (sitl_mock)"
                if self.cfg.identity is Identity.ARDUPILOT
                else "PX4 v1.15 (sitl_mock)"
            )
        if self.server.revision != self.mission_revision:
            self._mission_changed()
        s = self.state
        flying = s.airborne or (self.armed and self.nav.kind not in ("stand",))
        if not flying:
            s.airspeed = 0.0
            s.ground_e = s.ground_n = 0.0
            s.turn_rate = s.climb = 0.0
            return
        course, alt_cmd, turn_ff = self._guidance()
        ratio = self.tas_ratio
        psi_cmd = heading_for_course(course, ratio * max(s.airspeed, self.airframe.v_min), self.wind)
        integrate(s, self.airframe, psi_cmd, self.airspeed_target, alt_cmd, self.wind, dt, turn_ff,
                  tas_ratio=ratio)
        self._check_progress(dt)
        self._check_fence()

    # =============================================================== geofence

    def _fence_enabled(self) -> bool:
        if self.cfg.identity is not Identity.ARDUPILOT:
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
        if not self._fence_enabled():
            self.fence_breached = self.fence_recovery = False
            return
        breached = self.fence_shapes.breached((s.east, s.north))
        if breached and not self.fence_breached and self.armed and s.airborne:
            self.fence_breached = True
            self._text(f"{fence.POLYGON_NAME} fence breached", mavlink.MAV_SEVERITY_NOTICE)
            action = as_int(self.params["FENCE_ACTION"][0], 0)
            if action == fence.ACTION_RTL:
                self._set_mode(Mode.RTL)
                self.fence_recovery = True
            elif action in (fence.ACTION_GUIDED, fence.ACTION_GUIDED_THROTTLE_PASS):
                here = (s.east, s.north)
                target = (fence.nearest(self._rally_local, here)
                          if self.params["FENCE_RET_RALLY"][0] == 1.0 and self._rally_local else None)
                self._set_mode(Mode.GUIDED)
                self.nav = Nav("loiter", point=target or self.fence_shapes.fence_return_point(self.home_local),
                               alt=self.params["RTL_ALTITUDE"][0], radius=self.loiter_radius)  # fmt: skip
                self.fence_recovery = True
        elif not breached and self.fence_breached:
            self.fence_breached = self.fence_recovery = False
            self._text("Fence breach cleared", mavlink.MAV_SEVERITY_NOTICE)

    def _rtl_point(self) -> tuple[float, float]:
        """Where RTL flies: ArduPlane takes the nearest rally point over home."""
        if self.cfg.identity is Identity.ARDUPILOT:
            self._fence_enabled()  # refresh the rally points
            return fence.nearest(self._rally_local, (self.state.east, self.state.north)) or self.home_local
        return self.home_local

    def _guidance(self) -> tuple[float, float, float]:
        """Desired ground course, altitude and feed-forward turn rate for the current Nav."""
        s, nav = self.state, self.nav
        lookahead = max(100.0, 3.0 * max(s.airspeed, self.airframe.v_min))
        if nav.kind in ("waypoint", "land") and nav.point is not None:
            prev = nav.prev if nav.prev is not None else (s.east, s.north)
            return track_line(s.east, s.north, prev, nav.point, lookahead), nav.alt, 0.0
        if nav.kind == "loiter" and nav.point is not None:
            radius = self._orbit_radius(nav)
            course = orbit_course(s.east, s.north, nav.point, radius, nav.clockwise)
            d = math.hypot(s.east - nav.point[0], s.north - nav.point[1])
            ff = self.tas_ratio * s.airspeed / radius if d < 2 * radius else 0.0
            return course, nav.alt, -ff if nav.clockwise else ff
        ground_course = math.atan2(s.ground_n, s.ground_e) if s.groundspeed > 0.1 else s.psi
        return ground_course, nav.alt, 0.0  # straight (and climbing, for a takeoff)

    @property
    def tas_ratio(self) -> float:
        """True over equivalent airspeed where the vehicle flies now (1 without a temperature)."""
        temp = self.cfg.air_temperature_c
        return 1.0 if temp is None else eas2tas(self.home_alt_amsl + self.state.alt, temp)

    def _orbit_radius(self, nav: Nav) -> float:
        """The loiter radius flown: as asked, but never tighter than the turn rate allows."""
        v = max(self.state.airspeed, self.airspeed_target, self.airframe.v_min)
        return max(nav.radius, 1.15 * self.airframe.turn_radius(v))

    def _check_progress(self, dt: float) -> None:
        s, nav = self.state, self.nav
        if nav.kind == "takeoff":
            if s.alt >= nav.alt - 1.0:
                if nav.seq is not None:
                    self._reached(nav.seq)
                else:  # TAKEOFF mode: loiter once at altitude
                    self.nav = self._orbit_here(nav.alt)
            return
        if nav.kind in ("waypoint", "land") and nav.point is not None:
            prev = nav.prev if nav.prev is not None else nav.point
            p = leg_progress(s.east, s.north, prev, nav.point)
            dist = math.hypot(nav.point[0] - s.east, nav.point[1] - s.north)
            if nav.kind == "land":
                if dist <= nav.radius or nav.alt == 0.0:
                    nav.alt = 0.0
                    if s.alt <= 0.5:
                        self._landed()
                return
            if dist <= nav.radius or (p.length > 0 and p.along >= p.length):
                if nav.seq is not None:
                    self._reached(nav.seq)
                else:  # RTL: circle home
                    self.nav = Nav("loiter", point=nav.point, alt=nav.alt,
                                   radius=self.loiter_radius, clockwise=True)  # fmt: skip
            return
        if nav.kind == "loiter" and nav.point is not None:
            d = math.hypot(s.east - nav.point[0], s.north - nav.point[1])
            gamma = math.atan2(s.north - nav.point[1], s.east - nav.point[0])
            if nav.arrived or d <= self._orbit_radius(nav) * 1.1 + 5.0:
                nav.arrived = True  # like ArduPlane, time and turns count from first arrival
                nav.on_circle_time += dt
                if nav.last_gamma is not None:
                    nav.turned += abs(wrap_pi(gamma - nav.last_gamma))
                nav.last_gamma = gamma
            if nav.seq is None:
                return
            timed_out = nav.loiter_seconds is not None and nav.on_circle_time >= nav.loiter_seconds
            turned = nav.loiter_turns is not None and nav.turned >= 2 * math.pi * nav.loiter_turns
            if timed_out or turned:
                self._reached(nav.seq)

    def _landed(self) -> None:
        s = self.state
        s.airborne = False
        s.airspeed = 0.0
        s.alt = 0.0
        self.armed = False
        seq = self.nav.seq
        self.nav = Nav("stand")
        if seq is not None:
            self._reached(seq)
        self._text("Landed, disarmed")

    # =============================================================== mission execution

    def _items(self) -> list[MissionItem]:
        return self.server.items

    def px4_mission_refusal(self) -> str | None:
        """PX4 only: why the stored mission may not be started under MIS_TKO_LAND_REQ (None:
        it may). As PX4 v1.15, the mission is judged when it changes, with the parameter as it
        is then (a later parameter change does not re-judge it), and the verdict is said once."""
        if self.cfg.identity is not Identity.PX4:
            return None
        if self._mission_check is None or self._mission_check[0] != self.server.revision:
            items = self._items()
            takeoff = any(it.command == mavlink.MAV_CMD_NAV_TAKEOFF for it in items)
            landing = any(it.command == mavlink.MAV_CMD_NAV_LAND for it in items)
            rule = as_int(self.params[PX4_LANDING_PARAM][0], 0)
            if rule == 5:
                rule = 4 if not self.state.airborne else 2
            why = None
            if items and rule in (1, 3) and not takeoff:
                why = "Mission rejected: Takeoff waypoint required."
            elif items and rule in (2, 3) and not landing:
                why = "Mission rejected: Landing waypoint/pattern required."
            elif items and rule == 4 and takeoff != landing:
                why = "Mission rejected: Add Landing item or remove Takeoff."
            self._mission_check = (self.server.revision, why)
            if why:
                self._text(why, mavlink.MAV_SEVERITY_CRITICAL)
        return self._mission_check[1]

    def _mission_changed(self) -> None:
        self.mission_revision = self.server.revision
        self.px4_mission_refusal()
        self.jump_counts.clear()
        n = len(self._items())
        if self.mode is Mode.AUTO and self.nav.seq is not None:
            if self.current_seq < n:
                self._activate(self.current_seq, prev=self.nav.prev)
            else:
                self._mission_done()
        else:
            self.current_seq = self.first_seq
            self.mission_started = False
            self.mission_complete = False

    def _item_point(self, item: MissionItem) -> tuple[float, float] | None:
        if item.frame in GLOBAL_FRAMES:
            if item.x == 0 and item.y == 0:
                return None
            return self.frame.to_local(item.x / 1e7, item.y / 1e7)
        return None

    def _item_alt(self, item: MissionItem) -> float:
        if item.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            return item.z - self.home_alt_amsl
        return item.z

    def _reached(self, seq: int) -> None:
        self.reached.append(seq)
        self.reached_at[seq] = self.time
        self.reached_odometer[seq] = self.state.odometer
        self._outbox.append(mavlink.MAVLink_mission_item_reached_message(seq))
        point = self.nav.point
        self._activate(
            seq + 1, prev=point if point is not None else (self.state.east, self.state.north)
        )

    def _activate(self, seq: int, prev: tuple[float, float] | None) -> None:
        """Make ``seq`` the current item: run DO items at once, stop at the next NAV item."""
        items = self._items()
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
                    self.nav = nav
                    self._outbox.append(self.mission_current())
                    return
                self._outbox.append(mavlink.MAVLink_mission_item_reached_message(seq))
                seq += 1
                continue
            if seq < self.first_seq:
                seq = self.first_seq
                continue
            jump = self._run_do_item(seq, item)
            self.reached.append(seq)
            self.reached_at[seq] = self.time
            self.reached_odometer[seq] = self.state.odometer
            self._outbox.append(mavlink.MAVLink_mission_item_reached_message(seq))
            seq = jump if jump is not None else seq + 1
        self._mission_done()

    def _run_do_item(self, seq: int, item: MissionItem) -> int | None:
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(item.param1, item.param2)
        elif item.command == mavlink.MAV_CMD_DO_JUMP:
            target, repeat = as_int(item.param1), as_int(item.param2)
            done = self.jump_counts.get(seq, 0)
            if 0 <= target < len(self._items()) and (repeat < 0 or done < repeat):
                self.jump_counts[seq] = done + 1
                return target
        return None

    def _nav_for(self, item: MissionItem, prev: tuple[float, float] | None) -> Nav | None:
        s = self.state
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
                else self.loiter_radius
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
            return Nav("waypoint", point=self._rtl_point(), prev=here,
                       alt=self.params["RTL_ALTITUDE"][0], radius=self.wp_radius, seq=item.seq)  # fmt: skip
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return Nav("land", point=point or here, prev=prev or here, alt=alt,
                       radius=self.wp_radius, seq=item.seq)  # fmt: skip
        if point is None:
            return None
        radius = (
            item.param2
            if cmd == mavlink.MAV_CMD_NAV_WAYPOINT and item.param2 > 0
            else self.wp_radius
        )
        return Nav("waypoint", point=point, prev=prev or here, alt=alt, radius=radius, seq=item.seq)

    def _mission_done(self) -> None:
        self.mission_complete = True
        if self.mode is Mode.AUTO:
            if self.cfg.identity is Identity.ARDUPILOT:
                self._text("Mission complete, changing mode to RTL")
                self._set_mode(Mode.RTL)
            else:
                self._set_mode(Mode.LOITER)
        self._outbox.append(self.mission_current())

    def _jump_to(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: in AUTO, fly ``seq`` now; otherwise start there later."""
        n = len(self._items())
        if seq == 0 and self.first_seq == 1:
            seq = 1
        if not 0 <= seq < n:
            return False
        if self.mode is Mode.AUTO and self.armed:
            items = self._items()
            prev_nav = max((i for i in range(self.first_seq, seq) if items[i].command < MAV_CMD_NAV_LAST),
                           default=None)  # fmt: skip
            here = (self.state.east, self.state.north)
            prev = self.nav.point if prev_nav is not None and self.nav.seq == prev_nav else here
            self._activate(seq, prev=prev)
        else:
            self.current_seq = seq
            self.mission_started = True
            self.mission_complete = False
        return True

    def mission_current(self, seq: int | None = None) -> mavlink.MAVLink_message:
        """MISSION_CURRENT for the current item (or, echoing a MISSION_SET_CURRENT, ``seq``)."""
        n = len(self._items())
        total = max(0, n - self.first_seq)
        if total == 0:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            state = mavlink.MISSION_STATE_COMPLETE
        elif self.mode is Mode.AUTO:
            state = mavlink.MISSION_STATE_ACTIVE
        elif self.mission_started:
            state = mavlink.MISSION_STATE_PAUSED
        else:
            state = mavlink.MISSION_STATE_NOT_STARTED
        mode = 1 if self.mode is Mode.AUTO else 2
        return mavlink.MAVLink_mission_current_message(
            self.current_seq if seq is None else seq, total if n else 65535, state, mode
        )

    # =============================================================== modes

    def _orbit_here(self, alt: float | None = None) -> Nav:
        s = self.state
        return Nav("loiter", point=(s.east, s.north), alt=s.alt if alt is None else alt,
                   radius=self.loiter_radius, clockwise=True)  # fmt: skip

    def _set_mode(self, mode: Mode) -> None:
        s = self.state
        self.mode = mode
        if mode is Mode.AUTO:
            if self.mission_complete or not self.mission_started:
                self.current_seq = self.first_seq
            self._activate(self.current_seq, prev=(s.east, s.north))
        elif mode is Mode.RTL:
            self.nav = Nav("waypoint", point=self._rtl_point(), prev=(s.east, s.north),
                           alt=self.params["RTL_ALTITUDE"][0], radius=self.wp_radius)  # fmt: skip
        elif mode in _ORBIT_MODES:
            self.nav = (
                self._orbit_here()
                if s.airborne
                else Nav("takeoff", alt=self.params["TKOFF_ALT"][0])
            )
        elif mode is Mode.TAKEOFF:
            self.nav = Nav("takeoff", alt=max(s.alt, self.params["TKOFF_ALT"][0]))
        else:
            self.nav = Nav("straight" if s.airborne else "stand", alt=s.alt)

    def _request_mode(self, mode_number: int) -> int:
        try:
            mode = Mode(mode_number)
        except ValueError:
            return mavlink.MAV_RESULT_FAILED
        if mode is Mode.INITIALISING or self.booting:
            return mavlink.MAV_RESULT_FAILED
        if self.fence_recovery and self.fence_breached and mode is not self.mode:
            # ArduPlane's FENCE_OPTIONS default (bit 0): no mode change while recovering
            self._text(f"Mode change to {mode.name} denied, in fence recovery", mavlink.MAV_SEVERITY_NOTICE)
            return mavlink.MAV_RESULT_FAILED
        if mode is not self.mode:
            self._set_mode(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _decode_mode(
        self, base_mode: float, custom_main: float, custom_sub: float = 0.0
    ) -> int | None:
        """ArduPlane custom mode number from SET_MODE / DO_SET_MODE fields, or None."""
        if not (as_int(base_mode, 0) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return None
        if self.cfg.identity is Identity.PX4:
            mode = _MODE_OF_PX4.get((as_int(custom_main), as_int(custom_sub)))
            if mode is None and as_int(custom_main) in (_PX4_MAIN_POSCTL, _PX4_MAIN_STABILIZED):
                mode = Mode.CRUISE
            return None if mode is None else int(mode)
        return as_int(custom_main)

    # =============================================================== commands

    def _reposition(self, p: list[float], alt_amsl: bool) -> int:
        """MAV_CMD_DO_REPOSITION (ArduPlane): in GUIDED, or with the change-mode flag, loiter there.

        param2 bit 0 asks for GUIDED; param3 is the loiter radius (negative: counter-clockwise);
        x/y latitude/longitude, z altitude (relative unless the frame is MAV_FRAME_GLOBAL[_INT]).
        """
        lat, lon, alt = p[4], p[5], p[6]
        if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
            return mavlink.MAV_RESULT_DENIED
        if self.booting or not self.state.airborne:
            return mavlink.MAV_RESULT_FAILED
        if self.mode is not Mode.GUIDED and not as_int(p[1], 0) & 1:
            return mavlink.MAV_RESULT_FAILED
        if self._fence_enabled() and self.fence_shapes.breached(self.frame.to_local(lat, lon)):
            return mavlink.MAV_RESULT_DENIED  # ArduPlane 4.7: a destination outside the fence
        if self.mode is not Mode.GUIDED:
            self._set_mode(Mode.GUIDED)
        if not math.isfinite(alt):
            alt = self.state.alt
        elif alt_amsl:
            alt -= self.home_alt_amsl
        radius = p[2] if math.isfinite(p[2]) and p[2] != 0 else self.loiter_radius
        self.nav = Nav("loiter", point=self.frame.to_local(lat, lon), alt=alt, radius=abs(radius),
                       clockwise=radius > 0)  # fmt: skip
        return mavlink.MAV_RESULT_ACCEPTED

    def _change_speed(self, speed_type: float, speed: float) -> bool:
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
                self._text(f"Set airspeed {speed:.1f} m/s")
                return True
            self._text(f"Airspeed {speed:g} m/s outside [{lo:g}, {hi:g}]: ignored",
                       mavlink.MAV_SEVERITY_WARNING)  # fmt: skip
            return False
        if as_int(speed_type) == 1:
            self._text(f"Set groundspeed {speed:g}")
            return True
        return False

    def _command(
        self, cmd: int, p: list[float], peer: tuple[int, int], alt_amsl: bool = False
    ) -> list:
        """COMMAND_LONG / COMMAND_INT: do it and return the COMMAND_ACK (and any reply)."""
        R = mavlink
        extra: list = []

        def ack(result: int) -> list:
            return [*extra, R.MAVLink_command_ack_message(cmd, result, 0, 0, peer[0], peer[1])]

        if cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_SET_MESSAGE_INTERVAL,
                   R.MAV_CMD_GET_MESSAGE_INTERVAL, R.MAV_CMD_DO_SET_MODE,
                   R.MAV_CMD_DO_SET_MISSION_CURRENT, R.MAV_CMD_DO_CHANGE_SPEED,
                   R.MAV_CMD_COMPONENT_ARM_DISARM, R.MAV_CMD_MISSION_START) and not math.isfinite(p[0]):  # fmt: skip
            return ack(R.MAV_RESULT_DENIED)
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                if self.armed:
                    return ack(R.MAV_RESULT_ACCEPTED)
                if self.booting:
                    self._text("PreArm: AHRS not healthy", R.MAV_SEVERITY_CRITICAL)
                    return ack(R.MAV_RESULT_FAILED)
                if self.time < self.cfg.prearm_s:
                    texts = ARDUPLANE_PREARM_TEXTS if self.cfg.identity is Identity.ARDUPILOT else (
                        "Preflight Fail: ekf2 not ready",)
                    self._text(texts[int(self.time) % len(texts)], R.MAV_SEVERITY_CRITICAL)
                    return ack(R.MAV_RESULT_FAILED)
                if self._fence_enabled() and self.fence_shapes.breached((self.state.east, self.state.north)):
                    self._text(f"PreArm: Vehicle breaching {fence.POLYGON_NAME} fence", R.MAV_SEVERITY_CRITICAL)
                    return ack(R.MAV_RESULT_FAILED)
                if self.mode is Mode.AUTO and self.px4_mission_refusal() is not None:
                    self._text("Arming denied: Resolve system health failures first",
                               R.MAV_SEVERITY_CRITICAL)  # fmt: skip
                    return ack(R.MAV_RESULT_TEMPORARILY_REJECTED)
                self.armed = True
                self._text("Arming motors")
                return ack(R.MAV_RESULT_ACCEPTED)
            if p[0] == 0.0:
                if self.state.airborne and as_int(p[1]) != 21196:
                    self._text("Disarm refused: flying", R.MAV_SEVERITY_WARNING)
                    return ack(R.MAV_RESULT_FAILED)
                self.armed = False
                if self.state.airborne:
                    self.state.airborne = False
                    self.state.alt = 0.0
                    self.nav = Nav("stand")
                return ack(R.MAV_RESULT_ACCEPTED)
            return ack(R.MAV_RESULT_DENIED)
        if cmd == R.MAV_CMD_DO_SET_MODE:
            mode = self._decode_mode(p[0], p[1], p[2] if math.isfinite(p[2]) else 0.0)
            if mode is None:
                return ack(R.MAV_RESULT_UNSUPPORTED)
            return ack(self._request_mode(mode))
        if cmd == R.MAV_CMD_MISSION_START:
            if len(self._items()) <= self.first_seq:
                return ack(R.MAV_RESULT_FAILED)
            if self.px4_mission_refusal() is not None:
                return ack(R.MAV_RESULT_DENIED)
            if self.booting:
                return ack(R.MAV_RESULT_FAILED)
            first = as_int(p[0]) if p[0] > 0 else self.first_seq
            if not self.first_seq <= first < len(self._items()):
                return ack(R.MAV_RESULT_DENIED)
            self.mode = Mode.AUTO
            self._activate(first, prev=(self.state.east, self.state.north))
            return ack(R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self._jump_to(as_int(p[0])) if p[0] >= 0 else False
            extra.append(self.mission_current())
            return ack(R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED)
        if cmd == R.MAV_CMD_DO_CHANGE_SPEED:
            return ack(
                R.MAV_RESULT_ACCEPTED if self._change_speed(p[0], p[1]) else R.MAV_RESULT_FAILED
            )
        if cmd == R.MAV_CMD_DO_REPOSITION:
            return ack(self._reposition(p, alt_amsl))
        if cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ack(self._request_mode(Mode.RTL))
        if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = telemetry.NAME_OF_ID.get(as_int(p[0]))
            if name is None or name not in telemetry.STREAMABLE or not math.isfinite(p[1]):
                return ack(R.MAV_RESULT_DENIED)
            if p[1] < 0:
                self.intervals.pop(name, None)
            elif p[1] == 0:
                if name in telemetry.DEFAULT_INTERVALS:
                    self.intervals[name] = telemetry.DEFAULT_INTERVALS[name]
                else:
                    self.intervals.pop(name, None)
            else:
                self.intervals[name] = max(p[1] / 1e6, 0.01)
                self.next_due[name] = self.time
            return ack(R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = telemetry.NAME_OF_ID.get(as_int(p[0]))
            if name is None:
                return ack(R.MAV_RESULT_DENIED)
            iv = self.intervals.get(name)
            extra.append(
                R.MAVLink_message_interval_message(int(p[0]), -1 if iv is None else int(iv * 1e6))
            )
            return ack(R.MAV_RESULT_ACCEPTED)
        if cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                   R.MAV_CMD_GET_HOME_POSITION):  # fmt: skip
            msg_id = {R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: R.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      R.MAV_CMD_GET_HOME_POSITION: R.MAVLINK_MSG_ID_HOME_POSITION}.get(cmd, as_int(p[0]))  # fmt: skip
            name = telemetry.NAME_OF_ID.get(msg_id)
            if name is None:
                return ack(R.MAV_RESULT_DENIED)
            extra.append(self.message(name))
            return ack(R.MAV_RESULT_ACCEPTED)
        return ack(R.MAV_RESULT_UNSUPPORTED)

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
            if self._jump_to(int(msg.seq)):
                return [self.mission_current(int(msg.seq))]
            self._text(f"Mission item {msg.seq} does not exist", mavlink.MAV_SEVERITY_WARNING)
            return [self.mission_current()]
        if kind == "COMMAND_LONG":
            params = [
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                msg.param5,
                msg.param6,
                msg.param7,
            ]
            return self._command(msg.command, params, peer)
        if kind == "COMMAND_INT":
            params = [
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                msg.x / 1e7 if msg.frame in GLOBAL_FRAMES else float(msg.x),
                msg.y / 1e7 if msg.frame in GLOBAL_FRAMES else float(msg.y),
                msg.z,
            ]
            amsl = msg.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
            return self._command(msg.command, params, peer, alt_amsl=amsl)
        if kind == "SET_MODE":
            cm = int(msg.custom_mode)
            if self.cfg.identity is Identity.PX4:
                mode = self._decode_mode(msg.base_mode, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
            else:
                mode = self._decode_mode(msg.base_mode, cm)
            result = mavlink.MAV_RESULT_UNSUPPORTED if mode is None else self._request_mode(mode)
            return [
                mavlink.MAVLink_command_ack_message(
                    mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, *peer
                )
            ]
        if kind == "PARAM_REQUEST_READ":
            return self._param_read(msg)
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(name) for name in self.params]
        if kind == "PARAM_SET":
            return self._param_set(msg)
        return []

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
            self._text(f"Rejected unsigned/badly signed {name}", mavlink.MAV_SEVERITY_WARNING)

    def note_error(self, err: Exception) -> None:
        """A message that made the handler fail: count it, say so once, keep serving."""
        self.errors += 1
        if self.errors == 1:
            self._text(
                f"Ignored a malformed message ({type(err).__name__})", mavlink.MAV_SEVERITY_WARNING
            )

    def poll(self, now: float) -> list[mavlink.MAVLink_message]:
        """Mission transfer re-requests and give-up, on the link clock."""
        return self.server.poll(now)

    # =============================================================== parameters

    def _param_name(self, wire_name: str) -> str:
        """The mock's own name of a parameter as the ground station names it (PX4's names in
        PX4 mode); unknown names come back unchanged."""
        if self.cfg.identity is Identity.PX4:
            return _PX4_NAMES.get(wire_name, wire_name)
        return wire_name

    def _wire_name(self, name: str) -> str:
        if self.cfg.identity is Identity.PX4:
            return next((w for w, n in _PX4_NAMES.items() if n == name), name)
        return name

    def _param_value(self, name: str) -> mavlink.MAVLink_message:
        names = list(self.params)
        value, ptype = self.params[name]
        return mavlink.MAVLink_param_value_message(
            self._wire_name(name).encode(), self._to_wire(value, ptype), ptype, len(names), names.index(name)
        )

    def _to_wire(self, value: float, ptype: int) -> float:
        """PX4 sends an integer parameter's bytes in the float field (the parameter protocol's
        bytewise encoding); ArduPilot casts it to a float."""
        code = _INT_CODES.get(ptype)
        if self.cfg.identity is not Identity.PX4 or code is None:
            return float(value)
        return struct.unpack("<f", struct.pack(code, int(value)).ljust(4, b"\x00"))[0]

    def _from_wire(self, raw: float, ptype: int) -> float:
        code = _INT_CODES.get(ptype)
        if self.cfg.identity is not Identity.PX4 or code is None:
            return float(raw)
        return float(struct.unpack(code, struct.pack("<f", raw)[: struct.calcsize(code)])[0])

    def _param_read(self, msg) -> list:
        names = list(self.params)
        name = self._param_name(
            msg.param_id.rstrip("\x00")
            if isinstance(msg.param_id, str)
            else msg.param_id.decode(errors="replace").rstrip("\x00")
        )
        if name in self.params and msg.param_index == -1:
            return [self._param_value(name)]
        if msg.param_index >= 0 and msg.param_index < len(names) and not name:
            return [self._param_value(names[msg.param_index])]
        if name in self.params:
            return [self._param_value(name)]
        return []

    def _param_set(self, msg) -> list:
        name = self._param_name(
            msg.param_id.rstrip("\x00")
            if isinstance(msg.param_id, str)
            else msg.param_id.decode(errors="replace").rstrip("\x00")
        )
        if name not in self.params:
            return []
        _, ptype = self.params[name]
        value = self._from_wire(msg.param_value, ptype)
        if not math.isfinite(value):
            return []
        if ptype != _PARAM_REAL32:
            value = float(max(-32768, min(32767, round(value))))
        lo, hi = _PARAM_RANGES.get(name, (-math.inf, math.inf))
        if not lo <= value <= hi or name == "SYSID_THISMAV":  # SYSID: the port encodes the id
            return [self._param_value(name)]  # refused: report the value kept
        v_min, v_max = self.params["AIRSPEED_MIN"][0], self.params["AIRSPEED_MAX"][0]
        if (name == "AIRSPEED_MIN" and value > v_max) or (name == "AIRSPEED_MAX" and value < v_min):
            self._text(f"{name} {value:g} would leave AIRSPEED_MIN > AIRSPEED_MAX: refused",
                       mavlink.MAV_SEVERITY_WARNING)  # fmt: skip
            return [self._param_value(name)]
        self.params[name] = (value, ptype)
        if name == "AIRSPEED_MIN":
            self.airframe = replace(self.airframe, v_min=value)
        elif name == "AIRSPEED_MAX":
            self.airframe = replace(self.airframe, v_max=value)
        return [self._param_value(name)]

    # =============================================================== telemetry

    def telemetry(self) -> list[mavlink.MAVLink_message]:
        """Stream messages due at the current simulated time."""
        out = []
        t = self.time
        for name, interval in self.intervals.items():
            due = self.next_due.get(name, t)
            if t + 1e-9 >= due:
                out.append(self.message(name))
                # keep the schedule on the grid, but never try to catch up a backlog
                self.next_due[name] = max(due + interval, t)
        return out

    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode: ArduPlane's mode number, or PX4's main/sub mode encoding."""
        if self.cfg.identity is Identity.PX4:
            return px4_custom_mode(*_PX4_OF_MODE[self.mode])
        return int(self.mode)

    def message(self, name: str) -> mavlink.MAVLink_message:
        """The named telemetry message for the current state (see :mod:`sitl_mock.telemetry`)."""
        return telemetry.MESSAGES[name](self)
