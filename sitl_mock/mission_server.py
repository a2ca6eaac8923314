"""The vehicle side of the MAVLink mission protocol, as a pure state machine.

No sockets and no clock: the caller feeds in each received message with the
time it arrived, ``receive(msg, now) -> messages to send``, and calls
``poll(now)`` now and then for the vehicle's own re-requests and give-up.
Messages in and out are pymavlink message objects (ardupilotmega dialect);
the caller packs them. Times are seconds on the caller's clock (the link's).

The protocol follows https://mavlink.io/en/services/mission.html and the two
autopilot behaviours the ground station has to live with:

* ``UploadMode.ATOMIC`` (PX4): the stored mission is replaced only when an
  upload completes; an abandoned upload leaves the old mission in place.
* ``UploadMode.IN_PLACE`` (ArduPilot, ``MissionItemProtocol``): MISSION_COUNT
  truncates the stored mission to ``count`` items at once, and each received
  item overwrites (or appends) in place, so an abandoned upload leaves a
  mixture of new and old items.

With ``home`` given (ArduPilot's convention), item 0 is home: whatever is
uploaded as item 0 is stored, but reading item 0 always returns the home
position (a NAV_WAYPOINT in ``MAV_FRAME_GLOBAL``, altitude above mean sea
level), as ``AP_Mission::read_cmd_from_storage`` does.

Fence and rally points (``mission_type`` 1 and 2) are stored too, each in its own
list (``fence``, ``rally``; ``plan_revision`` counts their changes), by the same
protocol with the mission_type carried in every reply. Under ArduPilot's convention
(``home`` given), as ``MissionItemProtocol_Fence`` / ``_Rally`` do: a fence upload is
atomic (stored on completion, refused with MAV_MISSION_ERROR and "Fence validation
failed" when a polygon's vertices do not come as one run of param1 items), rally points
overwrite in place; only fence commands (5000-5004) and MAV_CMD_NAV_RALLY_POINT in a
relative-altitude frame are taken; a download gives a fence item back in frame 0 with
z = 0 and a rally point in frame 3 with its altitude in whole metres. Under PX4's, both
are atomic and read back as sent.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Frames whose x/y are latitude/longitude (degrees * 1e7 in the _INT forms).
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
#: Frames whose x/y are local metres (metres * 1e4 in the _INT forms).
LOCAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_LOCAL_ENU,
        mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
        mavlink.MAV_FRAME_BODY_NED,
        mavlink.MAV_FRAME_BODY_OFFSET_NED,
        mavlink.MAV_FRAME_BODY_FRD,
        mavlink.MAV_FRAME_LOCAL_FRD,
        mavlink.MAV_FRAME_LOCAL_FLU,
    }
)

INT32_MAX = 2**31 - 1

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
#: MAV_CMD_NAV_FENCE_RETURN_POINT .. MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
FENCE_COMMANDS = frozenset(range(mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT,
                                 mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION + 1))
POLYGON_COMMANDS = frozenset({mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                              mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
CIRCLE_COMMANDS = frozenset({mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                             mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})


class UploadMode(enum.Enum):
    """How a completed or abandoned upload affects the stored mission."""

    ATOMIC = "atomic"
    IN_PLACE = "in-place"


class ServerOutcome(enum.Enum):
    """What an operation ended with, as seen by the vehicle."""

    UPLOAD_ACCEPTED = "upload accepted"
    UPLOAD_RESTARTED = "upload restarted by a repeated MISSION_COUNT"
    UPLOAD_TIMED_OUT = "upload abandoned: the ground station stopped sending items"
    UPLOAD_CANCELLED = "upload cancelled by the ground station"
    UPLOAD_REFUSED = "upload refused"
    CLEARED = "mission cleared"
    CLEAR_REFUSED = "clear refused"
    DOWNLOAD_ACKED = "download acknowledged"


@dataclass(frozen=True)
class StoredItem:
    """One stored mission item, in MISSION_ITEM_INT form (x, y integers)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> StoredItem:
        """From MISSION_ITEM_INT, or from the legacy float MISSION_ITEM."""
        if msg.get_type() == "MISSION_ITEM_INT":
            x, y = int(msg.x), int(msg.y)
        else:
            x, y = _float_xy_to_int(msg.frame, msg.x, msg.y)
        return cls(
            seq=msg.seq,
            frame=msg.frame,
            command=msg.command,
            current=msg.current,
            autocontinue=msg.autocontinue,
            param1=msg.param1,
            param2=msg.param2,
            param3=msg.param3,
            param4=msg.param4,
            x=x,
            y=y,
            z=msg.z,
            mission_type=getattr(msg, "mission_type", 0),
        )

    def to_item_int(self, target_system: int, target_component: int) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type,
        )  # fmt: skip

    def to_item(self, target_system: int, target_component: int) -> mavlink.MAVLink_message:
        x, y = _int_xy_to_float(self.frame, self.x, self.y)
        return mavlink.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            x, y, self.z, self.mission_type,
        )  # fmt: skip


