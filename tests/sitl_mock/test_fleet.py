"""Whole fleets: a synchronised 20 km mission over UDP at speedup, and deterministic stepping."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.fleet import Fleet
from sitl_mock.geo import LocalFrame
from sitl_mock.modes import Mode
from sitl_mock.scenario import load_starts

from .missions import arm_and_auto, command, load, sync_mission
from .test_interop_pymavlink import upload

SCENARIO = load_starts("missions/paper-4v2t.json")
TOT_S = 500.0  # the time the speeds are planned for: length / speed


def path_for(x: float, y: float, heading_deg: float, length: float) -> list[tuple[float, float]]:
    """A gently curving path of about ``length`` metres from (x, y) along the heading, every 50 m."""
    c = math.radians(90.0 - heading_deg)
    s = np.arange(50.0, length + 1.0, 50.0)
    lateral = 400.0 * np.sin(s / 2500.0)
    e = x + s * math.cos(c) - lateral * math.sin(c)
    n = y + s * math.sin(c) + lateral * math.cos(c)
    return [(float(a), float(b)) for a, b in zip(e, n, strict=True)]


def polyline_length(points) -> float:
    p = np.asarray(points)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


@pytest.mark.slow
def test_four_vehicles_fly_a_synchronised_20_km_mission_in_seconds(make_fleet, make_peer):
    fleet = make_fleet(scenario=SCENARIO, airborne=True, speedup=100)
    frame = LocalFrame(SCENARIO.origin.lat, SCENARIO.origin.lon, SCENARIO.origin.alt_m)
    planned: dict[int, float] = {}
    path_len: dict[int, float] = {}
    speeds: dict[int, float] = {}
    peers = {}
    hold, speed_item = 2, 3  # home, start, hold, speed, path...
    for k, v in enumerate(SCENARIO.vehicles):
        path = path_for(v.x, v.y, v.heading_deg, 19000.0 + 500.0 * k)
        planned[v.id] = polyline_length([(v.x, v.y), *path])
        path_len[v.id] = polyline_length(path[39:])
        speeds[v.id] = planned[v.id] / TOT_S
        assert v.v_min <= speeds[v.id] <= v.v_max
        items = sync_mission(frame, (v.x, v.y), path, speed=speeds[v.id], alt=SCENARIO.altitude_m,
                             takeoff=False, target=v.id)  # fmt: skip
        peer = make_peer(fleet.port(v.id), target=v.id)
        peer.hello()
        wp = _Loader(items)
        assert upload(peer, wp) == mavlink.MAV_MISSION_ACCEPTED
        ack = peer.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        peers[v.id] = peer
    ids = [v.id for v in SCENARIO.vehicles]
    assert fleet.wait_for(lambda f: all(f.vehicle(k).current_seq == hold for k in ids), 15.0)
    t_start_wall = time.monotonic()
    for k in ids:  # the synchronised start: every vehicle jumps to its speed command
        peers[k].mav.mission_set_current_send(k, 1, speed_item)
    assert fleet.wait_for(lambda f: all(f.vehicle(k).current_seq > speed_item for k in ids), 5.0)
    t_start_sim = {k: fleet.vehicle(k).reached_at[speed_item] for k in ids}
    last = {k: len(fleet.vehicle(k).mission) - 1 for k in ids}
    gs_err = {k: [] for k in ids}

    def sample(f: Fleet) -> bool:
        for k in ids:
            s = f.vehicle(k)
            if s.time_s - t_start_sim[k] > 60 and s.current_seq < last[k]:
                gs_err[k].append(abs(s.groundspeed - speeds[k]) / speeds[k])
        return all(f.vehicle(k).current_seq == last[k] for k in ids)

    assert fleet.wait_for(sample, 25.0, interval=0.02), "the fleet did not finish its mission"
    wall = time.monotonic() - t_start_wall
    # measure from 2 km into the path: before that, the turn out of the hold circle (radius
    # set by the turn rate) adds whatever the geometry of the circle asks
    first = speed_item + 40
    snaps = fleet.snapshots()
    legs = {k: snaps[k].reached_at[last[k] - 1] - snaps[k].reached_at[first] for k in ids}
    flown = {
        k: snaps[k].reached_odometer[last[k] - 1] - snaps[k].reached_odometer[first] for k in ids
    }
    # how fast is a figure (bench/mock.py), not a test: printed, bounded only by the waits above
    print(f"\nwall {wall:.1f} s for {max(legs.values()):.0f} simulated s of path flying")
    print("flown vs planned m:", {k: f"{flown[k]:.0f}/{path_len[k]:.0f}" for k in ids})
    assert min(planned.values()) >= 19000.0
    for k in ids:
        assert max(gs_err[k]) < 0.02, f"vehicle {k}: groundspeed off by {max(gs_err[k]):.1%}"
        assert flown[k] == pytest.approx(path_len[k], rel=0.005)
        assert legs[k] == pytest.approx(path_len[k] / speeds[k], rel=0.01)


class _Loader:
    """The minimal part of pymavlink's MAVWPLoader that ``upload`` uses."""

    def __init__(self, items) -> None:
        self.items = items

    def count(self) -> int:
        return len(self.items)

    def wp(self, seq: int):
        return self.items[seq]


def test_manual_clock_steps_deterministically_with_wind():
    def fly() -> tuple[float, float, float, float]:
        fleet = Fleet(vehicles=2, base_port=0, realtime=False, boot_s=0.0, wind=(6.0, 0.0))
        ap = fleet.autopilots[2]
        frame = ap.frame
        load(ap, sync_mission(frame, (0.0, 0.0), [(0.0, 20000.0)], speed=40.0))
        arm_and_auto(ap)
        fleet.advance(120.0)
        assert ap.current_seq == 3  # holding
        command(ap, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 4)
        fleet.advance(120.0)
        s = fleet.vehicle(2)
        assert (
            fleet.vehicle(1).mode is Mode.MANUAL and fleet.vehicle(1).east == 0.0
        )  # on the ground
        return s.east, s.north, s.groundspeed, s.time_s

    a, b = fly(), fly()
    assert a == b  # same inputs, same flight
    # northbound with a 6 m/s wind from the west: crab into it, ground speed sqrt(40^2 - 6^2)
    assert a[2] == pytest.approx(math.sqrt(40.0**2 - 36.0), rel=0.005)
    assert a[3] == pytest.approx(240.0)


def test_port_in_use_is_reported_and_nothing_is_left_bound(make_fleet):
    fleet = make_fleet(2)
    other = Fleet(vehicles=3, base_port=fleet.base_port)
    with pytest.raises(OSError, match="already in use"):
        other.start()
    assert other._endpoints == {}
