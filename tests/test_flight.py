"""Smoke tests of the fly path over real UDP and real processes (the CLI, Ctrl-C).

The flights themselves (wind, loss, no correction, a vanishing vehicle, far starts) are
flown on the simulated clock in tests/test_flight_sim.py; these two check that the same
machine flies over sockets, in real time at --speedup, from the command line. They fly the
bundled ``sitl-4v2t`` (TOTs of about 270 s, where the paper's are 600 s: the flight is the
same machine, and half as long). The bounds are loose so that a loaded CI machine does not
fail them (at speedup 40 a tenth of a wall second is four seconds of the vehicles' clock).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.flightlog import read_log
from gcs_planner.scenario import load_scenario
from sitl_mock.fleet import Fleet

from .ports import free_base_port

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SPREAD_BOUND_S = 1.5  # tests/test_flight_sim.py and bench/flight.py measure < 0.01 s


def test_upload_fly_json_from_the_cli(tmp_path: Path) -> None:
    fig, log = tmp_path / "arrivals.png", tmp_path / "flight.jsonl"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_planner", "upload", "sitl-4v2t", "--vehicles", "4", "--fly", "--speedup", "40",
         "--json", "--solver", "exact", "--plot", str(fig), "--log", str(log)],
        capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    d = json.loads(proc.stdout)
    assert d["correction"] is True
    assert all(v["arrival_s"] > 0 for v in d["vehicles"])
    assert all(t["spread_s"] <= SPREAD_BOUND_S for t in d["targets"]), d["targets"]
    assert fig.read_bytes()[:4] == b"\x89PNG"
    # stderr is not a terminal: the dashboard prints plain periodic lines there, not escapes
    assert "phase=enroute" in proc.stderr and "\x1b[" not in proc.stderr
    for phase in ("arming", "holding", "aligning", "enroute", "done"):  # every phase is shown
        assert f"phase={phase}" in proc.stderr, phase
    for vid in range(1, 5):
        assert f"uav {vid} tgt" in proc.stderr
    # the flight log: every phase, the vehicles' figures, and it ends on the report's arrivals
    records = read_log(log)
    assert [r["phase"] for r in records if r["phase"] != records[0]["phase"]][0] == "arming"
    assert {"holding", "aligning", "enroute"} <= {r["phase"] for r in records} and records[-1]["phase"] == "done"
    elapsed = [r["elapsed_s"] for r in records]
    assert elapsed == sorted(elapsed) and len(records) >= elapsed[-1] * 0.5  # about one a second
    enroute = [r for r in records if r["phase"] == "enroute"]
    assert all(v["eta_error_s"] is not None and v["commanded_mps"] > 0 for v in enroute[len(enroute) // 2]["vehicles"])
    last = {c["target_id"]: c for c in records[-1]["coalitions"]}
    for t in d["targets"]:
        assert last[t["id"]]["measured_spread_s"] == pytest.approx(t["spread_s"], abs=1e-3)
    arrivals = {v["id"]: v["arrival_s"] for v in records[-1]["vehicles"]}
    assert arrivals == {v["id"]: pytest.approx(v["arrival_s"], abs=1e-3) for v in d["vehicles"]}


def test_ctrl_c_leaves_every_vehicle_loitering(tmp_path: Path) -> None:
    import signal

    from sitl_mock import Mode

    sc = load_scenario("sitl-4v2t")
    base = free_base_port(4)
    with Fleet(scenario=sc, base_port=base, speedup=30, boot_s=0.5) as fleet:
        urls = [a for v in sc.vehicles for a in ("--connect", f"udpout:127.0.0.1:{base + v.id}")]
        log = tmp_path / "flight.jsonl"
        proc = subprocess.Popen([sys.executable, "-m", "gcs_planner", "upload", "sitl-4v2t", *urls, "--fly",
                                 "--solver", "exact", "--log", str(log)], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert fleet.wait_for(lambda f: all(f.vehicle(v.id).reached for v in sc.vehicles)
                                  and any(len(f.vehicle(v.id).reached) > 4 for v in sc.vehicles),
                                  timeout=120), "the fleet never got under way"
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        assert proc.returncode == 130, err[-1500:]
        assert "LOITER" in err.strip().splitlines()[-1] and "Traceback" not in err
        assert fleet.wait_for(lambda f: all(f.vehicle(v.id).mode is Mode.LOITER for v in sc.vehicles),
                              timeout=10)
        # the log keeps what was flown, up to the interruption, every line whole
        records = read_log(log)
        assert "enroute" in {r["phase"] for r in records} and records[-1]["phase"] == "interrupted"
