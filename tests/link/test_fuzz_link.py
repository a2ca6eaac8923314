"""Fuzzing the ground station (issue 7): the transfer state machines in memory (hypothesis,
fast), then one Link over UDP on 127.0.0.1 with a hostile peer next to a good vehicle.

Invariants: nothing raises; every operation ends (bounded) once the input stops; an upload
succeeds only when every item was asked for; a download succeeds only with every item in
order; whatever the ground station sends is addressed to the vehicle; and a "verified"
upload is one whose vehicle really holds the plan.
"""

from __future__ import annotations

import contextlib
import os
import random
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_planner.link import (
    Clear,
    Command,
    Download,
    Link,
    LinkError,
    ParamRead,
    Result,
    SetCurrent,
    Upload,
)
from gcs_planner.link.signing import SigningKey, enable_signing
from gcs_planner.link.transfer import item_from_message
from gcs_planner.upload import verified_upload

from .hostile import HostilePeer, pack, random_datagram, random_message
from .memory import MemoryVehicle, items
from .udp_vehicle import UdpVehicle

VEHICLE = (7, 1)
#: CI runs a bounded fuzz; a longer run: GCS_PLANNER_FUZZ_EXAMPLES=20000 pytest tests/link/test_fuzz_link.py
EXAMPLES = int(os.environ.get("GCS_PLANNER_FUZZ_EXAMPLES", "300"))
_ENC = mavlink.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1])


def _operations(n_items: int) -> list:
    return [
        Upload(items(n_items), *VEHICLE), Download(*VEHICLE), Clear(*VEHICLE), SetCurrent(2, *VEHICLE),
        ParamRead(("AIRSPEED_MIN", "AIRSPEED_MAX"), *VEHICLE),
        Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], *VEHICLE),
    ]


def _wire(msg):
    """As the Link sees it: packed by the vehicle, parsed by pymavlink."""
    dec = mavlink.MAVLink(None)
    return dec.parse_char(pack(msg, *VEHICLE))


def _check_out(op, out) -> None:
    for m in out:
        m.pack(_ENC)  # every answer can be sent
        if hasattr(m, "target_system"):
            assert (m.target_system, m.target_component) == (op.target_system, op.target_component)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rng=st.randoms(use_true_random=True), n_items=st.integers(0, 12), which=st.integers(0, 5),
       steps=st.integers(1, 120))
def test_state_machines_survive_absurd_messages(rng, n_items, which, steps):
    op = _operations(n_items)[which]
    now = 0.0
    _check_out(op, op.start(now))
    for _ in range(steps):
        if rng.random() < 0.8:
            msg = _wire(random_message(rng, target=(255, 190)))
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            _check_out(op, op.receive(msg, now))
        else:
            now += rng.choice((0.01, 0.1, 0.26, 1.6, 3.1))
            _check_out(op, op.poll(now))
    for _ in range(100):  # the input stops: every operation ends within its silence limit
        if op.done:
            break
        now += 0.5
        _check_out(op, op.poll(now))
    assert op.done and op.outcome is not None and op.outcome.message
    if isinstance(op, Upload) and op.outcome.ok:
        assert op.all_sent or not op.items
    if isinstance(op, Download) and op.outcome.ok:
        assert len(op.items) == op.count and [i.seq for i in op.items] == list(range(op.count))


