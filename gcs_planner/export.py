"""Mission files: a QGroundControl ``.plan`` and a ``QGC WPL 110`` file per vehicle.

Both carry the same items the uploader sends (:mod:`gcs_planner.mission`), with positions
in degrees, so the ``*_INT`` frame of the wire becomes its float twin in the file
(``GLOBAL_RELATIVE_ALT_INT`` 6 -> ``GLOBAL_RELATIVE_ALT`` 3), as QGroundControl, MAVProxy
and Mission Planner write them.

- ``.plan`` (QGroundControl's JSON, mission version 2): home goes in
  ``plannedHomePosition``, not among the items (QGroundControl adds it itself for
  ArduPilot); ``firmwareType`` says whose conventions the items follow (3 ArduPilot,
  12 PX4), ``vehicleType`` 1 (fixed wing).
  With the plan's geofence (:mod:`.fence`), ``geoFence`` holds the inclusion polygon
  (``inclusion: true``) and an exclusion circle per keep-out disc (``inclusion: false``),
  each ``version`` 1, in a section of ``version`` 2, and ``rallyPoints`` the rally points
  as ``[lat, lon, alt]`` (altitude above home), as QGroundControl's GeoFenceController and
  RallyPointController write them.
- ``.waypoints`` (QGC WPL 110, tab separated): line 0 is home (frame 0, altitude above
  mean sea level), as MAVProxy and Mission Planner expect; the mission follows.

Files are written atomically (a temporary file in the same directory, then a rename), and
only after every file's content has been built, so an error leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from pathlib import Path

from .fence import Geofence, geofence
from .mission import (
    CMD_WAYPOINT,
    FILE_FRAME,
    FRAME_GLOBAL,
    MAV_TYPE_FIXED_WING,
    POSITIONAL,
    Autopilot,
    MissionItem,
    VehicleMission,
    plan_missions,
    to_global,
)
from .plan import Plan

FORMATS = ("plan", "wpl")
SUFFIX = {"plan": ".plan", "wpl": ".waypoints"}
class ExportError(ValueError):
    """An output location that cannot be written (bad input: exit status 2)."""


def _home(plan: Plan, mission: VehicleMission) -> tuple[float, float, float]:
    """Home: the vehicle's start on the ground, altitude of the scenario origin (AMSL)."""
    v = plan.scenario.vehicle(mission.vehicle_id)
    lat, lon = to_global(plan.scenario.origin, v.x, v.y)
    return lat / 1e7, lon / 1e7, plan.scenario.origin.alt_m


def _mission_items(mission: VehicleMission) -> list[MissionItem]:
    """The items without ArduPilot's home placeholder (files carry home separately)."""
    items = list(mission.items)
    return items[1:] if mission.autopilot.home_item else items


def _num(v: float) -> float | int:
    return int(v) if float(v).is_integer() else float(v)


def _degrees(plan: Plan, east: float, north: float) -> list[float]:
    lat, lon = to_global(plan.scenario.origin, float(east), float(north))
    return [lat / 1e7, lon / 1e7]


def geofence_section(plan: Plan, fence: Geofence | None) -> dict:
    """The ``.plan`` file's ``geoFence`` (empty without a fence)."""
    if fence is None:
        return {"circles": [], "polygons": [], "version": 2}
    return {
        "circles": [{"circle": {"center": _degrees(plan, c.x, c.y), "radius": _num(c.radius_m)},
                     "inclusion": False, "version": 1} for c in fence.exclusions],
        "polygons": [{"inclusion": True, "polygon": [_degrees(plan, e, n) for e, n in fence.inclusion],
                      "version": 1}],
        "version": 2,
    }


def rally_section(plan: Plan, fence: Geofence | None) -> dict:
    """The ``.plan`` file's ``rallyPoints``: ``[lat, lon, alt above home]`` each."""
    points = [] if fence is None else [[*_degrees(plan, e, n), _num(fence.altitude_m)] for e, n in fence.rally]
    return {"points": points, "version": 2}


