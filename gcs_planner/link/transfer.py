"""The ground side of the MAVLink mission and parameter protocols, as state machines.

No sockets and no clock: each operation is a plain object fed what arrived
(``receive(msg, now)``) and asked for re-sends (``poll(now)``); both return the messages
to send. ``start(now)`` returns the first ones. When ``done``, ``outcome`` holds a
:class:`Result` and a message. The driver (``link.connection``) owns the socket and the
clock; the tests drive these with a fake clock and lossy in-memory peers.

Timeouts and retries follow the mission protocol's recommendation (mavlink.io, "Timeouts
and Retries": 1500 ms for an answer, 250 ms for a mission item, at most 5 retries), which
QGroundControl's PlanManager also uses:

- a message that needs an answer is re-sent when none came within ``answer_timeout_s``
  (1.5 s: MISSION_COUNT, MISSION_REQUEST_LIST, MISSION_CLEAR_ALL); mission items use
  ``item_timeout_s`` (0.25 s): a download re-requests a missing item, an upload re-sends
  its last item when the next request does not come;
- an operation gives up when the vehicle has sent no valid answer for
  ``(retries + 1) * answer_timeout_s`` = 9 s;
- an upload whose items have all gone out waits at most two answer timeouts (3 s) for its
  MISSION_ACK, then ends UNACKNOWLEDGED (the verifying download tells whether it landed). Retries count silence, not attempts: at
  20 % loss a 300-item transfer loses hundreds of messages, and each re-request that is
  answered is progress, not a failure.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from ..mission import MissionItem, f32

Message = mavlink.MAVLink_message

MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION

#: What each MAV_MISSION_TYPE holds, for messages ("fence upload refused: ...").
TYPE_NAME: dict[int, str] = {
    mavlink.MAV_MISSION_TYPE_MISSION: "mission",
    mavlink.MAV_MISSION_TYPE_FENCE: "fence",
    mavlink.MAV_MISSION_TYPE_RALLY: "rally point",
}

#: What each MAV_MISSION_RESULT means, for a person reading the error.
ACK_MEANING: dict[int, str] = {
    mavlink.MAV_MISSION_ACCEPTED: "accepted",
    mavlink.MAV_MISSION_ERROR: "generic error: the vehicle is not accepting mission commands right now",
    mavlink.MAV_MISSION_UNSUPPORTED_FRAME: "a coordinate frame is not supported",
    mavlink.MAV_MISSION_UNSUPPORTED: "a command is not supported",
    mavlink.MAV_MISSION_NO_SPACE: "the mission exceeds the vehicle's storage space",
    mavlink.MAV_MISSION_INVALID: "a parameter has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM1: "param1 has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM2: "param2 has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM3: "param3 has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM4: "param4 has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM5_X: "x / latitude (param5) has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM6_Y: "y / longitude (param6) has an invalid value",
    mavlink.MAV_MISSION_INVALID_PARAM7: "z / altitude (param7) has an invalid value",
    mavlink.MAV_MISSION_INVALID_SEQUENCE: "a mission item was received out of sequence",
    mavlink.MAV_MISSION_DENIED: "the vehicle does not accept mission commands from this ground station",
    mavlink.MAV_MISSION_OPERATION_CANCELLED: "the vehicle cancelled the operation",
}

#: Refusals that a vehicle still booting gives and that succeed once it is ready.
RETRY_WHEN_READY = frozenset({
    mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_DENIED,
})


def ack_meaning(result: int) -> str:
    """A clear sentence for a MAV_MISSION_RESULT, unknown codes included."""
    name = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    label = name.name if name is not None else f"MAV_MISSION_RESULT {result}"
    return f"{label} ({ACK_MEANING.get(result, 'unknown result code')})"


class Result(Enum):
    SUCCESS = "success"
    REJECTED = "rejected"  # the vehicle answered with an error (``Outcome.ack``)
    TIMEOUT = "timeout"  # the vehicle stopped answering
    PROTOCOL_ERROR = "protocol error"  # an answer that makes no sense
    UNACKNOWLEDGED = "unacknowledged"  # every item went out but no MISSION_ACK came back


@dataclass(frozen=True)
class Outcome:
    result: Result
    message: str
    ack: int | None = None  # the MAV_MISSION_RESULT of a rejection

    @property
    def ok(self) -> bool:
        return self.result is Result.SUCCESS


@dataclass(frozen=True)
class Timing:
    """Timeouts and retries of the mission protocol (mavlink.io recommendation)."""

    answer_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5

    @property
    def give_up_s(self) -> float:
        """Silence after which an operation fails: (retries + 1) answer timeouts."""
        return (self.retries + 1) * self.answer_timeout_s


class ItemTimer:
    """How long a transfer waits for the answer to a mission item (or to its request) before
    sending it again: the protocol's item timeout (250 ms), or twice the link's round trip
    where that is longer, at most an answer timeout. On a fast link this is the mission
    protocol's 250 ms; on a slow one (1 s round trip) it keeps early re-sends from piling up
    duplicates that the vehicle answers late (ArduPilot answers an item re-sent after its
    final ACCEPTED with an ERROR ACK, which would land on what follows).

    A round trip is timed from the first send of a message to its answer, re-sent or not (on
    a slow link every message is re-sent before its first answer can come), and the link's is
    the least of the last :attr:`WINDOW`: a sample after a loss also holds the wait for the
    re-send, and a mean of those would lengthen the wait after every loss, the next samples
    with it. There is no back-off either: losses on a radio link are random, and a transfer
    gives up after a silence, not a count."""

    WINDOW = 16

    def __init__(self, timing: Timing) -> None:
        self.timing = timing
        self.timeout_s = timing.item_timeout_s
        self._samples: deque[float] = deque(maxlen=self.WINDOW)
        self._out: tuple[int, float] | None = None  # what went out last, and when first

    @property
    def round_trip_s(self) -> float | None:
        return min(self._samples) if self._samples else None

    def sent(self, key: int, now: float) -> None:
        if self._out is None or self._out[0] != key:
            self._out = (key, now)

    def answered(self, key: int, now: float) -> None:
        out = self._out
        if out is None or out[0] != key:
            return
        self._out = None
        self._samples.append(now - out[1])
        rtt = min(self._samples)
        self.timeout_s = min(self.timing.answer_timeout_s, max(self.timing.item_timeout_s, 2.0 * rtt))


def item_message(item: MissionItem, target_system: int, target_component: int) -> Message:
    """A MISSION_ITEM_INT carrying ``item``."""
    return mavlink.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        item.x, item.y, item.z, item.mission_type,
    )


def item_from_message(msg: Message) -> MissionItem:
    """A MISSION_ITEM_INT (or legacy float MISSION_ITEM) as a :class:`MissionItem`."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":  # float degrees
        if not all(math.isfinite(v) and abs(v * 1e7) < 2**31 for v in (x, y)):
            raise ValueError(f"mission item {msg.seq}: coordinates {x!r}, {y!r} are not degrees")
        x, y = int(round(x * 1e7)), int(round(y * 1e7))
    p1, p2, p3, p4, z = _float32s(msg.param1, msg.param2, msg.param3, msg.param4, msg.z)
    return MissionItem(
        seq=msg.seq, command=msg.command, frame=msg.frame, current=msg.current,
        autocontinue=msg.autocontinue, param1=p1, param2=p2, param3=p3, param4=p4,
        x=int(x), y=int(y), z=z, mission_type=getattr(msg, "mission_type", MISSION_TYPE),
    )


