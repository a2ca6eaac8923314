"""The mock survives garbage and absurd messages on its port and keeps serving (issue 7)."""

from __future__ import annotations

import math
import os
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import MockAutopilot
from sitl_mock.config import VehicleConfig
from sitl_mock.fleet import Codec
from sitl_mock.geo import LocalFrame

from .missions import sync_mission
from .test_interop_pymavlink import mission, upload

FRAME = LocalFrame(34.25, 108.95, 400.0)
HANDLED = [
    mavlink.MAVLink_mission_count_message, mavlink.MAVLink_mission_item_int_message,
    mavlink.MAVLink_mission_item_message, mavlink.MAVLink_mission_request_int_message,
    mavlink.MAVLink_mission_request_message, mavlink.MAVLink_mission_request_list_message,
    mavlink.MAVLink_mission_set_current_message, mavlink.MAVLink_mission_clear_all_message,
    mavlink.MAVLink_mission_ack_message, mavlink.MAVLink_command_long_message,
    mavlink.MAVLink_command_int_message, mavlink.MAVLink_set_mode_message,
    mavlink.MAVLink_param_request_read_message, mavlink.MAVLink_param_set_message,
    mavlink.MAVLink_param_request_list_message, mavlink.MAVLink_heartbeat_message,
]  # fmt: skip
INTS = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
        "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1)}  # fmt: skip
COMMANDS = [400, 176, 300, 178, 224, 511, 510, 512, 520, 410, 20, 22, 16, 183, 0, 65535]


def field_strategy(name: str, ftype: str):
    if name == "target_system":
        return st.sampled_from([1, 0, 2, 255])
    if name == "target_component":
        return st.sampled_from([1, 0, 190])
    if name == "command":
        return st.sampled_from(COMMANDS) | st.integers(0, 65535)
    if name in ("seq", "count", "start_index", "end_index"):
        return st.sampled_from([0, 1, 2, 3, 65535]) | st.integers(0, 65535)
    if ftype == "float":
        return st.floats(width=32) | st.sampled_from(
            [math.nan, math.inf, -math.inf, 3.4e38, -1.0, 0.0]
        )
    if ftype == "char":
        return st.binary(max_size=16) | st.sampled_from(
            [b"AIRSPEED_MIN", b"AIRSPEED_MAX", b"WP_RADIUS"]
        )
    lo, hi = INTS[ftype]
    return st.integers(lo, hi) | st.sampled_from([lo, hi, 0])


@st.composite
def absurd_message(draw):
    cls = draw(st.sampled_from(HANDLED))
    values = [
        draw(field_strategy(n, t)) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
    ]
    return cls(*values)


def random_absurd(rng: random.Random) -> mavlink.MAVLink_message:
    """Like ``absurd_message`` but from a seeded generator, for a fixed storm."""
    cls = rng.choice(HANDLED)
    values = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if name == "target_system":
            values.append(rng.choice([1, 0, 255]))
        elif ftype == "float":
            values.append(rng.choice([math.nan, math.inf, -1e30, 0.0, rng.uniform(-1e6, 1e6)]))
        elif ftype == "char":
            values.append(rng.randbytes(rng.randrange(17)))
        else:
            lo, hi = INTS[ftype]
            values.append(rng.choice([lo, hi, rng.randint(lo, hi)]))
    return cls(*values)


def loaded_autopilot(**kw) -> MockAutopilot:
    from .missions import arm_and_auto, load

    ap = MockAutopilot(VehicleConfig(system_id=1, frame=FRAME, boot_s=0.0, airborne=True, **kw))
    load(
        ap,
        sync_mission(
            FRAME, (500.0, 500.0), [(2000.0, 800.0), (3000.0, 3000.0)], speed=30.0, takeoff=False
        ),
    )
    arm_and_auto(ap)
    return ap


def assert_sane(ap: MockAutopilot) -> None:
    s = ap.state
    assert all(map(math.isfinite, (s.east, s.north, s.alt, s.psi, s.airspeed, s.groundspeed)))
    assert 0.0 <= s.airspeed <= ap.airframe.v_max + 1e-6, (s.airspeed, ap.airframe.v_max)
    assert ap.errors == 0
    enc = mavlink.MAVLink(None, 1, 1)
    for m in ap.telemetry():  # whatever it streams can still be sent
        m.pack(enc)
    frame = ap.message("HEARTBEAT").pack(enc)
    assert [m.get_type() for m in mavlink.MAVLink(None).parse_buffer(frame)] == ["HEARTBEAT"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(absurd_message(), min_size=1, max_size=12), st.sampled_from(["ardupilot", "px4"]))
def test_absurd_well_formed_messages_never_break_the_autopilot(msgs, identity):
    ap = loaded_autopilot(identity=identity)
    codec = Codec(1, 1, None)
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    now = 0.0
    for m in msgs:
        for decoded in codec.decode(m.pack(sender)):  # through the wire format, as on the port
            replies = ap.handle(decoded, now)
            codec.encode(replies)
        for _ in range(20):
            ap.step(0.05)
        codec.encode(ap.drain() + ap.poll(now) + ap.telemetry())
        now += 0.5
    assert_sane(ap)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_decode_to_nothing_harmful(data):
    codec = Codec(1, 1, None)
    msgs = codec.decode(data)
    assert isinstance(msgs, list)
    good = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 255, 190))
    assert [m.get_type() for m in codec.decode(good)] == ["HEARTBEAT"]  # the next datagram is fine


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_truncated_and_corrupted_frames(data):
    msg = data.draw(absurd_message())
    frame = bytearray(msg.pack(mavlink.MAVLink(None, 255, 190)))
    cut = data.draw(st.integers(0, len(frame)))
    flips = data.draw(
        st.lists(st.tuples(st.integers(0, len(frame) - 1), st.integers(1, 255)), max_size=4)
    )
    for i, x in flips:
        frame[i] ^= x
    codec = Codec(1, 1, None)
    ap = loaded_autopilot()
    for d in (bytes(frame[:cut]), bytes(frame), bytes(frame) * 2):
        for m in codec.decode(d):
            ap.handle(m, 0.0)
    for _ in range(40):
        ap.step(0.05)
    assert_sane(ap)


@pytest.mark.slow
def test_fleet_keeps_serving_after_a_storm_of_garbage(make_fleet, make_peer):
    fleet = make_fleet(1, speedup=5)
    peer = make_peer(fleet.port(1))
    peer.hello()
    rng = random.Random(11)
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    storm = [os.urandom(rng.randrange(1, 400)) for _ in range(150)]
    storm += [random_absurd(rng).pack(sender) for _ in range(150)]
    storm += [f[: rng.randrange(1, len(f))] for f in storm[150:200]]
    rng.shuffle(storm)
    for d in storm:
        peer.conn.write(d)
    peer.hello()
    while (
        peer.expect(["MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_COUNT"], timeout=1.5)
        is not None
    ):
        pass  # replies to the storm, and the vehicle's give-up on any upload it started
    wp = mission(fleet, legacy_items=False)
    assert upload(peer, wp) == mavlink.MAV_MISSION_ACCEPTED
    assert len(fleet.vehicle(1).mission) == wp.count()
    assert all(map(math.isfinite, (fleet.vehicle(1).lat, fleet.vehicle(1).lon)))
