"""MAVLink 2 signing on a keyed mock (issue 7, the mock's side)."""

from __future__ import annotations

import os

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .test_cli import sitl_mock

KEY = bytes(range(32))


def signed(peer, key: bytes = KEY):
    peer.conn.setup_signing(key, sign_outgoing=True)
    return peer


def test_signed_peer_is_served_unsigned_and_wrong_key_are_ignored(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=5, signing_key=KEY)
    good = signed(make_peer(fleet.port(1)))
    hb = good.hello()  # our decoder has the key: this heartbeat carried a valid signature
    assert good.conn.mav.signing.goodsig_count > 0 and hb is not None
    ack = good.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED and fleet.vehicle(1).armed
    good.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    plain = make_peer(fleet.port(1))
    plain.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)  # unsigned heartbeat: allowed
    assert plain.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None
    plain.conn.waypoint_count_send(3)
    assert plain.expect(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=0.5) is None
    text = good.expect("STATUSTEXT", where=lambda m: m.text.startswith("Rejected unsigned"))
    assert text is not None

    wrong = signed(make_peer(fleet.port(1)), key=os.urandom(32))
    wrong.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)
    wrong.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert good.expect("COMMAND_ACK", timeout=1.0) is None
    assert not fleet.vehicle(1).armed
    assert fleet.autopilots[1].signing_rejections >= 3


def test_replayed_signed_command_is_rejected(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=5, signing_key=KEY)
    good = signed(make_peer(fleet.port(1)))
    good.hello()
    frames = []
    good.conn.mav.set_send_callback(lambda m, *a: frames.append(m.get_msgbuf()))
    ack = good.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 33.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    good.conn.mav.set_send_callback(None)
    good.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 40.0)
    before = fleet.autopilots[1].signing_rejections
    good.conn.write(bytes(frames[0]))  # the same signed frame again: an old timestamp
    assert good.expect("COMMAND_ACK", timeout=1.0) is None
    assert fleet.vehicle(1).airspeed_target == 40.0
    assert fleet.autopilots[1].signing_rejections == before + 1


def test_cli_never_prints_the_key():
    r = sitl_mock("--signing-key", KEY.hex()[:-2], "--vehicles", "1")
    assert r.returncode == 2 and KEY.hex()[:-2] not in r.stderr