_FIVE_FLOAT32 = struct.Struct("<5f")


def _float32s(*values: float) -> tuple[float, ...]:
    """``values`` as the float32s they are on the wire (one struct round trip for the five
    floats of an item; :func:`~..mission.f32` for a value beyond float32's range)."""
    try:
        return _FIVE_FLOAT32.unpack(_FIVE_FLOAT32.pack(*values))
    except (OverflowError, struct.error):
        return tuple(f32(v) for v in values)


def _mission_type(msg: Message) -> int:
    return getattr(msg, "mission_type", MISSION_TYPE)


class Operation:
    """What the mission operations share: addressing, the silence timer, the outcome."""

    name = "operation"

    def __init__(self, target_system: int, target_component: int, timing: Timing | None = None,
                 mission_type: int = MISSION_TYPE):
        self.target_system = target_system
        self.target_component = target_component
        self.timing = timing or Timing()
        self.mission_type = mission_type  # mission, fence or rally points (MAV_MISSION_TYPE)
        self.outcome: Outcome | None = None
        self._last_answer = 0.0  # when the vehicle last gave a valid answer
        self._last_sent = 0.0
        self._pending: list[Message] = []  # what to re-send on a timeout
        self.resends = 0

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def progress(self) -> tuple[int, int]:
        return (1, 1) if self.done else (0, 1)

    def start(self, now: float) -> list[Message]:
        self._last_answer = now
        return self._send(self._first(), now)

    def poll(self, now: float) -> list[Message]:
        """Re-send what is unanswered, or give up after the silence limit."""
        if self.done:
            return []
        if now - self._last_answer >= self.timing.give_up_s:
            self._finish(Result.TIMEOUT, f"no answer to the {self.name} for "
                         f"{self.timing.give_up_s:g} s ({self.timing.retries} retries)")
            return []
        if self._pending and now - self._last_sent >= self._resend_after():
            self.resends += 1
            return self._send(self._pending, now)
        return []

    def receive(self, msg: Message, now: float) -> list[Message]:
        if self.done or (msg.get_type().startswith("MISSION") and _mission_type(msg) != self.mission_type):
            return []
        return self._on(msg, now)

    # -- for subclasses

    def _first(self) -> list[Message]:
        raise NotImplementedError

    def _on(self, msg: Message, now: float) -> list[Message]:
        raise NotImplementedError

    def _resend_after(self) -> float:
        return self.timing.answer_timeout_s

    def _send(self, msgs: list[Message], now: float) -> list[Message]:
        self._pending = msgs
        self._last_sent = now
        return list(msgs)

    def _answered(self, now: float) -> None:
        self._last_answer = now

    def _finish(self, result: Result, message: str, ack: int | None = None) -> list[Message]:
        self.outcome = Outcome(result, message, ack)
        self._pending = []
        return []

    def _rejected(self, msg: Message) -> list[Message]:
        return self._finish(Result.REJECTED, f"{self.name} refused: {ack_meaning(msg.type)}", msg.type)