def plan_document(plan: Plan, mission: VehicleMission, fence: Geofence | None = None) -> dict:
    """The QGroundControl ``.plan`` JSON of one vehicle's mission (with its geofence and
    rally points when ``fence`` is given)."""
    items = []
    for jump, it in enumerate(_mission_items(mission), start=1):
        positional = it.command in POSITIONAL
        lat, lon, alt = (it.lat_deg, it.lon_deg, it.z) if positional else (0, 0, 0)
        d: dict = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": jump,
            "frame": FILE_FRAME.get(it.frame, it.frame),
            "params": [_num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                       _num(lat), _num(lon), _num(alt)],
            "type": "SimpleItem",
        }
        if positional:
            d.update({"AMSLAltAboveTerrain": None, "Altitude": _num(alt), "AltitudeMode": 1})
        items.append(d)
    home = _home(plan, mission)
    return {
        "fileType": "Plan",
        "geoFence": geofence_section(plan, fence),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": round(mission.speed_mps, 3),
            "firmwareType": mission.autopilot.mav_autopilot,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": [home[0], home[1], home[2]],
            "vehicleType": MAV_TYPE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": rally_section(plan, fence),
        "version": 1,
    }


def wpl_text(plan: Plan, mission: VehicleMission) -> str:
    """The ``QGC WPL 110`` text of one vehicle's mission, home first."""
    lat, lon, alt = _home(plan, mission)
    rows = [(0, 1, FRAME_GLOBAL, CMD_WAYPOINT, 0, 0, 0, 0, lat, lon, alt, 1)]
    for it in _mission_items(mission):
        positional = it.command in POSITIONAL
        rows.append((len(rows), 0, FILE_FRAME.get(it.frame, it.frame), it.command, it.param1,
                     it.param2, it.param3, it.param4, it.lat_deg if positional else 0.0,
                     it.lon_deg if positional else 0.0, it.z if positional else 0.0, it.autocontinue))
    lines = ["QGC WPL 110"]
    for r in rows:
        head = "\t".join(str(int(v)) for v in r[:4])
        params = "\t".join(f"{float(v):.8f}" for v in r[4:11])
        lines.append(f"{head}\t{params}\t{int(r[11])}")
    return "\n".join(lines) + "\n"


def file_stem(scenario_name: str) -> str:
    """The scenario's name as the start of a file name: letters, digits, spaces, ``.``, ``_``
    and ``-`` kept, any other run of characters one ``_``, no leading or trailing dot or
    space. A name such as ``../x`` would otherwise put the files outside ``--out``."""
    stem = re.sub(r"[^\w .-]+", "_", scenario_name).strip(" .")
    return stem or "scenario"


def mission_files(plan: Plan, fmt: str, autopilot: Autopilot = Autopilot.ARDUPILOT,
                  fence: bool = True) -> dict[str, str]:
    """File name -> content for every assigned vehicle (nothing written); a ``.plan`` file
    carries the plan's geofence and rally points unless ``fence`` is false."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    keepouts = geofence(plan) if fence and fmt == "plan" else None
    out = {}
    stem = file_stem(plan.scenario.name)
    for vid, m in plan_missions(plan, autopilot).items():
        name = f"{stem}-vehicle{vid}{SUFFIX[fmt]}"
        if fmt == "plan":
            out[name] = json.dumps(plan_document(plan, m, keepouts), indent=2) + "\n"
        else:
            out[name] = wpl_text(plan, m)
    return out


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename (never half a file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def export_missions(plan: Plan, out_dir: str | Path, fmt: str,
                    autopilot: Autopilot = Autopilot.ARDUPILOT, fence: bool = True) -> list[Path]:
    """Write one mission file per assigned vehicle into ``out_dir`` (created if missing)."""
    files = mission_files(plan, fmt, autopilot, fence)
    d = Path(out_dir)
    if os.path.exists(d) and not os.path.isdir(d):  # os.path: Path.exists raises on a name too long
        raise ExportError(f"{d}: exists and is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(f"{d}: cannot create the directory: {err.strerror}") from None
    if not os.access(d, os.W_OK):
        raise ExportError(f"{d}: directory is not writable")
    written = []
    for name, text in files.items():
        path = d / name
        try:
            write_atomically(path, text)
        except OSError as err:
            raise ExportError(f"{path}: cannot write: {err.strerror}") from None
        written.append(path)
    return written
