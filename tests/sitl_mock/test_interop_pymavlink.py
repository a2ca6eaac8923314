"""Interop over UDP 127.0.0.1 with pymavlink's own helpers (mavutil + mavwp)."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.link import FaultModel
from sitl_mock.modes import Mode

pytestmark = pytest.mark.interop

REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT


def mission(fleet, legacy_items: bool) -> mavwp.MAVWPLoader:
    """home, takeoff, two waypoints, loiter: built with pymavlink's waypoint loader."""
    s = fleet.vehicle(1)
    wp = mavwp.MAVWPLoader(target_system=1, target_component=1)
    rows = [(16, s.lat, s.lon, 0.0), (22, 0.0, 0.0, 60.0), (16, s.lat + 0.01, s.lon, 100.0),
            (16, s.lat + 0.01, s.lon + 0.01, 110.0), (17, s.lat, s.lon + 0.01, 120.0)]  # fmt: skip
    for seq, (cmd, lat, lon, alt) in enumerate(rows):
        if legacy_items:
            wp.add(
                mavlink.MAVLink_mission_item_message(
                    1, 1, seq, REL, cmd, 0, 1, 0, 0, 0, 0, lat, lon, alt
                )
            )
        else:
            wp.add(mavlink.MAVLink_mission_item_int_message(
                1, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 0, 0, 0,
                round(lat * 1e7), round(lon * 1e7), alt))  # fmt: skip
    return wp


def upload(peer, wp: mavwp.MAVWPLoader, timeout: float = 15.0, quiet_s: float = 3.0) -> int:
    """Answer the vehicle's item requests until its final MISSION_ACK; re-send the count if it
    goes quiet for ``quiet_s`` (its final ACK lost, say), or if, the last item sent, the ACK
    that comes is ArduPilot's MAV_MISSION_ERROR for an item that arrived after the upload
    ended (a duplicated one: the upload's own ACK was lost, and whether it was accepted is
    unknown)."""
    peer.conn.waypoint_count_send(wp.count())
    deadline = time.monotonic() + timeout
    last = time.monotonic()
    sent_last = False
    while time.monotonic() < deadline:
        m = peer.expect(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], timeout=0.5)
        if m is None:
            if time.monotonic() - last > quiet_s:
                peer.conn.waypoint_count_send(wp.count())
                last, sent_last = time.monotonic(), False
            continue
        last = time.monotonic()
        if m.get_type() == "MISSION_ACK":
            if m.type == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                continue  # ArduPilot's NACK of a duplicated item: the upload goes on
            if m.type == mavlink.MAV_MISSION_ERROR and sent_last:
                peer.conn.waypoint_count_send(wp.count())  # start again: the outcome is unknown
                sent_last = False
                continue
            return m.type
        peer.mav.send(wp.wp(m.seq))
        sent_last = m.seq == wp.count() - 1
    raise AssertionError("upload did not finish")


def download(peer, timeout: float = 10.0) -> list:
    """pymavlink's legacy download: MISSION_REQUEST_LIST, then MISSION_REQUEST per item."""
    peer.conn.waypoint_request_list_send()
    count = peer.expect("MISSION_COUNT", timeout)
    assert count is not None
    items = []
    for seq in range(count.count):
        got = None
        for _ in range(5):
            peer.conn.waypoint_request_send(seq)
            got = peer.expect(
                ["MISSION_ITEM", "MISSION_ITEM_INT"], 1.0, where=lambda m, s=seq: m.seq == s
            )
            if got is not None:
                break
        assert got is not None, f"item {seq} never came"
        items.append(got)
    peer.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, 0)
    return items


