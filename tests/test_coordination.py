"""In-flight coordination: progress, coalition arrival, wind triangle, arrival detection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs_planner.coordination import (
    EN_ROUTE_RESPONSE_TAU_S,
    REACH_SETTLE_S,
    AirspeedReach,
    ArrivalDetector,
    PathTrack,
    RateLimiter,
    coalition_arrival,
    ground_speed_for,
    speed_command,
    wind_triangle_airspeed,
)


def test_project_on_an_l_shaped_path() -> None:
    track = PathTrack.from_points(np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0]]))
    assert track.length_m == 2000.0
    s, xt = track.project(np.array([400.0, 30.0]))
    assert s == pytest.approx(400.0) and xt == pytest.approx(30.0)
    s, xt = track.project(np.array([1020.0, 700.0]))
    assert s == pytest.approx(1700.0) and xt == pytest.approx(20.0)
    assert track.tangent(1500.0) == pytest.approx([0.0, 1.0])


def test_project_near_keeps_progress_on_a_path_that_crosses_itself() -> None:
    # out east, up, back west across the first leg's line, then down across it
    pts = np.array([[0.0, 0.0], [5000.0, 0.0], [5000.0, 100.0], [2000.0, 100.0], [2000.0, -5000.0]])
    track = PathTrack.from_points(pts)
    pos = np.array([2000.0, 10.0])  # near leg 1 at s=2000 and near the last leg at s~8190
    assert track.project(pos, near_s=1990.0, window_m=1000.0)[0] == pytest.approx(2000.0)
    assert track.project(pos, near_s=8180.0, window_m=1000.0)[0] == pytest.approx(8190.0)


def test_coalition_arrival_keeps_tot_while_feasible() -> None:
    v_min, v_max = np.array([30.0, 30.0]), np.array([50.0, 50.0])
    assert coalition_arrival(100.0, 600.0, np.array([20000.0, 15000.0]), v_min, v_max) == 600.0
    # member 0 can no longer make it: earliest 100 + 30000/50 = 700, latest 100 + 24000/30 = 900
    assert coalition_arrival(100.0, 600.0, np.array([30000.0, 24000.0]), v_min, v_max) == 700.0
    # disjoint: earliest 100+45000/50=1000, latest 100+6000/30=300 -> middle 650
    assert coalition_arrival(100.0, 600.0, np.array([45000.0, 6000.0]), v_min, v_max) == 650.0


@given(st.floats(10, 60), st.floats(0, 2 * math.pi), st.floats(0, 15), st.floats(0, 2 * math.pi))
def test_wind_triangle(g: float, track_angle: float, w: float, w_angle: float) -> None:
    t = np.array([math.cos(track_angle), math.sin(track_angle)])
    wind = w * np.array([math.cos(w_angle), math.sin(w_angle)])
    a = wind_triangle_airspeed(g, t, wind)
    # flying airspeed a with the crab that holds the track gives ground speed g along it
    air = g * t - wind
    assert np.linalg.norm(air) == pytest.approx(a)
    assert (air + wind) @ t == pytest.approx(g)
    if g > w:  # the inverse: that airspeed gives back g along the track
        assert ground_speed_for(a, t, wind) == pytest.approx(g, rel=1e-9, abs=1e-9)


def test_headwind_needs_more_airspeed() -> None:
    east = np.array([1.0, 0.0])
    assert wind_triangle_airspeed(40.0, east, np.array([-8.0, 0.0])) == pytest.approx(48.0)
    assert wind_triangle_airspeed(40.0, east, np.array([8.0, 0.0])) == pytest.approx(32.0)
    assert speed_command(0.0, 100.0, 6000.0, east, np.zeros(2), 30.0, 50.0) == 50.0  # clipped


def test_rate_limiter() -> None:
    r = RateLimiter(min_interval_s=2.0, min_change_mps=0.5)
    assert r.should_send(0.0, 40.0)
    assert not r.should_send(1.0, 45.0)  # too soon
    assert not r.should_send(3.0, 40.2)  # too small
    assert r.should_send(3.0, 41.0)
    r.reset()  # a mission speed item replaced it: the same value goes again, at once
    assert r.should_send(3.1, 41.0)


def test_arrival_detector_finds_closest_approach_between_fixes() -> None:
    det = ArrivalDetector(target=np.array([1000.0, 5.0]), capture_m=100.0)
    times = np.arange(0.0, 40.0, 1.0)  # 1 Hz fixes at 40 m/s: the pass is between two fixes
    for t in times:
        if det.update(float(t), np.array([40.0 * t + 13.0, 0.0])):
            break
    assert det.arrived
    assert det.best_t == pytest.approx((1000.0 - 13.0) / 40.0, abs=1e-9)
    assert det.best_d == pytest.approx(5.0)


def _fly(correct: bool, wind: np.ndarray, seed: int) -> float:
    """Two vehicles on straight 20 km paths, one released late and both in wind; returns spread."""
    rng = np.random.default_rng(seed)
    tot = 500.0
    L = np.array([20000.0, 18000.0])
    v_min, v_max = np.array([30.0, 30.0]), np.array([50.0, 50.0])
    east = np.array([1.0, 0.0])
    flown = np.zeros(2)
    air = L / tot  # the planned (still-air) speeds, as uploaded
    cmd = air.copy()
    delay = np.array([0.0, 8.0 + 4 * rng.random()])  # vehicle 1 leaves its loiter late
    arrive = np.full(2, np.nan)
    dt = 0.1
    for step in range(20000):
        t = step * dt
        if correct and step % 10 == 0:
            to_go = L - flown
            arr = coalition_arrival(t, tot, to_go, v_min, v_max)
            cmd = np.array([speed_command(t, arr, to_go[k], east, wind, v_min[k], v_max[k])
                            for k in range(2)])
        air += (cmd - air) * min(1.0, dt / 2.0)  # first-order airspeed response, tau = 2 s
        moving = t >= delay
        flown += np.where(moving & np.isnan(arrive), (air + wind[0]) * dt, 0.0)
        done = np.isnan(arrive) & (flown >= L)
        arrive[done] = t
        if not np.isnan(arrive).any():
            break
    return float(arrive.max() - arrive.min())


@pytest.mark.parametrize("wind", [np.zeros(2), np.array([-8.0, 0.0]), np.array([6.0, 0.0])])
def test_correction_brings_a_coalition_together(wind: np.ndarray) -> None:
    for seed in range(3):
        assert _fly(True, wind, seed) <= 0.3
    assert _fly(False, wind, 0) > 2.0  # the same flight without correction arrives apart


def test_arrival_after_passing_the_target_waypoint_waits_for_the_closest_approach() -> None:
    """Switched to the next item a little before the target (its acceptance radius), then
    kept outside the capture radius by a wide turn: the arrival is still the closest pass."""
    det = ArrivalDetector(target=np.array([0.0, 0.0]), capture_m=100.0)
    t = np.arange(0.0, 30.0, 0.2)
    track = np.stack([40.0 * (t - 15.0), np.full_like(t, 150.0)], axis=1)  # passes 150 m off at t = 15
    for ti, p in zip(t, track, strict=True):
        if ti >= 14.0:
            det.passed = True  # MISSION_CURRENT moved past the target item a second early
        if det.update(float(ti), p):
            break
    assert det.arrived and det.best_t == pytest.approx(15.0, abs=1e-6)
    assert det.best_d == pytest.approx(150.0)


def _lagged(reach: AirspeedReach, commands, ceiling: float, floor: float, tau: float = 2.0,
            a0: float = 12.0, dt: float = 0.5, t0: float = 0.0) -> list[tuple[float, float, float]]:
    """Feed ``reach`` an aircraft that follows its command with a first-order lag ``tau``
    inside ``[floor, ceiling]`` (what it can fly) from time ``t0``; ``commands`` is a list of
    (seconds, value); returns what was fed."""
    a, t, seen = a0, t0, []
    for duration, cmd in commands:
        for _ in range(int(duration / dt)):
            a += (float(np.clip(cmd, floor, ceiling)) - a) * (1 - math.exp(-dt / tau))
            t += dt
            reach.update(t, cmd, a)
            seen.append((t, cmd, a))
    return seen


def test_airspeed_reach_learns_a_ceiling_below_the_window_and_only_after_settling() -> None:
    """PX4's SIH airplane on its hold: commanded 13, it flies about 11.3."""
    reach = AirspeedReach(10.5, 13.0)
    _lagged(reach, [(REACH_SETTLE_S - 2.0, 13.0)], ceiling=11.3, floor=10.5)
    assert reach.hi == 13.0  # not yet: a slow aircraft may still be accelerating
    _lagged(reach, [(30.0, 13.0)], ceiling=11.3, floor=10.5, a0=11.0, t0=REACH_SETTLE_S - 2.0)
    assert reach.hi == pytest.approx(11.3, abs=0.01) and reach.lo == 10.5


