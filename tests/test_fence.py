"""The geofence and rally points of a plan (pure), and their .plan export."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.export import mission_files
from gcs_planner.fence import (
    PLAN_MARGIN_M,
    FenceAction,
    FenceError,
    breach_at,
    check_plan_inside,
    fence_items,
    fence_parameters,
    flown_parts,
    geofence,
    plan_json,
    plan_violations,
    rally_items,
    turn_back_m,
)
from gcs_planner.mission import (
    MISSION_TYPE_FENCE,
    MISSION_TYPE_RALLY,
    Autopilot,
    mission_differences,
    to_global,
)
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario


@pytest.fixture(scope="module")
def paper():
    return plan_mission(load_scenario(None), solver="exact")


@pytest.fixture(scope="module")
def team():
    return plan_mission(load_scenario("team-8v4t"), solver="exact")


def test_paper_fence_is_the_area_inset_by_a_u_turn_with_every_keep_out_and_start(paper):
    sc = paper.scenario
    f = geofence(paper)
    room = 2 * max(v.turn_radius() for v in sc.vehicles) + 50.0
    assert f.inset_m == pytest.approx(room) == turn_back_m(sc) and f.turn_back_short_m == 0
    xmin, ymin, xmax, ymax = sc.area_m
    assert f.inclusion.tolist() == [[xmin + room, ymin + room], [xmax - room, ymin + room],
                                    [xmax - room, ymax - room], [xmin + room, ymax - room]]
    discs = [t for t in sc.threats if t.radius_m > 0]
    assert [(c.x, c.y, c.radius_m) for c in f.exclusions] == [(t.x, t.y, math.ceil(t.radius_m)) for t in discs]
    assert f.rally.tolist() == [[vp.vehicle.x, vp.vehicle.y] for vp in paper.assigned]
    check_plan_inside(paper, f)  # the plan never touches its own fence


def test_where_the_plan_flies_closer_to_the_edge_the_fence_keeps_clear_of_it(team):
    f = geofence(team)
    assert 0 < f.inset_m < f.turn_back_m and f.turn_back_short_m == pytest.approx(f.turn_back_m - f.inset_m)
    check_plan_inside(team, f)
    # the closest the plan comes to the fence is the margin kept for tracking errors
    edge = min(float(np.min(np.minimum.reduce([pts[:, 0] - f.inclusion[0, 0] - r, f.inclusion[1, 0] - pts[:, 0] - r,
                                                pts[:, 1] - f.inclusion[0, 1] - r, f.inclusion[2, 1] - pts[:, 1] - r])))
               for _, _, pts, r in flown_parts(team))
    assert edge == pytest.approx(PLAN_MARGIN_M, abs=1e-6) == 100.0


def test_a_plan_that_leaves_the_fence_is_refused_naming_the_vehicle(team):
    with pytest.raises(FenceError, match=r"^vehicle \d+: its .* beyond the inclusion fence"):
        check_plan_inside(team, geofence(team, inset_m=1500.0))


def test_a_plan_whose_loiter_enters_a_keep_out_is_refused(paper):
    f = geofence(paper)
    vp = paper.assigned[0]
    bad = dataclasses.replace(f, exclusions=(*f.exclusions, dataclasses.replace(
        f.exclusions[0], x=vp.vehicle.x, y=vp.vehicle.y - 500.0, radius_m=200.0, label="X")))
    with pytest.raises(FenceError, match=rf"^vehicle {vp.id}: its .* keep-out disc of threat 'X'"):
        check_plan_inside(paper, bad)
    assert list(plan_violations(paper, bad)) == [vp.id]


def test_fence_and_rally_items(paper):
    f = geofence(paper)
    fi, ri = fence_items(paper, f), rally_items(paper, f)
    assert [it.seq for it in fi] == list(range(len(fi)))
    assert {it.mission_type for it in fi} == {MISSION_TYPE_FENCE}
    assert [it.command for it in fi] == ([mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
                                         + [mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION] * len(f.exclusions))
    assert [it.param1 for it in fi[:4]] == [4.0] * 4
    assert [it.param1 for it in fi[4:]] == [c.radius_m for c in f.exclusions]
    assert (fi[4].x, fi[4].y) == to_global(paper.scenario.origin, f.exclusions[0].x, f.exclusions[0].y)
    assert {it.mission_type for it in ri} == {MISSION_TYPE_RALLY}
    assert {(it.command, it.frame, it.z) for it in ri} == {
        (mavlink.MAV_CMD_NAV_RALLY_POINT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 1000.0)}


def test_ardupilot_stored_forms_verify_and_a_changed_altitude_does_not(paper):
    f = geofence(paper)
    for items in (fence_items(paper, f), rally_items(paper, f)):
        stored = [Autopilot.ARDUPILOT.stored(it) for it in items]
        assert {it.frame for it in stored} != {it.frame for it in items}
        assert mission_differences(items, stored, Autopilot.ARDUPILOT) == []  # item 0 compared too
        assert mission_differences(items, list(items), Autopilot.PX4) == []
    fi = fence_items(paper, f)
    moved = [Autopilot.ARDUPILOT.stored(it) for it in fi]
    moved[0] = dataclasses.replace(moved[0], x=moved[0].x + 1)
    assert mission_differences(fi, moved, Autopilot.ARDUPILOT)[0].startswith("fence item 0: position")
    ri = rally_items(paper, f)
    assert Autopilot.ARDUPILOT.stored(dataclasses.replace(ri[0], z=1000.7)).z == 1000.0  # int16 metres
    low = [dataclasses.replace(Autopilot.ARDUPILOT.stored(it), z=990.0) for it in ri]
    assert mission_differences(ri, low, Autopilot.ARDUPILOT)[0] == "rally item 0: altitude 990, expected 1000"
    assert mission_differences(ri, low[:2], Autopilot.ARDUPILOT) == ["the vehicle holds 2 rally items, 4 were sent"]


def test_fence_parameters_enable_last():
    p = fence_parameters(Autopilot.ARDUPILOT, FenceAction.GUIDED)
    assert list(p) == ["FENCE_TYPE", "FENCE_ACTION", "FENCE_RET_RALLY", "FENCE_ENABLE"]
    assert p == {"FENCE_TYPE": 4.0, "FENCE_ACTION": 6.0, "FENCE_RET_RALLY": 1.0, "FENCE_ENABLE": 1.0}
    assert fence_parameters(Autopilot.ARDUPILOT, FenceAction.RTL, rally=False)["FENCE_RET_RALLY"] == 0.0
    assert fence_parameters(Autopilot.PX4, FenceAction.RTL) == {"GF_ACTION": 3.0}
    assert fence_parameters(Autopilot.GENERIC, FenceAction.RTL) == {}


def test_plan_json_carries_fence_and_rally(paper):
    d = json.loads(json.dumps(plan_json(paper)))
    assert d["scenario"] == paper.scenario.name and len(d["fence"]["inclusion"]) == 4
    assert [e["threat"] for e in d["fence"]["exclusions"]] == [t.id for t in paper.scenario.threats if t.radius_m > 0]
    assert [r["vehicle"] for r in d["rally"]] == [vp.id for vp in paper.assigned]


def test_plan_export_geofence_and_rally_points_as_qgroundcontrol_writes_them(paper):
    files = mission_files(paper, "plan")
    f = geofence(paper)
    for text in files.values():
        doc = json.loads(text)
        gf = doc["geoFence"]
        assert set(gf) == {"circles", "polygons", "version"} and gf["version"] == 2
        assert [set(c) for c in gf["circles"]] == [{"circle", "inclusion", "version"}] * len(f.exclusions)
        assert all(c["inclusion"] is False and c["version"] == 1 and set(c["circle"]) == {"center", "radius"}
                   for c in gf["circles"])
        assert [c["circle"]["radius"] for c in gf["circles"]] == [c.radius_m for c in f.exclusions]
        (poly,) = gf["polygons"]
        assert set(poly) == {"inclusion", "polygon", "version"} and poly["inclusion"] is True
        assert len(poly["polygon"]) == 4 and all(len(v) == 2 and 34 < v[0] < 35 for v in poly["polygon"])
        rp = doc["rallyPoints"]
        assert rp["version"] == 2 and [len(p) for p in rp["points"]] == [3] * len(paper.assigned)
    empty = json.loads(next(iter(mission_files(paper, "plan", fence=False).values())))
    assert empty["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert empty["rallyPoints"] == {"points": [], "version": 2}


def test_breach_at_names_where_a_vehicle_would_breach(paper):
    f = geofence(paper)
    o = paper.scenario.origin
    start = paper.assigned[0].vehicle
    lat, lon = to_global(o, start.x, start.y)
    assert breach_at(f, o, lat / 1e7, lon / 1e7) is None
    lat, lon = to_global(o, 0.0, 0.0)  # the origin: a corner of the area, outside the inset fence
    assert breach_at(f, o, lat / 1e7, lon / 1e7) == f"it is {f.inset_m:.0f} m outside the inclusion fence"
    disc = f.exclusions[0]
    lat, lon = to_global(o, disc.x, disc.y)
    assert breach_at(f, o, lat / 1e7, lon / 1e7) == f"it is inside the keep-out disc of threat {disc.label!r}"
