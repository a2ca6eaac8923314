"""The local frame agrees with pymap3d (what the ground station uses) and inverts exactly."""

from __future__ import annotations

import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.geo import LocalFrame


@settings(max_examples=200, deadline=None)
@given(st.floats(-80, 80), st.floats(-179, 179), st.floats(-100, 3000),
       st.floats(-40_000, 40_000), st.floats(-40_000, 40_000))  # fmt: skip
def test_forward_matches_pymap3d_and_inverse_round_trips(lat0, lon0, alt0, east, north):
    frame = LocalFrame(lat0, lon0, alt0)
    lat, lon = frame.to_global(east, north)
    e, n = frame.to_local(lat, lon)
    assert (e, n) == (pytest.approx(east, abs=1e-3), pytest.approx(north, abs=1e-3))
    pe, pn, _ = pymap3d.geodetic2enu(lat, lon, alt0, lat0, lon0, alt0)
    assert (e, n) == (pytest.approx(float(pe), abs=1e-6), pytest.approx(float(pn), abs=1e-6))