@settings(max_examples=max(1, EXAMPLES * 2 // 5), deadline=None)
@given(rng=st.randoms(use_true_random=True), n=st.integers(1, 10))
def test_an_upload_with_hostile_messages_in_between_still_completes_with_the_real_vehicle(rng, n):
    """Absurd messages from the vehicle's own id mixed into a real exchange: the machine may
    fail (a spoofed refusal), but a success means every item went to the vehicle."""
    vehicle = MemoryVehicle(sysid=VEHICLE[0])
    up = Upload(items(n), *VEHICLE)
    now = 0.0
    to_vehicle = up.start(now)
    for _ in range(400):
        if up.done:
            break
        now += 0.01
        back = [m for msg in to_vehicle for m in vehicle.receive(_wire(msg), now)] + vehicle.poll(now)
        if rng.random() < 0.3:
            back.append(random_message(rng, types=("MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT",
                                                    "MISSION_ITEM_INT", "HEARTBEAT"), target=(255, 190)))
        to_vehicle = [m for msg in back for m in up.receive(_wire(msg), now)] + up.poll(now)
    assert up.done
    if up.outcome.ok and vehicle.incoming is None and vehicle.mission:
        assert [item_from_message(m) for m in vehicle.mission] == items(n)
    assert up.outcome.result in set(Result)


def _drive(op, msgs, until_s: float = 30.0):
    """Feed ``msgs`` at t = 0.1 s, then poll on a fake clock until done (bounded)."""
    op.start(0.0)
    for m in msgs:
        op.receive(_wire(m), 0.1)
    now = 0.1
    while not op.done and now < until_s:
        now += 0.25
        op.poll(now)
    return op.outcome, now


def test_named_absurd_messages():
    m = mavlink
    # a download told the mission holds 65535 items, then silence: a bounded timeout
    out, t = _drive(Download(*VEHICLE), [m.MAVLink_mission_count_message(255, 190, 65535, 0)])
    assert out.result is Result.TIMEOUT and t <= 9.0 + 0.5
    # an unknown MISSION_ACK code: a refusal with a sentence, not a crash or a success
    out, _ = _drive(Upload(items(3), *VEHICLE), [m.MAVLink_mission_ack_message(255, 190, 200, 0)])
    assert out.result is Result.REJECTED and "MAV_MISSION_RESULT 200 (unknown result code)" in out.message
    # requests out of range, and an ACCEPTED before every item was asked for: no success
    up = Upload(items(3), *VEHICLE)
    out, _ = _drive(up, [m.MAVLink_mission_request_int_message(255, 190, 65535, 0),
                         m.MAVLink_mission_request_int_message(255, 190, 3, 0),
                         m.MAVLink_mission_request_int_message(255, 190, 0, 0),
                         m.MAVLink_mission_ack_message(255, 190, 0, 0)])
    assert up.highest_requested == 0 and out.result is Result.TIMEOUT
    # a PARAM_VALUE of NaN for a name we did not ask for, then one we did
    pr = ParamRead(("AIRSPEED_MAX",), *VEHICLE)
    out, _ = _drive(pr, [m.MAVLink_param_value_message(b"SOMETHING_ELSE", float("nan"), 9, 65535, 65535),
                         m.MAVLink_param_value_message(b"AIRSPEED_MAX", 45.0, 9, 1, 0)])
    assert out.ok and pr.values == {"AIRSPEED_MAX": 45.0}
    # a COMMAND_ACK for another command, then an unknown result code for ours
    cmd = Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], *VEHICLE)
    out, _ = _drive(cmd, [m.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 0, 0),
                          m.MAVLink_command_ack_message(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 250, 0, 0, 0, 0)])
    assert out.result is Result.REJECTED and "MAV_RESULT 250" in out.message


def test_a_legacy_mission_item_with_nan_coordinates_is_not_taken():
    """MISSION_ITEM (float degrees) with x = NaN: dropped and re-requested, not a crash."""
    down = Download(*VEHICLE)
    down.start(0.0)
    down.receive(_wire(mavlink.MAVLink_mission_count_message(255, 190, 1, 0)), 0.0)
    bad = mavlink.MAVLink_mission_item_message(255, 190, 0, 3, 16, 0, 1, 0, 0, 0, 0,
                                               float("nan"), float("inf"), 100.0, 0)
    assert down.receive(_wire(bad), 0.1) == []
    assert not down.done
    good = mavlink.MAVLink_mission_item_message(255, 190, 0, 3, 16, 0, 1, 0, 0, 0, 0, 47.0, 8.0, 100.0, 0)
    down.receive(_wire(good), 0.2)
    assert down.outcome is not None and down.outcome.ok and down.items[0].x == 470000000


# ------------------------------------------------------------------ over UDP


def _link_addr(link: Link) -> tuple[str, int]:
    host, port = link._conn.port.getsockname()  # the link's own UDP socket
    return "127.0.0.1", port


