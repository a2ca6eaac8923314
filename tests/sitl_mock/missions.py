"""Building mission items in local metres, and loading them into an autopilot in memory."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: F401 - re-exported for tests

from sitl_mock.autopilot import MockAutopilot
from sitl_mock.geo import LocalFrame

GCS = (255, 190)
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
LOITER_TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS
CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH


def from_gcs(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Give a locally built message the header a ground station's would have."""
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=GCS[0], srcComponent=GCS[1])
    return msg


def item(frame: LocalFrame, seq: int, command: int, east: float = 0.0, north: float = 0.0,
         alt: float = 100.0, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
         target: int = 1, at_origin_zero: bool = False) -> mavlink.MAVLink_message:  # fmt: skip
    """A MISSION_ITEM_INT at (east, north) metres of ``frame`` (lat/lon 0 with ``at_origin_zero``)."""
    if at_origin_zero:
        lat = lon = 0
    else:
        la, lo = frame.to_global(east, north)
        lat, lon = round(la * 1e7), round(lo * 1e7)
    return from_gcs(mavlink.MAVLink_mission_item_int_message(
        target, 1, seq, REL, command, 0, 1, p1, p2, p3, 0.0, lat, lon, alt))  # fmt: skip


def sync_mission(frame: LocalFrame, start: tuple[float, float], path: list[tuple[float, float]],
                 speed: float, alt: float = 100.0, takeoff: bool = True,
                 target: int = 1) -> list[mavlink.MAVLink_message]:  # fmt: skip
    """The design's mission layout: home, (takeoff), start, hold, speed, path..., loiter."""
    rows: list[tuple] = [(WAYPOINT, 0.0, 0.0, 0.0, {})]
    if takeoff:
        rows.append((TAKEOFF, 0.0, 0.0, alt, {"at_origin_zero": True}))
    rows += [(WAYPOINT, *start, alt, {}), (LOITER_UNLIM, *start, alt, {}),
             (CHANGE_SPEED, 0.0, 0.0, 0.0, {"p1": 0.0, "p2": speed, "at_origin_zero": True})]  # fmt: skip
    rows += [(WAYPOINT, e, n, alt, {"p2": 30.0}) for e, n in path]
    rows.append((LOITER_UNLIM, *path[-1], alt, {}))
    out = [
        item(frame, seq, cmd, e, n, a, target=target, **kw)
        for seq, (cmd, e, n, a, kw) in enumerate(rows)
    ]
    for it in out:  # a command without a position in MAV_FRAME_MISSION, as MAVLink says (PX4 insists)
        if it.command == CHANGE_SPEED:
            it.frame = mavlink.MAV_FRAME_MISSION
    return out


def load(ap: MockAutopilot, items: list[mavlink.MAVLink_message], now: float = 0.0) -> None:
    """Upload ``items`` through the vehicle's own mission protocol, in memory."""
    out = ap.handle(
        from_gcs(mavlink.MAVLink_mission_count_message(ap.sysid, 1, len(items), 0)), now
    )
    for it in items:
        assert out and out[-1].get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"), out
        assert out[-1].seq == it.seq
        it.target_system = ap.sysid
        out = ap.handle(it, now)
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == mavlink.MAV_MISSION_ACCEPTED, out


def command(ap: MockAutopilot, cmd: int, *params: float) -> list[mavlink.MAVLink_message]:
    p = list(params) + [0.0] * (7 - len(params))
    return ap.handle(from_gcs(mavlink.MAVLink_command_long_message(ap.sysid, 1, cmd, 0, *p)), 0.0)


def ack_of(replies: list[mavlink.MAVLink_message]) -> int:
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, replies
    return acks[0].result


def run_until(ap: MockAutopilot, cond, max_s: float, dt: float = 0.05) -> list[mavlink.MAVLink_message]:
    """Step until ``cond(ap)`` holds (at most ``max_s`` simulated seconds); return what was said."""
    said: list[mavlink.MAVLink_message] = []
    t = 0.0
    while not cond(ap):
        assert t < max_s, f"condition not met after {max_s} simulated seconds"
        ap.step(dt)
        said += ap.drain()
        t += dt
    return said


def arm_and_auto(ap: MockAutopilot) -> None:
    assert (
        ack_of(command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == mavlink.MAV_RESULT_ACCEPTED
    )
    auto = (4, 4) if ap.cfg.identity.value == "px4" else (10,)  # PX4 main/sub mode, ArduPlane's 10
    assert ack_of(command(ap, mavlink.MAV_CMD_DO_SET_MODE, 1, *auto)) == mavlink.MAV_RESULT_ACCEPTED
