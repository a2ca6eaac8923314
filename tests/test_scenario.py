"""Scenario loading and validation: the bundled files, YAML, and every kind of bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gcs_planner.scenario import (
    MAX_SCENARIO_BYTES,
    ScenarioError,
    bundled_scenarios,
    load_scenario,
    parse_scenario,
)

from .cli_runs import gcs_plan

ROOT = Path(__file__).resolve().parents[1]
BAD = Path(__file__).parent / "bad_scenarios"

#: each bad file and a fragment its one-line error must contain (the field, or the reason)
BAD_CASES = {
    "altitude_above_ceiling.json": "altitude_m: 19500 m with 8 layers 120 m apart reaches 20340 m",
    "area_inverted.json": "area_m",
    "area_reaches_the_pole.json": "area_m: reaches 0.127° of latitude from origin.lat 88.95, past 89°",
    "area_too_large.json": "area_m: spans 3e+06 m, more than the 2000 km",
    "bad_yaml.yaml": "not valid YAML",
    "duplicate_target_ids.json": "targets[1].id: duplicate id",
    "duplicate_threat_ids.json": "threats[1].id: duplicate id",
    "duplicate_vehicle_ids.json": "vehicles[1].id: duplicate id",
    "empty.json": "not valid JSON",
    "infinite_altitude.json": "Infinity",
    "missing_vehicle_speed.json": "vehicles[0].v_max: required field is missing",
    "missing_vehicles.json": "vehicles: required field is missing",
    "nan_threat.json": "NaN",
    "negative_power.json": "threats[0].power",
    "separation_layer_step_too_small.json": "separation.layer_step_m: 50 m is less than the vertical minimum",
    "separation_zero_horizontal.json": "separation.horizontal_m",
    "speed_window_inverted.json": "vehicles[0].v_min",
    "start_in_keepout.json": "vehicles[1]: (5100, 5200) lies inside the keep-out disc of threat 'T1'",
    "syntax_error.json": "not valid JSON",
    "sysid_out_of_range.json": "vehicles[0].id",
    "target_in_keepout.json": "targets[0]",
    "target_outside_area.json": "targets[0]: point (9000, 12000) lies outside area_m",
    "threat_outside_area.json": "threats[1]",
    "too_few_vehicles.json": "require 3 vehicles but the scenario has 2",
    "top_level_list.json": "must be a JSON/YAML object",
    "unknown_field.json": "vehicles[0].colour: unknown field",
    "vehicle_outside_area.json": "vehicles[0]: point (-200, 1000)",
    "wrong_type_area.json": "area_m",
    "wrong_type_speed.json": "vehicles[1].v_min",
    "yaml_nan_speed.yaml": "vehicles[0].v_min: must be a finite number",
    "zero_turn_rate.json": "vehicles[0].max_turn_rate_deg_s",
}


def test_corpus_is_complete() -> None:
    assert sorted(p.name for p in BAD.iterdir()) == sorted(BAD_CASES)
    assert len(BAD_CASES) >= 15


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_bad_scenario_is_refused_with_the_field(name: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario(BAD / name)
    assert BAD_CASES[name] in str(err.value)
    assert "\n" not in str(err.value)


def test_bad_scenarios_exit_2_with_one_line() -> None:
    """Through the CLI, each file on its own run (in-process: tests/cli_runs.py; the real
    ``python -m gcs_planner plan`` is smoke-tested in test_cli_plan.py and just below)."""
    for name, fragment in BAD_CASES.items():
        proc = gcs_plan("plan", str(BAD / name))
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1, (name, proc.stderr)
        assert fragment in lines[0] and "Traceback" not in proc.stderr
        assert proc.stdout == ""


def test_a_bad_scenario_through_the_real_entry_point() -> None:
    proc = subprocess.run([sys.executable, "-m", "gcs_planner", "plan", str(BAD / "unknown_field.json")],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs-plan: error: "), proc.stderr
    assert BAD_CASES["unknown_field.json"] in lines[0]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.json")
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)


@pytest.mark.parametrize("name", ["s" * 300, "s" * 300 + ".json"], ids=["bare", "json"])
def test_a_name_too_long_to_open_is_one_line(tmp_path: Path, name: str) -> None:
    """The file system refuses the name (ENAMETOOLONG) already in ``stat``, which
    ``Path.exists`` raises rather than answers: the bundled-name lookup must not crash on it."""
    proc = gcs_plan("plan", str(tmp_path / name))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith(": cannot read: File name too long"), proc.stderr
    assert proc.stdout == ""


def test_a_file_past_the_size_bound_is_refused(tmp_path: Path) -> None:
    """Read in full, a device such as ``/dev/zero`` would fill the memory; the bound refuses
    anything past 64 MiB in one line. A sparse file one byte past it stands in for the
    device, so that a regression reads 64 MiB and fails, rather than filling the machine."""
    big = tmp_path / "big.json"
    with big.open("wb") as f:
        f.truncate(MAX_SCENARIO_BYTES + 1)
    with pytest.raises(ScenarioError, match="larger than 64 MiB: not a scenario file"):
        load_scenario(big)


def test_bundled_scenarios_load() -> None:
    names = {load_scenario(p).name: load_scenario(p) for p in bundled_scenarios()}
    paper = names["paper-4v2t"]
    assert paper.area_m == (0.0, 0.0, 30000.0, 30000.0)
    assert len(paper.threats) == 22 and len(paper.vehicles) == 4 and len(paper.targets) == 2
    assert all(t.uavs_required == 2 for t in paper.targets)
    assert all((v.v_min, v.v_max) == (30.0, 50.0) for v in paper.vehicles)
    assert "paper gives no coordinates" in paper.description
    assert len(names["team-8v4t"].vehicles) == 8 and len(names["team-8v4t"].targets) == 4
    assert len(names["dense-220"].threats) >= 200


def test_default_and_bundled_name() -> None:
    assert load_scenario().name == "paper-4v2t"
    assert load_scenario("dense-220").name == "dense-220"


def test_yaml_equals_json(tmp_path: Path) -> None:
    src = json.loads(bundled_scenarios()[0].read_text())
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(src))
    assert load_scenario(tmp_path / "s.yaml") == load_scenario(bundled_scenarios()[0])


def test_model_is_frozen_and_weights_default() -> None:
    s = load_scenario()
    with pytest.raises(AttributeError):
        s.name = "x"  # type: ignore[misc]
    data = json.loads((ROOT / "missions" / "paper-4v2t.json").read_text())
    data.pop("weights")
    assert parse_scenario(data).weights.exposure == 1.0
    v = s.vehicles[0]
    assert v.turn_radius() == pytest.approx(50.0 / 0.17453292519943295)


def test_separation_defaults_and_field() -> None:
    """Issue 15: optional; defaults ArduPilot's avoidance fail thresholds, layers 20 m wider."""
    data = json.loads((ROOT / "missions" / "paper-4v2t.json").read_text())
    data.pop("separation", None)
    sep = parse_scenario(data).separation
    assert (sep.horizontal_m, sep.vertical_m, sep.layer_step_m, sep.max_layers) == (300.0, 100.0, 120.0, 8)
    data["separation"] = {"horizontal_m": 150, "vertical_m": 30}
    sep = parse_scenario(data).separation
    assert (sep.horizontal_m, sep.vertical_m, sep.layer_step_m) == (150.0, 30.0, 50.0)
    data["separation"] = {"vertical_m": 30, "layer_step_m": 30, "max_layers": 3}
    assert parse_scenario(data).separation.layer_step_m == 30.0
    for bad, field in (({"max_layers": 0}, "separation.max_layers"),
                       ({"vertical_m": -1}, "separation.vertical_m"),
                       ({"spacing": 3}, "separation.spacing: unknown field")):
        data["separation"] = bad
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            parse_scenario(data)
