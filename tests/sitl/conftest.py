"""Real autopilots for the tests: ArduPlane SITL instances, always stopped afterwards.

The binary comes from ``$ARDUPLANE_SITL`` (the file, or a folder holding ``arduplane``), else
``arduplane`` on PATH, else ``shared/ardupilot/arduplane`` beside the checkout; where there is
none the tests skip and say why.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator

import pytest

from gcs_planner.scenario import Scenario
from gcs_planner.sitl import (
    SitlError,
    SitlFleet,
    arduplane_ports,
    find_arduplane,
    free_instances,
    start_arduplane,
)


@pytest.fixture(scope="session")
def arduplane_binary() -> str:
    try:
        return str(find_arduplane())
    except SitlError as err:
        pytest.skip(f"ArduPlane SITL not available: {err}")


@pytest.fixture
def arduplane(arduplane_binary: str) -> Iterator[Callable[..., SitlFleet]]:
    """``arduplane(scenario, speedup=..., home=..., vehicle_ids=...)`` starts one instance per
    vehicle (free instance numbers, sysid = vehicle id, fresh parameters) and waits until each
    listens; every fleet started is stopped when the test ends."""
    fleets: list[SitlFleet] = []

    def start(sc: Scenario, *, speedup: float = 10.0, home: str = "start",
              vehicle_ids: list[int] | None = None) -> SitlFleet:
        n = len(vehicle_ids) if vehicle_ids is not None else len(sc.vehicles)
        first = random.randrange(30, 120)  # clear of instances 0-3, which a user's `--sitl` means
        fleet = start_arduplane(sc, vehicle_ids, binary=arduplane_binary, speedup=speedup, home=home,
                                instances=free_instances(n, arduplane_ports, first=first))
        fleets.append(fleet)
        fleet.wait_ready(30.0)
        return fleet

    yield start
    for f in fleets:
        f.stop()
