"""Suite-wide collection rules.

Run in parallel (``pytest -n 2 --dist loadgroup``, pytest-xdist), the real-autopilot tests
(tests/sitl) all go to one worker, one after another: they start ArduPlane / PX4 processes
that fly in real time and would starve each other of the two cores; the other worker takes
everything else. Without xdist this changes nothing.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SITL_TESTS = Path(__file__).resolve().parent / "sitl"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        if SITL_TESTS in item.path.parents:
            item.add_marker(pytest.mark.xdist_group("sitl"))
