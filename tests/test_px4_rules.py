"""PX4's mission rules the ground station checks before uploading (pure)."""

from __future__ import annotations

import pytest

from gcs_planner.upload import px4_start_refusal


@pytest.mark.parametrize(("rule", "takeoff", "landing", "landed", "refused"), [
    (0, True, False, True, False),
    (1, True, False, True, False),
    (1, False, False, False, True),  # airborne: our mission has no takeoff
    (2, True, False, True, True),  # the build's default: a landing is required
    (2, True, True, True, False),
    (3, True, True, True, False),
    (3, False, True, False, True),
    (4, True, False, True, True),
    (4, False, False, False, False),  # neither
    (4, False, True, False, True),
    (5, True, False, True, True),  # landed: as 4
    (5, False, False, True, False),
    (5, False, False, False, True),  # in the air: a landing is required
    (5, False, True, False, False),
    (9, True, False, True, False),  # unknown values require nothing (PX4's default branch)
])
def test_px4_start_refusal_follows_mis_tko_land_req(rule, takeoff, landing, landed, refused):
    why = px4_start_refusal(rule, takeoff, landing, landed)
    assert (why is not None) == refused
    if why:
        assert why.startswith("PX4 requires")
