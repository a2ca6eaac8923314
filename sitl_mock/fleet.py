"""A fleet of simulated vehicles on UDP, driven by one simulated clock.

``Fleet`` owns the only clock: a fixed-step loop that advances simulated time
``speedup`` times faster than the wall clock (or, with ``realtime=False``, only
when the caller says so with :meth:`Fleet.advance`), in a background thread.
Each step integrates every vehicle, then collects the telemetry due at that
simulated instant, so telemetry stamps and rates are in simulated time.
Received messages are answered as soon as they arrive.

    with Fleet(vehicles=4, base_port=24540, speedup=50) as fleet:
        fleet.wait_for(lambda f: f.vehicle(1).mode is Mode.MANUAL, timeout=5)
        print(fleet.vehicle(1).lat, fleet.vehicle(1).groundspeed)

Vehicle k has system id k and listens on 127.0.0.1:(base_port + k).
"""

from __future__ import annotations

import dataclasses
import math
import select
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import MockAutopilot, Snapshot
from sitl_mock.config import VehicleConfig
from sitl_mock.geo import LocalFrame
from sitl_mock.link import FaultModel, UdpEndpoint
from sitl_mock.mission_server import UploadMode
from sitl_mock.modes import VehicleIdentity
from sitl_mock.scenario import load_starts
from sitl_mock.signing import SigningGate
from sitl_mock.vehicle import Airframe

#: ArduPilot SITL's default home (CMAC, Canberra): lat, lon, metres above MSL.
DEFAULT_HOME = (-35.363262, 149.165237, 584.0)
DEFAULT_STEP_S = 0.05
GROUND_SPACING_M = 20.0
MAX_STEPS_PER_TICK = 400


@dataclass(frozen=True)
class LoopStats:
    """How well the loop kept up: simulated seconds run, and seconds it fell behind."""

    steps: int
    sim_time_s: float
    wall_time_s: float
    lag_s: float


_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC16 = struct.Struct("<H")
_CRC_EXTRA = [bytes((b,)) for b in range(256)]
_UNKNOWN = object()
#: message class -> its fields in wire order (None: it has array fields, pymavlink packs it)
_PLAIN_FIELDS: dict[type, tuple[str, ...] | None] = {}


class Codec:
    """MAVLink 2 framing for one vehicle: an encoder with its sequence and a parser."""

    def __init__(self, system_id: int, component_id: int, signing_key: bytes | None) -> None:
        self.encoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.encoder.WIRE_PROTOCOL_VERSION = "2.0"
        self.decoder = mavlink.MAVLink(None)
        self.decoder.robust_parsing = True
        self.gate = (
            SigningGate(self.encoder, self.decoder, signing_key)
            if signing_key is not None
            else None
        )

    def encode(self, msgs: Iterable[mavlink.MAVLink_message]) -> list[bytes]:
        """The frames of ``msgs``, each with the next packet sequence number (as
        ``MAVLink.send`` numbers them, and an autopilot: a ground station counts loss by
        the gaps)."""
        out = []
        frame = self._frame if self.gate is None else None
        e = self.encoder
        for m in msgs:
            try:
                out.append(frame(m) if frame is not None else m.pack(e))
            except Exception:  # noqa: BLE001 - a bad field must not stop the vehicle
                continue
            e.seq = (e.seq + 1) % 256
        return out

    def _frame(self, m: mavlink.MAVLink_message) -> bytes:
        """``m.pack(encoder)``'s bytes (unsigned MAVLink 2), framed here for a message without
        array fields (all the telemetry): its payload from pymavlink's own struct, the trailing
        zeros cut, header and CRC (with pymavlink's CRC_EXTRA) around it; any other message
        is packed by pymavlink. The same frames at a third of the cost, for the streams."""
        cls = type(m)
        fields = _PLAIN_FIELDS.get(cls, _UNKNOWN)
        if fields is _UNKNOWN:
            plain = all(n == 0 for n in cls.array_lengths)
            fields = _PLAIN_FIELDS[cls] = tuple(cls.ordered_fieldnames) if plain else None
        if fields is None:
            return m.pack(self.encoder)
        payload = cls.unpacker.pack(*[getattr(m, f) for f in fields]).rstrip(b"\0") or b"\0"
        e, msg_id = self.encoder, cls.id
        frame = _V2_HEADER.pack(mavlink.PROTOCOL_MARKER_V2, len(payload), 0, 0, e.seq, e.srcSystem,
                                e.srcComponent, msg_id & 0xFFFF, msg_id >> 16) + payload
        crc = mavlink.x25crc(frame[1:])
        crc.accumulate(_CRC_EXTRA[cls.crc_extra])
        return frame + _CRC16.pack(crc.crc)

    def decode(self, datagram: bytes) -> list[mavlink.MAVLink_message]:
        """Every well-formed message in one datagram; anything else is dropped. A datagram
        that is one whole MAVLink 2 frame (as ground stations send them) goes straight to
        pymavlink's ``decode``, without its byte-stream parser."""
        d = self.decoder
        n = len(datagram)
        if (n >= 12 and datagram[0] == mavlink.PROTOCOL_MARKER_V2
                and datagram[2] & ~mavlink.MAVLINK_IFLAG_SIGNED == 0
                and n == 12 + datagram[1] + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if datagram[2] else 0)):
            try:
                return [d.decode(bytearray(datagram))]
            except Exception:  # noqa: BLE001 - a bad checksum or signature: dropped
                return []
        msgs: list[mavlink.MAVLink_message] = []
        try:
            msgs = [m for m in (d.parse_buffer(datagram) or []) if m.get_type() != "BAD_DATA"]
        except Exception:  # noqa: BLE001 - garbage on the port is not our problem
            msgs = []
        # a datagram holds whole frames: never let a truncated one poison the next
        d.buf = bytearray()
        d.buf_index = 0
        d.expected_length = mavlink.HEADER_LEN_V1 + 2
        return msgs


