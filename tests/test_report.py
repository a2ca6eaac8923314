"""The plan and upload tables in narrow terminals: every row whole, no number or word cut short."""

from __future__ import annotations

import io
import json
import re
import sys
from pathlib import Path
from types import SimpleNamespace

from gcs_planner.report import print_missions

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


def _reports(n: int) -> tuple[list, dict]:
    """``n`` vehicles' upload reports (vehicle 3's failed, with a long reason) and fence reports,
    shaped like ``upload.UploadReport`` and ``keepouts.KeepoutReport``."""
    class Keepout:
        def status(self) -> str:
            return "5 / 1 ok"

        def on_breach(self) -> str:
            return "RTL"

    reports = [SimpleNamespace(vehicle_id=i, target_id=(i - 1) // 4 + 1, items=57, speed_mps=40.0 + i / 8,
                               tot_s=1234.5 + i, verified=i != 3,
                               error="the vehicle did not answer MISSION_REQUEST_LIST within 9 s (6 tries)")
               for i in range(1, n + 1)]
    return reports, {i: Keepout() for i in range(1, n + 1)}


def test_the_upload_report_in_a_narrow_terminal_cuts_no_number_and_no_word(monkeypatch) -> None:
    """Rich shrank every column to fit 80 (or 60) columns: "47.…", "1234…", "MISSION…"."""
    reports, keepouts = _reports(64)
    for width in (80, 60):
        monkeypatch.setenv("FORCE_COLOR", "1")  # rich takes the output for a terminal ...
        monkeypatch.setenv("COLUMNS", str(width))  # ... this wide
        out = io.StringIO()
        print_missions("big", reports, keepouts, file=out)
        text = re.sub(r"\x1b\[[0-9;]*m", "", out.getvalue())
        assert "…" not in text
        for r in reports:
            row = next(line for line in text.splitlines() if line.split()[:1] == [str(r.vehicle_id)])
            assert f"{r.speed_mps:.2f}" in row.split() and f"{r.tot_s:.1f}" in row.split(), (width, row)
        if width == 80:  # compact, the reason folded in its column: every line fits
            assert max(len(line) for line in text.splitlines()) <= 80
    monkeypatch.delenv("FORCE_COLOR")
    out = io.StringIO()
    print_missions("big", reports, keepouts, file=out)  # a file: as wide as the table, the reason whole
    assert "FAILED: " + reports[2].error in out.getvalue()