class Upload(Operation):
    """Upload a mission: MISSION_COUNT, then answer each MISSION_REQUEST_INT (or legacy
    MISSION_REQUEST, answered with MISSION_ITEM_INT all the same) until MISSION_ACK."""

    name = "mission upload"

    def __init__(self, items: Sequence[MissionItem], target_system: int, target_component: int,
                 timing: Timing | None = None, mission_type: int | None = None):
        kind = mission_type if mission_type is not None else (items[0].mission_type if items else MISSION_TYPE)
        super().__init__(target_system, target_component, timing, kind)
        self.name = f"{TYPE_NAME.get(kind, f'mission type {kind}')} upload"
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"mission item {i} has seq {it.seq}")
            if it.mission_type != kind:
                raise ValueError(f"mission item {i} has mission_type {it.mission_type}, not {kind}")
        self.items = tuple(items)
        self.highest_requested = -1
        self._messages: dict[int, Message] = {}
        self._last_item_resent = False
        self.timer = ItemTimer(self.timing)  # item k out, request k + 1 in (the count is item -1)

    @property
    def progress(self) -> tuple[int, int]:
        n = len(self.items)
        if self.outcome is not None and self.outcome.ok:
            return n, n
        return self.highest_requested + 1 if self.highest_requested >= 0 else 0, n

    @property
    def all_sent(self) -> bool:
        """Every item has been requested and sent (the vehicle may hold them all)."""
        return self.highest_requested == len(self.items) - 1

    def poll(self, now: float) -> list[Message]:
        """As :meth:`Operation.poll`; and once every item is out, waiting for the ACK is
        bounded by two answer timeouts: a vehicle that stored everything and whose ACK was
        lost may not answer a re-sent last item (PX4 repeats its ACCEPTED; ArduPilot, no longer
        receiving, answers MAV_MISSION_ERROR, see :meth:`_on`), so the upload ends
        UNACKNOWLEDGED and the caller's download decides."""
        if (not self.done and self.items and self.all_sent
                and now - self._last_answer >= 2 * self.timing.answer_timeout_s):
            self._finish(Result.UNACKNOWLEDGED, f"all {len(self.items)} items sent but no MISSION_ACK "
                         f"within {2 * self.timing.answer_timeout_s:g} s")
            return []
        out = super().poll(now)
        if out:
            self._last_item_resent = self.all_sent
        return out

    def _first(self) -> list[Message]:
        return [mavlink.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self.items), self.mission_type)]

    def _resend_after(self) -> float:
        """MISSION_COUNT waits an answer timeout; an item waits the item timeout (250 ms) for
        the next request, or twice the link's measured round trip where that is longer (at
        most an answer timeout): on a slow link every early re-send is a duplicate the vehicle
        answers late (ArduPilot with an INVALID_SEQUENCE or, after the last item, an ERROR
        ACK). Re-sending the last item recovers a lost item at once; a lost request only the
        vehicle's own re-request timer recovers (1 s on ArduPilot and the mock): both ignore
        a duplicate item rather than ask again."""
        return self.timing.answer_timeout_s if self.highest_requested < 0 else self.timer.timeout_s

    def start(self, now: float) -> list[Message]:
        self.timer.sent(-1, now)
        return super().start(now)

    def _on(self, msg: Message, now: float) -> list[Message]:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = msg.seq
            if not 0 <= seq < len(self.items):
                return []  # a stale or corrupt request: the vehicle will re-request
            self._answered(now)
            self.timer.answered(seq - 1, now)
            self.highest_requested = max(self.highest_requested, seq)
            msg = self._messages.get(seq)
            if msg is None:  # built once: a re-request is answered with the same message
                msg = self._messages[seq] = item_message(self.items[seq], self.target_system,
                                                         self.target_component)
            self.timer.sent(seq, now)
            return self._send([msg], now)
        if kind == "MISSION_ACK":
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self.highest_requested == len(self.items) - 1 or not self.items:
                    return self._finish(Result.SUCCESS, f"{len(self.items)} items accepted")
                return []  # an accept before the last item was asked for is stale
            if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and self.highest_requested >= 0:
                return []  # ArduPilot NACKs an out-of-order item and carries on: so do we
            self._answered(now)
            if msg.type == mavlink.MAV_MISSION_ERROR and self._last_item_resent:
                # the answer to the last item sent again: ArduPilot says ERROR once it has
                # finished the upload (its ACCEPTED was lost) as well as when it refused it
                return self._finish(Result.UNACKNOWLEDGED, f"all {len(self.items)} items sent, and the last one, "
                                    f"sent again, was answered {ack_meaning(msg.type)}")
            return self._rejected(msg)
        return []


