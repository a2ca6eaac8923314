"""Start and stop SITL autopilots on loopback, one per scenario vehicle (an I/O edge).

ArduPlane SITL (``arduplane``, built with ``./waf configure --board sitl; ./waf plane``) runs
one process per vehicle, each in its own working directory (it writes ``eeprom.bin`` and
logs there). Instance ``I`` speaks MAVLink on TCP 127.0.0.1:(5760 + 10 I), the port
``--sitl`` connects to, and exits by itself when the process that started it exits, so the
launcher stays in the foreground while the vehicles fly.

A vehicle's home (where it sits on the ground at boot) is either its scenario start, along
its start heading, or the scenario origin (``home="origin"``), from where the mission's
takeoff and first leg fly it to its start.

PX4 SITL (v1.15 with its SIH airplane, ``shared/px4/``: ``start.sh I WORKDIR [GCS_PORT]``)
runs one process per vehicle too. Instance ``I`` is system id ``I + 1`` (PX4's start-up script
sets it), so vehicle ``k`` of a scenario is instance ``k - 1``. It listens for its ground
station on UDP 127.0.0.1:(18570 + I) and sends its stream to UDP 127.0.0.1:(24550 + I) (or the
GCS port given), which the ground station listens on (``udpin:``, ``--px4-sitl``). Its home is
given as ``PX4_HOME_LAT`` / ``PX4_HOME_LON`` in **degE7**: this build's ``SIH_LOC_LAT0`` /
``SIH_LOC_LON0`` are integer parameters, and degrees are truncated to whole 1e-7 degrees (a
home near 0 N 0 E). PX4 keeps a lock file and a socket per instance in /tmp
(``px4_lock-I``, ``px4-sock-I``): the launcher removes those of the instances it stopped.

Used by ``gcs-plan sitl`` and by the SITL test fixtures alike.
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pymap3d

from .scenario import Scenario

#: ArduPlane's MAVLink port of instance 0 (SERIAL0); instance I adds 10 I.
ARDUPILOT_BASE_PORT = 5760
ARDUPLANE_ENV = "ARDUPLANE_SITL"
#: PX4 instance I: system id I + 1, ground-station link on UDP 18570 + I, its stream sent
#: to UDP 24550 + I by default (``shared/px4/start.sh``).
PX4_ENV = "PX4_SITL"
PX4_LOCAL_BASE_PORT = 18570
PX4_GCS_BASE_PORT = 24550
#: Where PX4 keeps an instance's lock file and command socket (fixed in the binary).
PX4_RUN_FILES = ("/tmp/px4_lock-{i}", "/tmp/px4-sock-{i}")
#: PX4 instance I's offboard link (the start script's layout): it binds UDP 24580 + I and
#: sends to UDP 24540 + I.
PX4_OFFBOARD_BIND_BASE_PORT = 24580
PX4_OFFBOARD_SEND_BASE_PORT = 24540
#: PX4 instances this far apart hear each other: instance I sends its offboard stream to the
#: ground-station port of instance I - 10, and binds the ground-station port of instance
#: I + 30, where instance I + 40 sends its offboard stream.
PX4_CLASHING_OFFSETS = tuple(sorted({
    PX4_GCS_BASE_PORT - PX4_OFFBOARD_SEND_BASE_PORT,
    PX4_OFFBOARD_BIND_BASE_PORT - PX4_GCS_BASE_PORT,
    PX4_OFFBOARD_BIND_BASE_PORT - PX4_OFFBOARD_SEND_BASE_PORT,
}))


class SitlError(RuntimeError):
    """A SITL autopilot that cannot be found or started (the message says why)."""


@dataclass(frozen=True)
class Home:
    """Where a SITL vehicle boots: WGS84 degrees, metres above mean sea level, compass heading."""

    lat: float
    lon: float
    alt_m: float
    heading_deg: float

    def arg(self) -> str:
        return f"{self.lat:.7f},{self.lon:.7f},{self.alt_m:.2f},{self.heading_deg:.1f}"


def vehicle_homes(sc: Scenario, where: str = "start") -> dict[int, Home]:
    """Each scenario vehicle's home: its start along its heading, or the scenario origin."""
    out = {}
    for v in sc.vehicles:
        east, north = (v.x, v.y) if where == "start" else (0.0, 0.0)
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, sc.origin.lat, sc.origin.lon, sc.origin.alt_m)
        out[v.id] = Home(float(lat), float(lon), sc.origin.alt_m, v.heading_deg)
    return out


