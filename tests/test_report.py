"""The plan table in a real 80-column terminal: a 64-vehicle plan's rows are whole, one line each."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import cli_runs
from .terminal import needs_tmux, terminal, wait_screen

ROOT = Path(__file__).resolve().parents[1]


def _numbers(line: str) -> list[float] | None:
    """The figures of a table row made of numbers only (a vehicle's; a coalition's lists ids with commas)."""
    parts = line.split()
    if len(parts) < 7 or not all(p.replace(".", "", 1).isdigit() for p in parts):
        return None
    return [float(p) for p in parts]


@needs_tmux
def test_a_64_vehicle_plan_fits_an_80_column_terminal_one_row_per_vehicle(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT))
    from bench.scenarios import scenario_dict

    path = tmp_path / "big.json"
    path.write_text(json.dumps(scenario_dict(3, 60, 64, 16, 4)))
    plan = json.loads(cli_runs.gcs_plan("plan", str(path), "--json", "--allow-conflicts").stdout)
    cmd = f"env -u COLUMNS -u LINES {sys.executable} -m gcs_planner plan {path} --allow-conflicts; sleep 120"
    with terminal(cmd, 80, 200) as session:
        text = wait_screen(session, lambda t: "closest pair" in t, 120, "the whole plan")
    rows = {int(n[0]): n for line in text.splitlines() if (n := _numbers(line))}
    assert len(plan["vehicles"]) == 64
    for v in plan["vehicles"]:
        row = rows.get(v["id"])
        # a row the terminal wrapped would have lost its last figures to the next line
        assert row is not None and len(row) == 8, (v["id"], text)
        _, target, route, length, cost, speed, arrival, altitude = row
        assert (target, route) == (v["target"], v["route"])
        # the table rounds the exact figure to 0.1, the JSON to 0.001: within 0.05 + 0.001
        assert abs(length - v["path_length_m"]) <= 0.0505 and abs(arrival - v["arrival_s"]) <= 0.0505
        assert altitude == round(v["altitude_m"])