@pytest.mark.parametrize("legacy", [False, True], ids=["int-items", "legacy-requests-and-items"])
def test_pymavlink_uploads_downloads_arms_starts_and_sees_it_move(make_fleet, make_peer, legacy):
    fleet = make_fleet(1, speedup=20, legacy_requests=legacy)
    peer = make_peer(fleet.port(1))
    hb = peer.hello()
    assert (hb.type, hb.autopilot) == (
        mavlink.MAV_TYPE_FIXED_WING,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    )
    assert (
        hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == Mode.MANUAL
    )
    wp = mission(fleet, legacy_items=legacy)
    if legacy:
        req = None
        peer.conn.waypoint_count_send(wp.count())
        req = peer.expect(["MISSION_REQUEST", "MISSION_REQUEST_INT"])
        assert req.get_type() == "MISSION_REQUEST"  # as ArduPlane 4.x asks
    assert upload(peer, wp) == mavlink.MAV_MISSION_ACCEPTED
    got = download(peer)
    assert len(got) == wp.count()
    for mine, theirs in zip([wp.wp(i) for i in range(1, wp.count())], got[1:], strict=True):
        # as ArduPlane stores it: an integer frame comes back as its float twin
        assert (theirs.command, theirs.frame) == (mine.command, {5: 0, 6: 3}.get(mine.frame, mine.frame))
        lat_theirs = theirs.x if theirs.get_type() == "MISSION_ITEM" else theirs.x / 1e7
        lat_mine = mine.x if mine.get_type() == "MISSION_ITEM" else mine.x / 1e7
        assert lat_theirs == pytest.approx(lat_mine, abs=4e-6)  # float32 in legacy MISSION_ITEM
        assert theirs.z == pytest.approx(mine.z)
    assert got[0].frame == mavlink.MAV_FRAME_GLOBAL and got[0].z == pytest.approx(584.0)  # home
    ack = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    peer.conn.set_mode("AUTO")
    ack = peer.expect("COMMAND_ACK", where=lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    first = peer.expect("GLOBAL_POSITION_INT")
    hb = peer.expect("HEARTBEAT", where=lambda m: m.custom_mode == Mode.AUTO)
    assert hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    reached = peer.expect("MISSION_ITEM_REACHED", timeout=10.0, where=lambda m: m.seq == 2)
    assert reached is not None
    later = peer.expect("GLOBAL_POSITION_INT")
    assert later.lat - first.lat > 0.009 * 1e7  # flew about a kilometre north
    assert later.relative_alt > 50_000
    cur = peer.expect("MISSION_CURRENT", where=lambda m: m.seq == 3)
    assert cur is not None


def test_telemetry_is_stamped_with_simulated_time(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=10)
    peer = make_peer(fleet.port(1))
    peer.hello()
    a = peer.expect("GLOBAL_POSITION_INT")
    b = peer.expect(
        "GLOBAL_POSITION_INT", timeout=3.0, where=lambda m: m.time_boot_ms > a.time_boot_ms + 5000
    )
    assert b is not None  # 5 simulated seconds within 3 wall seconds at speedup 10 (bounded wait)
    # the stamp is the fleet's simulated clock (not the wall clock): it is at most the fleet's
    # time now, and recent (how fast it runs is bench/mock.py's figure, not an assertion)
    sim_now = fleet.stats().sim_time_s
    assert sim_now - 2.0 <= b.time_boot_ms / 1000.0 <= sim_now + 1e-6
    n = 0
    start = b.time_boot_ms
    while True:
        m = peer.expect("GLOBAL_POSITION_INT", timeout=2.0)
        n += 1
        if m.time_boot_ms >= start + 10_000:
            break
    assert 38 <= n <= 42  # 4 Hz of simulated time over 10 simulated seconds


def test_stop_answering_and_resume(make_fleet, make_peer):
    fleet = make_fleet(2, speedup=5)
    peer = make_peer(fleet.port(2), target=2)
    peer.hello()
    fleet.silence(2)
    peer.expect("HEARTBEAT", timeout=0.3)  # let anything in flight arrive
    while peer.conn.recv_match(blocking=False) is not None:
        pass
    assert peer.expect("HEARTBEAT", timeout=1.0) is None
    fleet.resume(2)
    assert peer.expect("HEARTBEAT", timeout=2.0) is not None
    assert fleet.vehicle(2).time_s > 0


def test_upload_over_a_lossy_link_completes_with_rerequests(make_fleet, make_peer):
    fleet = make_fleet(
        1, speedup=5, faults=FaultModel(loss=0.15, duplicate=0.1, reorder=0.1, seed=3)
    )
    peer = make_peer(fleet.port(1))
    peer.hello(timeout=10)
    wp = mission(fleet, legacy_items=False)
    # at speedup 5 the mock re-requests a lost item within 0.2 s: a second of quiet means the
    # final ACK (or the count) was lost. Seeded loss, but which messages it hits depends on
    # timing: the test took 6-25 s with 3 s of quiet and a 25 s bound (once past it in CI),
    # 2-10 s over 12 runs with 1 s
    assert upload(peer, wp, timeout=60.0, quiet_s=1.0) == mavlink.MAV_MISSION_ACCEPTED
    assert len(fleet.vehicle(1).mission) == wp.count()
    assert fleet.vehicle(1).mission[3].x == wp.wp(3).x


def test_boot_phase_over_udp(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=1, boot_s=30.0)
    peer = make_peer(fleet.port(1))
    hb = peer.hello()
    assert hb.custom_mode == Mode.INITIALISING
    peer.conn.waypoint_count_send(3)
    ack = peer.expect("MISSION_ACK")
    assert ack is not None and ack.type == mavlink.MAV_MISSION_NO_SPACE
    ack = peer.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    text = peer.expect("STATUSTEXT", where=lambda m: m.text.startswith("PreArm:"))
    assert text is not None


@pytest.mark.parametrize("mode", ["atomic", "in-place"])
def test_abandoned_upload_over_udp_keeps_or_truncates(make_fleet, make_peer, mode):
    fleet = make_fleet(1, speedup=5, upload=mode, legacy_requests=False)  # asks with _INT
    peer = make_peer(fleet.port(1))
    peer.hello()
    wp = mission(fleet, legacy_items=False)
    assert upload(peer, wp) == mavlink.MAV_MISSION_ACCEPTED
    old = fleet.vehicle(1).mission
    peer.conn.waypoint_count_send(3)
    req = peer.expect("MISSION_REQUEST_INT", where=lambda m: m.seq == 0)
    new0 = wp.wp(2)
    new0.seq = 0
    peer.mav.send(new0)
    assert peer.expect("MISSION_REQUEST_INT", where=lambda m: m.seq == 1) is not None
    assert req is not None
    peer.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)  # walk away
    assert fleet.wait_for(lambda f: not f.autopilots[1].server.uploading, 2.0)
    now = fleet.vehicle(1).mission
    if mode == "atomic":
        assert now == old
    else:
        assert len(now) == 3 and now[0].x == new0.x and now[1:] == old[1:3]


def test_latency_delays_every_answer(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=1, faults=FaultModel(latency_s=0.15))
    peer = make_peer(fleet.port(1))
    peer.hello()
    t0 = time.monotonic()
    ack = peer.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 33.0)
    rtt = time.monotonic() - t0
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert 0.3 <= rtt < 1.5