def _search_roots() -> list[Path]:
    """Folders holding a ``shared/`` of test autopilots: above the working directory and
    above this source tree (a checkout next to ``shared/``)."""
    here = [Path.cwd(), *Path.cwd().parents, *Path(__file__).resolve().parents]
    seen: list[Path] = []
    for p in here:
        if p not in seen:
            seen.append(p)
    return seen


def sim_wind_params(wind_en: tuple[float, float]) -> dict[str, float]:
    """ArduPilot SITL's wind parameters for a wind ``wind_en`` (east, north, m/s: where the air
    moves to, as ``--wind`` everywhere in gcs-planner): SIM_WIND_DIR is where it comes *from*."""
    east, north = wind_en
    speed = math.hypot(east, north)
    from_deg = math.degrees(math.atan2(-east, -north)) % 360.0 if speed > 0 else 0.0
    return {"SIM_WIND_SPD": speed, "SIM_WIND_DIR": from_deg}


def find_binary(explicit: str | None, env: str, names: Sequence[str], shared: str) -> Path:
    """The autopilot binary: ``explicit``, else ``$env``, else ``names`` on PATH, else
    ``shared/<shared>`` next to the working directory or this checkout.

    Raises :class:`SitlError` saying where it looked.
    """
    for given, what in ((explicit, "the option"), (os.environ.get(env), f"${env}")):
        if given:
            p = Path(given).expanduser()
            if p.is_dir():
                p = p / names[0]
            if p.is_file() and os.access(p, os.X_OK):
                return p.resolve()
            raise SitlError(f"{given} (from {what}) is not an executable {names[0]}")
    for name in names:
        found = shutil.which(name)
        if found:
            return Path(found).resolve()
    for root in _search_roots():
        p = root / "shared" / shared
        if p.is_file() and os.access(p, os.X_OK):
            return p.resolve()
    raise SitlError(f"no {names[0]} found: give its path with --binary or ${env}, "
                    f"or put it on PATH (looked for shared/{shared} too)")


def find_arduplane(explicit: str | None = None) -> Path:
    """The ArduPlane SITL binary (see :func:`find_binary`)."""
    return find_binary(explicit, ARDUPLANE_ENV, ("arduplane",), "ardupilot/arduplane")


def arduplane_ports(instance: int) -> tuple[tuple[str, int], ...]:
    """What ArduPlane instance ``instance`` binds on 127.0.0.1: SERIAL0-2 (TCP), RC in (UDP)."""
    base = ARDUPILOT_BASE_PORT + 10 * instance
    return (("tcp", base), ("tcp", base + 2), ("tcp", base + 3), ("udp", base - 259))


def arduplane_url(instance: int) -> str:
    return f"tcp:127.0.0.1:{ARDUPILOT_BASE_PORT + 10 * instance}"