def _float_xy_to_int(frame: int, x: float, y: float) -> tuple[int, int]:
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0

    def conv(v: float) -> int:
        if not math.isfinite(v):
            return 0
        return max(-INT32_MAX, min(INT32_MAX, round(v * scale)))

    return conv(x), conv(y)


def _int_xy_to_float(frame: int, x: int, y: int) -> tuple[float, float]:
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return x / scale, y / scale


#: The float twin of each integer global frame (ArduPilot hands stored items back in it).
_FLOAT_TWIN = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
#: Commands ArduPilot stores with a location.
_WITH_LOCATION = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TURNS, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
})
_LOITERS = frozenset({mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
                      mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LOITER_TO_ALT})


def ardupilot_storage(item: StoredItem) -> StoredItem:
    """What ArduPlane 4.7 keeps of an uploaded item, as its download hands it back
    (measured on ArduPlane SITL, ``shared/ardupilot/README.md``): an integer frame becomes its
    float twin, a command without a location comes back in frame 0, a waypoint's hold time is
    dropped (fixed wing ignores it), its acceptance and pass radii are whole metres (at most
    255), a loiter radius is whole metres with its sign; a fence item comes back in frame 0
    with z = 0 and only param1 (vertex count, radius), a rally point in frame 3 with its
    altitude in whole metres and no params (``MissionItemProtocol_Fence`` / ``_Rally``);
    neither keeps autocontinue."""
    if item.mission_type == FENCE:
        return replace(item, frame=mavlink.MAV_FRAME_GLOBAL, z=0.0, autocontinue=0,
                       param2=0.0, param3=0.0, param4=0.0)
    if item.mission_type == RALLY:
        return replace(item, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, z=float(int(item.z)),
                       autocontinue=0, param1=0.0, param2=0.0, param3=0.0, param4=0.0)
    if item.mission_type != 0 or item.command not in _WITH_LOCATION:
        return replace(item, frame=mavlink.MAV_FRAME_GLOBAL)
    item = replace(item, frame=_FLOAT_TWIN.get(item.frame, item.frame))
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
        return replace(item, param1=0.0, param2=float(min(255, max(0, int(item.param2)))),
                       param3=float(min(255, int(abs(item.param3)))))
    if item.command in _LOITERS:
        return replace(item, param3=float(math.trunc(item.param3)))
    return item


