"""The synchronised start's pure core: hold timing, the push instant, the hold airspeed law.

The closed-loop tests fly a point-mass vehicle round its hold circle on one simulated
clock (1 s steps of the law, 0.05 s steps of the kinematics, a first-order airspeed lag)
and check that it passes its exit at the push.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.hold import (
    FINAL_S,
    FINAL_TRIM_MPS,
    HoldProgress,
    HoldState,
    arc_time,
    hold_airspeed,
    push_delay,
)

R = 400.0
CENTRE = np.array([1000.0, 2000.0])
EXIT = CENTRE + np.array([0.0, R])  # due north of the centre: clockwise it heads east there


def on_circle(bearing: float) -> np.ndarray:
    return CENTRE + R * np.array([math.cos(bearing), math.sin(bearing)])


def state(bearing: float, wind=(0.0, 0.0), final=40.0, lo=30.0, hi=50.0, airspeed=None) -> HoldState:
    return HoldState(CENTRE, R, EXIT, on_circle(bearing), np.asarray(wind, dtype=float), final, lo, hi,
                     airspeed)


def test_angle_to_exit_is_clockwise():
    assert state(math.pi / 2).angle_to_exit == pytest.approx(0.0)
    assert state(0.0).angle_to_exit == pytest.approx(1.5 * math.pi)  # east: three quarters to go
    assert state(math.pi).angle_to_exit == pytest.approx(0.5 * math.pi)  # west: a quarter
    assert state(0.0).on_circle and not HoldState(CENTRE, R, EXIT, CENTRE, np.zeros(2), 40, 30, 50).on_circle


def test_on_circle_needs_the_loiter_course():
    east = on_circle(0.0)  # clockwise there the course is due south
    def at(velocity):
        return HoldState(CENTRE, R, EXIT, east, np.zeros(2), 40, 30, 50, velocity=np.asarray(velocity, float))
    assert at([0.0, -40.0]).on_circle and at([10.0, -38.0]).on_circle
    assert not at([0.0, 40.0]).on_circle  # anticlockwise
    assert not at([40.0, 0.0]).on_circle  # crossing the circle outward


def test_arc_time_in_still_air_is_length_over_airspeed():
    assert arc_time(state(0.0), math.pi, 40.0)[0] == pytest.approx(R * math.pi / 40.0)
    assert arc_time(state(0.0), 2 * math.pi, np.array([30.0, 50.0])) == pytest.approx(
        [2 * math.pi * R / 30.0, 2 * math.pi * R / 50.0])


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.5, 12.0), direction=st.floats(0.0, 2 * math.pi), start=st.floats(-math.pi, math.pi))
def test_wind_lengthens_every_lap(speed, direction, start):
    """A closed circuit at constant airspeed always takes longer in wind than in still air."""
    wind = speed * np.array([math.cos(direction), math.sin(direction)])
    lap = arc_time(state(start, wind), 2 * math.pi, 40.0)[0]
    assert lap > 2 * math.pi * R / 40.0


def test_push_delay_fits_every_vehicle_and_respects_the_lead():
    states = [state(b) for b in (0.3, 1.9, -2.5, 2.9)]
    delay, laps = push_delay(states, [1.0] * 4, lead_s=25.0, horizon_s=900.0)
    assert delay >= 25.0
    for s, n in zip(states, laps, strict=True):
        angle = s.angle_to_exit + 2 * math.pi * n
        fast, slow = arc_time(s, angle, np.array([s.hi, s.lo]))
        assert fast <= delay + 1e-6 and delay <= slow + 1e-6
    # vehicles at the same phase and speeds push when one of them alone could
    alone = push_delay([state(0.3)], [1.0], 25.0, 900.0)
    assert push_delay([state(0.3)] * 3, [1.0] * 3, 25.0, 900.0) == (alone[0], alone[1] * 3)
    # one at its exit already: the lead is long enough to go round once at some airspeed
    assert push_delay([state(math.pi / 2)], [1.0], 2 * math.pi * R / 45.0, 900.0)[0] == pytest.approx(
        2 * math.pi * R / 45.0)
    # a clock that runs 50 times faster (a mock at --speedup 50) shortens the wall delay
    fast_clock = push_delay(states, [50.0] * 4, lead_s=0.5, horizon_s=18.0)
    assert fast_clock is not None and fast_clock[0] == pytest.approx(delay / 50.0, rel=1e-6)


def test_no_push_without_authority_at_different_phases():
    pinned = [state(0.3, lo=40.0, hi=40.0), state(2.0, lo=40.0, hi=40.0)]
    assert push_delay(pinned, [1.0, 1.0], 25.0, 300.0) is None


def test_hold_airspeed_two_parts_and_final_trim():
    s = state(0.0)  # 1.5 pi to go: 1885 m
    arc = 1.5 * math.pi * R
    # 50 s left: the last 15 s at 40 m/s (600 m), the rest in 35 s
    assert hold_airspeed(s, s.angle_to_exit, 50.0) == pytest.approx((arc - 600.0) / 35.0, abs=0.05)  # pieces of 1/16 rad
    # flying 50 m/s now: the lag down to 40 m/s still carries it (50 - 40) * 2 s = 20 m
    assert hold_airspeed(state(0.0, airspeed=50.0), s.angle_to_exit, 50.0) == pytest.approx(
        (arc - 20.0 - 600.0) / 35.0, abs=0.05)
    assert hold_airspeed(s, s.angle_to_exit + 2 * math.pi, 60.0) == 50.0  # cannot make it: top speed
    assert hold_airspeed(s, s.angle_to_exit, 1000.0) == 30.0  # far too early: bottom speed
    # inside the final part only a trim about the planned airspeed is allowed
    near = state(math.pi / 2 + 0.1)
    assert 37.0 - 1e-9 <= hold_airspeed(near, near.angle_to_exit, 0.5) <= 43.0 + 1e-9


def test_progress_unwraps_through_the_cut():
    p = HoldProgress(CENTRE, angle_total=3 * math.pi)
    for b in np.linspace(3.0, -9.0, 200):  # clockwise through +-pi twice
        p.update(on_circle(float(b)))
    assert p.flown == pytest.approx(12.0)
    assert p.to_go == pytest.approx(3 * math.pi - 12.0)


def fly_hold(start_bearing: float, wind, final: float, lag_s: float, rng_seed: int = 0):
    """Point-mass flight round the hold under the law; returns the distance along the circle
    (metres, positive = not yet there) between the vehicle and its exit at the push."""
    rng = np.random.default_rng(rng_seed)
    wind = np.asarray(wind, dtype=float)
    bearing, airspeed = start_bearing, 40.0
    lead = float(rng.uniform(0.0, 20.0))  # the push is chosen some seconds into the hold
    s0 = state(bearing, wind, final, airspeed=airspeed)
    delay, (laps,) = push_delay([s0], [1.0], lead + FINAL_S + 10.0, 900.0)
    progress = HoldProgress.from_state(s0, laps)
    t, dt, command = 0.0, 0.05, airspeed
    while t < delay - 1e-9:
        if abs(t - round(t)) < 1e-9:  # the law runs once a second, as the flight loop does
            command = hold_airspeed(state(bearing, wind, final, airspeed=airspeed), progress.to_go, delay - t)
        airspeed += (command - airspeed) * (1 - math.exp(-dt / lag_s))
        track = np.array([math.sin(bearing), -math.cos(bearing)])  # clockwise tangent
        along, cross = float(track @ wind), float(track[1] * wind[0] - track[0] * wind[1])
        ground = along + math.sqrt(max(airspeed**2 - cross**2, 0.0))
        bearing -= ground * dt / R
        progress.update(on_circle(bearing))
        t += dt
    return progress.to_go * R, airspeed


@pytest.mark.parametrize("wind", [(0.0, 0.0), (0.0, 8.0), (-6.0, 5.0)], ids=["still", "north-8", "gusty-corner"])
@pytest.mark.parametrize("bearing", [0.0, 1.0, 2.5, -2.0])
def test_law_brings_the_vehicle_to_its_exit_at_the_push(wind, bearing):
    miss, airspeed = fly_hold(bearing, wind, final=42.0, lag_s=2.0)
    assert abs(miss) <= 6.0  # metres along the circle: about 0.15 s at 42 m/s
    assert airspeed == pytest.approx(42.0, abs=FINAL_TRIM_MPS)  # leaving at about the planned airspeed


def test_law_copes_with_a_slower_airspeed_response_than_its_nominal():
    miss, airspeed = fly_hold(2.5, (0.0, 8.0), final=36.0, lag_s=5.0)  # ArduPlane's TECS default
    assert abs(miss) <= 25.0
    assert airspeed == pytest.approx(36.0, abs=2.0)