class Download(Operation):
    """Download the mission: MISSION_REQUEST_LIST, MISSION_COUNT, then MISSION_REQUEST_INT
    item by item (re-requested while missing, after :class:`ItemTimer`'s timeout), then
    MISSION_ACK."""

    name = "mission download"

    def __init__(self, target_system: int, target_component: int, timing: Timing | None = None,
                 mission_type: int = MISSION_TYPE):
        super().__init__(target_system, target_component, timing, mission_type)
        self.name = f"{TYPE_NAME.get(mission_type, f'mission type {mission_type}')} download"
        self.count: int | None = None
        self.items: list[MissionItem] = []
        self._asked_again = False  # after a refusal (see _on)
        self.timer = ItemTimer(self.timing)  # request k out, item k in

    @property
    def progress(self) -> tuple[int, int]:
        return len(self.items), self.count if self.count is not None else 1

    def _first(self) -> list[Message]:
        return [mavlink.MAVLink_mission_request_list_message(
            self.target_system, self.target_component, self.mission_type)]

    def _resend_after(self) -> float:
        return self.timing.answer_timeout_s if self.count is None else self.timer.timeout_s

    def _request(self, now: float) -> list[Message]:
        if self.count is not None and len(self.items) == self.count:
            ack = mavlink.MAVLink_mission_ack_message(
                self.target_system, self.target_component, mavlink.MAV_MISSION_ACCEPTED, self.mission_type)
            self._finish(Result.SUCCESS, f"{self.count} items downloaded")
            return [ack]
        self.timer.sent(len(self.items), now)
        return self._send([mavlink.MAVLink_mission_request_int_message(
            self.target_system, self.target_component, len(self.items), self.mission_type)], now)

    def _on(self, msg: Message, now: float) -> list[Message]:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.count is None:
                self._answered(now)
                self.count = msg.count
                return self._request(now)
            return []  # a duplicate answer to a re-sent request list
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.count is not None:
            if msg.seq != len(self.items):
                return []  # out of sequence: dropped, the expected item is re-requested
            try:
                item = item_from_message(msg)
            except ValueError:
                return []  # a corrupt item (NaN degrees): dropped, re-requested like a lost one
            self._answered(now)
            self.timer.answered(msg.seq, now)
            self.items.append(item)
            return self._request(now)
        if kind == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
            if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                return []  # about an item a ground station sent: a download sends none (stale)
            if not self._asked_again:
                # Asked again once: a late answer to the upload before looks the same (ArduPilot
                # answers an item re-sent after its ACCEPTED with ERROR, a round trip later).
                self._asked_again = True
                self.resends += 1
                return self._send(self._pending, now)
            return self._rejected(msg)
        return []


