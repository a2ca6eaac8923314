"""The whole ``--fly`` path on four PX4 SITL SIH airplanes, closed loop, SIH at 2x real time.

Upload (with the landing opt-in), AUTO.MISSION and arming, the hold, the aligned push, the speed
commands and the correction, the arrival report: every coalition arrives within 1 s of itself
(bench/flight.py --autopilot px4 carries the figures, docs/px4.md). The SIH airplane holds
10.5-13 m/s in turns and climbs too (FW_AIRSPD_MAX 20 is out of its reach, and it accelerates
slowly), and on its hold circle it does not fly what it is commanded (the flight learns what it
does fly: coordination.AirspeedReach), so the plan holds back 30 % of that window at each end
(``--reserve 0.3``) for the correction. PX4_SIM_SPEED_FACTOR 2: about three minutes of wall time
(six in real time; 4x flies too, in two, but leaves PX4 little slack on a loaded machine: its
own protocol timeouts run on its faster clock).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.scenario import load_scenario

from ..flight_story import flight_story
from .test_px4_upload import connect, px4_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(900)]


def test_four_px4_fly_the_plan_and_every_coalition_arrives_together(px4, tmp_path):
    sc_path = px4_scenario(tmp_path, 4)
    fleet = px4(load_scenario(sc_path), speedup=2.0)
    plot, log = tmp_path / "arrivals.png", tmp_path / "flight.jsonl"
    out = subprocess.run([sys.executable, "-m", "gcs_planner", "upload", str(sc_path), *connect(fleet.urls),
                          "--allow-no-landing", "--fly", "--reserve", "0.3", "--json", "--plot", str(plot),
                          "--log", str(log)],
                         cwd=ROOT, capture_output=True, text=True, timeout=840,
                         # its own session: the kernel's autogroup scheduling then gives the ground
                         # station its share beside the suite's other workers, as each PX4 has its own
                         start_new_session=True)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["correction"] and len(report["targets"]) == 2
    assert all(v["arrival_s"] is not None for v in report["vehicles"])
    for t in report["targets"]:
        arrivals = {v["id"]: v["arrival_s"] for v in report["vehicles"] if v["id"] in t["vehicles"]}
        why = f"target {t}: arrivals {arrivals}\n{flight_story(log, t['vehicles'])}"
        assert t["spread_s"] <= 1.0, why
        # on its planned TOT, within what the correction could not make up of the start
        assert all(abs(a - t["tot_s"]) < 15.0 for a in arrivals.values()), why
    assert plot.stat().st_size > 10_000  # Fig. 6 drawn
