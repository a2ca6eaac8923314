"""Fly one vehicle into a keep-out disc and watch the autopilot act on the breach.

Shared by the mock and the ArduPlane SITL tests: arm (retried while the pre-arm checks
settle), AUTO (the mission's takeoff), then, once climbing, DO_REPOSITION (COMMAND_INT,
"change mode" flag: GUIDED) to a point beyond the disc; returns once the autopilot says the fence
is breached and has switched to the fence action's mode. Every wait is bounded, on the
vehicle's own messages.
"""

from __future__ import annotations

import time

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link import Link
from gcs_planner.link.commands import ARDUPLANE_MODES, arm, set_mode


def wait_for(link: Link, cond, timeout_s: float, what: str, texts: list[str]) -> None:
    """Drive the link's I/O loop (bounded) until ``cond()``."""
    if not link.loop.run_until(cond, max(timeout_s, 0.0)):
        raise AssertionError(f"{what} within {timeout_s:g} s; the vehicle said: {texts[-6:]}")


def mode(link: Link) -> int | None:
    hb = link.latest("HEARTBEAT")
    return None if hb is None else hb[0].custom_mode


def fly_into_disc(link: Link, origin, disc_en: tuple[float, float], radius_m: float, alt_m: float, *,
                  timeout_s: float, action_mode: str = "RTL") -> list[str]:
    """Returns every STATUSTEXT the vehicle sent. The GUIDED destination lies beyond the disc,
    on the far side from the vehicle (ArduPlane refuses a destination inside an exclusion
    fence), so the straight leg to it crosses the disc."""
    ident = link.wait_vehicle()
    vid, comp = ident.system_id, ident.component_id
    texts: list[str] = []
    acks: list[int] = []

    def note(m, _t):
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_REPOSITION:
            acks.append(m.result)

    link.add_listener(note)
    deadline = time.monotonic() + timeout_s
    while not link.run(arm().operation(vid, comp)).ok:  # refused while the EKF settles
        assert time.monotonic() < deadline, f"not armed: {texts[-4:]}"
        time.sleep(0.5)
    assert link.run(set_mode(ident.autopilot, "AUTO").operation(vid, comp)).ok, texts[-4:]

    def position() -> tuple[float, float, float] | None:
        pos = link.latest("GLOBAL_POSITION_INT")
        if pos is None:
            return None
        e, n, _ = pymap3d.geodetic2enu(pos[0].lat / 1e7, pos[0].lon / 1e7, origin.alt_m,
                                       origin.lat, origin.lon, origin.alt_m)
        return float(e), float(n), pos[0].relative_alt / 1000.0

    wait_for(link, lambda: (position() or (0, 0, -1))[2] > 40.0, deadline - time.monotonic(), "no climb to 40 m", texts)
    e, n, _ = position()
    away = np.array(disc_en) - (e, n)
    far = np.array(disc_en) + away / np.hypot(*away) * (radius_m + 400.0)
    lat, lon, _ = pymap3d.enu2geodetic(far[0], far[1], 0.0, origin.lat, origin.lon, origin.alt_m)
    link.send(mavlink.MAVLink_command_int_message(
        vid, comp, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
        -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, round(float(lat) * 1e7), round(float(lon) * 1e7),
        alt_m))
    wait_for(link, lambda: bool(acks), 10.0, "no COMMAND_ACK to DO_REPOSITION", texts)
    assert acks[0] == mavlink.MAV_RESULT_ACCEPTED, f"DO_REPOSITION: MAV_RESULT {acks[0]}; {texts[-4:]}"
    target = ARDUPLANE_MODES[action_mode]
    wait_for(link, lambda: any("fence breached" in t for t in texts) and mode(link) == target,
             deadline - time.monotonic(), f"no fence breach and {action_mode}", texts)
    return texts