#: Commands PX4 v1.15 takes with a position (a global frame) and what it keeps of each:
#: the 1-based parameters it stores (``mavlink_mission.cpp``); the others come back 0.
_PX4_POSITIONAL = {
    mavlink.MAV_CMD_NAV_WAYPOINT: (1, 2, 4), mavlink.MAV_CMD_NAV_LOITER_UNLIM: (3, 4),
    mavlink.MAV_CMD_NAV_LOITER_TIME: (1, 2, 3, 4), mavlink.MAV_CMD_NAV_LAND: (2, 4),
    mavlink.MAV_CMD_NAV_TAKEOFF: (4,), mavlink.MAV_CMD_NAV_LOITER_TO_ALT: (1, 2, 4),
}
#: Positional commands whose param4 PX4 keeps as a yaw (radians inside, degrees on the wire).
_PX4_YAW = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                      mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF})
#: Commands PX4 takes without a position (in MAV_FRAME_MISSION), the ones the mock runs.
_PX4_WITHOUT_POSITION = frozenset({
    mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_DO_SET_HOME,
    mavlink.MAV_CMD_DO_LAND_START, mavlink.MAV_CMD_NAV_DELAY, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_CONDITION_DELAY,
})


def px4_refusal(item: StoredItem) -> int | None:
    """The MAV_MISSION_RESULT PX4 v1.15 answers an item with, or None when it takes it: a
    command that needs no position in a global frame (DO_CHANGE_SPEED in frame 6, say) is
    MAV_MISSION_UNSUPPORTED, as is a positional one in MAV_FRAME_MISSION; other frames
    MAV_MISSION_UNSUPPORTED_FRAME (``parse_mavlink_mission_item``)."""
    if item.mission_type != 0:
        return None
    if item.frame in GLOBAL_FRAMES:
        return None if item.command in _PX4_POSITIONAL else mavlink.MAV_MISSION_UNSUPPORTED
    if item.frame == mavlink.MAV_FRAME_MISSION:
        return None if item.command in _PX4_WITHOUT_POSITION else mavlink.MAV_MISSION_UNSUPPORTED
    return mavlink.MAV_MISSION_UNSUPPORTED_FRAME


def px4_storage(item: StoredItem) -> StoredItem:
    """What PX4 v1.15 keeps of an accepted item, as its download hands it back: a positional
    command only the parameters it uses (a takeoff's pitch is dropped: PX4 takes it from
    FW_TKO_PITCH_MIN), its yaw (param4) as degrees in [0, 360); an item in MAV_FRAME_MISSION
    all of it."""
    kept = _PX4_POSITIONAL.get(item.command)
    if item.mission_type != 0 or kept is None or item.frame not in GLOBAL_FRAMES:
        return item
    params = {f"param{k}": (getattr(item, f"param{k}") if k in kept else 0.0) for k in (1, 2, 3, 4)}
    if item.command in _PX4_YAW and math.isfinite(params["param4"]):
        params["param4"] = params["param4"] % 360.0
    return replace(item, **params)


def _invalid_field(item: StoredItem) -> int | None:
    """The MAV_MISSION_RESULT for an item no autopilot would store, or None.

    As ArduPilot (``AP_Mission::mavlink_int_to_mission_cmd``): a latitude or
    longitude out of range, or an altitude that is not a number. NaN in
    param1-4 is allowed: MAVLink uses it for "default".
    """
    if item.frame in GLOBAL_FRAMES:
        if abs(item.x) > 90 * 10**7:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if abs(item.y) > 180 * 10**7:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(item.z):
        return mavlink.MAV_MISSION_INVALID_PARAM7
    return None


@dataclass
class _Upload:
    """An upload in progress: who sends it, how many items, which one is next."""

    peer: tuple[int, int]
    mission_type: int
    count: int
    next_seq: int
    last_request: float
    last_progress: float
    received: list[StoredItem]