def _parse_upload(upload: UploadMode | str | None) -> UploadMode | None:
    if upload is None or isinstance(upload, UploadMode):
        return upload
    return UploadMode(upload)


def _parse_identity(identity: VehicleIdentity | str) -> VehicleIdentity:
    return identity if isinstance(identity, VehicleIdentity) else VehicleIdentity(identity)


class Fleet:
    """Simulated vehicles, their UDP endpoints and the one clock that drives them.

    Arguments: ``vehicles`` (count, ignored with ``scenario``), ``base_port``,
    ``speedup`` (simulated seconds per wall second), ``scenario`` (a path, read
    by :func:`sitl_mock.scenario.load_starts`, or any object with the same
    ``origin``, ``altitude_m`` and ``vehicles``: vehicles at their starts, ids
    from the file, airspeed limits v_min/v_max, turn rate), ``home`` (lat, lon,
    alt; vehicles stand 20 m apart east of it), ``airborne`` (start flying at
    the start heading and the scenario altitude), ``wind`` (east, north m/s),
    ``faults`` (a :class:`FaultModel`, applied on every vehicle's link),
    ``upload`` ("atomic" / "in-place"; default follows ``identity``),
    ``identity`` ("ardupilot" / "px4"), ``legacy_requests``, ``boot_s``
    (simulated seconds of boot phase; 0 to skip), ``step_s`` (fixed step),
    ``realtime`` (False: time moves only with :meth:`advance`), ``signing_key``,
    ``airframe`` (overrides of :class:`~sitl_mock.vehicle.Airframe` fields for every
    vehicle, e.g. ``{"orbit_airspeed_centre": 11.3, "orbit_airspeed_gain": 0.7}``: an aircraft
    that does not fly the airspeed it is commanded, like PX4's SIH airplane on a loiter).
    """

    def __init__(
        self,
        vehicles: int = 4,
        *,
        base_port: int = 14540,
        speedup: float = 1.0,
        scenario: object | str | Path | None = None,
        home: tuple[float, float, float] = DEFAULT_HOME,
        airborne: bool = False,
        wind: tuple[float, float] = (0.0, 0.0),
        faults: FaultModel | None = None,
        upload: UploadMode | str | None = None,
        identity: VehicleIdentity | str = VehicleIdentity.ARDUPILOT,
        legacy_requests: bool | None = None,
        boot_s: float = 3.0,
        step_s: float = DEFAULT_STEP_S,
        realtime: bool = True,
        signing_key: bytes | None = None,
        altitude_m: float = 100.0,
        airframe: Mapping[str, float] | None = None,
    ) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        if not (math.isfinite(step_s) and step_s > 0):
            raise ValueError(f"step_s must be positive, got {step_s}")
        self.base_port = base_port
        self.speedup = float(speedup)
        self.step_s = float(step_s)
        self.realtime = realtime
        self.faults = faults or FaultModel()
        self.signing_key = signing_key
        self.lock = threading.RLock()
        self.autopilots: dict[int, MockAutopilot] = {}
        for cfg in self._configs(vehicles, scenario, home, airborne, wind, _parse_upload(upload),
                                 _parse_identity(identity), legacy_requests, boot_s, altitude_m):  # fmt: skip
            if airframe:
                cfg = dataclasses.replace(cfg, airframe=dataclasses.replace(cfg.airframe, **airframe))
            self.autopilots[cfg.system_id] = MockAutopilot(cfg)
        for sysid in self.autopilots:
            if not 1 <= sysid <= 255 or not 0 < base_port + sysid < 65536:
                raise ValueError(
                    f"vehicle {sysid}: port {base_port + sysid} is not a valid UDP port"
                )
        self.sim_time = 0.0
        self.steps = 0
        self.lag_s = 0.0
        self.loop_errors = 0
        self._silenced: set[int] = set()
        self._endpoints: dict[int, UdpEndpoint] = {}
        self._codecs: dict[int, Codec] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wall_start = 0.0
        self._pending: dict[int, list[mavlink.MAVLink_message]] = {k: [] for k in self.autopilots}
        self._in_process = False

    # ------------------------------------------------------------- construction

    def _configs(
        self, count, scenario, home, airborne, wind, upload, identity, legacy, boot_s, altitude_m
    ):
        common = dict(airborne=airborne, identity=identity, upload_mode=upload,
                      legacy_requests=legacy, boot_s=boot_s, wind=tuple(wind))  # fmt: skip
        if scenario is not None:
            if isinstance(scenario, (str, Path)):
                scenario = load_starts(scenario)
            o = scenario.origin
            frame = LocalFrame(o.lat, o.lon, o.alt_m)
            for v in scenario.vehicles:
                airframe = Airframe(
                    v_min=v.v_min, v_max=v.v_max, max_turn_rate_deg_s=v.max_turn_rate_deg_s
                )
                yield VehicleConfig(system_id=v.id, frame=frame, start=(v.x, v.y), heading_deg=v.heading_deg,
                                    airframe=airframe, altitude_m=scenario.altitude_m, **common)  # fmt: skip
            return
        if count < 1:
            raise ValueError(f"the fleet needs at least one vehicle, got {count}")
        frame = LocalFrame(*home)
        for k in range(1, count + 1):
            yield VehicleConfig(system_id=k, frame=frame, start=(GROUND_SPACING_M * (k - 1), 0.0),
                                heading_deg=0.0, altitude_m=altitude_m, **common)  # fmt: skip

    # ------------------------------------------------------------------ access

    @property
    def ids(self) -> list[int]:
        return sorted(self.autopilots)

    def port(self, system_id: int) -> int:
        return self.base_port + system_id

    def vehicle(self, system_id: int) -> Snapshot:
        """A consistent copy of one vehicle's state (position, mode, armed, mission...)."""
        with self.lock:
            return self.autopilots[system_id].snapshot()

    def snapshots(self) -> dict[int, Snapshot]:
        with self.lock:
            return {k: ap.snapshot() for k, ap in self.autopilots.items()}

    def silence(self, system_id: int) -> None:
        """Stop answering for one vehicle (it keeps flying; its link goes quiet)."""
        with self.lock:
            self._silenced.add(system_id)

    def resume(self, system_id: int) -> None:
        """Answer for the vehicle again."""
        with self.lock:
            self._silenced.discard(system_id)

    def stats(self) -> LoopStats:
        with self.lock:
            wall = time.monotonic() - self._wall_start if self._wall_start else 0.0
            return LoopStats(self.steps, self.sim_time, wall, self.lag_s)

    def wait_for(
        self, predicate: Callable[[Fleet], bool], timeout: float, interval: float = 0.01
    ) -> bool:
        """Wait (at most ``timeout`` wall seconds) until ``predicate(fleet)`` holds."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                if predicate(self):
                    return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(interval)

    # ------------------------------------------------------------------ clock

    def _step_all(self) -> None:
        """One fixed step of simulated time for every vehicle, telemetry included."""
        dt = self.step_s
        for k, ap in self.autopilots.items():
            try:
                ap.step(dt)
                self._pending[k].extend(ap.telemetry())
            except Exception as err:  # noqa: BLE001 - one vehicle's bug must not stop the fleet
                ap.note_error(err)
        self.sim_time += dt
        self.steps += 1

    def advance(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time now, regardless of the wall clock.

        Meant for ``realtime=False`` fleets (deterministic tests); the telemetry
        it produces is sent by the loop if the fleet is started.
        """
        if self.realtime and self._thread is not None:
            raise RuntimeError(
                "advance() drives the clock only for a fleet made with realtime=False"
            )
        n = round(seconds / self.step_s)
        with self.lock:
            for _ in range(n):
                self._step_all()
            if self._thread is None and not self._in_process:
                for k in self._pending:
                    self._pending[k].clear()

    # ------------------------------------------------------------------ in process

    def open_in_process(self) -> Fleet:
        """Serve ground stations in this process, without sockets: the caller moves the
        clock (:meth:`advance`) and carries the datagrams (:meth:`exchange`), so a test
        drives vehicles and ground station on one simulated clock."""
        if self.realtime or self._thread is not None:
            raise RuntimeError("in-process driving needs a fleet made with realtime=False, not started")
        self._in_process = True
        for k in self.ids:
            self._codecs.setdefault(k, Codec(k, self.autopilots[k].compid, self.signing_key))
        return self

    def exchange(self, system_id: int, datagrams: Iterable[bytes], now: float) -> list[bytes]:
        """Hand vehicle ``system_id`` the datagrams a ground station sent, at link time ``now``;
        return every datagram it sends (its answers and the telemetry due since the last call)."""
        ap, codec = self.autopilots[system_id], self._codecs[system_id]
        with self.lock:
            out = self._pending[system_id]
            if system_id in self._silenced:
                out.clear()
                ap.drain()
                return []
            for d in datagrams:
                for msg in codec.decode(d):
                    try:
                        out.extend(ap.handle(msg, now))
                    except Exception as err:  # noqa: BLE001 - keep serving whatever arrives
                        ap.note_error(err)
            if codec.gate is not None:
                for msg_id in codec.gate.take_rejected():
                    ap.note_unsigned(msg_id, now)
            out.extend(ap.poll(now))
            out.extend(ap.drain())
            sent = codec.encode(out)
            out.clear()
            return sent

    # ------------------------------------------------------------------ I/O loop

    def start(self) -> Fleet:
        """Bind every vehicle's port and start the loop thread."""
        if self._thread is not None:
            return self
        try:
            for k in self.ids:
                salt = k if self.faults.seed is not None else 0
                self._endpoints[k] = UdpEndpoint(self.port(k), self.faults, salt)
                self._codecs[k] = Codec(k, self.autopilots[k].compid, self.signing_key)
        except OSError:
            self._close_endpoints()
            raise
        self._stop.clear()
        self._wall_start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="sitl-mock-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop and close every socket. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_endpoints()

    def _close_endpoints(self) -> None:
        for ep in self._endpoints.values():
            ep.close()
        self._endpoints.clear()

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        sim_origin = self.sim_time
        wall_origin = time.monotonic()
        tick = max(self.step_s / self.speedup, 0.002)
        by_fd = {ep.fileno(): k for k, ep in self._endpoints.items()}
        ready: list[int] = list(by_fd)
        while not self._stop.is_set():
            now = time.monotonic()
            with self.lock:
                self._service_links(now, {by_fd[fd] for fd in ready})
                if self.realtime:
                    target = sim_origin + (now - wall_origin) * self.speedup
                    n = int((target - self.sim_time) / self.step_s + 1e-9)
                    if n > MAX_STEPS_PER_TICK:  # cannot keep up: run what we can, log the lag
                        self.lag_s += (n - MAX_STEPS_PER_TICK) * self.step_s / self.speedup
                        sim_origin -= (n - MAX_STEPS_PER_TICK) * self.step_s
                        n = MAX_STEPS_PER_TICK
                    for _ in range(n):
                        self._step_all()
                try:
                    self._flush(now)
                except Exception as err:  # noqa: BLE001 - keep the loop alive, say it once
                    self._report(err)
                due = [
                    t for t in (ep.next_due() for ep in self._endpoints.values()) if t is not None
                ]
            timeout = tick
            if due:
                timeout = min(timeout, max(0.0, min(due) - time.monotonic()))
            try:
                ready, _, _ = select.select(list(by_fd), [], [], timeout)
            except (OSError, ValueError):
                if self._stop.is_set():
                    break
                raise

    def _report(self, err: Exception) -> None:
        self.loop_errors += 1
        if self.loop_errors == 1:
            print(
                f"sitl-mock: internal error in the fleet loop (continuing): {err!r}",
                file=sys.stderr,
            )

    def _service_links(self, now: float, readable: set[int]) -> None:
        """Read the sockets that have data (and delay lines that are due); answer at once."""
        for k, ep in self._endpoints.items():
            ap, codec = self.autopilots[k], self._codecs[k]
            held = ep.inbound is not None and ep.inbound.next_due() is not None
            datagrams = ep.read(now) if k in readable or held else []
            if k in self._silenced:
                continue
            out = self._pending[k]
            for d in datagrams:
                for msg in codec.decode(d):
                    try:
                        out.extend(ap.handle(msg, now))
                    except Exception as err:  # noqa: BLE001 - keep serving whatever arrives
                        ap.note_error(err)
            if codec.gate is not None:
                for msg_id in codec.gate.take_rejected():
                    ap.note_unsigned(msg_id, now)
            out.extend(ap.poll(now))

    def _flush(self, now: float) -> None:
        for k, ep in self._endpoints.items():
            ap = self.autopilots[k]
            out = self._pending[k]
            out.extend(ap.drain())
            if k in self._silenced:
                out.clear()
                ep.flush(now)
                continue
            if out:
                ep.write(self._codecs[k].encode(out), now)
                out.clear()
            else:
                ep.flush(now)
