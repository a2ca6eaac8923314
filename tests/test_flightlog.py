"""The flight log (``--log``): snapshots as JSON Lines, throttled, each line whole."""

from __future__ import annotations

import io
import json

from gcs_planner.coordination import CoalitionStatus, FlightSnapshot, VehicleStatus
from gcs_planner.flightlog import FlightLog, read_log, snapshot_record
from gcs_planner.separation import Closest


def snap(elapsed: float, phase: str = "enroute", eta_error: float | None = 0.123456) -> FlightSnapshot:
    v = VehicleStatus(id=3, target_id=1, mode="AUTO", armed=True, commanded_mps=12.3456789,
                      airspeed_mps=12.0, to_go_m=1500.0, eta_error_s=eta_error)
    c = CoalitionStatus(target_id=1, vehicle_ids=(3, 4), tot_s=149.1449, predicted_spread_s=0.25)
    return FlightSnapshot(t_s=elapsed * 2, phase=phase, vehicles=(v,), coalitions=(c,), elapsed_s=elapsed,
                          closest=Closest((3, 4), 412.34, 30.0, 2.5))


def test_a_record_is_the_snapshot_in_plain_json_values() -> None:
    r = json.loads(json.dumps(snapshot_record(snap(7.0))))
    assert r["phase"] == "enroute" and r["t_s"] == 14.0 and r["elapsed_s"] == 7.0
    (v,) = r["vehicles"]
    assert v["id"] == 3 and v["commanded_mps"] == 12.346 and v["eta_error_s"] == 0.123 and v["armed"] is True
    assert r["coalitions"] == [{"target_id": 1, "vehicle_ids": [3, 4], "tot_s": 149.145, "arrival_s": None,
                                "predicted_spread_s": 0.25, "measured_spread_s": None}]
    assert r["closest"]["vehicles"] == [3, 4] and r["closest"]["horizontal_m"] == 412.3


def test_one_line_a_second_and_one_at_each_change_of_phase() -> None:
    out = io.StringIO()
    log = FlightLog(out, every_s=1.0)
    for k in range(31):  # 3 s of snapshots every 0.1 s, the phase changing at 1.55 s
        log.write(snap(0.1 * k, "aligning" if k < 16 else "enroute", eta_error=None if k < 16 else 0.5))
    lines = out.getvalue().splitlines()
    got = [(round(r["elapsed_s"], 1), r["phase"]) for r in map(json.loads, lines)]
    assert got == [(0.0, "aligning"), (1.0, "aligning"), (1.6, "enroute"), (2.6, "enroute")]


def test_read_back_from_a_file(tmp_path) -> None:
    path = tmp_path / "flight.jsonl"
    log = FlightLog.open(path, every_s=0.0)
    log.write(snap(0.0, "streams"))
    log.write(snap(0.5, "arming"))
    # flushed line by line: readable while the flight goes on, before the log is closed
    assert [r["phase"] for r in read_log(path)] == ["streams", "arming"]
    log.close()
    assert path.read_text().count("\n") == 2
