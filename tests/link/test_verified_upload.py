"""The verified upload over real sockets against a vehicle with exact faults."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link import Link, LinkError
from gcs_planner.link.transfer import item_from_message
from gcs_planner.upload import MissionInvalidError, verified_upload

from .memory import MemoryVehicle, items
from .udp_vehicle import UdpVehicle

pytestmark = pytest.mark.timeout(30)


def run(vehicle, its, **kw):
    uv = UdpVehicle(vehicle, **kw)
    try:
        with Link(uv.url) as link:
            link.wait_vehicle(5)
            return verified_upload(link, its)
    finally:
        uv.close()


def test_lost_final_ack_is_verified_by_download():
    v = MemoryVehicle(reack=False)
    acks = []

    def drop(m):
        if m.get_type() == "MISSION_ACK" and not acks:
            acks.append(m)
            return True
        return False

    t0 = time.monotonic()
    run(v, items(20), drop_out=drop)
    assert acks  # the ACK really was lost
    assert [item_from_message(m) for m in v.mission] == items(20)
    assert time.monotonic() - t0 < 3.0 + 2.0  # the 3 s final-ACK bound, then a download


def test_a_vehicle_holding_something_else_fails_verification_and_ardupilot_is_told_invalid():
    v = MemoryVehicle()

    def corrupt(m):
        if m.seq == 3:
            m.param2 = m.param2 + 1.0
        return m

    with pytest.raises(MissionInvalidError) as err:
        run(v, items(10), corrupt=corrupt)
    assert err.value.vehicle_id == 1
    assert "verification failed: item 3: param2 6, expected 5" in err.value.reason
    assert "mission is now invalid" in err.value.reason and "it was cleared" in err.value.reason
    assert v.mission == []  # cleared


def test_on_px4_a_failed_verification_is_not_called_invalid():
    v = MemoryVehicle()

    def corrupt(m):
        if m.seq == 2:
            m.x += 10
        return m

    with pytest.raises(LinkError) as err:
        run(v, items(5), corrupt=corrupt, autopilot=mavlink.MAV_AUTOPILOT_PX4)
    assert not isinstance(err.value, MissionInvalidError)
    assert "item 2: position" in err.value.reason and "invalid" not in err.value.reason


def test_rejection_names_the_result():
    v = MemoryVehicle(reject_at=(4, mavlink.MAV_MISSION_INVALID_PARAM2))
    with pytest.raises(MissionInvalidError) as err:
        run(v, items(8))
    assert "MAV_MISSION_INVALID_PARAM2 (param2 has an invalid value)" in err.value.reason