class Clear(Operation):
    """Clear the mission: MISSION_CLEAR_ALL until MISSION_ACK."""

    name = "mission clear"

    def __init__(self, target_system: int, target_component: int, timing: Timing | None = None,
                 mission_type: int = MISSION_TYPE):
        super().__init__(target_system, target_component, timing, mission_type)
        self.name = f"{TYPE_NAME.get(mission_type, f'mission type {mission_type}')} clear"

    def _first(self) -> list[Message]:
        return [mavlink.MAVLink_mission_clear_all_message(
            self.target_system, self.target_component, self.mission_type)]

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "MISSION_ACK":
            return []
        if msg.type == mavlink.MAV_MISSION_ACCEPTED:
            return self._finish(Result.SUCCESS, f"{TYPE_NAME.get(self.mission_type, 'items')} cleared")
        return self._rejected(msg)


class SetCurrent(Operation):
    """Set the current mission item: MISSION_SET_CURRENT until MISSION_CURRENT shows it."""

    name = "set current item"

    def __init__(self, seq: int, target_system: int, target_component: int, timing: Timing | None = None):
        super().__init__(target_system, target_component, timing)
        self.seq = seq

    def _first(self) -> list[Message]:
        return [mavlink.MAVLink_mission_set_current_message(
            self.target_system, self.target_component, self.seq)]

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() == "MISSION_CURRENT" and msg.seq == self.seq:
            return self._finish(Result.SUCCESS, f"current item is {self.seq}")
        return []


