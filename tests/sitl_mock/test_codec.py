"""The fleet's codec frames messages itself for speed: the bytes must be pymavlink's."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import telemetry
from sitl_mock.fleet import Codec, Fleet


def test_the_codec_frames_every_message_as_pymavlink_packs_it() -> None:
    fleet = Fleet(vehicles=1, realtime=False, boot_s=0.0, airborne=True, step_s=0.2)
    ap = fleet.autopilots[1]
    msgs = []
    for _ in range(50):  # the streams over a stretch of flight: changing fields, trailing zeros
        ap.step(0.2)
        msgs += [build(ap.telemetry_snapshot()) for build in telemetry.MESSAGES.values()]
    msgs += [
        mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
        mavlink.MAVLink_statustext_message(6, b"Arm: GPS 1: Bad fix", 0, 0),  # a char array
        mavlink.MAVLink_param_value_message(b"WP_RADIUS", 90.0, 9, 300, 12),
        mavlink.MAVLink_mission_item_int_message(255, 190, 3, 0, 16, 0, 1, 0, 0, 0, 0, -353632620,
                                                 1491652370, 100.0, 0),
        mavlink.MAVLink_mission_count_message(255, 190, 0, 0),  # an all-zero payload
    ]
    msgs *= 3  # past 255 frames: the sequence number wraps
    ours = Codec(1, 1, None)
    sent: list[bytes] = []
    theirs = mavlink.MAVLink(Capture(sent), srcSystem=1, srcComponent=1)
    for m in msgs:
        theirs.send(m)
    frames = ours.encode(msgs)
    assert len(frames) > 256 and frames == sent  # byte for byte, sequence numbers included
    decoded = [theirs.decode(bytearray(f)) for f in frames]
    assert [m.get_type() for m in decoded] == [m.get_type() for m in msgs]
    assert [m.get_seq() for m in decoded] == [k % 256 for k in range(len(msgs))]


class Capture:
    """Where pymavlink's ``MAVLink.send`` writes its frames."""

    def __init__(self, into: list[bytes]) -> None:
        self.into = into

    def write(self, buf: bytes) -> None:
        self.into.append(bytes(buf))


def test_a_message_with_a_bad_field_is_dropped_not_raised() -> None:
    bad = mavlink.MAVLink_mission_current_message(2**20, 3, 0, 0)  # seq is a uint16
    good = mavlink.MAVLink_mission_current_message(2, 3, 0, 0)
    assert len(Codec(1, 1, None).encode([bad, good])) == 1
