"""TOT windows, common TOT and elongation (Eq. 9-13)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs_planner.timing import arrival_windows, coalition_tot, elongated_tot, speeds


def test_windows_eq_9_10() -> None:
    w = arrival_windows(np.array([30000.0, 24000.0]), np.array([30.0, 20.0]), np.array([50.0, 40.0]))
    assert w.tolist() == [[600.0, 1000.0], [600.0, 1200.0]]


def test_common_tot_is_earliest_common_time() -> None:
    assert coalition_tot(np.array([[600.0, 1000.0], [700.0, 1200.0]])) == 700.0
    assert coalition_tot(np.array([[600.0, 650.0], [700.0, 1200.0]])) is None


members = st.lists(
    st.tuples(st.floats(1000, 60000), st.floats(15, 35), st.floats(1, 30)), min_size=1, max_size=4
)


@given(members)
def test_elongation_makes_every_member_fly_inside_its_window(ms) -> None:
    length = np.array([m[0] for m in ms])
    v_min = np.array([m[1] for m in ms])
    v_max = v_min + np.array([m[2] for m in ms])
    tot, extra = elongated_tot(length, v_min, v_max)
    flown = length + extra
    v = speeds(flown, tot)
    assert (v >= v_min * (1 - 1e-9)).all() and (v <= v_max * (1 + 1e-9)).all()
    plain = coalition_tot(arrival_windows(length, v_min, v_max))
    if plain is not None:  # Eq. 11-12: no elongation when the windows meet
        assert tot == pytest.approx(plain) and np.allclose(extra, 0.0, atol=1e-6)
    else:
        assert extra.max() > 0
    # nobody can arrive earlier than T* = max L / v_max, so it is the least elongation
    assert tot == pytest.approx((length / v_max).max())
