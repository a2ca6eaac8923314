"""The flight's airspeed commands: re-sent until acknowledged, a newer one replacing an older.

A lost DO_CHANGE_SPEED left the vehicle flying its old airspeed while the flight took the new
one as commanded, and ``coordination.AirspeedReach`` learnt from that gap a floor (or ceiling)
the vehicle does not have: the coalition's arrival then moved off its TOT (6 of 20 loss
seeds of the paper flight in tests/test_flight_sim.py, 5-24 s early).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_planner.flight import AIRSPEED_TIMING, _AirspeedCommand
from gcs_planner.link.connection import Identity
from gcs_planner.mission import Autopilot

IDENT = Identity(7, 1, Autopilot.ARDUPILOT, mavlink.MAV_TYPE_FIXED_WING)


def ack(result: int = mavlink.MAV_RESULT_ACCEPTED) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_CHANGE_SPEED, result, 0, 0, 255, 190)


def airspeeds(out) -> list[float]:
    assert all(vid == 7 and m.get_type() == "COMMAND_LONG" for vid, m in out)
    assert all(m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and m.target_system == 7 for _, m in out)
    return [m.param2 for _, m in out]


def test_an_unanswered_airspeed_command_is_sent_again_until_acknowledged() -> None:
    cmd = _AirspeedCommand(7, IDENT)
    assert airspeeds(cmd.send(41.5, 100.0)) == [41.5]
    assert cmd.poll(100.0 + 0.5 * AIRSPEED_TIMING.answer_timeout_s) == []  # not yet due
    again = cmd.poll(100.0 + AIRSPEED_TIMING.answer_timeout_s)
    assert airspeeds(again) == [41.5] and again[0][1].confirmation == 1
    assert cmd.on_message(ack(), 101.0) == []
    assert cmd.poll(110.0) == []  # acknowledged: never again


def test_a_newer_airspeed_replaces_one_still_unanswered_and_cancel_stops_it() -> None:
    cmd = _AirspeedCommand(7, IDENT)
    cmd.send(35.0, 0.0)
    assert airspeeds(cmd.send(38.0, 0.25)) == [38.0]
    assert airspeeds(cmd.poll(0.25 + AIRSPEED_TIMING.answer_timeout_s)) == [38.0]  # the newer one only
    cmd.cancel()  # the push: the mission's own airspeed item takes over
    assert cmd.poll(5.0) == []


def test_an_autopilot_that_never_answers_costs_a_bounded_number_of_resends() -> None:
    cmd = _AirspeedCommand(7, IDENT)
    cmd.send(40.0, 0.0)
    sent = sum(len(cmd.poll(0.05 * k)) for k in range(1, 400))  # 20 s of polls
    assert sent == AIRSPEED_TIMING.retries