def port_in_use(kind: str, port: int) -> bool:
    """Whether 127.0.0.1:``port`` is bound (by probing a bind, so no client slot is taken)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError as err:
        return err.errno == errno.EADDRINUSE
    finally:
        s.close()
    return False


def free_instances(count: int, ports: Callable[[int], Sequence[tuple[str, int]]], *,
                   first: int = 0, limit: int = 200) -> list[int]:
    """``count`` instance numbers from ``first`` up whose ports are all free now."""
    out: list[int] = []
    for i in range(first, first + limit):
        if not any(port_in_use(kind, p) for kind, p in ports(i)):
            out.append(i)
            if len(out) == count:
                return out
    raise SitlError(f"no {count} free SITL instance numbers in {first}-{first + limit - 1}")


@dataclass
class SitlVehicle:
    """One running SITL autopilot process."""

    vehicle_id: int
    instance: int
    url: str
    workdir: Path
    process: subprocess.Popen
    ports: tuple[tuple[str, int], ...]
    run_files: bool = False  # PX4: remove its /tmp lock file and socket once stopped

    def ready(self) -> bool:
        """Its MAVLink port is listening (probed by bind, so no client slot is taken)."""
        kind, port = self.ports[0]
        return port_in_use(kind, port)


@dataclass
class SitlFleet:
    """SITL autopilots for some scenario vehicles; a context manager that always stops them."""

    vehicles: list[SitlVehicle] = field(default_factory=list)
    _tmp: list[tempfile.TemporaryDirectory] = field(default_factory=list)

    @property
    def urls(self) -> list[str]:
        return [v.url for v in self.vehicles]

    def __enter__(self) -> SitlFleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Block until every instance listens on its MAVLink port (bounded); an instance
        that exits first, or the timeout, raises :class:`SitlError`."""
        deadline = time.monotonic() + timeout_s
        pending = list(self.vehicles)
        while pending:
            for v in list(pending):
                code = v.process.poll()
                if code is not None:
                    raise SitlError(f"vehicle {v.vehicle_id}: SITL instance {v.instance} exited "
                                    f"with status {code} (its files: {v.workdir})")
                if v.ready():
                    pending.remove(v)
            if pending and time.monotonic() > deadline:
                raise SitlError(f"SITL instances {[v.instance for v in pending]} not listening "
                                f"after {timeout_s:.0f} s")
            if pending:
                time.sleep(0.05)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Terminate every instance (then kill what is left) and remove their folders."""
        for v in self.vehicles:
            if v.process.poll() is None:
                v.process.send_signal(signal.SIGTERM)
        for v in self.vehicles:
            try:
                v.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                v.process.kill()
                v.process.wait(timeout=5)
            if v.run_files:
                remove_px4_run_files(v.instance)
        self.vehicles.clear()
        for t in self._tmp:
            t.cleanup()
        self._tmp.clear()


def start_arduplane(
    sc: Scenario,
    vehicle_ids: Sequence[int] | None = None,
    *,
    binary: str | Path | None = None,
    speedup: float = 1.0,
    home: str = "start",
    instances: Sequence[int] | None = None,
    defaults: str | Path | None = None,
    workdir: str | Path | None = None,
    params: dict[str, float] | None = None,
    log: bool = False,
) -> SitlFleet:
    """Start one ArduPlane SITL per vehicle (``vehicle_ids``, default all), system id = the
    vehicle id, fresh parameters and mission (``-w``), booting at once (``--serial0 tcp:0``).

    ``instances`` default to the lowest free ones, ``defaults`` to ``plane.parm`` next to
    the binary; ``params`` (e.g. :func:`sim_wind_params`) are written to a parameter file of
    each instance's own, loaded after the defaults. Returns without waiting: see
    :meth:`SitlFleet.wait_ready`.
    """
    exe = find_arduplane(None if binary is None else str(binary))
    ids = list(vehicle_ids) if vehicle_ids is not None else [v.id for v in sc.vehicles]
    homes = vehicle_homes(sc, home)
    unknown = [i for i in ids if i not in homes]
    if unknown:
        raise SitlError(f"no vehicle {unknown[0]} in the scenario")
    inst = list(instances) if instances is not None else free_instances(len(ids), arduplane_ports)
    if len(inst) != len(ids):
        raise SitlError(f"{len(ids)} vehicles but {len(inst)} instance numbers")
    busy = [i for i in inst if any(port_in_use(k, p) for k, p in arduplane_ports(i))]
    if busy:
        raise SitlError(f"SITL instance {busy[0]}: port {arduplane_url(busy[0]).rsplit(':', 1)[1]} "
                        "or one of its others is already in use (another SITL running?)")
    parm = Path(defaults) if defaults is not None else exe.parent / "plane.parm"
    fleet = SitlFleet()
    try:
        for vid, i in zip(ids, inst, strict=True):
            if workdir is None:
                tmp = tempfile.TemporaryDirectory(prefix=f"arduplane-{vid}-")
                fleet._tmp.append(tmp)
                wd = Path(tmp.name)
            else:
                wd = Path(workdir) / f"vehicle-{vid}"
                wd.mkdir(parents=True, exist_ok=True)
            cmd = [str(exe), "--model", "plane", "--speedup", f"{speedup:g}", "-w",
                   "--home", homes[vid].arg(), "--serial0", "tcp:0", "-I", str(i), "--sysid", str(vid)]
            files = [str(parm)] if parm.is_file() else []
            if params:
                extra = wd / "gcs-plan.parm"
                extra.write_text("".join(f"{k} {v:.6g}\n" for k, v in params.items()))
                files.append(str(extra))
            if files:
                cmd += ["--defaults", ",".join(files)]
            out = open(wd / "arduplane.log", "wb") if log else subprocess.DEVNULL  # noqa: SIM115
            proc = subprocess.Popen(cmd, cwd=wd, stdin=subprocess.DEVNULL, stdout=out,
                                    stderr=subprocess.STDOUT)
            if log:
                out.close()
            fleet.vehicles.append(SitlVehicle(vid, i, arduplane_url(i), wd, proc, arduplane_ports(i)))
    except BaseException:
        fleet.stop()
        raise
    return fleet


# ---------------------------------------------------------------------------- PX4


def find_px4(explicit: str | None = None) -> Path:
    """PX4 SITL's ``start.sh``: ``explicit`` (the file or its folder), else ``$PX4_SITL``, else
    ``shared/px4/start.sh`` next to the working directory or this checkout.

    Raises :class:`SitlError` saying where it looked.
    """
    for given, what in ((explicit, "the option"), (os.environ.get(PX4_ENV), f"${PX4_ENV}")):
        if given:
            p = Path(given).expanduser()
            if p.is_dir():
                p = p / "start.sh"
            if p.is_file() and (p.parent / "bin" / "px4").is_file():
                return p.resolve()
            raise SitlError(f"{given} (from {what}) is not a PX4 SITL folder with start.sh and bin/px4")
    for root in _search_roots():
        p = root / "shared" / "px4" / "start.sh"
        if p.is_file() and (p.parent / "bin" / "px4").is_file():
            return p.resolve()
    raise SitlError(f"no PX4 SITL found: give its folder with --binary or ${PX4_ENV} "
                    "(looked for shared/px4/start.sh too)")


def px4_clash(instances: Sequence[int], running: Callable[[int], bool]) -> tuple[int, int] | None:
    """A pair ``(i, j)``: instance ``i`` of ``instances`` and an instance ``j`` of them, or one
    ``running``, :data:`PX4_CLASHING_OFFSETS` apart; None when there is none."""
    mine = set(instances)
    for i in instances:
        for d in PX4_CLASHING_OFFSETS:
            for j in (i - d, i + d):
                if j in mine or (j >= 0 and running(j)):
                    return i, j
    return None


def px4_instance(vehicle_id: int) -> int:
    """The PX4 instance of a vehicle: PX4 makes instance I system id I + 1."""
    if not 1 <= vehicle_id <= 255:
        raise SitlError(f"vehicle {vehicle_id}: PX4 SITL system ids are 1-255")
    return vehicle_id - 1


def px4_gcs_url(instance: int) -> str:
    """Where the ground station listens for PX4 instance ``instance`` (``--px4-sitl``)."""
    return f"udpin:127.0.0.1:{PX4_GCS_BASE_PORT + instance}"


def px4_ports(instance: int) -> tuple[tuple[str, int], ...]:
    """What PX4 instance ``instance`` binds on 127.0.0.1 (its ground-station link first: the
    one that shows it is up; then offboard, payload, gimbal and SIH display links), and the
    ground station's own port for it."""
    i = instance
    return (("udp", PX4_LOCAL_BASE_PORT + i), ("udp", PX4_OFFBOARD_BIND_BASE_PORT + i), ("udp", 14280 + i),
            ("udp", 13030 + i), ("udp", 19450 + i), ("udp", PX4_GCS_BASE_PORT + i))