def test_airspeed_reach_is_not_lowered_by_a_vehicle_that_follows_its_commands() -> None:
    """Steps of 2.5 m/s with a 2 s lag (the mock, ArduPlane): short of the command only for
    a few seconds each time, so the window stays whole."""
    reach = AirspeedReach(10.0, 20.0)
    _lagged(reach, [(20.0, 20.0), (20.0, 10.0), (20.0, 17.5), (20.0, 12.5)] * 3, ceiling=20.0, floor=10.0)
    assert (reach.lo, reach.hi) == (10.0, 20.0)


def test_airspeed_reach_learns_a_floor_and_is_raised_again_by_what_is_flown() -> None:
    reach = AirspeedReach(10.0, 20.0)
    _lagged(reach, [(40.0, 10.0)], ceiling=20.0, floor=11.5, a0=15.0)
    assert reach.lo == pytest.approx(11.5, abs=0.01)
    _lagged(reach, [(40.0, 20.0)], ceiling=17.0, floor=11.5, a0=11.5, t0=40.0)
    assert reach.hi == pytest.approx(17.0, abs=0.01)
    # flown faster later (out of the bank, say): the ceiling follows, up to the window
    _lagged(reach, [(40.0, 20.0)], ceiling=25.0, floor=11.5, a0=17.0, t0=80.0)
    assert reach.hi == pytest.approx(20.0, abs=1e-6) and reach.lo == pytest.approx(11.5, abs=0.01)


