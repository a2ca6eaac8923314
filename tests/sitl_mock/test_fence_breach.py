"""The mock acts on a fence breach as ArduPlane does (ArduPlane/fence.cpp), in memory."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import MockAutopilot
from sitl_mock.config import VehicleConfig
from sitl_mock.geo import LocalFrame
from sitl_mock.modes import Mode, VehicleIdentity
from sitl_mock.vehicle import Airframe

from .missions import ack_of, command, from_gcs, run_until

FRAME = LocalFrame(34.25, 108.95, 400.0)
FENCE, RALLY = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
DISC = (2000.0, 0.0, 300.0)  # an exclusion circle straight ahead of the vehicle
AREA = [(-3000.0, -3000.0), (6000.0, -3000.0), (6000.0, 3000.0), (-3000.0, 3000.0)]
RALLY_POINTS = [(-1000.0, 500.0), (4000.0, 0.0)]  # the second is nearer to the disc


def fence_item(seq, command_id, east, north, p1, mission_type=FENCE, z=0.0,
               frame=mavlink.MAV_FRAME_GLOBAL_INT):
    lat, lon = FRAME.to_global(east, north)
    return from_gcs(mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, command_id, 0, 1, p1, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), z, mission_type))


def send(ap, items, mission_type):
    out = ap.handle(from_gcs(mavlink.MAVLink_mission_count_message(1, 1, len(items), mission_type)), 0.0)
    for it in items:
        assert out[-1].seq == it.seq
        out = ap.handle(it, 0.0)
    assert out[-1].type == mavlink.MAV_MISSION_ACCEPTED


def fenced(action: float, ret_rally: float = 0.0, enable: float = 1.0) -> MockAutopilot:
    """Airborne, flying east at 100 m toward DISC, with a fence and rally points uploaded."""
    ap = MockAutopilot(VehicleConfig(system_id=1, frame=FRAME, boot_s=0.0, airborne=True, heading_deg=90.0,
                                 airframe=Airframe(v_min=20, v_max=50, max_turn_rate_deg_s=12)))
    send(ap, [fence_item(i, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, e, n, 4.0)
              for i, (e, n) in enumerate(AREA)]
         + [fence_item(4, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, DISC[0], DISC[1], DISC[2])], FENCE)
    send(ap, [fence_item(i, mavlink.MAV_CMD_NAV_RALLY_POINT, e, n, 0.0, RALLY, 100.0,
                         mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) for i, (e, n) in enumerate(RALLY_POINTS)], RALLY)
    for name, value in (("FENCE_ACTION", action), ("FENCE_RET_RALLY", ret_rally), ("FENCE_ENABLE", enable)):
        out = ap.handle(from_gcs(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value,
                                                                   mavlink.MAV_PARAM_TYPE_INT8)), 0.0)
        assert out[0].param_value == value  # checked back, as the ground station does
    return ap


def texts(msgs):
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def in_disc(ap):
    return math.dist((ap.state.east, ap.state.north), DISC[:2]) < DISC[2]


def test_breach_of_an_exclusion_circle_is_reported_and_rtl_flies_to_the_nearest_rally_point():
    ap = fenced(action=1)
    said = run_until(ap, lambda a: a.fence_breached, 200.0)
    assert "Polygon fence breached" in texts(said)
    assert in_disc(ap) and ap.mode is Mode.RTL
    assert ap.nav.point == pytest.approx(RALLY_POINTS[1], abs=1.0)  # nearer than home and rally 0
    # ArduPlane's FENCE_OPTIONS default: no mode change while the breach lasts
    assert ack_of(command(ap, mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.CRUISE)) == mavlink.MAV_RESULT_FAILED
    assert any("denied, in fence recovery" in t for t in texts(ap.drain()))
    said = run_until(ap, lambda a: not a.fence_breached, 200.0)
    assert "Fence breach cleared" in texts(said) and not in_disc(ap)
    assert ack_of(command(ap, mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.CRUISE)) == mavlink.MAV_RESULT_ACCEPTED


def test_guided_action_loiters_at_the_nearest_rally_point_with_fence_ret_rally():
    ap = fenced(action=6, ret_rally=1)
    run_until(ap, lambda a: a.fence_breached, 200.0)
    assert ap.mode is Mode.GUIDED and ap.nav.kind == "loiter"
    assert ap.nav.point == pytest.approx(RALLY_POINTS[1], abs=1.0)


def test_guided_action_without_rally_goes_to_the_inclusion_polygons_centroid():
    ap = fenced(action=6, ret_rally=0)
    run_until(ap, lambda a: a.fence_breached, 200.0)
    assert ap.nav.point == pytest.approx((1500.0, 0.0), abs=1.0)


def test_report_only_says_so_and_keeps_flying():
    ap = fenced(action=0)
    said = run_until(ap, lambda a: a.fence_breached, 200.0)
    assert "Polygon fence breached" in texts(said) and ap.mode is Mode.CRUISE


def test_a_disabled_fence_is_not_acted_on():
    ap = fenced(action=1, enable=0)
    run_until(ap, in_disc, 200.0)
    ap.step(0.05)
    assert not ap.fence_breached and ap.mode is Mode.CRUISE


def test_arming_inside_an_exclusion_circle_is_refused():
    ap = MockAutopilot(VehicleConfig(system_id=1, frame=FRAME, boot_s=0.0, start=DISC[:2]))
    send(ap, [fence_item(0, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, *DISC)], FENCE)
    ap.params["FENCE_ENABLE"] = (1.0, mavlink.MAV_PARAM_TYPE_INT8)
    assert ack_of(command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == mavlink.MAV_RESULT_FAILED
    assert "PreArm: Vehicle breaching Polygon fence" in texts(ap.drain())


def test_px4_identity_has_no_arduplane_fence_parameters():
    ap = MockAutopilot(VehicleConfig(system_id=1, frame=FRAME, boot_s=0.0, identity=VehicleIdentity.PX4))
    assert "FENCE_ENABLE" not in ap.params and "GF_ACTION" in ap.params


def test_a_guided_destination_inside_an_exclusion_circle_is_denied_as_arduplane_does():
    ap = fenced(action=1)
    lat, lon = FRAME.to_global(*DISC[:2])
    assert ack_of(command(ap, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, lat, lon, 100.0)) == mavlink.MAV_RESULT_DENIED
    lat, lon = FRAME.to_global(DISC[0] + 1000.0, 0.0)
    assert ack_of(command(ap, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, lat, lon, 100.0)) == mavlink.MAV_RESULT_ACCEPTED
