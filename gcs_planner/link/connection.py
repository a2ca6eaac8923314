"""One MAVLink link to one vehicle: its socket, its identity, its telemetry, its operation.

A :class:`Link` owns a pymavlink ``mavutil`` connection (``udpin:``, ``udpout:``, ``tcp:``
strings; or any object with ``mav``, ``recv_msg()``, ``close()``, such as the test
harness's in-memory pipe) and is driven by a :class:`~.loop.Loop`, the one I/O loop that
serves every link of a fleet in the thread that drives it. Each step the loop has the link
read what arrived (:meth:`Link.read`: the latest message of each type is kept for the
dashboard; the one operation in progress, a ``transfer.Operation``, is fed and its answers
sent) and poll (:meth:`Link.poll`: the ground station's HEARTBEAT at 1 Hz, re-sends). The
blocking calls (:meth:`Link.run`, :meth:`Link.wait_vehicle`, :meth:`Link.wait_ready`) drive
the loop until they are done; nothing happens between them.

The vehicle is whoever sends the first autopilot HEARTBEAT (not a GCS, autopilot field not
INVALID): its system and component ids address everything after, and messages from other
systems on the same link are ignored. One vehicle per link, as an ArduPilot SITL TCP port
serves one client (and PX4 answers only the first address that talks to it).

With a :class:`~.signing.SigningKey` the link signs everything it sends (MAVLink 2 signing,
its own link id, a monotonic timestamp) and drops every frame not signed with the key, so
a vehicle with another key (or none) is never identified and the reason says why.

Garbage and truncated frames are dropped and counted (``dropped``, ``last_drop``); the
machines are hardened against absurd fields (tests/link/test_fuzz_link.py), and an
exception in one is a bug that ends the caller's call with it, never a silent drop.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import os
import re
import socket
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # mission_type and MISSION_ITEM_INT need MAVLink 2

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ..mission import Autopilot  # noqa: E402
from .loop import Loop, outcome_task  # noqa: E402
from .signing import SigningKey, SigningStats, enable_signing  # noqa: E402
from .transfer import Message, Operation, Outcome, Result  # noqa: E402

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl
HEARTBEAT_PERIOD_S = 1.0
#: ArduPlane's flight mode number while its EKF initialises (it refuses missions then).
ARDUPLANE_INITIALISING = 16
SITL_BASE_PORT = 5760  # ArduPilot SITL instance i serves tcp:127.0.0.1:(5760 + 10 i)
#: Messages read from one link in one step of the loop (a flood cannot starve the others).
MAX_READ_PER_STEP = 1000
#: Bytes asked of a socket at once (a UDP datagram; the MAVLink frames a TCP stream holds).
READ_CHUNK = 65535
#: Connections read in chunks and parsed directly (see :meth:`Link.read`).
_CHUNKED = (mavutil.mavudp, mavutil.mavtcp)
#: Bytes of a MAVLink 2 frame around its payload (10 header, 2 checksum).
_V2_MIN_FRAME = 12
#: Errors of a send on a TCP stream whose peer has gone.
_STREAM_GONE = frozenset({errno.EPIPE, errno.ECONNRESET, errno.ENOTCONN, errno.ECONNABORTED})
#: What pymavlink raises for a frame it cannot take, in either dialect a connection may use.
_MAV_ERRORS = (mavlink.MAVError, ardupilotmega.MAVError)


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
    if host and all(c.isdigit() or c == "." for c in host):  # meant as an address: a typo is no name
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise ConnectionSpecError(f"bad connection string {url!r}: {host} is not an IPv4 address") from None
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


class _StreamWriter:
    """Where pymavlink writes a TCP link's frames: the whole frame or an error (``mavtcp.write``
    swallows a reset after printing to stdout, and may send part of a frame)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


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
                 signing_key: SigningKey | None = None, accept_unsigned: bool = False,
                 loop: Loop | None = None, connection: Any = None):
        if connection is None:
            kind, host, port = check_url(url)
            if kind in ("udpin", "udp", "tcpin"):
                _check_port_free(kind, host, port, url)
            try:
                connection = mavutil.mavlink_connection(
                    url, source_system=system_id, source_component=component_id,
                    dialect="ardupilotmega", retries=1, autoreconnect=False)
            except OSError as err:
                raise LinkError(None, f"cannot open {url}: {err.strerror or err}", url) from None
            connection.robust_parsing = True
            connection.mav.robust_parsing = True
            if isinstance(connection, mavutil.mavtcp):
                connection.mav.file = _StreamWriter(connection.port)
        self._conn = connection
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.heartbeat_period_s = heartbeat_period_s
        self.signing_link_id: int | None = None
        self.signing: SigningStats | None = None
        if signing_key is not None:
            self.signing_link_id, self.signing = enable_signing(
                self._conn.mav, signing_key, accept_unsigned=accept_unsigned)
        self.dropped = 0  # frames pymavlink could not parse (garbage, a hostile peer)
        self.last_drop: str | None = None
        self._slot = threading.Lock()  # guards only the check-and-set of the operation slot
        self._op: Operation | None = None
        self.closed = False
        self.identity: Identity | None = None
        self.error: str | None = None
        self._latest: dict[str, tuple[Message, float]] = {}
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=50)
        self._next_heartbeat = -float("inf")
        self._texts = StatusTextJoiner()
        self._listeners: list[Callable[[Message, float], None]] = []
        self.received = 0
        self.loop = loop if loop is not None else Loop()
        self.loop.add(self)

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the socket and leave the loop (idempotent)."""
        with self.loop._driving:  # not in the middle of a step that reads this link
            self.closed = True
            with contextlib.suppress(OSError):
                self._conn.close()

    def move_to(self, loop: Loop) -> None:
        """Be driven by ``loop`` from now on (links used together share one loop)."""
        self.loop.remove(self)
        self.loop = loop
        loop.add(self)

    def fileno(self) -> int | None:
        return None if self.closed else getattr(self._conn, "fd", None)

    @property
    def vehicle_id(self) -> int | None:
        return self.identity.system_id if self.identity else None

    def wait_vehicle(self, timeout_s: float = 10.0) -> Identity:
        """Drive the loop until the vehicle's HEARTBEAT names it; :class:`LinkError` on timeout."""
        if self.identity is None:
            self.loop.run_until(lambda: self.identity is not None or self.closed, timeout_s)
        if self.identity is None:
            raise self.no_vehicle_error(timeout_s)
        return self.identity

    def no_vehicle_error(self, timeout_s: float) -> LinkError:
        why = self.error or f"no vehicle HEARTBEAT within {timeout_s:g} s"
        hint = self.signing_hint()
        return LinkError(None, f"{why}; {hint}" if hint else why, self.url)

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
        """The last message of ``msg_type`` from the vehicle and when it came (loop time)."""
        return self._latest.get(msg_type)

    def add_listener(self, fn: Callable[[Message, float], None]) -> None:
        """Call ``fn(msg, now)`` for every message from the vehicle's system, in the thread
        that drives the loop; an exception in ``fn`` ends that driving call with it."""
        self._listeners.append(fn)

    @property
    def heartbeat_age_s(self) -> float | None:
        hb = self.latest("HEARTBEAT")
        return None if hb is None else self.loop.now() - hb[1]

    @property
    def booting(self) -> bool:
        """The vehicle is still starting up (MAV_STATE_BOOT, or ArduPlane in INITIALISING): it
        refuses missions until it is ready. (MAV_STATE_UNINIT is not booting: peers that
        never report a state, such as MAVSDK's server components, send it for ever.)"""
        hb = self.latest("HEARTBEAT")
        if hb is None:
            return True
        return vehicle_booting(self.identity, hb[0])

    @property
    def on_ground(self) -> bool:
        """Landed (EXTENDED_SYS_STATE when the vehicle sends it; else: disarmed)."""
        ext = self.latest("EXTENDED_SYS_STATE")
        hb = self.latest("HEARTBEAT")
        return vehicle_on_ground(None if ext is None else ext[0], None if hb is None else hb[0])

    def wait_ready(self, timeout_s: float) -> bool:
        """Drive the loop (bounded) until the vehicle no longer reports booting."""
        self.loop.run_until(lambda: not self.booting or self.closed, timeout_s)
        return not self.booting

    # ---------------------------------------------------------------- operations

    def send(self, msg: Message) -> None:
        """Send one message to the vehicle."""
        if self.closed:
            return
        try:
            self._conn.mav.send(msg)
        except OSError as err:  # a closed TCP peer, an unreachable UDP port
            self.error = f"send failed: {err.strerror or err}"
            if isinstance(self._conn, mavutil.mavtcp) and err.errno in _STREAM_GONE:
                self.closed = True

    def begin(self, op: Operation, now: float) -> None:
        """Make ``op`` this link's running operation and send its first messages."""
        with self._slot:
            if self._op is not None:
                raise RuntimeError("an operation is already running on this link")
            self._op = op
        for m in op.start(now):
            self.send(m)

    def end(self, op: Operation, timed_out_s: float | None = None) -> Outcome:
        """Free the slot and return ``op``'s outcome (a timeout if it did not finish)."""
        with self._slot:
            if self._op is op:
                self._op = None
        if not op.done:
            if self.closed or self.error:
                return Outcome(Result.TIMEOUT, f"link closed: {self.error or 'stopped'}")
            return Outcome(Result.TIMEOUT, f"{op.name} did not finish within {timed_out_s:g} s")
        assert op.outcome is not None
        hint = self.signing_hint() if op.outcome.result is Result.TIMEOUT else None
        if hint:
            return Outcome(op.outcome.result, f"{op.outcome.message}; {hint}", op.outcome.ack)
        return op.outcome

    def run(self, op: Operation, timeout_s: float | None = None,
            on_progress: Callable[[int, int], None] | None = None) -> Outcome:
        """Run ``op`` to completion against the vehicle (driving the loop) and return its outcome.

        Bounded: the operation gives up after its own silence limit; ``timeout_s`` bounds
        the whole operation too (default: unbounded while the vehicle keeps answering).
        ``on_progress(done, total)`` is called about every 50 ms.
        """
        if self.identity is None:
            self.wait_vehicle()
        return self.loop.run_task(outcome_task(self, op, timeout_s, on_progress))

    # ---------------------------------------------------------------- the loop's side

    def read(self, now: float, once: bool = False) -> list[Message]:
        """What has arrived (bounded, so a flood cannot starve the rest of the step), handled;
        returns the messages from the vehicle, for the loop's machines. ``once``: one datagram
        (or one read of a TCP stream) only, for a loop that knows the socket is readable and
        asks again (no read that finds nothing).

        A UDP or TCP socket is read in whole chunks and parsed by pymavlink directly (not
        through ``mavutil``'s ``recv_msg``, whose per-message bookkeeping this link does not
        use): a datagram that is one whole MAVLink 2 frame (as every autopilot sends them) goes
        straight to ``MAVLink.decode``; any other chunk through pymavlink's parser, every frame
        of it at once, a datagram's leftover bytes (a truncated frame) dropped with it rather
        than prefixed to the next one. A frame that does not decode (CRC, signature, garbage)
        is dropped and counted."""
        mine: list[Message] = []
        if self.closed:
            return mine
        conn = self._conn
        chunked = isinstance(conn, _CHUNKED)
        budget = MAX_READ_PER_STEP
        while budget > 0:
            if chunked:
                msgs = self._read_chunk(conn)
                if msgs is None:
                    break
            else:
                try:
                    msg = conn.recv_msg()
                except _MAV_ERRORS as err:  # a frame pymavlink could not parse
                    self._drop(f"unparsable frame: {err}")
                    budget -= 1
                    continue
                except OSError as err:  # the peer closed a TCP link
                    self.error = f"receive failed: {err.strerror or err}"
                    self.closed = True
                    break
                if msg is None:
                    break
                msgs = (msg,)
            for msg in msgs:
                budget -= 1
                if self._handle(msg, now):
                    mine.append(msg)
            if once and chunked:
                break
        return mine

    def _read_chunk(self, conn: Any) -> list[Message] | None:
        """The frames of one datagram (UDP) or of what the stream holds (TCP); ``None`` when
        nothing is waiting or the link just closed."""
        if isinstance(conn, mavutil.mavtcp):
            data = self._recv_stream(conn)
        else:
            try:
                data = conn.recv(READ_CHUNK)
            except OSError as err:
                self.error = f"receive failed: {err.strerror or err}"
                self.closed = True
                return None
        if not data:
            return None
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        mav = conn.mav
        udp = isinstance(conn, mavutil.mavudp)
        n = len(data)
        if (udp and n >= _V2_MIN_FRAME and data[0] == mavlink.PROTOCOL_MARKER_V2 and not mav.buf
                and data[2] & ~mavlink.MAVLINK_IFLAG_SIGNED == 0
                and n == _V2_MIN_FRAME + data[1] + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0)):
            try:  # one whole frame: pymavlink's decode, without its byte-stream parser
                msg = mav.decode(bytearray(data))
            except _MAV_ERRORS as err:
                self._drop(f"undecodable frame: {err}")
                return []
            mav.total_bytes_received += n
            mav.total_packets_received += 1
            return [msg]
        out: list[Message] = []
        chunk = data
        for _ in range(MAX_READ_PER_STEP):
            try:
                msg = mav.parse_char(chunk)
            except _MAV_ERRORS as err:  # a frame pymavlink could not parse
                self._drop(f"unparsable frame: {err}")
                chunk = b""
                continue
            if msg is None:
                break
            out.append(msg)
            if not mav.buf:  # pymavlink empties its buffer once every byte is parsed
                return out
            chunk = b""
        if udp:  # a datagram holds whole frames: forget any remnant
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
        return out

    def _recv_stream(self, conn: Any) -> bytes | None:
        """What a TCP stream holds, read from its socket here rather than by ``mavtcp.recv``:
        that one takes the peer's end of the stream (EOF) for "nothing yet" and prints "EOF on
        TCP socket" to stdout, so a SITL that exits would make the loop spin on a readable
        socket and flood the output. Here the end, or a reset, closes the link with the reason."""
        try:
            data = conn.port.recv(READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as err:
            self.error = f"receive failed: {err.strerror or err}"
            self.closed = True
            return None
        if not data:
            self.error = "the vehicle closed the TCP connection"
            self.closed = True
            return None
        return data

    def poll(self, now: float) -> None:
        """The ground station's heartbeat when due, and the running operation's re-sends."""
        if self.closed:
            return
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.heartbeat_period_s
            self.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))
        op = self._op
        if op is not None:
            for m in op.poll(now):
                self.send(m)

    def _drop(self, why: str) -> None:
        self.dropped += 1
        self.last_drop = why[:200]

    def _handle(self, msg: Message, now: float) -> bool:
        """Identity, telemetry, STATUSTEXT and the running operation; True for a message
        from the vehicle's system."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return False
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.identity is None:
            if (kind == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS
                    and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID):
                self.identity = Identity(src, comp, Autopilot.from_heartbeat(msg.autopilot), msg.type)
            else:
                return False
        ident = self.identity
        if src != ident.system_id:
            return False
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
            return True
        target = getattr(msg, "target_system", 0)
        op = self._op
        if op is not None and target in (0, self.system_id):
            for m in op.receive(msg, now):
                self.send(m)
        return True


def statustext_of(msg: Message) -> str:
    """A STATUSTEXT's text as a str (pymavlink gives bytes or str)."""
    text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
    return text.rstrip("\x00")


