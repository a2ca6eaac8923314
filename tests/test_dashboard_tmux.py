"""The live dashboard in a real terminal: tmux runs ``gcs-plan upload --fly``, we read the screen."""

from __future__ import annotations

import sys

import pytest

from gcs_planner.scenario import load_scenario
from sitl_mock.fleet import Fleet

from .ports import free_base_port
from .terminal import needs_tmux, terminal, wait_screen

pytestmark = [pytest.mark.slow, needs_tmux]


def row(text: str, vid: int) -> str:
    """Vehicle ``vid``'s dashboard row: the last line that starts with it and has the
    dashboard's 13 columns (14 words when STALE; the upload and coalition tables have fewer)."""
    rows = [line for line in text.splitlines()
            if (parts := line.split()) and parts[0] == str(vid) and len(parts) in (13, 14)]
    return rows[-1] if rows else ""


def test_dashboard_rows_update_and_mark_a_silent_vehicle_stale() -> None:
    sc = load_scenario()
    base = free_base_port(4)
    with Fleet(scenario=sc, base_port=base, speedup=30, boot_s=1.0) as fleet:
        urls = " ".join(f"--connect udpout:127.0.0.1:{base + v.id}" for v in sc.vehicles)
        cmd = f"env -u COLUMNS -u LINES {sys.executable} -m gcs_planner upload {urls} --fly --solver exact; sleep 30"
        with terminal(cmd, 160, 45) as session:
            first = wait_screen(session, lambda t: "enroute" in t and all(row(t, v) for v in range(1, 5)),
                                150, "the enroute dashboard with four rows")  # climb, hold, align
            for v in range(1, 5):
                assert "AUTO" in row(first, v)
            later = wait_screen(session, lambda t: row(t, 1) != row(first, 1), 20, "a changing row")
            assert "STALE" not in later
            fleet.silence(3)
            stale = wait_screen(session, lambda t: "STALE" in row(t, 3), 20, "vehicle 3 marked stale")
            assert "STALE" not in row(stale, 1)
            fleet.resume(3)
            wait_screen(session, lambda t: "STALE" not in row(t, 3), 20, "vehicle 3 fresh again")
