"""Plan -> mission items: the layout of docs/design.md, geodesy, spacing, wind legs, comparison."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.mission import (
    CMD_CHANGE_SPEED,
    CMD_LOITER_UNLIM,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME,
    FRAME_NONE,
    POSITIONAL,
    TAKEOFF_ALT_M,
    Autopilot,
    acceptance_radius,
    airspeed_for,
    exit_acceptance_radius,
    flown_length_m,
    loiter_radius,
    mission_differences,
    path_waypoints,
    plan_missions,
    speeds_outside,
    vehicle_mission,
)
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_scenario(None), solver="exact")


class ArcPath:
    """A path of the smoothing contract (length_m, start, end, sample, heading_at) made of arcs of radius
    R joined by straights: the worst case for chord shortening."""

    def __init__(self, start, radius, turns_deg, straight_m=2000.0):
        self.radius = radius
        pieces = []  # (kind, length, heading at start, turn sign)
        heading = 0.0  # radians from east, counter-clockwise
        for t in turns_deg:
            pieces.append(("line", straight_m, heading, 0))
            pieces.append(("arc", self.radius * math.radians(abs(t)), heading, math.copysign(1, t)))
            heading += math.radians(t)
        pieces.append(("line", straight_m, heading, 0))
        self.pieces = pieces
        self.start = np.asarray(start, dtype=float)
        self.length_m = sum(p[1] for p in pieces)
        self.end = self.point(self.length_m)

    def heading_at(self, s):
        for kind, length, h, sign in self.pieces:  # the mission needs the start and end headings
            if s <= length:
                return h + (sign * s / self.radius if kind == "arc" else 0.0)
            s -= length
        kind, length, h, sign = self.pieces[-1]
        return h + (sign * length / self.radius if kind == "arc" else 0.0)

    def point(self, s):
        p = self.start.copy()
        for kind, length, h, sign in self.pieces:
            d = min(s, length)
            if kind == "line":
                p = p + d * np.array([math.cos(h), math.sin(h)])
            else:
                c = p + self.radius * np.array([math.cos(h + sign * math.pi / 2), math.sin(h + sign * math.pi / 2)])
                a0 = h - sign * math.pi / 2
                a = a0 + sign * d / self.radius
                p = c + self.radius * np.array([math.cos(a), math.sin(a)])
            s -= d
            if s <= 0:
                break
        return p

    def sample(self, spacing_m=50.0):
        n = max(1, math.ceil(self.length_m / spacing_m))
        return np.array([self.point(s) for s in np.linspace(0.0, self.length_m, n + 1)])


def with_path(plan, vehicle_id, path):
    vehicles = tuple(replace(vp, path=path) if vp.id == vehicle_id else vp for vp in plan.vehicles)
    return replace(plan, vehicles=vehicles)


def local(plan, item):
    """Back to local metres; the height is the one enu2geodetic gave for up = 0."""
    o = plan.scenario.origin
    lat, lon = item.x / 1e7, item.y / 1e7
    e0, n0, _ = pymap3d.geodetic2enu(lat, lon, o.alt_m, o.lat, o.lon, o.alt_m)
    _, _, h = pymap3d.enu2geodetic(e0, n0, 0.0, o.lat, o.lon, o.alt_m)
    e, n, _ = pymap3d.geodetic2enu(lat, lon, h, o.lat, o.lon, o.alt_m)
    return np.array([e, n])


@pytest.mark.parametrize("autopilot", list(Autopilot))
def test_layout_follows_the_mission_contract(plan, autopilot):
    m = vehicle_mission(plan, 1, autopilot, on_ground=True)
    cmds = [it.command for it in m.items]
    head = [CMD_WAYPOINT] if autopilot is Autopilot.ARDUPILOT else []
    assert cmds[: len(head) + 4] == head + [CMD_TAKEOFF, CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_CHANGE_SPEED]
    assert cmds[-3:] == [CMD_WAYPOINT, CMD_WAYPOINT, CMD_LOITER_UNLIM]  # target, over it, loiter
    assert [it.seq for it in m.items] == list(range(m.count))
    assert sum(it.current for it in m.items) == 1 and m.items[0].current == 1
    assert all(it.frame == (FRAME if it.command in POSITIONAL else FRAME_NONE) for it in m.items)
    assert all(it.mission_type == 0 and it.autocontinue == 1 for it in m.items)
    assert m.items[m.hold_seq].command == CMD_LOITER_UNLIM
    assert m.items[m.speed_seq].command == CMD_CHANGE_SPEED and m.speed_seq == m.hold_seq + 1
    assert m.items[m.target_seq].command == CMD_WAYPOINT and m.target_seq == m.count - 3


def test_speed_item_is_the_planned_airspeed(plan):
    vp = plan.vehicle(2)
    m = vehicle_mission(plan, 2)
    sp = m.items[m.speed_seq]
    assert sp.param1 == 0.0  # airspeed, not ground speed (docs/design.md)
    assert sp.param2 == pytest.approx(vp.speed_mps, rel=1e-6)
    assert sp.param3 == -1.0  # throttle unchanged
    assert m.tot_s == vp.arrival_s


def test_positions_go_through_the_scenario_origin(plan):
    vp = plan.vehicle(3)
    m = vehicle_mission(plan, 3, Autopilot.PX4)
    assert np.allclose(local(plan, m.items[m.hold_seq - 1]), vp.path.start, atol=0.02)
    assert np.allclose(local(plan, m.items[m.hold_seq]), m.hold_centre_en, atol=0.02)
    assert np.allclose(local(plan, m.items[m.target_seq]), vp.path.end, atol=0.02)
    target = plan.scenario.target(vp.target_id)
    assert np.allclose(local(plan, m.items[m.target_seq]), target.position, atol=0.02)
    # then straight on over the target to its loiter circle, along the path's final heading
    h = float(vp.path.heading_at(vp.path.length_m))
    over, loiter = m.items[m.target_seq + 1], m.items[m.target_seq + 2]
    assert np.allclose(local(plan, over), target.position + loiter.param3 * np.array([np.cos(h), np.sin(h)]),
                       atol=0.05)
    assert np.allclose(local(plan, loiter), target.position, atol=0.02)
    assert all(it.z == vp.altitude_m for it in m.items if it.command not in (CMD_CHANGE_SPEED, CMD_TAKEOFF))
    # the takeoff climbs out to 50 m only: the rest is climbed on the way and round the hold
    assert [it.z for it in m.items if it.command == CMD_TAKEOFF] == [min(vp.altitude_m, TAKEOFF_ALT_M)]


def test_each_vehicle_holds_its_own_altitude_layer_to_the_target(plan):
    """Issue 15: the layer of the plan is the altitude of every positional item but home and the
    takeoff (which climbs out to TAKEOFF_ALT_M)."""
    for c in plan.coalitions:
        alts = []
        for vid in c.vehicle_ids:
            vp = plan.vehicle(vid)
            m = vehicle_mission(plan, vid, Autopilot.ARDUPILOT)
            zs = {it.z for it in m.items[1:] if it.command not in (CMD_CHANGE_SPEED, CMD_TAKEOFF)}
            assert zs == {np.float32(vp.altitude_m)}
            alts.append(vp.altitude_m)
        assert len(set(alts)) == len(alts)  # coalition members never share a layer
    assert {vp.altitude_m for vp in plan.assigned} > {plan.scenario.altitude_m}


def test_hold_loiter_passes_through_the_start_along_the_start_heading(plan):
    for vp in plan.assigned:
        m = vehicle_mission(plan, vp.id)
        hold = m.items[m.hold_seq]
        assert hold.param3 == m.hold_radius_m > 0  # positive radius: clockwise
        radial = vp.path.start - np.array(m.hold_centre_en)
        assert np.hypot(*radial) == pytest.approx(m.hold_radius_m, abs=1e-6)
        # clockwise motion at the start point: the radial turned 90 degrees to the right
        along = np.array([radial[1], -radial[0]]) / m.hold_radius_m
        h = float(vp.path.heading_at(0.0))
        assert along == pytest.approx([np.cos(h), np.sin(h)], abs=1e-9)


def test_airborne_vehicle_gets_no_takeoff(plan):
    m = vehicle_mission(plan, 1, Autopilot.PX4, on_ground=False)
    assert m.items[0].command == CMD_WAYPOINT and CMD_TAKEOFF not in [it.command for it in m.items]
    assert m.items[0].current == 1


def test_every_assigned_vehicle_gets_a_mission(plan):
    ms = plan_missions(plan, {1: Autopilot.ARDUPILOT, 2: Autopilot.PX4, 3: Autopilot.PX4, 4: Autopilot.GENERIC})
    assert sorted(ms) == sorted(vp.id for vp in plan.assigned)
    px4 = vehicle_mission(plan, 1, Autopilot.PX4)
    assert ms[1].count == px4.count + 1  # the home item
    assert [it.command for it in ms[1].items[1:]] == [it.command for it in px4.items]


def test_unassigned_vehicle_is_refused(plan):
    spare = replace(plan, vehicles=tuple(replace(vp, target_id=None) if vp.id == 1 else vp for vp in plan.vehicles))
    with pytest.raises(ValueError, match="vehicle 1"):
        vehicle_mission(spare, 1)


@pytest.mark.parametrize("turns", [[90, -90], [180, 170, -120], [45] * 7, [360]])
def test_flown_length_matches_planned_within_half_a_percent(plan, turns):
    vp = plan.vehicle(1)
    radius = vp.vehicle.turn_radius()
    path = ArcPath(vp.path.start, radius, turns, straight_m=300.0)
    p2 = with_path(plan, 1, path)
    m = vehicle_mission(p2, 1)
    wps = path_waypoints(path, radius)
    assert abs(m.flown_length_m - path.length_m) / path.length_m < 0.005
    # the estimate is honest: the chords alone are shorter than the path, corners shorter still
    chords = float(np.linalg.norm(np.diff(wps, axis=0), axis=1).sum())
    assert m.flown_length_m < chords < path.length_m
    # straight parts are thinned to their ends, curved parts sampled every R/6 or closer
    steps = np.linalg.norm(np.diff(wps, axis=0), axis=1)
    assert steps.min() <= radius / 6 + 1e-6


def test_flown_length_of_the_paper_plan(plan):
    for vp in plan.assigned:
        m = vehicle_mission(plan, vp.id)
        assert abs(m.flown_length_m - vp.path.length_m) / vp.path.length_m < 0.005


def test_acceptance_and_loiter_radius_are_stored_exactly_by_ardupilot():
    assert acceptance_radius(286.5) == 36.0  # 3/4 of R/6, whole metres
    assert loiter_radius(286.5) == 290.0  # above 255 m ArduPilot keeps 10 m units
    assert loiter_radius(120.2) == 121.0
    assert loiter_radius(30.0) >= 30.0


def test_flown_length_of_a_right_angle():
    r = 100.0
    pts = np.array([[0, 0], [1000, 0], [1000, 1000]], dtype=float)
    expected = 2000 - (2 * r * math.tan(math.pi / 4) - r * math.pi / 2)
    assert flown_length_m(pts, r) == pytest.approx(expected)


def test_airspeed_for_headwind_tailwind_and_crosswind():
    east = np.array([1.0, 0.0])
    assert airspeed_for(40.0, east, (8.0, 0.0)) == pytest.approx(32.0)  # tailwind
    assert airspeed_for(40.0, east, (-8.0, 0.0)) == pytest.approx(48.0)  # headwind
    assert airspeed_for(40.0, east, (0.0, 9.0)) == pytest.approx(math.hypot(40, 9))
    assert airspeed_for(40.0, east, None) == 40.0


def test_wind_gives_a_speed_item_per_leg_after_the_waypoint_that_starts_it(plan):
    vp = plan.vehicle(1)
    radius = vp.vehicle.turn_radius()
    path = ArcPath(vp.path.start, radius, [90], straight_m=3000.0)  # east, then north
    p2 = with_path(plan, 1, path)
    m = vehicle_mission(p2, 1, Autopilot.PX4, wind_en=(0.0, 8.0))
    speeds = [i for i, it in enumerate(m.items) if it.command == CMD_CHANGE_SPEED]
    assert speeds[0] == m.speed_seq
    assert len(speeds) >= 3  # the crosswind leg, some of the turn, the tailwind leg
    assert m.airspeeds_mps[0] == pytest.approx(math.hypot(vp.speed_mps, 8.0), rel=1e-5)
    assert m.airspeeds_mps[-1] == pytest.approx(vp.speed_mps - 8.0, abs=0.1)
    for i in speeds[1:]:
        assert m.items[i - 1].command == CMD_WAYPOINT  # right after the leg's first waypoint
    # without wind one speed item only
    still = vehicle_mission(p2, 1, Autopilot.PX4)
    assert [it.command for it in still.items].count(CMD_CHANGE_SPEED) == 1


def test_differences_found_and_home_ignored_on_ardupilot(plan):
    m = vehicle_mission(plan, 1, Autopilot.ARDUPILOT)
    # what ArduPlane 4.7 hands back (shared/ardupilot/README.md): integer frames as their float
    # twins, commands without a position in frame 0, its own home as item 0
    twin = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}
    got = [replace(it, frame=twin[it.frame] if it.command in POSITIONAL else 0) for it in m.items]
    got[0] = replace(got[0], x=got[0].x + 1000, current=0)  # ArduPilot reports its own home
    got[1] = replace(got[1], current=1)  # current is state, not data
    assert mission_differences(m.items, got, Autopilot.ARDUPILOT) == []
    assert mission_differences(m.items, got, Autopilot.PX4) != []
    # a radius stored other than sent would fly differently: still a difference
    loiter = replace(got[m.hold_seq], param3=got[m.hold_seq].param3 - 0.5)
    assert "param3" in mission_differences(m.items, [*got[:m.hold_seq], loiter, *got[m.hold_seq + 1:]],
                                           Autopilot.ARDUPILOT)[0]
    # the integer frame itself is a different frame: a wrong altitude reference is not absorbed
    agl = [replace(it, frame=mavlink.MAV_FRAME_GLOBAL) if it.command in POSITIONAL else it for it in got]
    assert "frame" in mission_differences(m.items, agl, Autopilot.ARDUPILOT)[0]
    bad = list(got)
    bad[m.speed_seq] = replace(bad[m.speed_seq], param2=bad[m.speed_seq].param2 + 0.5)
    assert "param2" in mission_differences(m.items, bad, Autopilot.ARDUPILOT)[0]
    bad = list(got)
    bad[-1] = replace(bad[-1], y=bad[-1].y + 1)
    assert "position" in mission_differences(m.items, bad, Autopilot.ARDUPILOT)[0]
    assert "holds 3 items" in mission_differences(m.items, m.items[:3], Autopilot.ARDUPILOT)[0]


def test_speeds_outside_limits(plan):
    m = vehicle_mission(plan, 2)
    a = m.airspeeds_mps[0]
    assert speeds_outside(m, None, None) == []
    assert speeds_outside(m, a - 1, a + 1) == []
    assert speeds_outside(m, a + 1, None) == [a]
    assert speeds_outside(m, None, a - 1) == [a]


def test_the_start_point_follows_the_speed_command(plan):
    """Leaving the hold, an autopilot tracks from the loiter's centre to the next waypoint: that
    next waypoint is the start point itself, so the path's first leg starts there."""
    for vp in plan.assigned:
        m = vehicle_mission(plan, vp.id)
        after = m.items[m.speed_seq + 1]
        assert after.command == CMD_WAYPOINT
        assert np.allclose(local(plan, after), vp.path.start, atol=0.02)
        assert (after.x, after.y) == (m.items[m.hold_seq - 1].x, m.items[m.hold_seq - 1].y)
        # wide: a vehicle a little past its start at the push takes it as reached
        assert after.param2 == exit_acceptance_radius(m.hold_radius_m) >= 0.2 * m.hold_radius_m


