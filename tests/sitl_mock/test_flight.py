"""Flight model and guidance, stepped directly in simulated time (no network, no wall clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock.autopilot import MockAutopilot
from sitl_mock.config import VehicleConfig
from sitl_mock.geo import LocalFrame
from sitl_mock.vehicle import (
    AircraftState,
    Airframe,
    groundspeed_on_course,
    heading_for_course,
    integrate,
    track_line,
)

from .missions import arm_and_auto, command, from_gcs, load, mavlink, run_until, sync_mission

FRAME = LocalFrame(34.25, 108.95, 400.0)
AIRFRAME = Airframe(v_min=30, v_max=50, max_turn_rate_deg_s=10)


def flying(wind=(0.0, 0.0), heading_deg=90.0) -> MockAutopilot:
    cfg = VehicleConfig(system_id=1, frame=FRAME, airframe=AIRFRAME, airborne=True, altitude_m=1000,
                        boot_s=0.0, wind=wind, heading_deg=heading_deg)  # fmt: skip
    return MockAutopilot(cfg)


def wavy_path(length_m: float, spacing: float = 50.0) -> list[tuple[float, float]]:
    """A gently curving path east, sampled every ``spacing`` metres (like a smoothed plan)."""
    x = np.arange(spacing, length_m, spacing)
    y = 600.0 * np.sin(x / 3000.0)
    return [(float(a), float(b)) for a, b in zip(x, y, strict=True)]


def polyline_length(points) -> float:
    p = np.asarray(points)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def test_still_air_groundspeed_settles_within_two_percent_of_command():
    ap = flying()
    load(ap, sync_mission(FRAME, (0.0, 0.0), [(20000.0, 0.0)], speed=42.0, takeoff=False))
    arm_and_auto(ap)
    run_until(ap, lambda a: a.current_seq == 2, 60)  # holding at the start point
    ap.handle(from_gcs(mavlink.MAVLink_mission_set_current_message(1, 1, 3)), 0.0)
    assert ap.airspeed_target == 42.0
    run_until(ap, lambda a: a.state.east > 3000, 200)
    samples = []
    for _ in range(400):
        ap.step(0.05)
        samples.append(ap.state.groundspeed)
    assert max(abs(g - 42.0) / 42.0 for g in samples) < 0.02


@pytest.mark.parametrize("course_deg", [0.0, 60.0, 135.0, 270.0])
def test_with_wind_groundspeed_follows_the_wind_triangle(course_deg):
    wind = (8.0, -5.0)
    ap = flying(wind=wind)
    c = math.radians(course_deg)
    far = (20000.0 * math.cos(c), 20000.0 * math.sin(c))
    load(ap, sync_mission(FRAME, (0.0, 0.0), [far], speed=40.0, takeoff=False))
    arm_and_auto(ap)
    run_until(ap, lambda a: a.current_seq == 2, 120)
    command(ap, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    run_until(ap, lambda a: math.hypot(a.state.east, a.state.north) > 4000, 400)
    d = np.array([math.cos(c), math.sin(c)])
    w = np.array(wind)
    cross = w[0] * d[1] - w[1] * d[0]
    expected = float(w @ d + math.sqrt(40.0**2 - cross**2))  # the wind triangle, solved here
    gs = []
    for _ in range(200):
        ap.step(0.05)
        gs.append(ap.state.groundspeed)
        course = math.atan2(ap.state.ground_n, ap.state.ground_e)
        assert abs(math.remainder(course - c, 2 * math.pi)) < math.radians(1.0)
    assert np.mean(gs) == pytest.approx(expected, rel=0.005)
    assert abs(np.mean(gs) - 40.0) > 1.0  # the wind really changes it


def test_wind_triangle_heading_and_groundspeed_agree():
    for course in np.linspace(-math.pi, math.pi, 13):
        wind = (6.0, 9.0)
        psi = heading_for_course(course, 35.0, wind)
        ge, gn = 35.0 * math.cos(psi) + wind[0], 35.0 * math.sin(psi) + wind[1]
        assert abs(math.remainder(math.atan2(gn, ge) - course, 2 * math.pi)) < 1e-9
        assert math.hypot(ge, gn) == pytest.approx(
            groundspeed_on_course(course, 35.0, wind), rel=1e-9
        )


def test_turn_rate_never_exceeds_the_limit():
    s = AircraftState(airspeed=40.0, psi=0.0)
    c = AIRFRAME.max_turn_rate
    for _ in range(400):
        integrate(s, AIRFRAME, math.pi * 0.9, 40.0, 0.0, (0.0, 0.0), 0.05)
        assert abs(s.turn_rate) <= c + 1e-12


def test_an_airframe_that_does_not_fly_its_command_settles_where_it_says():
    """PX4's SIH airplane as the mock flies it: a ceiling on the path, and on a loiter 0.7 of
    each commanded change about 11.3 m/s."""
    sih = Airframe(v_min=10.5, v_max=13.0, max_turn_rate_deg_s=10.0, top_airspeed=12.5,
                   orbit_airspeed_centre=11.3, orbit_airspeed_gain=0.7)
    for cmd, orbiting, flown in [(13.0, False, 12.5), (11.0, False, 11.0), (13.0, True, 12.49),
                                 (10.55, True, 10.775), (10.0, True, 10.5)]:
        s = AircraftState(airspeed=11.0, psi=0.0)
        for _ in range(600):  # 30 s: 15 airspeed time constants
            integrate(s, sih, 0.0, cmd, 0.0, (0.0, 0.0), 0.05, turn_ff=0.1 if orbiting else 0.0)
        assert s.airspeed == pytest.approx(flown, abs=1e-3), (cmd, orbiting)
    assert Airframe(v_min=10.0, v_max=20.0).flown_airspeed(17.0, orbiting=True) == 17.0  # by default: the command
    # en route (not on a loiter) short of every command by its bias, inside its window
    biased = Airframe(v_min=10.5, v_max=13.0, top_airspeed=12.5, airspeed_bias=-0.4)
    assert [biased.flown_airspeed(c, orbiting=False) for c in (12.0, 13.0, 10.6)] == pytest.approx([11.6, 12.5, 10.5])
    assert biased.flown_airspeed(12.0, orbiting=True) == 12.0


def test_line_following_converges_onto_the_segment():
    s = AircraftState(east=0.0, north=800.0, airspeed=40.0, psi=0.0)
    a, b = (0.0, 0.0), (20000.0, 0.0)
    for _ in range(2400):
        course = track_line(s.east, s.north, a, b, 120.0)
        integrate(
            s, AIRFRAME, heading_for_course(course, 40.0, (0, 0)), 40.0, 0.0, (0.0, 0.0), 0.05
        )
    assert abs(s.north) < 1.0


def test_flown_length_matches_the_waypoint_polyline():
    ap = flying()
    path = wavy_path(20000.0)
    load(ap, sync_mission(FRAME, (0.0, 0.0), path, speed=40.0, takeoff=False))
    arm_and_auto(ap)
    run_until(ap, lambda a: a.current_seq == 2, 120)
    start_odo = ap.state.odometer
    start = (ap.state.east, ap.state.north)
    command(ap, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    n_items = len(ap.server.items)
    run_until(ap, lambda a: a.current_seq == n_items - 1, 1200)
    flown = ap.state.odometer - start_odo
    planned = polyline_length([(0.0, 0.0), *path])
    # the vehicle starts somewhere on its hold circle and completes the last waypoint
    # within its acceptance radius (30 m): both bound the difference
    slack = math.hypot(*start) + 30.0
    print(f"flown {flown:.1f} m, polyline {planned:.1f} m, hold offset {math.hypot(*start):.1f} m")
    assert abs(flown - planned) < slack + 0.002 * planned
