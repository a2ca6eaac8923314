"""The dashboard renders snapshots: rows for every vehicle, stale marking, plain lines."""

from __future__ import annotations

import io
from dataclasses import replace

from rich.console import Console

from gcs_planner.coordination import CoalitionStatus, FlightSnapshot, VehicleStatus
from gcs_planner.dashboard import Dashboard, plain_lines, render


def snapshot(stale: bool = False) -> FlightSnapshot:
    vs = tuple(
        VehicleStatus(id=i, target_id=1 + (i > 2), mode="AUTO", armed=True, commanded_mps=40.0 + i,
                      airspeed_mps=39.5 + i, groundspeed_mps=41.0, flown_m=1000.0 * i,
                      to_go_m=20000.0 - 1000 * i, eta_s=500.0 + i, eta_error_s=0.1 * i,
                      cross_track_m=3.0, link_age_s=9.0 if (stale and i == 3) else 0.2,
                      stale=stale and i == 3)
        for i in range(1, 5)
    )
    cs = (CoalitionStatus(1, (1, 2), 600.0, 600.4, 0.1), CoalitionStatus(2, (3, 4), 620.0, 621.0, 0.3))
    return FlightSnapshot(t_s=123.4, phase="enroute", vehicles=vs, coalitions=cs)


def text_of(snap: FlightSnapshot) -> str:
    console = Console(file=io.StringIO(), width=80, record=True, color_system=None)
    console.print(render(snap))
    return console.export_text()


def test_every_vehicle_has_a_row() -> None:
    out = text_of(snapshot())
    lines = out.splitlines()
    for i in range(1, 5):
        row = next(line for line in lines if line.split()[:1] == [str(i)] and len(line.split()) == 13)
        assert "AUTO" in row and f"{40.0 + i:.1f}" in row
    assert "enroute" in out and "STALE" not in out


def test_stale_vehicle_is_marked() -> None:
    out = text_of(snapshot(stale=True))
    row = next(line for line in out.splitlines() if "STALE" in line)
    assert row.split()[0] == "3" and "9.0s" in row


def test_plain_lines_when_not_a_terminal() -> None:
    buf = io.StringIO()
    with Dashboard(stream=buf, plain_every_s=10.0) as dash:
        dash.show(replace(snapshot(), elapsed_s=300.0))
        dash.show(FlightSnapshot(125.0, "enroute", snapshot().vehicles, (), elapsed_s=302.0))  # within 10 s: skipped
        dash.show(FlightSnapshot(140.0, "enroute", snapshot(True).vehicles, (), elapsed_s=316.0))
    out = buf.getvalue()
    assert out.count("phase=enroute") == 2
    assert "\x1b[" not in out  # no terminal escapes
    assert "uav 3" in out and "STALE" in out
    assert len(plain_lines(snapshot())) == 1 + 4 + 2


def test_plain_lines_come_periodically_in_every_phase_before_the_push() -> None:
    """Issue 11: t_s counts from the push, so before it the period must run on the flight's
    own clock (elapsed_s): arming, climbing, holding and aligning print every 10 s too."""
    buf = io.StringIO()
    phases = ["streams"] + ["arming"] * 30 + ["holding"] * 300 + ["aligning"] * 60
    with Dashboard(stream=buf, plain_every_s=10.0) as dash:
        for k, phase in enumerate(phases):  # one snapshot a second of the flight, t_s stays 0
            dash.show(replace(snapshot(), t_s=0.0, phase=phase, elapsed_s=float(k)))
    out = buf.getvalue()
    assert out.count("phase=arming") == 3  # at 1, 11, 21 s
    assert out.count("phase=holding") == 30
    assert out.count("phase=aligning") == 6
    assert out.count("phase=streams") == 1


def test_the_closest_pair_is_shown_and_marked_when_below_the_minimum():
    from gcs_planner.coordination import FlightSnapshot
    from gcs_planner.dashboard import plain_lines
    from gcs_planner.scenario import Separation
    from gcs_planner.separation import current

    minimum = Separation(horizontal_m=300.0, vertical_m=100.0)
    apart = current({1: (0.0, 0.0, 1000.0), 2: (50.0, 0.0, 1120.0), 3: (5000.0, 0.0, 1000.0)}, minimum)
    snap = FlightSnapshot(t_s=1.0, phase="enroute", vehicles=(), coalitions=(), closest=apart)
    line = plain_lines(snap)[-1]
    assert "UAV1-UAV2" in line and "50 m apart" in line and "120 m above" in line and "BELOW" not in line
    close = current({1: (0.0, 0.0, 1000.0), 2: (50.0, 0.0, 1040.0)}, minimum)
    assert "BELOW THE MINIMUM" in plain_lines(FlightSnapshot(1.0, "enroute", (), (), closest=close))[-1]