def test_px4_stored_form_drops_the_parameters_px4_does_not_keep(plan):
    m = vehicle_mission(plan, 1, Autopilot.PX4)
    assert m.items[0].command == CMD_TAKEOFF and m.items[0].param1 > 0  # the pitch we send
    # what PX4 v1.15 hands back: a takeoff without its pitch (PX4 uses FW_TKO_PITCH_MIN), a
    # waypoint's pass radius and any unused parameter 0, yaw in [0, 360), DO items as sent
    got = [replace(it, param1=0.0) if it.command == CMD_TAKEOFF else it for it in m.items]
    assert mission_differences(m.items, got, Autopilot.PX4) == []
    assert mission_differences(m.items, got, Autopilot.GENERIC) != []  # no one else drops it
    sent = replace(m.items[1], param3=12.0, param4=-90.0)
    assert Autopilot.PX4.stored(sent) == replace(sent, param3=0.0, param4=270.0)
    speed = m.items[m.speed_seq]
    assert speed.frame == mavlink.MAV_FRAME_MISSION and Autopilot.PX4.stored(speed) == speed
    # what would fly differently is still a difference: a loiter radius, a position
    bad = list(got)
    bad[m.hold_seq] = replace(bad[m.hold_seq], param3=bad[m.hold_seq].param3 + 1.0)
    assert "param3" in mission_differences(m.items, bad, Autopilot.PX4)[0]
    bad = list(got)
    bad[m.speed_seq] = replace(bad[m.speed_seq], param2=bad[m.speed_seq].param2 - 1.0)
    assert "param2" in mission_differences(m.items, bad, Autopilot.PX4)[0]