def test_airspeed_reach_learns_a_bias_and_commands_it_away() -> None:
    """PX4's SIH airplane on its hold, commanded 10.55, flies about 10.7: a vehicle at the
    floor of its window is faster than the timing thought, and the window it flies is
    shifted by the bias."""
    reach = AirspeedReach(10.5, 13.0)
    a, t = 11.0, 0.0
    for _ in range(200):  # 100 s at 0.5 s: a steady command flown 0.17 m/s fast
        a += (10.55 + 0.17 - a) * (1 - math.exp(-0.5 / 2.0))
        t += 0.5
        reach.update(t, 10.55, a)
    assert reach.bias == pytest.approx(0.17, abs=0.02)
    lo, hi = reach.window
    assert lo == pytest.approx(10.67, abs=0.02) and hi == 13.0  # not past what was ever flown
    assert reach.command_for(11.0) == pytest.approx(10.83, abs=0.02)
    assert reach.command_for(10.5) == 10.5  # never outside the window
    # a new command: the bias is not learnt from the response while it settles
    before = reach.bias
    reach.update(t + 0.5, 12.5, 10.9)
    reach.update(t + 1.0, 12.5, 11.5)
    assert reach.bias == before


def _en_route(reach: AirspeedReach, bias: float, ceiling: float, seconds: float = 120.0, seed: int = 0,
              jitter: float = 0.3, tau: float = 3.0, dt: float = 0.2) -> None:
    """Feed ``reach`` a vehicle en route: re-commanded every second about 12.3 m/s, by up to
    ``jitter`` (the correction on PX4's noisy SIH airplane), flying each command ``bias`` off
    with a first-order lag ``tau``, up to ``ceiling``."""
    rng = np.random.default_rng(seed)
    a, cmd, t = 12.3 + bias, 12.3, 0.0
    while t < seconds:
        if abs(t - round(t)) < 1e-9:
            cmd = 12.3 + float(rng.uniform(-jitter, jitter))
        a += (min(cmd + bias, ceiling) - a) * (1 - math.exp(-dt / tau))
        t = round(t + dt, 6)
        reach.update(t, cmd, a)


@pytest.mark.parametrize("bias", [-0.8, -0.5, -0.3, 0.2])
def test_airspeed_reach_en_route_learns_a_bias_under_commands_that_move_every_second(bias: float) -> None:
    """En route no command stands BIAS_SETTLE_S, so the hold's rule learns nothing; against the
    lagged command the bias is learnt, and a vehicle 0.5 m/s short of every command is not
    mistaken for one with a ceiling (which would stop the coalition's timing at what it flew)."""
    en_route = AirspeedReach(10.5, 13.0, response_tau_s=EN_ROUTE_RESPONSE_TAU_S)
    _en_route(en_route, bias, ceiling=13.7)
    assert en_route.bias == pytest.approx(bias, abs=0.08)
    lo, hi = en_route.window
    assert hi == pytest.approx(min(13.0, 13.0 + bias), abs=0.08)  # what a command of 13 flies
    assert en_route.command_for(12.3) == pytest.approx(min(12.3 - bias, 13.0), abs=0.08)
    hold_rule = AirspeedReach(10.5, 13.0)
    _en_route(hold_rule, bias, ceiling=13.7)
    assert abs(hold_rule.bias) < 0.6 * abs(bias)  # why en route learns against the lagged command


def test_airspeed_reach_en_route_still_learns_a_ceiling_beyond_its_bias() -> None:
    """Short of every command by its bias (0.3) and, above 12.2, held there: a ceiling."""
    reach = AirspeedReach(10.5, 13.0, response_tau_s=EN_ROUTE_RESPONSE_TAU_S)
    _en_route(reach, -0.3, ceiling=12.3 - 0.3 - 0.1, jitter=0.05, seconds=60.0)  # learns the bias first
    _lagged(reach, [(40.0, 13.0)], ceiling=11.6, floor=10.5, tau=3.0, a0=11.9, t0=60.0, dt=0.2)
    assert reach.hi == pytest.approx(11.6, abs=0.05)
