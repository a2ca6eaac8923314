"""In-memory test peer: a vehicle-side mission server and a lossy wire with a fake clock.

This is an independent, deliberately simple implementation of the vehicle side of the
protocol (it requests items itself and re-requests after 250 ms, as autopilots do), so the
ground-side state machines can be tested against it with no network and no real time.
"""

from __future__ import annotations

import random
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link.transfer import Operation
from gcs_planner.mission import MissionItem

GCS = 255


class MemoryVehicle:
    """The vehicle side: stores a mission, serves uploads, downloads, clear, set current, params."""

    def __init__(self, sysid: int = 1, *, legacy_requests: bool = False, params: dict | None = None,
                 refuse_count: int | None = None, refuse_times: int = 0, reject_at: tuple[int, int] | None = None,
                 reack: bool = True, nack_late: bool = False):
        self.sysid = sysid
        self.legacy = legacy_requests
        self.mission: list = []
        self.params = params or {}
        self.refuse_count = refuse_count  # MISSION_ACK code for the first refuse_times MISSION_COUNTs
        self.refuse_times = refuse_times
        self.reject_at = reject_at  # (seq, code): refuse the upload when item seq arrives
        self.incoming: list | None = None
        self.expected = 0
        self.last_request = 0.0
        self.current = 0
        self.alive = True
        self.counts_seen = 0
        self.reack = reack
        self.nack_late = nack_late  # an item when no upload runs: MAV_MISSION_ERROR (ArduPilot)
        self.count = 0

    def _req(self, seq: int):
        cls = mavlink.MAVLink_mission_request_message if self.legacy else mavlink.MAVLink_mission_request_int_message
        return cls(GCS, 0, seq, 0)

    def receive(self, msg, now: float) -> list:
        if not self.alive:
            return []
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            self.counts_seen += 1
            if self.refuse_count is not None and self.refuse_times > 0:
                self.refuse_times -= 1
                return [mavlink.MAVLink_mission_ack_message(GCS, 0, self.refuse_count, 0)]
            if msg.count == 0:
                self.mission = []
                return [mavlink.MAVLink_mission_ack_message(GCS, 0, 0, 0)]
            self.incoming, self.expected, self.last_request = [], 0, now
            self.count = msg.count
            return [self._req(0)]
        if kind == "MISSION_ITEM_INT" and self.incoming is not None:
            if msg.seq != self.expected:
                return [self._req(self.expected)]
            if self.reject_at and msg.seq == self.reject_at[0]:
                self.incoming = None
                return [mavlink.MAVLink_mission_ack_message(GCS, 0, self.reject_at[1], 0)]
            self.incoming.append(msg)
            self.expected += 1
            self.last_request = now
            if self.expected == self.count:
                self.mission, self.incoming = self.incoming, None
                return [mavlink.MAVLink_mission_ack_message(GCS, 0, mavlink.MAV_MISSION_ACCEPTED, 0)]
            return [self._req(self.expected)]
        if (kind == "MISSION_ITEM_INT" and self.incoming is None and self.reack
                and self.mission and msg.seq == len(self.mission) - 1):
            # the last item again: the ACK was lost, acknowledge again (as PX4 does)
            return [mavlink.MAVLink_mission_ack_message(GCS, 0, mavlink.MAV_MISSION_ACCEPTED, 0)]
        if kind == "MISSION_ITEM_INT" and self.incoming is None and self.nack_late:
            return [mavlink.MAVLink_mission_ack_message(GCS, 0, mavlink.MAV_MISSION_ERROR, 0)]
        if kind == "MISSION_REQUEST_LIST":
            return [mavlink.MAVLink_mission_count_message(GCS, 0, len(self.mission), 0)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and 0 <= msg.seq < len(self.mission):
            m = self.mission[msg.seq]
            return [mavlink.MAVLink_mission_item_int_message(
                GCS, 0, m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                m.param3, m.param4, m.x, m.y, m.z, 0)]
        if kind == "MISSION_CLEAR_ALL":
            self.mission = []
            return [mavlink.MAVLink_mission_ack_message(GCS, 0, mavlink.MAV_MISSION_ACCEPTED, 0)]
        if kind == "MISSION_SET_CURRENT" and 0 <= msg.seq < len(self.mission):
            self.current = msg.seq
            return [mavlink.MAVLink_mission_current_message(msg.seq)]
        if kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
            if name in self.params:
                return [mavlink.MAVLink_param_value_message(name.encode(), self.params[name], 9, len(self.params), 0)]
        return []

    def poll(self, now: float) -> list:
        if self.alive and self.incoming is not None and now - self.last_request >= 0.25:
            self.last_request = now
            return [self._req(self.expected)]
        return []


class Wire:
    """Carries messages both ways with loss, latency and optional reordering (seeded)."""

    def __init__(self, loss: float = 0.0, latency_s: float = 0.005, jitter_s: float = 0.0,
                 seed: int = 0, drop: Callable[[object, str], bool] | None = None):
        self.loss, self.latency, self.jitter = loss, latency_s, jitter_s
        self.rng = random.Random(seed)
        self.queue: list[tuple[float, int, str, object]] = []
        self.n = 0
        self.drop = drop
        self.sent = {"up": 0, "down": 0}

    def put(self, now: float, direction: str, msgs: list) -> None:
        for m in msgs:
            self.sent[direction] += 1
            if self.drop is not None and self.drop(m, direction):
                continue
            if self.rng.random() < self.loss:
                continue
            self.n += 1
            at = now + self.latency + (self.rng.random() * self.jitter if self.jitter else 0.0)
            self.queue.append((at, self.n, direction, m))

    def due(self, now: float) -> list[tuple[str, object]]:
        ready = sorted(q for q in self.queue if q[0] <= now)
        self.queue = [q for q in self.queue if q[0] > now]
        return [(d, m) for _, _, d, m in ready]


def roundtrip(msg):
    """Pack and parse a message, as the wire would (catches encoding mistakes)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = msg.pack(mav)
    return mav.parse_char(buf)


def run(op: Operation, vehicle: MemoryVehicle, wire: Wire | None = None, *, dt: float = 0.01,
        limit_s: float = 600.0) -> float:
    """Drive ``op`` against ``vehicle`` on a fake clock until done; return the fake time taken."""
    wire = wire or Wire()
    now = 0.0
    wire.put(now, "up", op.start(now))
    while not op.done:
        now += dt
        if now > limit_s:
            raise AssertionError("operation did not finish in the fake time limit")
        for direction, m in wire.due(now):
            m = roundtrip(m)
            if direction == "up":
                wire.put(now, "down", vehicle.receive(m, now))
            else:
                wire.put(now, "up", op.receive(m, now))
        wire.put(now, "down", vehicle.poll(now))
        wire.put(now, "up", op.poll(now))
    return now


def items(n: int) -> list[MissionItem]:
    """``n`` distinct waypoint items."""
    return [MissionItem(seq=i, command=16, current=int(i == 0), param2=5.0,
                        x=340000000 + 100 * i, y=1080000000 - 37 * i, z=float(100 + i)) for i in range(n)]