class ParamRead(Operation):
    """Read parameters by name (PARAM_REQUEST_READ until PARAM_VALUE).

    A vehicle that lacks a parameter does not answer; after the silence limit the
    operation succeeds with the names it found (``values``) and the others missing.
    ``bytewise``: integer values come in the bytewise encoding (PX4, :func:`decode_param`).
    """

    name = "parameter read"

    def __init__(self, names: Sequence[str], target_system: int, target_component: int,
                 timing: Timing | None = None, bytewise: bool = False):
        super().__init__(target_system, target_component, timing or Timing(answer_timeout_s=1.0, retries=2))
        self.bytewise = bytewise
        self.names = tuple(names)
        self.bytewise = bytewise
        self.values: dict[str, float] = {}
        self.types: dict[str, int] = {}  # MAV_PARAM_TYPE of each value read

    def _requests(self) -> list[Message]:
        return [mavlink.MAVLink_param_request_read_message(
            self.target_system, self.target_component, n.encode(), -1)
            for n in self.names if n not in self.values]

    def _first(self) -> list[Message]:
        return self._requests()

    def poll(self, now: float) -> list[Message]:
        if not self.done and now - self._last_answer >= self.timing.give_up_s:
            missing = [n for n in self.names if n not in self.values]
            self._finish(Result.SUCCESS, f"missing: {', '.join(missing)}" if missing else "all read")
            return []
        return super().poll(now)

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "PARAM_VALUE":
            return []
        pid = param_name(msg)
        if pid in self.names and pid not in self.values:
            self.values[pid] = decode_param(msg.param_value, int(msg.param_type), self.bytewise)
            self.types[pid] = int(msg.param_type)
            self._answered(now)
            self._pending = self._requests()
            if not self._pending:
                return self._finish(Result.SUCCESS, "all read")
        return []


def param_name(msg: Message) -> str:
    """A PARAM_VALUE's name as text (pymavlink gives bytes or str, NUL-padded)."""
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode(errors="replace")
    return pid.rstrip("\x00")


#: Parameter types whose values are whole numbers (compared after rounding), and their
#: struct codes for the bytewise encoding.
INTEGER_PARAM_TYPES: dict[int, str] = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def decode_param(raw: float, param_type: int, bytewise: bool) -> float:
    """A PARAM_VALUE's ``param_value`` as the number it stands for.

    The parameter protocol has two encodings of integer values in that float field
    (mavlink.io "Parameter Protocol", MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE / _C_CAST):
    PX4 puts the integer's bytes there (``bytewise``), ArduPilot casts it to a float.
    """
    code = INTEGER_PARAM_TYPES.get(param_type)
    if not bytewise or code is None:
        return float(raw)
    raw_bytes = struct.pack("<f", raw)
    return float(struct.unpack(code, raw_bytes[:struct.calcsize(code)])[0])


def encode_param(value: float, param_type: int, bytewise: bool) -> float:
    """The ``param_value`` of a PARAM_SET carrying ``value`` (see :func:`decode_param`)."""
    code = INTEGER_PARAM_TYPES.get(param_type)
    if not bytewise or code is None:
        return float(value)
    packed = struct.pack(code, int(round(value))).ljust(4, b"\x00")
    return struct.unpack("<f", packed)[0]


