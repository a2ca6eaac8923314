"""The simulated world of the harness: a fake clock and in-memory pipes to the mock fleet."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_planner.link import GCS_SYSTEM_ID, Link, Loop
from gcs_planner.link.connection import GCS_COMPONENT_ID
from gcs_planner.link.signing import SigningKey
from sitl_mock.fleet import Fleet
from sitl_mock.link import DelayLine, FaultModel

#: Simulated seconds per wait of the loop (the granularity of every timer in a harness run).
STEP_S = 0.05


def _whole_v2_frame(data: bytes) -> bool:
    """Whether ``data`` is exactly one MAVLink 2 frame (signed or not), by its header."""
    n = len(data)
    return (n >= 12 and data[0] == mavlink.PROTOCOL_MARKER_V2
            and data[2] & ~mavlink.MAVLINK_IFLAG_SIGNED == 0
            and n == 12 + data[1] + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0))


class _Error:
    """A frame pymavlink refused, kept in order with the messages."""

    def __init__(self, err: Exception) -> None:
        self.err = err


class MemoryConnection:
    """The ground station's end of one in-memory pipe: what a Link needs of a connection
    (``mav`` to encode and sign, ``recv_msg()``, ``close()``); one datagram per message."""

    def __init__(self, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID) -> None:
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.outbox: list[bytes] = []
        self.inbox: deque = deque()
        self.closed = False
        self.fd = None

    def write(self, buf: bytes) -> None:  # pymavlink writes each packed message here
        if not self.closed:
            self.outbox.append(bytes(buf))

    def deliver(self, datagram: bytes) -> None:
        """One datagram in: a whole MAVLink 2 frame (as the mock sends every message) goes
        straight to pymavlink's ``decode``, as :meth:`Link.read` does for UDP; anything else
        through pymavlink's parser, a truncated remnant dropped with the datagram."""
        d = self.mav
        if _whole_v2_frame(datagram):
            try:
                msg = d.decode(bytearray(datagram))
            except mavlink.MAVError as err:  # robust parsing: what the parser would return
                msg = mavlink.MAVLink_bad_data(bytearray(datagram), err.message)
            self.inbox.append(msg)
            return
        try:
            msgs = d.parse_buffer(datagram) or []
        except mavlink.MAVError as err:
            self.inbox.append(_Error(err))
            msgs = []
        self.inbox.extend(msgs)
        # a datagram holds whole frames: never let a truncated one poison the next
        d.buf, d.buf_index, d.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2

    def recv_msg(self):
        if not self.inbox:
            return None
        m = self.inbox.popleft()
        if isinstance(m, _Error):
            raise m.err
        return m

    def close(self) -> None:
        self.closed = True


class SimWorld:
    """The harness's clock and wire: each :meth:`wait` is one fixed step of the fleet."""

    def __init__(self, fleet: Fleet, *, faults: FaultModel | None = None, step_s: float = STEP_S) -> None:
        self.fleet = fleet.open_in_process()
        self.t = 0.0
        self.step_s = step_s
        self.faults = faults or FaultModel()
        self.pipes: dict[int, MemoryConnection] = {}
        self._up: dict[int, DelayLine] = {}
        self._down: dict[int, DelayLine] = {}
        self.steps = 0
        self._owed = 0.0
        self._timers: list[tuple[float, Callable[[], object]]] = []

    def at(self, t: float, fn: Callable[[], object]) -> None:
        """Call ``fn()`` once the world's clock reaches ``t`` (e.g. a vehicle coming back)."""
        self._timers.append((t, fn))

    def now(self) -> float:
        return self.t

    def line_stats(self) -> dict[str, int]:
        """What the fault lines did, summed over both directions and every vehicle."""
        lines = [*self._up.values(), *self._down.values()]
        return {k: sum(getattr(d, k) for d in lines) for k in ("dropped", "duplicated", "reordered")}

    def connection(self, system_id: int, gcs_system_id: int = GCS_SYSTEM_ID) -> MemoryConnection:
        """The in-memory pipe to vehicle ``system_id`` (one ground station per vehicle)."""
        conn = MemoryConnection(gcs_system_id)
        self.pipes[system_id] = conn
        self._up[system_id] = DelayLine(self.faults, 2 * system_id)
        self._down[system_id] = DelayLine(self.faults, 2 * system_id + 1)
        return conn

    def wait(self, links: Sequence[Link], timeout_s: float) -> None:
        """One step: what the ground sent goes up, the fleet moves ``step_s``, its answers
        and telemetry come down (through the fault lines)."""
        t = self.t
        for k, conn in self.pipes.items():
            for d in conn.outbox:
                self._up[k].push(d, t)
            conn.outbox.clear()
        self._owed += self.step_s  # the fleet moves in its own fixed steps
        n = int(self._owed / self.fleet.step_s + 1e-9)
        if n:
            self.fleet.advance(n * self.fleet.step_s)
            self._owed -= n * self.fleet.step_s
        self.t = t = round(t + self.step_s, 9)
        self.steps += 1
        due = [fn for when, fn in self._timers if when <= t]
        self._timers = [(when, fn) for when, fn in self._timers if when > t]
        for fn in due:
            fn()
        for k, conn in self.pipes.items():
            arrived = self._up[k].due(t)
            for d in self.fleet.exchange(k, arrived, t):  # type: ignore[arg-type]
                self._down[k].push(d, t)
            if not conn.closed:
                for d in self._down[k].due(t):
                    conn.deliver(d)  # type: ignore[arg-type]

    def open_links(self, ids: Sequence[int] | None = None, *, signing_key: SigningKey | None = None,
                   system_id: int = GCS_SYSTEM_ID, timeout_s: float = 30.0) -> list[Link]:
        """One link per vehicle on one loop in this world, each vehicle identified."""
        loop = Loop(self)
        links = [Link(f"memory:{k}", connection=self.connection(k, system_id), loop=loop,
                      system_id=system_id, signing_key=signing_key)
                 for k in (ids if ids is not None else self.fleet.ids)]
        loop.run_until(lambda: all(lk.identity is not None for lk in links), timeout_s)
        for lk in links:
            if lk.identity is None:
                raise lk.no_vehicle_error(timeout_s)
        return links
