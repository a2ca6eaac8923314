"""gcs_planner.sitl's rules that need no autopilot running: which PX4 instances clash."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_planner.scenario import load_scenario
from gcs_planner.sitl import SitlError, find_px4, px4_clash, start_px4

ROOT = Path(__file__).resolve().parents[1]


def nothing_running(_: int) -> bool:
    return False


def test_consecutive_instances_do_not_clash() -> None:
    assert px4_clash([0, 1, 2, 3], nothing_running) is None
    assert px4_clash([5], lambda j: j in (4, 6, 20, 25)) is None  # 1, 15 and 20 apart: no port shared


@pytest.mark.parametrize("offset", [10, 30, 40])
def test_instances_10_30_or_40_apart_clash_in_one_fleet_or_with_a_running_one(offset: int) -> None:
    assert px4_clash([0, offset], nothing_running) == (0, offset)
    assert px4_clash([50], lambda j: j == 50 + offset) == (50, 50 + offset)
    assert px4_clash([50], lambda j: j == 50 - offset) == (50, 50 - offset)


def test_a_fleet_whose_instances_would_hear_each_other_is_refused_before_anything_starts(tmp_path) -> None:
    try:
        script = find_px4()
    except SitlError as err:
        pytest.skip(f"PX4 SITL not available: {err}")
    doc = json.loads((ROOT / "missions" / "px4-sih-4v2t.json").read_text())
    doc["vehicles"][1]["id"] = 11  # instances 0 and 10: 10 sends to 0's link
    path = tmp_path / "clash.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(SitlError, match="PX4 instance 0 and instance 10 .in this fleet. would hear each other"):
        start_px4(load_scenario(path), start_script=script)
