"""One MAVLink link to one vehicle: the thin driver around the protocol state machines.

A :class:`Link` owns a pymavlink ``mavutil`` connection (``udpin:``, ``udpout:``, ``tcp:``
strings), one reader thread and the clock. The reader thread parses what arrives, keeps the
latest message of each type (telemetry for the flight loop and the dashboard), sends the
ground station's HEARTBEAT at 1 Hz, and feeds the one operation in progress
(``transfer.Operation``) with the vehicle's messages, sending what it answers. Callers block
in :meth:`Link.run` until the operation is done; each link runs its own operation, so a
fleet transfers concurrently.

The vehicle is whoever sends the first autopilot HEARTBEAT (not a GCS, autopilot field not
INVALID): its system and component ids address everything after, and messages from other
systems on the same link are ignored. One vehicle per link, as an ArduPilot SITL TCP port
serves one client.

With a :class:`~.signing.SigningKey` the link signs everything it sends (MAVLink 2 signing,
its own link id, a monotonic timestamp) and drops every frame not signed with the key, so
a vehicle with another key (or none) is never identified and the reason says why.

The reader thread survives whatever arrives: garbage, truncated frames, absurd fields. A
message that makes handling it raise is dropped and counted (``dropped``, ``last_drop``),
and the link keeps serving the vehicle.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")  # mission_type and MISSION_ITEM_INT need MAVLink 2

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ..mission import Autopilot  # noqa: E402
from .signing import SigningKey, SigningStats, enable_signing  # noqa: E402
from .transfer import Message, Operation, Outcome, Result  # noqa: E402

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl
HEARTBEAT_PERIOD_S = 1.0
#: ArduPlane's flight mode number while its EKF initialises (it refuses missions then).
ARDUPLANE_INITIALISING = 16
SITL_BASE_PORT = 5760  # ArduPilot SITL instance i serves tcp:127.0.0.1:(5760 + 10 i)


class LinkError(RuntimeError):
    """A failure on the link to one vehicle: ``vehicle_id`` (or the URL) and the reason."""

    def __init__(self, vehicle_id: int | None, reason: str, url: str | None = None):
        self.vehicle_id = vehicle_id
        self.reason = reason
        self.url = url
        who = f"vehicle {vehicle_id}" if vehicle_id is not None else (url or "link")
        super().__init__(f"{who}: {reason}")


class ConnectionSpecError(ValueError):
    """A connection string that cannot be opened as given (bad form, port in use): bad input."""


_URL = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([^:]*):(\d+)$")


def sitl_url(instance: int) -> str:
    """The TCP URL of ArduPilot SITL instance ``instance`` (0-based)."""
    return f"tcp:127.0.0.1:{SITL_BASE_PORT + 10 * instance}"


def check_url(url: str) -> tuple[str, str, int]:
    """Validate a mavutil connection string; return (kind, host, port).

    Raises :class:`ConnectionSpecError` naming what is wrong.
    """
    m = _URL.match(url.strip())
    if not m:
        raise ConnectionSpecError(
            f"bad connection string {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    kind, host, port_s = m.groups()
    port = int(port_s)
    if not 1 <= port <= 65535:
        raise ConnectionSpecError(f"bad connection string {url!r}: port {port} is not in 1-65535")
    if kind in ("udpout", "tcp") and not host:
        raise ConnectionSpecError(f"bad connection string {url!r}: no host to connect to")
    return kind, host or "0.0.0.0", port


def _check_port_free(kind: str, host: str, port: int, url: str) -> None:
    """mavutil binds UDP with SO_REUSEADDR, which hides a port in use: probe it first."""
    stype = socket.SOCK_DGRAM if kind in ("udpin", "udp") else socket.SOCK_STREAM
    probe = socket.socket(socket.AF_INET, stype)
    try:
        probe.bind((host, port))
    except OSError as err:
        if err.errno == errno.EADDRINUSE:
            raise ConnectionSpecError(f"cannot listen on {url}: port {port} is already in use") from None
        raise ConnectionSpecError(f"cannot listen on {url}: {err.strerror}") from None
    finally:
        probe.close()


class StatusTextJoiner:
    """STATUSTEXT chunks joined into whole texts (MAVLink 2: a text longer than 50 characters
    goes out as chunks sharing a non-zero ``id``, the last one shorter than 50; PX4 sends its
    longer messages so, e.g. "Arming denied: Resolve system health failures first"). PX4's
    trailing tab (its marker of a text that also went out as an event) is dropped."""

    SIZE = 50
    MAX_CHUNKS = 8  # a text whose end never comes is given out as it stands

    def __init__(self) -> None:
        self._parts: dict[int, list[str]] = {}

    def add(self, text: str, text_id: int = 0) -> str | None:
        """The whole text once complete, else ``None`` (a chunk of a longer one)."""
        raw = text.split("\x00", 1)[0]
        if not text_id:
            return raw.rstrip("\t")
        parts = self._parts.setdefault(text_id, [])
        parts.append(raw)
        if len(raw) < self.SIZE or len(parts) >= self.MAX_CHUNKS:
            del self._parts[text_id]
            return "".join(parts).rstrip("\t")
        return None


@dataclass(frozen=True)
class Identity:
    """Who answered on a link, from its HEARTBEAT."""

    system_id: int
    component_id: int
    autopilot: Autopilot
    vehicle_type: int  # MAV_TYPE


class Link:
    """A MAVLink link to one vehicle (see the module docstring). Use as a context manager."""

    def __init__(self, url: str, *, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = GCS_COMPONENT_ID, heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
                 signing_key: SigningKey | None = None, accept_unsigned: bool = False):
        kind, host, port = check_url(url)
        if kind in ("udpin", "udp", "tcpin"):
            _check_port_free(kind, host, port, url)
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.heartbeat_period_s = heartbeat_period_s
        try:
            self._conn = mavutil.mavlink_connection(
                url, source_system=system_id, source_component=component_id,
                dialect="ardupilotmega", retries=1, autoreconnect=False)
        except OSError as err:
            raise LinkError(None, f"cannot open {url}: {err.strerror or err}", url) from None
        self._conn.robust_parsing = True
        self._conn.mav.robust_parsing = True
        self.signing_link_id: int | None = None
        self.signing: SigningStats | None = None
        if signing_key is not None:
            self.signing_link_id, self.signing = enable_signing(
                self._conn.mav, signing_key, accept_unsigned=accept_unsigned)
        self.dropped = 0  # messages whose handling raised (a hostile or broken peer)
        self.last_drop: str | None = None
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._op: Operation | None = None
        self._op_done = threading.Event()
        self._stop = threading.Event()
        self._identified = threading.Event()
        self.identity: Identity | None = None
        self.error: str | None = None
        self._latest: dict[str, tuple[Message, float]] = {}
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=50)
        self._texts = StatusTextJoiner()
        self._listeners: list[Callable[[Message, float], None]] = []
        self._next_heartbeat = 0.0
        self.received = 0
        self._thread = threading.Thread(target=self._read_loop, name=f"link {url}", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the reader thread and close the socket (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self._conn.close()

    @property
    def vehicle_id(self) -> int | None:
        return self.identity.system_id if self.identity else None

    def wait_vehicle(self, timeout_s: float = 10.0) -> Identity:
        """Block until the vehicle's HEARTBEAT names it; :class:`LinkError` on timeout."""
        if not self._identified.wait(timeout_s):
            why = self.error or f"no vehicle HEARTBEAT within {timeout_s:g} s"
            hint = self.signing_hint()
            raise LinkError(None, f"{why}; {hint}" if hint else why, self.url)
        assert self.identity is not None
        return self.identity

    def signing_hint(self) -> str | None:
        """Why the vehicle may be ignoring us or we it, from the signature checks (key-free)."""
        st = self.signing
        if st is not None:
            if st.good == 0 and st.bad:
                return (f"{st.bad} frames arrived signed with a different key (or replayed): "
                        "check the signing key")
            if st.good == 0 and st.unsigned_refused:
                return (f"{st.unsigned_refused} unsigned frames refused: the vehicle does not sign, "
                        "but a signing key is set")
            return None
        if self._conn.mav.signing.sig_count:
            return ("the vehicle signs its messages (MAVLink 2 signing) and may ignore unsigned ones: "
                    "give its signing key (--signing-key)")
        return None

    # ---------------------------------------------------------------- telemetry

    def latest(self, msg_type: str) -> tuple[Message, float] | None:
        """The last message of ``msg_type`` from the vehicle and when it came (monotonic s)."""
        return self._latest.get(msg_type)

    def add_listener(self, fn: Callable[[Message, float], None]) -> None:
        """Call ``fn(msg, now)`` for every message from the vehicle (in the reader thread)."""
        self._listeners.append(fn)

    @property
    def heartbeat_age_s(self) -> float | None:
        hb = self.latest("HEARTBEAT")
        return None if hb is None else time.monotonic() - hb[1]

    @property
    def booting(self) -> bool:
        """The vehicle is still starting up (MAV_STATE_BOOT, or ArduPlane in INITIALISING): it
        refuses missions until it is ready. (MAV_STATE_UNINIT is not booting: peers that
        never report a state, such as MAVSDK's server components, send it for ever.)"""
        hb = self.latest("HEARTBEAT")
        if hb is None:
            return True
        msg = hb[0]
        if msg.system_status == mavlink.MAV_STATE_BOOT:
            return True
        ident = self.identity
        return bool(ident and ident.autopilot is Autopilot.ARDUPILOT
                    and ident.vehicle_type == mavlink.MAV_TYPE_FIXED_WING
                    and msg.custom_mode == ARDUPLANE_INITIALISING)

    @property
    def on_ground(self) -> bool:
        """Landed (EXTENDED_SYS_STATE when the vehicle sends it; else: disarmed)."""
        ext = self.latest("EXTENDED_SYS_STATE")
        if ext is not None and ext[0].landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
            return ext[0].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        hb = self.latest("HEARTBEAT")
        return not (hb and hb[0].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait (bounded) until the vehicle no longer reports booting."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if not self.booting:
                return True
            time.sleep(0.05)
        return not self.booting

    # ---------------------------------------------------------------- operations

    def send(self, msg: Message) -> None:
        """Send one message to the vehicle (any thread)."""
        with self._send_lock:
            try:
                self._conn.mav.send(msg)
            except OSError as err:  # a closed TCP peer, an unreachable UDP port
                self.error = f"send failed: {err.strerror or err}"

    def run(self, op: Operation, timeout_s: float | None = None,
            on_progress: Callable[[int, int], None] | None = None) -> Outcome:
        """Run ``op`` to completion against the vehicle and return its outcome.

        Bounded: the operation gives up after its own silence limit; ``timeout_s`` bounds
        the whole operation too (default: unbounded while the vehicle keeps answering).
        ``on_progress(done, total)`` is called from this thread about every 50 ms.
        """
        ident = self.identity
        if ident is None:
            ident = self.wait_vehicle()
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._lock:
            if self._op is not None:
                raise RuntimeError("an operation is already running on this link")
            self._op = op
            self._op_done.clear()
            out = op.start(time.monotonic())
        for m in out:
            self.send(m)
        try:
            while not self._op_done.wait(0.05):
                if on_progress is not None:
                    on_progress(*op.progress)
                if self._stop.is_set() or not self._thread.is_alive():
                    return Outcome(Result.TIMEOUT, f"link closed: {self.error or 'stopped'}")
                if deadline is not None and time.monotonic() > deadline:
                    return Outcome(Result.TIMEOUT, f"{op.name} did not finish within {timeout_s:g} s")
            assert op.outcome is not None
            if on_progress is not None:
                on_progress(*op.progress)
            hint = self.signing_hint() if op.outcome.result is Result.TIMEOUT else None
            if hint:
                return Outcome(op.outcome.result, f"{op.outcome.message}; {hint}", op.outcome.ack)
            return op.outcome
        finally:
            with self._lock:
                self._op = None

    # ---------------------------------------------------------------- reader

    def _read_loop(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= self._next_heartbeat:
                    self._next_heartbeat = now + self.heartbeat_period_s
                    self.send(mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))
                self._conn.select(0.01)
                for _ in range(1000):  # bounded, so a flood cannot starve the heartbeat
                    try:
                        msg = self._conn.recv_msg()
                    except mavlink.MAVError as err:  # a frame pymavlink could not parse
                        self._drop(f"unparsable frame: {err}")
                        continue
                    if msg is None:
                        break
                    try:
                        self._handle(msg, time.monotonic())
                    except Exception as err:  # noqa: BLE001 - a hostile message must not stop the link
                        self._drop(f"{msg.get_type()}: {type(err).__name__}: {err}")
                self._poll(time.monotonic())
        except Exception as err:  # noqa: BLE001 - the reason goes to whoever waits on the link
            self.error = f"{type(err).__name__}: {err}"
            self._stop.set()
            self._op_done.set()

    def _drop(self, why: str) -> None:
        self.dropped += 1
        self.last_drop = why[:200]

    def _handle(self, msg: Message, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.identity is None:
            if (kind == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS
                    and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID):
                self.identity = Identity(src, comp, Autopilot.from_heartbeat(msg.autopilot), msg.type)
                self._identified.set()
            else:
                return
        ident = self.identity
        if src != ident.system_id:
            return
        self.received += 1
        if comp == ident.component_id:
            self._latest[kind] = (msg, now)
        if kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            whole = self._texts.add(text, getattr(msg, "id", 0))
            if whole is not None:
                self.statustext.append((now, msg.severity, whole))
        for fn in self._listeners:
            fn(msg, now)
        if comp != ident.component_id:
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.system_id):
            return
        with self._lock:
            op = self._op
            out = [] if op is None else op.receive(msg, now)
            if op is not None and op.done:
                self._op_done.set()
        for m in out:
            self.send(m)

    def _poll(self, now: float) -> None:
        with self._lock:
            op = self._op
            if op is None:
                return
            out = op.poll(now)
            if op.done:
                self._op_done.set()
        for m in out:
            self.send(m)


def open_links(urls: list[str], *, timeout_s: float = 10.0, system_id: int = GCS_SYSTEM_ID,
               signing_key: SigningKey | None = None) -> list[Link]:
    """Open every URL and wait for each vehicle's HEARTBEAT (concurrently, bounded).

    Two links that reach the same system id are an error; so is a link with no vehicle.
    On any error the links already opened are closed.
    """
    links: list[Link] = []
    try:
        for url in urls:
            links.append(Link(url, system_id=system_id, signing_key=signing_key))
        deadline = time.monotonic() + timeout_s
        for link in links:
            link.wait_vehicle(max(0.0, deadline - time.monotonic()))
        seen: dict[int, str] = {}
        for link in links:
            sid = link.vehicle_id
            assert sid is not None
            if sid in seen:
                raise LinkError(sid, f"both {seen[sid]} and {link.url} reach system id {sid}: "
                                "one link per vehicle")
            seen[sid] = link.url
        return links
    except BaseException:
        for link in links:
            link.close()
        raise
