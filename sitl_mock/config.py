"""Everything fixed about one simulated vehicle at start-up, and the real autopilots' habits it copies."""

from __future__ import annotations

from dataclasses import dataclass, field

from sitl_mock.geo import LocalFrame
from sitl_mock.mission_server import UploadMode
from sitl_mock.modes import VehicleIdentity
from sitl_mock.vehicle import Airframe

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
    identity: VehicleIdentity = VehicleIdentity.ARDUPILOT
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
        self.identity = VehicleIdentity(self.identity)  # also accepts "ardupilot" / "px4"
        if self.legacy_requests is None:
            self.legacy_requests = self.identity is VehicleIdentity.ARDUPILOT
        if self.prearm_s is None:
            settles = self.identity is VehicleIdentity.ARDUPILOT and self.boot_s > 0 and not self.airborne
            self.prearm_s = max(self.boot_s, ARDUPLANE_PREARM_S) if settles else self.boot_s
        if self.upload_mode is not None:
            self.upload_mode = UploadMode(self.upload_mode)