def _uploads_during(peer: HostilePeer, link: Link, vehicle: UdpVehicle, limit_s: float = 20.0) -> list[str]:
    """Upload again and again until the hostile peer has sent everything (bounded): each
    one either verifies, with the vehicle holding exactly the plan, or fails as a LinkError."""
    outcomes: list[str] = []
    deadline = time.monotonic() + limit_s
    n = 5
    while (peer.thread.is_alive() or not outcomes) and time.monotonic() < deadline:
        plan = items(n)
        n = n % 25 + 5
        try:
            verified_upload(link, plan)
        except LinkError as err:
            assert err.vehicle_id == link.vehicle_id and err.reason
            outcomes.append("failed")
        else:
            assert [item_from_message(m) for m in vehicle.vehicle.mission] == plan
            outcomes.append("verified")
        assert not link.closed and link.error is None
    assert peer.wait(5) and peer.sent == peer.count
    return outcomes


@pytest.mark.timeout(40)
def test_link_survives_a_hostile_peer_and_still_verifies_uploads():
    """Garbage and absurd messages from other system ids (and broken frames claiming the
    vehicle's id) while uploading to a good vehicle: every upload verifies, the reader lives."""
    vehicle = UdpVehicle(MemoryVehicle(sysid=7))
    try:
        with Link(vehicle.url) as link:
            link.wait_vehicle(5)
            with HostilePeer(_link_addr(link), seed=1, count=3000, sysids=(3, 250, 255, 1), rate_hz=1000) as peer:
                outcomes = _uploads_during(peer, link, vehicle)
            assert outcomes and set(outcomes) == {"verified"}
            assert link.identity.system_id == 7
            verified_upload(link, items(12))  # and after the storm
            assert [item_from_message(m) for m in vehicle.vehicle.mission] == items(12)
    finally:
        vehicle.close()


@pytest.mark.timeout(60)
def test_a_peer_spoofing_the_vehicle_id_never_yields_a_false_verified():
    """Well-formed absurd messages *from the vehicle's id* (unsigned: they cannot be told
    apart): each upload either verifies (and the vehicle holds the plan) or fails with a
    LinkError naming the vehicle; never another exception, and the reader thread lives on."""
    vehicle = UdpVehicle(MemoryVehicle(sysid=7))
    try:
        with Link(vehicle.url) as link:
            link.wait_vehicle(5)
            with HostilePeer(_link_addr(link), seed=3, count=2000, sysids=(7,), rate_hz=400) as peer:
                outcomes = _uploads_during(peer, link, vehicle, limit_s=40)
    finally:
        vehicle.close()
    assert len(outcomes) >= 3
    print("spoofed uploads:", {o: outcomes.count(o) for o in set(outcomes)})


@pytest.mark.timeout(40)
def test_with_signing_a_spoofing_peer_cannot_disturb_the_upload():
    key = SigningKey(bytes(range(32)))
    vehicle = UdpVehicle(MemoryVehicle(sysid=7))
    enable_signing(vehicle.mav, key, link_id=0)
    enable_signing(vehicle.parser, key)
    try:
        with Link(vehicle.url, signing_key=key) as link:
            link.wait_vehicle(5)
            with HostilePeer(_link_addr(link), seed=5, count=1500, sysids=(7,), rate_hz=500) as peer:
                outcomes = _uploads_during(peer, link, vehicle)
            assert outcomes and set(outcomes) == {"verified"}
            assert link.signing.good > 0 and link.signing.unsigned_refused > 200
    finally:
        vehicle.close()


def test_random_datagrams_never_raise_out_of_the_parser_as_the_link_drives_it():
    """The Link's parse path (robust pymavlink parsing) over 5000 hostile datagrams."""
    rng = random.Random(11)
    dec = mavlink.MAVLink(None)
    dec.robust_parsing = True
    parsed = 0
    for _ in range(5000):
        with contextlib.suppress(mavlink.MAVError):  # the Link counts these as dropped frames
            parsed += len(dec.parse_buffer(random_datagram(rng, (1, 7, 255))) or [])
    assert parsed > 1000