class ParamSet(Operation):
    """Set one parameter and check it back (parameter protocol: PARAM_SET, re-sent until
    a PARAM_VALUE of that name comes back; mavlink.io "Write parameters").

    The vehicle answers a PARAM_SET with the value it now holds: the same value is
    SUCCESS, another one (out of range, read-only) REJECTED, naming what it kept. ``param_type``
    should be the vehicle's own type for it (from :class:`ParamRead`); integer types compare
    whole numbers, REAL32 to float32; ``bytewise`` as for :class:`ParamRead`.
    """

    name = "parameter set"

    def __init__(self, param: str, value: float, target_system: int, target_component: int,
                 param_type: int = mavlink.MAV_PARAM_TYPE_REAL32, timing: Timing | None = None,
                 bytewise: bool = False):
        super().__init__(target_system, target_component, timing or Timing(answer_timeout_s=1.0, retries=2))
        self.param = param
        self.value = float(value)
        self.param_type = param_type
        self.bytewise = bytewise
        self.name = f"setting {param}"
        self.kept: float | None = None  # what the vehicle reported holding

    def _first(self) -> list[Message]:
        return [mavlink.MAVLink_param_set_message(
            self.target_system, self.target_component, self.param.encode(),
            encode_param(self.value, self.param_type, self.bytewise), self.param_type)]

    def _matches(self, got: float) -> bool:
        if self.param_type in INTEGER_PARAM_TYPES:
            return round(got) == round(self.value)
        return f32(got) == f32(self.value)

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "PARAM_VALUE" or param_name(msg) != self.param:
            return []
        self._answered(now)
        self.kept = decode_param(msg.param_value, int(msg.param_type), self.bytewise)
        if self._matches(self.kept):
            return self._finish(Result.SUCCESS, f"{self.param} = {self.value:g}")
        return self._finish(Result.REJECTED, f"{self.param} set to {self.value:g} but the vehicle "
                            f"kept {self.kept:g}")


#: What each MAV_RESULT of a COMMAND_ACK means.
COMMAND_RESULT: dict[int, str] = {
    mavlink.MAV_RESULT_ACCEPTED: "accepted",
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected (try again later)",
    mavlink.MAV_RESULT_DENIED: "denied",
    mavlink.MAV_RESULT_UNSUPPORTED: "unsupported",
    mavlink.MAV_RESULT_FAILED: "failed",
    mavlink.MAV_RESULT_IN_PROGRESS: "in progress",
    mavlink.MAV_RESULT_COMMAND_LONG_ONLY: "accepted only as COMMAND_LONG",
    mavlink.MAV_RESULT_COMMAND_INT_ONLY: "accepted only as COMMAND_INT",
}


class Command(Operation):
    """A MAV_CMD by the command protocol: COMMAND_LONG until its COMMAND_ACK.

    Re-sent after the answer timeout with ``confirmation`` counting up (mavlink.io command
    protocol); IN_PROGRESS acknowledgements keep it waiting; any other result ends it.
    ``outcome.ack`` is the MAV_RESULT.
    """

    name = "command"

    def __init__(self, command: int, params: Sequence[float], target_system: int, target_component: int,
                 timing: Timing | None = None):
        super().__init__(target_system, target_component, timing)
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("a command has at most 7 parameters")
        self.command = command
        self.params = p
        self.confirmation = 0
        entry = mavlink.enums["MAV_CMD"].get(command)
        self.name = f"command {entry.name if entry else command}"

    def _message(self) -> Message:
        return mavlink.MAVLink_command_long_message(
            self.target_system, self.target_component, self.command, self.confirmation, *self.params)

    def _first(self) -> list[Message]:
        return [self._message()]

    def poll(self, now: float) -> list[Message]:
        if (not self.done and self._pending and now - self._last_sent >= self._resend_after()
                and now - self._last_answer < self.timing.give_up_s):
            self.confirmation = min(255, self.confirmation + 1)
            self._pending = [self._message()]
        return super().poll(now)

    def _on(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "COMMAND_ACK" or msg.command != self.command:
            return []
        self._answered(now)
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._pending = []  # the vehicle is working on it: wait, do not re-send
            return []
        meaning = COMMAND_RESULT.get(msg.result, f"MAV_RESULT {msg.result}")
        if msg.result == mavlink.MAV_RESULT_ACCEPTED:
            return self._finish(Result.SUCCESS, f"{self.name} accepted", msg.result)
        return self._finish(Result.REJECTED, f"{self.name} {meaning}", msg.result)
