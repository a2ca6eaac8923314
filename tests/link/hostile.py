"""A hostile MAVLink peer: random bytes, broken frames and well-formed messages with absurd
fields, for fuzzing the ground station (tests/link/test_fuzz_link.py, bench/soak.py --fuzz).

Messages are built from pymavlink's own field tables, so every field is drawn over its
whole wire range with the edges favoured (0, the maximum, NaN, infinities, 65535 counts,
out-of-range sequence numbers, target ids that are not ours). ``HostilePeer`` sprays them
over UDP from 127.0.0.1 to one 127.0.0.1 address, bounded in count and rate.
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
import struct
import threading

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: What a ground station reacts to, and some it should ignore.
FUZZ_TYPES = (
    "HEARTBEAT", "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
    "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "PARAM_VALUE",
    "COMMAND_ACK", "STATUSTEXT", "GLOBAL_POSITION_INT", "VFR_HUD", "EXTENDED_SYS_STATE",
    "SYS_STATUS", "ATTITUDE", "GPS_RAW_INT", "NAV_CONTROLLER_OUTPUT", "WIND",
)
_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1), "uint16_t": (0, 2**16 - 1),
    "int16_t": (-2**15, 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1),
}
_ABSURD_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4e38, -3.4e38, 1e-45)
_CLASSES = {name: mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")] for name in FUZZ_TYPES}


def _int(rng: random.Random, lo: int, hi: int) -> int:
    r = rng.random()
    if r < 0.35:
        return rng.choice((lo, hi, 0 if lo <= 0 <= hi else lo, 1 if lo <= 1 <= hi else hi, hi - 1))
    if r < 0.6:
        return rng.randint(max(lo, 0), min(hi, 300))  # near the valid values: seq, ids, codes
    return rng.randint(lo, hi)


def _float(rng: random.Random) -> float:
    if rng.random() < 0.4:
        return rng.choice(_ABSURD_FLOATS)
    v = rng.uniform(-1e6, 1e6) if rng.random() < 0.5 else rng.uniform(-100.0, 100.0)
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _value(rng: random.Random, ftype: str, length: int) -> object:
    if ftype == "char":
        n = rng.randint(0, length or 1)
        return bytes(rng.randint(0, 255) for _ in range(n))
    if ftype in ("float", "double"):
        one = lambda: _float(rng)  # noqa: E731
    else:
        lo, hi = _INT_RANGES[ftype]
        one = lambda: _int(rng, lo, hi)  # noqa: E731
    return [one() for _ in range(length)] if length else one()


def random_message(rng: random.Random, types: tuple[str, ...] = FUZZ_TYPES,
                   target: tuple[int, int] | None = None) -> mavlink.MAVLink_message:
    """A well-formed message of one of ``types`` with every field drawn at random (edges favoured).

    With ``target``, target_system / target_component are often set to it (the fields that
    make the ground station look at a message at all), else they are random too.
    """
    cls = _CLASSES[rng.choice(types)]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    kwargs = {}
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        kwargs[name] = _value(rng, ftype, lengths[name])
    if target is not None and rng.random() < 0.7:
        for name, val in zip(("target_system", "target_component"), target, strict=True):
            if name in kwargs:
                kwargs[name] = val
    if "mission_type" in kwargs and rng.random() < 0.7:
        kwargs["mission_type"] = 0
    return cls(**kwargs)


def pack(msg: mavlink.MAVLink_message, sysid: int, compid: int = 1, seq: int = 0) -> bytes:
    """The message as a MAVLink 2 frame from (sysid, compid)."""
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.seq = seq % 256
    return bytes(msg.pack(enc, force_mavlink1=False))


def random_datagram(rng: random.Random, sysids: tuple[int, ...], target: tuple[int, int] | None = None) -> bytes:
    """One datagram: random bytes, a truncated or bit-flipped frame, several frames, or one
    well-formed frame with absurd fields from one of ``sysids``."""
    kind = rng.random()
    frame = pack(random_message(rng, target=target), rng.choice(sysids), rng.choice((1, 1, 0, 190, 255)),
                 rng.randint(0, 255))
    if kind < 0.15:
        return bytes(rng.randint(0, 255) for _ in range(rng.randint(0, 300)))
    if kind < 0.3:
        return frame[: rng.randint(0, max(0, len(frame) - 1))]
    if kind < 0.45:
        b = bytearray(frame)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind < 0.55:
        return b"\xfd" + frame[1:] if frame[0] != 0xFD else b"\xfe" + frame[1:]  # wrong magic / v1 header
    if kind < 0.65:
        more = pack(random_message(rng, target=target), rng.choice(sysids))
        return frame + more[: rng.randint(1, len(more))]  # a whole frame, then half of one
    return frame


class HostilePeer:
    """Sends ``count`` random datagrams from 127.0.0.1 to ``addr`` (a 127.0.0.1 port), in a thread."""

    def __init__(self, addr: tuple[str, int], *, seed: int, count: int, sysids: tuple[int, ...],
                 target: tuple[int, int] | None = (255, 190), rate_hz: float = 500.0):
        if addr[0] != "127.0.0.1":
            raise ValueError("the hostile peer only ever sends to 127.0.0.1")
        self.addr = addr
        self.rng = random.Random(seed)
        self.count = count
        self.sysids = sysids
        self.target = target
        self.period = 1.0 / rate_hz
        self.sent = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="hostile-peer", daemon=True)

    def start(self) -> HostilePeer:
        self.thread.start()
        return self

    def _run(self) -> None:
        # about 10 ms of datagrams at a time: the thread then wakes 100 times a second, not
        # rate_hz times (each wake-up waits for the GIL, and at 1 kHz on a loaded machine the
        # flood took many times its planned 3 s)
        burst = max(1, round(0.01 / self.period))
        while self.sent < self.count and not self._stop.is_set():
            for _ in range(min(burst, self.count - self.sent)):
                data = random_datagram(self.rng, self.sysids, self.target)
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, self.addr)
                self.sent += 1
            self._stop.wait(self.period * burst)

    def wait(self, timeout: float) -> bool:
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def close(self) -> None:
        self._stop.set()
        if self.thread.is_alive():
            self.thread.join(2.0)
        self.sock.close()

    def __enter__(self) -> HostilePeer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