class MissionServer:
    """Vehicle side of the mission protocol for one vehicle (pure, no I/O).

    ``items`` is the stored mission (mission_type 0). ``revision`` increases
    every time the stored mission changes, so the autopilot can notice.
    ``refuse_uploads_with`` (a MAV_MISSION_RESULT) makes MISSION_COUNT be
    answered with that result, as ArduPlane does while it boots (NO_SPACE).
    ``busy_after_list_s`` makes it PX4's mission manager: once it has answered a
    MISSION_REQUEST_LIST it is sending that list until the peer's MISSION_ACK, or until that
    many seconds pass without a message from the peer (PX4: 5 s), and answers any
    MISSION_COUNT meanwhile with MAV_MISSION_ERROR (busy).
    ``storage`` maps an accepted item to what the vehicle keeps of it (a download returns
    that), e.g. :func:`ardupilot_storage`; ``refuse`` gives the MAV_MISSION_RESULT of an item
    the vehicle does not take (None: taken), e.g. :func:`px4_refusal`.
    """

    def __init__(
        self,
        system_id: int,
        component_id: int = 1,
        *,
        upload_mode: UploadMode = UploadMode.IN_PLACE,
        home: Callable[[], StoredItem] | None = None,
        legacy_requests: bool = False,
        max_items: int = 724,
        request_timeout_s: float = 1.0,
        upload_timeout_s: float = 8.0,
        may_clear: Callable[[], bool] | None = None,
        current: Callable[[], int] | None = None,
        mission_types: frozenset[int] = frozenset({MISSION, FENCE, RALLY}),
        max_fence_items: int = 84,
        max_rally_items: int = 20,
        storage: Callable[[StoredItem], StoredItem] | None = None,
        refuse: Callable[[StoredItem], int | None] | None = None,
        busy_after_list_s: float | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.upload_mode = upload_mode
        self.home = home
        self.legacy_requests = legacy_requests
        self.max_items = max_items
        self.request_timeout_s = request_timeout_s
        self.upload_timeout_s = upload_timeout_s
        self.may_clear = may_clear
        self.current = current
        self.storage = storage
        self.refuse = refuse
        self.busy_after_list_s = busy_after_list_s
        self._sending: tuple[tuple[int, int], float] | None = None  # (peer, last heard) of a list being sent
        self.items: list[StoredItem] = []
        self.revision = 0
        self.mission_types = mission_types
        self.max_fence_items = max_fence_items
        self.max_rally_items = max_rally_items
        self.fence: list[StoredItem] = []
        self.rally: list[StoredItem] = []
        self.plan_revision = 0  # changes of the fence or the rally points
        self.refuse_uploads_with: int | None = None
        self.outcomes: list[ServerOutcome] = []
        self._upload: _Upload | None = None
        self._last_upload: tuple[tuple[int, int], int, int] | None = None  # peer, type, count
        self.statustexts: list[str] = []

    # ------------------------------------------------------------------ queries

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    @property
    def last_outcome(self) -> ServerOutcome | None:
        return self.outcomes[-1] if self.outcomes else None

    @property
    def ardupilot(self) -> bool:
        """ArduPilot's conventions (home as item 0) rather than PX4's."""
        return self.home is not None

    def stored(self, mission_type: int) -> list[StoredItem]:
        """The stored list of ``mission_type`` (mission, fence or rally points)."""
        return {MISSION: self.items, FENCE: self.fence, RALLY: self.rally}[mission_type]

    def item(self, seq: int, mission_type: int = MISSION) -> StoredItem | None:
        """The item as a download returns it (home for item 0 under ArduPilot's rule)."""
        if mission_type != MISSION:  # stored as ``storage`` keeps them
            items = self.stored(mission_type)
            return items[seq] if 0 <= seq < len(items) else None
        if seq == 0 and self.home is not None:
            item = replace(self.home(), seq=0)
        elif 0 <= seq < len(self.items):
            item = self.items[seq]
        else:
            return None
        flag = int(self.current is not None and self.current() == seq)
        return item if item.current == flag else replace(item, current=flag)

    # ------------------------------------------------------------------- inputs

    def receive(self, msg: mavlink.MAVLink_message, now: float) -> list[mavlink.MAVLink_message]:
        """Handle one mission-protocol message; return the replies to send."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return []
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        kind = msg.get_type()
        if (
            kind != "MISSION_ACK"
            and mission_type not in self.mission_types
            and not (kind == "MISSION_CLEAR_ALL" and mission_type == mavlink.MAV_MISSION_TYPE_ALL)
        ):
            # Unknown plan types (and any this server is told not to store) are refused.
            if kind == "MISSION_CLEAR_ALL":
                self.outcomes.append(ServerOutcome.CLEAR_REFUSED)
            elif kind == "MISSION_COUNT":
                self.outcomes.append(ServerOutcome.UPLOAD_REFUSED)
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        return handler(self, msg, peer, now)

    def poll(self, now: float) -> list[mavlink.MAVLink_message]:
        """Re-request a missing item, or give the upload up after a long silence."""
        up = self._upload
        if up is None:
            return []
        if now - up.last_progress > self.upload_timeout_s:
            self._abandon(ServerOutcome.UPLOAD_TIMED_OUT)
            what = {FENCE: "Fence", RALLY: "Rally"}.get(up.mission_type, "Mission")
            self.statustexts.append(f"{what} upload timeout")
            return [self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        if now - up.last_request >= self.request_timeout_s:
            up.last_request = now
            return [self._request(up)]
        return []

    # ----------------------------------------------------------------- handlers

    def _mode(self, mission_type: int) -> UploadMode:
        """ArduPilot writes a fence only once it is complete; everything else as configured."""
        return UploadMode.ATOMIC if mission_type == FENCE else self.upload_mode

    def _busy_sending(self, now: float) -> bool:
        if self._sending is not None and now - self._sending[1] > (self.busy_after_list_s or 0.0):
            self._sending = None  # PX4's protocol timeout: back to idle
        return self._sending is not None

    def _on_count(self, msg, peer, now):
        mt = getattr(msg, "mission_type", MISSION)
        if self._busy_sending(now):
            self.outcomes.append(ServerOutcome.UPLOAD_REFUSED)
            return [self._ack(peer, mavlink.MAV_MISSION_ERROR, mt)]
        if self.refuse_uploads_with is not None:
            self.outcomes.append(ServerOutcome.UPLOAD_REFUSED)
            return [self._ack(peer, self.refuse_uploads_with, mt)]
        if self._upload is not None:
            if self._upload.peer != peer or self._upload.mission_type != mt:
                return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
            self.outcomes.append(ServerOutcome.UPLOAD_RESTARTED)
            self._upload = None
        count = int(msg.count)
        limit = {MISSION: self.max_items, FENCE: self.max_fence_items, RALLY: self.max_rally_items}[mt]
        if count > limit:
            self.outcomes.append(ServerOutcome.UPLOAD_REFUSED)
            what = {FENCE: "fence", RALLY: "rally"}.get(mt, "")
            self.statustexts.append(f"Only {limit} {what + ' ' if what else ''}items are supported")
            return [self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mt)]
        stored = self.stored(mt)
        if self._mode(mt) is UploadMode.IN_PLACE and count < len(stored):
            del stored[count:]
            self._changed(mt)
        if count == 0:
            self._store([], mt)
            self.outcomes.append(ServerOutcome.UPLOAD_ACCEPTED)
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)]
        self._upload = _Upload(peer, mt, count, 0, now, now, [])
        return [self._request(self._upload)]

    def _on_item(self, msg, peer, now):
        up = self._upload
        if up is None:
            return self._on_item_without_upload(msg, peer)
        mt = up.mission_type
        if getattr(msg, "mission_type", MISSION) != mt:
            return []  # an item of another plan type: not part of this upload
        if peer != up.peer:
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
        if msg.seq != up.next_seq:
            # ArduPilot NACKs any item but the one it asked for (MissionItemProtocol::
            # handle_mission_item); PX4 ignores it (mavlink_mission.cpp). Neither re-asks at
            # once: their request timer does.
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)] if self.ardupilot else []
        item = StoredItem.from_message(msg)
        if item.frame not in GLOBAL_FRAMES | LOCAL_FRAMES | {mavlink.MAV_FRAME_MISSION}:
            self._abandon(ServerOutcome.UPLOAD_REFUSED)
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, mt)]
        refusal = _invalid_field(item) if mt == MISSION else self._invalid_plan_item(item, mt)
        if refusal is None and self.refuse is not None and mt == MISSION:
            refusal = self.refuse(item)
        if refusal is not None:
            self._abandon(ServerOutcome.UPLOAD_REFUSED)
            return [self._ack(peer, refusal, mt)]
        item = replace(item, current=0)
        if self.storage is not None:
            item = self.storage(item)
        up.received.append(item)
        if self._mode(mt) is UploadMode.IN_PLACE:
            stored = self.stored(mt)
            if item.seq < len(stored):
                stored[item.seq] = item
            else:
                stored.append(item)
            self._changed(mt)
        up.next_seq += 1
        up.last_progress = now
        if up.next_seq >= up.count:
            self._upload = None
            self._last_upload = (peer, mt, up.count)
            if mt == FENCE and self.ardupilot and not _polygons_complete(up.received):
                self.outcomes.append(ServerOutcome.UPLOAD_REFUSED)
                self.statustexts.append("Fence validation failed")
                return [self._ack(peer, mavlink.MAV_MISSION_ERROR, mt)]
            if self._mode(mt) is UploadMode.ATOMIC:
                self._store(up.received, mt)
            self.outcomes.append(ServerOutcome.UPLOAD_ACCEPTED)
            self.statustexts.append({MISSION: "Flight plan received", RALLY: "Rally points received",
                                     FENCE: "New fence"}[mt])
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)]
        up.last_request = now
        return [self._request(up)]

    def _on_item_without_upload(self, msg, peer):
        """An item when no upload runs: most often the ground station re-sending the last one
        because the final MISSION_ACK was lost. ArduPilot answers MAV_MISSION_ERROR (not
        receiving: GCS_MAVLINK::handle_mission_item); PX4 repeats its ACCEPTED for the last
        item of the upload it completed, and refuses any other with "IGN MISSION_ITEM: No
        transfer" and MAV_MISSION_ERROR."""
        mt = getattr(msg, "mission_type", MISSION)
        if not self.ardupilot:
            last = self._last_upload
            if last is not None and last == (peer, mt, msg.seq + 1):
                return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)]
            self.statustexts.append("IGN MISSION_ITEM: No transfer")
        return [self._ack(peer, mavlink.MAV_MISSION_ERROR, mt)]

    def _invalid_plan_item(self, item: StoredItem, mission_type: int) -> int | None:
        """The MAV_MISSION_RESULT for a fence or rally item this vehicle does not take, or None
        (ArduPilot: ``convert_MISSION_ITEM_INT_to_AC_PolyFenceItem`` / ``_RallyLocation``)."""
        if mission_type == FENCE:
            if item.command not in FENCE_COMMANDS:
                return mavlink.MAV_MISSION_UNSUPPORTED
            if item.frame not in GLOBAL_FRAMES:
                return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
            p1 = item.param1
            if not math.isfinite(p1) or (item.command in POLYGON_COMMANDS and not 0 <= p1 <= 255):
                return mavlink.MAV_MISSION_INVALID_PARAM1
            if item.command in CIRCLE_COMMANDS and p1 <= 0:
                return mavlink.MAV_MISSION_INVALID_PARAM1
        else:
            if item.command != mavlink.MAV_CMD_NAV_RALLY_POINT:
                return mavlink.MAV_MISSION_UNSUPPORTED
            if self.ardupilot and item.frame not in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                     mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
            if not -32768 <= item.z <= 32767:
                return mavlink.MAV_MISSION_INVALID_PARAM7
        if abs(item.x) > 90 * 10**7:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if abs(item.y) > 180 * 10**7:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        return None

    def _on_request_list(self, msg, peer, now):
        mt = getattr(msg, "mission_type", MISSION)
        if self._upload is not None:
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
        if self.busy_after_list_s is not None and self._count(mt) > 0:
            self._sending = (peer, now)
        return [mavlink.MAVLink_mission_count_message(peer[0], peer[1], self._count(mt), mt)]

    def _on_request(self, msg, peer, now):
        mt = getattr(msg, "mission_type", MISSION)
        if self._upload is not None:
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
        if self._sending is not None and self._sending[0] == peer:
            self._sending = (peer, now)
        if mt == MISSION:
            item = self.item(msg.seq) if msg.seq < self._count() or msg.seq == 0 else None
        else:
            item = self.item(msg.seq, mt)
        if item is None:
            return [
                mavlink.MAVLink_mission_count_message(peer[0], peer[1], self._count(mt), mt),
                self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt),
            ]
        if msg.get_type() == "MISSION_REQUEST":
            return [item.to_item(*peer)]
        return [item.to_item_int(*peer)]

    def _on_ack(self, msg, peer, now):
        if self._sending is not None and self._sending[0] == peer:
            self._sending = None
        up = self._upload
        if up is not None and peer == up.peer:
            # A ground station may cancel its own upload with a MISSION_ACK.
            self._abandon(ServerOutcome.UPLOAD_CANCELLED)
        elif msg.type == mavlink.MAV_MISSION_ACCEPTED:
            self.outcomes.append(ServerOutcome.DOWNLOAD_ACKED)
        return []

    def _on_clear_all(self, msg, peer, now):
        mt = msg.mission_type
        mission_too = mt in (MISSION, mavlink.MAV_MISSION_TYPE_ALL)
        if self._upload is not None or (mission_too and self.may_clear is not None and not self.may_clear()):
            self.outcomes.append(ServerOutcome.CLEAR_REFUSED)
            return [self._ack(peer, mavlink.MAV_MISSION_ERROR, msg.mission_type)]
        for t in (MISSION, FENCE, RALLY) if mt == mavlink.MAV_MISSION_TYPE_ALL else (mt,):
            self._store([], t)
        self.outcomes.append(ServerOutcome.CLEARED)
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type)]

    _handlers = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
    }

    # ------------------------------------------------------------------ helpers

    def _count(self, mission_type: int = MISSION) -> int:
        return len(self.stored(mission_type))

    def _changed(self, mission_type: int) -> None:
        if mission_type == MISSION:
            self.revision += 1
        else:
            self.plan_revision += 1

    def _store(self, items: list[StoredItem], mission_type: int = MISSION) -> None:
        if mission_type == MISSION:
            self.items = list(items)
        elif mission_type == FENCE:
            self.fence = list(items)
        else:
            self.rally = list(items)
        self._changed(mission_type)

    def _abandon(self, outcome: ServerOutcome) -> None:
        self._upload = None
        self.outcomes.append(outcome)

    def _request(self, up: _Upload) -> mavlink.MAVLink_message:
        if self.legacy_requests:
            return mavlink.MAVLink_mission_request_message(*up.peer, up.next_seq, up.mission_type)
        return mavlink.MAVLink_mission_request_int_message(*up.peer, up.next_seq, up.mission_type)

    def _ack(self, peer: tuple[int, int], result: int, mission_type: int = 0):
        return mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)


def _polygons_complete(items: list[StoredItem]) -> bool:
    """Every polygon's vertices come as one run of ``param1`` (at least 3) items of one kind."""
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in POLYGON_COMMANDS:
            i += 1
            continue
        n = int(it.param1)
        run = items[i:i + n]
        if n < 3 or len(run) < n or any(r.command != it.command or int(r.param1) != n for r in run):
            return False
        i += n
    return True
