"""Synthetic missions of any length near a scenario origin, for fleet tests and the bench."""

from __future__ import annotations

from gcs_planner.mission import CMD_WAYPOINT, Autopilot, MissionItem, to_global
from gcs_planner.scenario import Origin


def synthetic_items(n: int, origin: Origin, autopilot: Autopilot = Autopilot.ARDUPILOT,
                    salt: int = 0) -> list[MissionItem]:
    """``n`` distinct waypoints on a lawnmower pattern 100 m apart (item 0 home on ArduPilot)."""
    out = []
    for i in range(n):
        e, north = 100.0 * (i % 20) + salt, 100.0 * (i // 20)
        x, y = to_global(origin, e, north)
        z = 0.0 if (autopilot.home_item and i == 0) else 500.0 + i % 7
        out.append(MissionItem(seq=i, command=CMD_WAYPOINT, current=int(i == 0), param2=5.0, x=x, y=y, z=z))
    return out
