"""Suite-wide rules: how the tests share the machine.

``python -m pytest`` runs on three workers (pytest-xdist, ``-n 3 --dist loadgroup`` in
pyproject.toml), on two cores. Most of a real-time test is waiting: for SITL processes that
fly in real time, or for a mock fleet flying over UDP at a speedup. So

- the PX4 flight (three to four minutes at PX4's 2x, :data:`PX4_FLIGHT`) starts at once on
  one worker;
- the other real-time tests (:data:`REAL_TIME`) run one after another on a second, so that
  at most two fleets fly at once: first the ArduPlane flights at 10x (four ArduPlanes then
  take about half a core, four PX4 at 2x most of one; at 20x, more than a core, beside the
  PX4 flight a spread reached 4.5 s), then the ArduPlane and PX4 uploads, fences and
  launchers, the mock flights over UDP and the terminal dashboard;
- each flight's ground station runs in a session of its own, as each PX4 does, so that the
  kernel's autogroup scheduling gives it its share beside the other workers;
- a third worker takes the CPU-bound rest (planning, property tests, in-process flights on
  the simulated clock) at a lower priority (``os.nice``), so that it takes only the CPU the
  real-time tests leave; the first two join it when their groups are done.

Without xdist (``-n 0``) none of this applies and the tests run in order.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

TESTS = Path(__file__).resolve().parent
SITL_TESTS = TESTS / "sitl"
#: The longest test, in a group of its own so that it starts at once.
PX4_FLIGHT = SITL_TESTS / "test_px4_flight.py"
#: The real-time group starts with these (the longest).
FIRST = SITL_TESTS / "test_arduplane_flight.py"
#: Tests outside tests/sitl whose bounds assume the real-time processes get the CPU they need.
REAL_TIME = {TESTS / name for name in (
    "test_flight.py", "test_dashboard_tmux.py", "test_keepouts_mock.py", "sitl_mock/test_fleet.py",
    "test_faults.py",  # a lossy upload over UDP: every lost datagram costs a wall-clock timer
)}
#: How much lower the priority of the CPU-bound tests is, run beside the real-time ones.
BATCH_NICENESS = 10

# Hypothesis: no per-example deadline on a shared machine (CI's profile, loaded where $CI is
# set, has none either).
settings.register_profile("suite", deadline=None)
if not os.environ.get("CI"):
    settings.load_profile("suite")


def _group(item: pytest.Item) -> str | None:
    if item.path == PX4_FLIGHT:
        return "px4-flight"
    if SITL_TESTS in item.path.parents or item.path in REAL_TIME:
        return "real-time"
    return None


def _parallel(config: pytest.Config) -> bool:
    """Whether this is an xdist worker: the workers collect and run, the controller schedules."""
    return hasattr(config, "workerinput")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not _parallel(config):
        return
    for item in items:
        group = _group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
    # xdist hands out the largest group first (the real-time tests, in the order of their
    # items: the ArduPlane flights first), then the others in order: the PX4 flight goes to the
    # second worker at once
    items.sort(key=lambda item: (_group(item) is None, item.path != FIRST))


_niced = False


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A worker that has done its real-time group runs the CPU-bound tests at low priority."""
    global _niced
    if _niced or not os.environ.get("PYTEST_XDIST_WORKER") or _group(item) is not None or not hasattr(os, "nice"):
        return
    os.nice(BATCH_NICENESS)
    _niced = True
