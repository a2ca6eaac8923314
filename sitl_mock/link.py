"""The UDP endpoint of one simulated vehicle, with seedable fault injection.

A vehicle listens on 127.0.0.1:port and sends to every address it has heard
from (a ground station may come and go; the newest few are kept). Faults are
applied by a :class:`DelayLine` in each direction: loss, fixed latency,
duplication, and reordering (a packet held back by a random extra delay so that
later ones overtake it). The delay line is pure (time passed in, no sockets),
so it is tested alone with a fake clock.
"""

from __future__ import annotations

import heapq
import random
import socket
from dataclasses import dataclass

MAX_PEERS = 8
LOCALHOST = "127.0.0.1"


class PortInUseError(OSError):
    """A vehicle's UDP port is taken by another process."""

    def __init__(self, port: int) -> None:
        super().__init__(f"UDP port {port} on {LOCALHOST} is already in use")
        self.port = port


@dataclass(frozen=True)
class FaultModel:
    """Probabilities per datagram and a one-way latency (seconds, wall clock)."""

    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay_s: float = 0.05
    seed: int | None = None

    @property
    def active(self) -> bool:
        return any((self.loss, self.latency_s, self.duplicate, self.reorder))


class DelayLine:
    """Datagrams in, the same datagrams out later, some lost, doubled or reordered."""

    def __init__(self, faults: FaultModel, seed_salt: int = 0) -> None:
        self.faults = faults
        seed = None if faults.seed is None else faults.seed * 1000 + seed_salt
        self.rng = random.Random(seed)
        self._heap: list[tuple[float, int, object]] = []  # (due, order pushed, payload)
        self._order = 0
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0

    def push(self, payload: object, now: float) -> None:
        f = self.faults
        if f.loss and self.rng.random() < f.loss:
            self.dropped += 1
            return
        copies = 1
        if f.duplicate and self.rng.random() < f.duplicate:
            copies = 2
            self.duplicated += 1
        for _ in range(copies):
            delay = f.latency_s
            if f.reorder and self.rng.random() < f.reorder:
                delay += self.rng.uniform(0.0, f.reorder_delay_s) + 1e-6
                self.reordered += 1
            self._order += 1
            heapq.heappush(self._heap, (now + delay, self._order, payload))

    def due(self, now: float) -> list[object]:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= now:
            out.append(heapq.heappop(heap)[2])
        return out

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def clear(self) -> None:
        self._heap.clear()


class UdpEndpoint:
    """A non-blocking UDP socket on 127.0.0.1:port that answers whoever wrote to it."""

    def __init__(self, port: int, faults: FaultModel | None = None, salt: int = 0) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((LOCALHOST, port))
        except OSError as err:
            self.sock.close()
            raise PortInUseError(port) from err
        self.sock.setblocking(False)
        self.peers: list[tuple[str, int]] = []
        self.faults = faults or FaultModel()
        self.inbound = DelayLine(self.faults, 2 * salt) if self.faults.active else None
        self.outbound = DelayLine(self.faults, 2 * salt + 1) if self.faults.active else None
        self.sent = 0
        self.received = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self, now: float) -> list[bytes]:
        """Drain the socket; return the datagrams due for the vehicle now."""
        fresh: list[bytes] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on Linux
                continue
            if addr[0] != LOCALHOST:
                continue  # this mock only ever talks to the local machine
            self._remember(addr)
            self.received += 1
            fresh.append(data)
        if self.inbound is None:
            return fresh
        for d in fresh:
            self.inbound.push(d, now)
        return self.inbound.due(now)  # type: ignore[return-value]

    def write(self, datagrams: list[bytes], now: float) -> None:
        if self.outbound is None:
            self._send(datagrams)
            return
        for d in datagrams:
            self.outbound.push(d, now)
        self.flush(now)

    def flush(self, now: float) -> None:
        if self.outbound is not None:
            self._send(self.outbound.due(now))  # type: ignore[arg-type]

    def next_due(self) -> float | None:
        dues = [d.next_due() for d in (self.inbound, self.outbound) if d is not None]
        dues = [d for d in dues if d is not None]
        return min(dues) if dues else None

    def _remember(self, addr: tuple[str, int]) -> None:
        if self.peers and self.peers[-1] == addr:
            return
        if addr in self.peers:
            self.peers.remove(addr)
        self.peers.append(addr)
        del self.peers[:-MAX_PEERS]

    def _send(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            for addr in self.peers:
                try:
                    self.sock.sendto(d, addr)
                    self.sent += 1
                except OSError:
                    pass  # peer gone or buffer full: UDP is allowed to lose it

    def close(self) -> None:
        self.sock.close()
