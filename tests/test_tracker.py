"""The tracker's fix conversion, written out in scalars for speed, against pymap3d."""

from __future__ import annotations

import numpy as np
import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link.connection import Identity
from gcs_planner.mission import Autopilot, vehicle_mission
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.tracker import VehicleTracker

PLAN = plan_mission(load_scenario("sitl-4v2t"), solver="exact")
TRACKER = VehicleTracker(PLAN, vehicle_mission(PLAN, 1), Identity(1, 1, Autopilot.ARDUPILOT, mavlink.MAV_TYPE_FIXED_WING))


@settings(max_examples=60, deadline=None)
@given(st.floats(-40_000, 40_000), st.floats(-40_000, 40_000))
def test_a_fix_lands_where_pymap3d_puts_it(east: float, north: float) -> None:
    origin = PLAN.scenario.origin
    tracker = TRACKER
    lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, origin.lat, origin.lon, 0.0)
    fix = mavlink.MAVLink_global_position_int_message(1000, round(lat * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, 0)
    fix._header = mavlink.MAVLink_header(fix.id, srcSystem=1, srcComponent=1)
    tracker.on_message(fix, 1.0)
    e, n, _ = pymap3d.geodetic2enu(fix.lat * 1e-7, fix.lon * 1e-7, 0.0, origin.lat, origin.lon, 0.0)
    assert tracker.pos is not None
    np.testing.assert_allclose(tracker.pos, [e, n], atol=1e-6)