def px4_sends_to(instance: int) -> tuple[str, int]:
    """Where PX4 instance ``instance`` sends its offboard stream (a port nobody else may hold)."""
    return ("udp", PX4_OFFBOARD_SEND_BASE_PORT + instance)


def px4_running(instance: int) -> bool:
    """Whether a PX4 process holds instance ``instance``'s lock file (a POSIX record lock, as
    PX4 takes it; a stale file does not count)."""
    import fcntl

    path = Path(PX4_RUN_FILES[0].format(i=instance))
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return False
    except OSError:
        return True  # someone else's file we may not even open: taken
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.lockf(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def remove_px4_run_files(instance: int) -> None:
    """Remove an instance's lock file and socket once no PX4 holds them."""
    if px4_running(instance):
        return
    for pattern in PX4_RUN_FILES:
        Path(pattern.format(i=instance)).unlink(missing_ok=True)


def start_px4(
    sc: Scenario,
    vehicle_ids: Sequence[int] | None = None,
    *,
    start_script: str | Path | None = None,
    home: str = "start",
    gcs_ports: Sequence[int] | None = None,
    workdir: str | Path | None = None,
    log: bool = False,
    speedup: float = 1.0,
) -> SitlFleet:
    """Start one PX4 SITL (SIH airplane) per vehicle (``vehicle_ids``, default all): instance
    vehicle id - 1, a fresh working directory (fresh parameters and mission), home at the
    vehicle's start (or the scenario origin), its stream sent to ``gcs_ports`` (default
    24550 + instance). ``speedup`` is PX4's ``PX4_SIM_SPEED_FACTOR``: SIH then runs lockstep
    that many times faster than real time (as far as the machine keeps up; PX4 scales its
    link-loss timeouts with it). Returns without waiting: see :meth:`SitlFleet.wait_ready`;
    the vehicle's URL is then ``udpin:127.0.0.1:GCS_PORT``.
    """
    script = find_px4(None if start_script is None else str(start_script))
    ids = list(vehicle_ids) if vehicle_ids is not None else [v.id for v in sc.vehicles]
    homes = vehicle_homes(sc, home)
    unknown = [i for i in ids if i not in homes]
    if unknown:
        raise SitlError(f"no vehicle {unknown[0]} in the scenario")
    if not (math.isfinite(speedup) and 0.1 <= speedup <= 100.0):
        raise SitlError(f"speedup must be in 0.1-100, got {speedup:g}")
    inst = [px4_instance(vid) for vid in ids]
    ports = list(gcs_ports) if gcs_ports is not None else [PX4_GCS_BASE_PORT + i for i in inst]
    if len(ports) != len(ids):
        raise SitlError(f"{len(ids)} vehicles but {len(ports)} ground-station ports")
    clash = px4_clash(inst, px4_running)
    if clash is not None:
        i, j = clash
        raise SitlError(f"vehicle {i + 1}: PX4 instance {i} and instance {j} ({'in this fleet' if j in inst else 'running'}) "
                        f"would hear each other (PX4's ports of instances {', '.join(map(str, PX4_CLASHING_OFFSETS))} "
                        f"apart overlap): give the vehicles other ids")
    for vid, i in zip(ids, inst, strict=True):
        if px4_running(i):
            raise SitlError(f"vehicle {vid}: PX4 instance {i} is already running (its lock file "
                            f"{PX4_RUN_FILES[0].format(i=i)} is held)")
        # (its GCS port is not checked: a ground station may listen there already)
        busy = [p for k, p in px4_ports(i)[:-1] if port_in_use(k, p)]
        if busy:
            raise SitlError(f"vehicle {vid}: PX4 instance {i} needs UDP port {busy[0]}, which is in use")
    fleet = SitlFleet()
    try:
        for vid, i, gport in zip(ids, inst, ports, strict=True):
            if workdir is None:
                tmp = tempfile.TemporaryDirectory(prefix=f"px4-{vid}-")
                fleet._tmp.append(tmp)
                wd = Path(tmp.name)
            else:
                wd = Path(workdir) / f"vehicle-{vid}"
                if wd.exists():
                    shutil.rmtree(wd)  # a fresh folder is a fresh vehicle
                wd.mkdir(parents=True)
            h = homes[vid]
            env = dict(os.environ, PX4_HOME_LAT=str(round(h.lat * 1e7)), PX4_HOME_LON=str(round(h.lon * 1e7)),
                       PX4_HOME_ALT=f"{h.alt_m:.2f}", PX4_SIM_SPEED_FACTOR=f"{speedup:g}")
            out = open(wd / "px4.log", "wb") if log else subprocess.DEVNULL  # noqa: SIM115
            proc = subprocess.Popen(["sh", str(script), str(i), str(wd / "px4"), str(gport)], cwd=wd, env=env,
                                    stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            if log:
                out.close()
            fleet.vehicles.append(SitlVehicle(vid, i, f"udpin:127.0.0.1:{gport}", wd, proc,
                                              px4_ports(i)[:-1], run_files=True))
    except BaseException:
        fleet.stop()
        raise
    return fleet
