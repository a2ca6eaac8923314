"""``gcs-plan plan`` through the command line: the real ``python -m gcs_planner`` for the
contract, the plot and a large piped table; in-process (tests/cli_runs.py) for the errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from . import cli_runs

ROOT = Path(__file__).resolve().parents[1]


def gcs_plan(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def test_plan_json_follows_the_contract() -> None:
    proc = gcs_plan("plan", "--json", "--solver", "exact")
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["scenario"] == "paper-4v2t" and d["solver"] == "exact"
    assert isinstance(d["objective"], float)
    assert {t["id"] for t in d["targets"]} == {1, 2}
    assert all(len(t["vehicles"]) == 2 for t in d["targets"])
    keys = {"id", "target", "route", "speed_mps", "route_length_m", "route_cost", "waypoints", "path",
            "path_length_m", "arrival_s", "elongation_m"}
    for v in d["vehicles"]:
        assert keys <= set(v)
        tot = next(t["tot_s"] for t in d["targets"] if t["id"] == v["target"])
        assert v["arrival_s"] == pytest.approx(tot)
        assert v["path_length_m"] / v["speed_mps"] == pytest.approx(tot, abs=1e-3)
        assert v["path"][0] == v["waypoints"][0] and v["path"][-1] == v["waypoints"][-1]
    assert len(d["candidates"]) == 4 * 2
    assert all(1 <= len(c["routes"]) <= 3 for c in d["candidates"])
    assert {"routes", "assignment", "total"} <= set(d["timing_ms"])


def test_plan_table_and_plot(tmp_path: Path) -> None:
    out = tmp_path / "plan.png"
    proc = gcs_plan("plan", "--solver", "exact", "--plot", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "paper-4v2t" in proc.stdout and "TOT" in proc.stdout and "speed" in proc.stdout
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000
    assert [p.name for p in tmp_path.iterdir()] == ["plan.png"]  # no temporary left behind


def test_bad_arguments_exit_2_with_one_line(tmp_path: Path) -> None:
    """In-process (tests/cli_runs.py): the same one-line errors, without a process each."""
    for args in (["plan", "--solver", "magic"], ["plan", "--routes", "0"], ["plan", "--bogus"],
                 ["frobnicate"], ["plan", "--plot", str(tmp_path / "no" / "such" / "dir.png")],
                 ["plan", "--wind", "8"], ["plan", "--wind", "nan,1"], ["plan", "--wind", "0,12"]):
        proc = cli_runs.gcs_plan(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, args
    assert list(tmp_path.iterdir()) == []


def test_plan_for_a_wind() -> None:
    proc = cli_runs.gcs_plan("plan", "--json", "--solver", "exact", "--wind", "0,8")
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["wind_mps"] == [0.0, 8.0]
    # every heading must hold the ground speed: at most v_max - |w| less the reserve
    assert all(38.0 < v["speed_mps"] < 42.0 for v in d["vehicles"] if v["target"] is not None)
    proc = cli_runs.gcs_plan("plan", "--wind", "0,12")
    assert "12 m/s wind leaves no ground speed" in proc.stderr


def test_large_plan_table_never_cuts_a_number(tmp_path: Path) -> None:
    """64 vehicles, piped and with an 60-column terminal width: every figure is whole."""
    import os

    sys.path.insert(0, str(ROOT))
    from bench.scenarios import scenario_dict

    path = tmp_path / "big.json"
    path.write_text(json.dumps(scenario_dict(3, 60, 64, 16, 4)))
    env = {**os.environ, "COLUMNS": "60"}
    # 64 vehicles into 16 targets need more than the 8 default altitude layers: accepted, as said
    table = subprocess.run([sys.executable, "-m", "gcs_planner", "plan", str(path), "--allow-conflicts"],
                           capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert table.returncode == 0, table.stderr
    assert "…" not in table.stdout
    d = json.loads(cli_runs.gcs_plan("plan", str(path), "--json", "--allow-conflicts").stdout)
    rows = {line.split("│")[1].strip(): line for line in table.stdout.splitlines()
            if line.startswith("│") and line.split("│")[1].strip().isdigit()}
    for v in d["vehicles"]:
        row = rows.get(str(v["id"]))
        assert row is not None, v["id"]
        cells = [float(c) for c in row.split("│")[1:-1] if c.strip().replace(".", "", 1).isdigit()]
        # the table rounds the exact figure to 0.1, the JSON to 0.001: within 0.05 + 0.001
        for figure in (v["path_length_m"], v["arrival_s"]):
            assert any(abs(c - figure) <= 0.0505 for c in cells), (figure, row)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts the process's threads in /proc (Linux)")
@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("2", "2")])
def test_the_process_holds_openblas_to_one_thread_unless_told(given: str | None, expected: str) -> None:
    """``cli.run`` sets ``OPENBLAS_NUM_THREADS=1`` before numpy is imported (its threads only
    spin for a planner's small arrays), and keeps a value the user gave. Unset, a ``plan`` ends
    with its main thread alone; a plain ``import numpy`` starts a thread for every core beyond
    the first (on a one-core machine none, where the thread count cannot tell)."""
    script = ("import os, sys\nfrom gcs_planner import cli\nsys.argv = ['gcs-plan', 'plan', '--json']\n"
              "try:\n    cli.run()\nexcept SystemExit:\n    pass\n"
              "print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')), file=sys.stderr)")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=120)
    value, threads = proc.stderr.split()[-2:]
    assert value == expected, proc.stderr
    assert json.loads(proc.stdout)["scenario"] == "paper-4v2t"
    if given is None:
        assert int(threads) == 1, proc.stderr
