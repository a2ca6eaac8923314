"""Real autopilots for the tests: ArduPlane and PX4 SITL instances, always stopped afterwards.

The binary comes from ``$ARDUPLANE_SITL`` (the file, or a folder holding ``arduplane``), else
``arduplane`` on PATH, else ``shared/ardupilot/arduplane`` beside the checkout; where there is
none the tests skip and say why.
"""

from __future__ import annotations

import os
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
              vehicle_ids: list[int] | None = None, params: dict[str, float] | None = None) -> SitlFleet:
        n = len(vehicle_ids) if vehicle_ids is not None else len(sc.vehicles)
        first = random.randrange(30, 120)  # clear of instances 0-3, which a user's `--sitl` means
        fleet = start_arduplane(sc, vehicle_ids, binary=arduplane_binary, speedup=speedup, home=home,
                                instances=free_instances(n, arduplane_ports, first=first), params=params)
        fleets.append(fleet)
        fleet.wait_ready(30.0)
        return fleet

    yield start
    for f in fleets:
        f.stop()


# ---------------------------------------------------------------------------- PX4
# PX4 SITL (SIH airplane) from $PX4_SITL (a folder like shared/px4/, or its start.sh), else
# shared/px4/ beside the checkout; where there is none the tests skip and say why. PX4 makes
# instance I system id I + 1, so a test's scenario gets the ids of free instances.

@pytest.fixture(scope="session")
def px4_start_script() -> str:
    from gcs_planner.sitl import find_px4

    try:
        return str(find_px4())
    except SitlError as err:
        pytest.skip(f"PX4 SITL not available: {err}")


#: PX4 instances a test process picks from, by xdist worker (gw0, gw1, gw2, ...). PX4
#: instance I sends its offboard stream to 24540 + I, our link for instance I - 10, and binds
#: 24580 + I, our link for instance I + 30: fleets whose instances differ by 10, 30 or 40 hear
#: each other (seen: a link for system 77 reached system 37). Apart by more than 40, two
#: workers starting fleets at the same moment cannot clash.
PX4_INSTANCE_RANGES = (range(20, 60), range(120, 160), range(200, 240))


def px4_instance_range() -> range:
    """Where this test process picks PX4 instances (clear of a user's 0-3)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:]
    return PX4_INSTANCE_RANGES[int(worker) % len(PX4_INSTANCE_RANGES) if worker.isdigit() else 0]


def px4_free_ids(n: int) -> list[int]:
    """System ids of ``n`` consecutive free PX4 instances in :func:`px4_instance_range`: PX4
    instance I is system id I + 1. Free: no PX4 holds it or one that would hear it
    (``sitl.px4_clash``), and none of its ports (nor where it sends, ``sitl.px4_sends_to``) is bound."""
    from gcs_planner.sitl import port_in_use, px4_clash, px4_ports, px4_running, px4_sends_to

    def free(i: int) -> bool:
        ports = (*px4_ports(i), px4_sends_to(i))
        return not px4_running(i) and not any(port_in_use(k, p) for k, p in ports)

    where = px4_instance_range()
    for _ in range(50):
        first = random.randrange(where.start, where.stop - n + 1)
        block = range(first, first + n)
        if all(free(i) for i in block) and px4_clash(list(block), px4_running) is None:
            return [i + 1 for i in range(first, first + n)]
    raise SitlError(f"no {n} consecutive free PX4 instances")


@pytest.fixture
def px4(px4_start_script: str) -> Iterator[Callable[..., SitlFleet]]:
    """``px4(scenario, gcs_ports=..., speedup=...)`` starts one PX4 SITL per scenario vehicle
    (instance = vehicle id - 1, own work folder, home at the vehicle's start, its stream sent
    to ``gcs_ports``, SIH at ``speedup``) and waits until each listens; every fleet started is stopped (and its lock
    files removed) when the test ends. At most 4 at once per test: the machine is shared."""
    from gcs_planner.sitl import start_px4

    fleets: list[SitlFleet] = []

    def start(sc: Scenario, *, gcs_ports: list[int] | None = None, speedup: float = 1.0) -> SitlFleet:
        assert len(sc.vehicles) <= 4
        fleet = start_px4(sc, start_script=px4_start_script, gcs_ports=gcs_ports, log=True, speedup=speedup)
        fleets.append(fleet)
        fleet.wait_ready(30.0)
        return fleet

    yield start
    for f in fleets:
        f.stop()