def vehicle_booting(identity: Identity | None, heartbeat: Message) -> bool:
    """MAV_STATE_BOOT, or ArduPlane in its INITIALISING mode."""
    if heartbeat.system_status == mavlink.MAV_STATE_BOOT:
        return True
    return bool(identity and identity.autopilot is Autopilot.ARDUPILOT
                and identity.vehicle_type == mavlink.MAV_TYPE_FIXED_WING
                and heartbeat.custom_mode == ARDUPLANE_INITIALISING)


def vehicle_on_ground(ext_sys_state: Message | None, heartbeat: Message | None) -> bool:
    """Landed: EXTENDED_SYS_STATE when the vehicle sends it, else disarmed."""
    if ext_sys_state is not None and ext_sys_state.landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
        return ext_sys_state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    return not (heartbeat and heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def open_links(urls: list[str], *, timeout_s: float = 10.0, system_id: int = GCS_SYSTEM_ID,
               signing_key: SigningKey | None = None, loop: Loop | None = None) -> list[Link]:
    """Open every URL on one loop and wait for each vehicle's HEARTBEAT (all at once, bounded).

    Two links that reach the same system id are an error; so is a link with no vehicle.
    On any error the links already opened are closed.
    """
    loop = loop if loop is not None else Loop()
    links: list[Link] = []
    try:
        for url in urls:
            links.append(Link(url, system_id=system_id, signing_key=signing_key, loop=loop))
        loop.run_until(lambda: all(lk.identity is not None or lk.closed for lk in links), timeout_s)
        for link in links:
            if link.identity is None:
                raise link.no_vehicle_error(timeout_s)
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
