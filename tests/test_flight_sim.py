"""Whole flights in one process on one simulated clock: the ground station's loop and
machines against the mock fleet through an in-memory, seeded lossy pipe (tests/harness).

Deterministic: the same run gives the same result every time, so the bounds here are
close to what the flights measure (bench/flight.py carries the figures). Each flight is
several simulated minutes and takes a few seconds of CPU.
"""

from __future__ import annotations

import io
from dataclasses import replace

import pytest

from gcs_planner.dashboard import Dashboard
from gcs_planner.flight import REACH_SLACK_S, FlightError, FlightInterrupted, reach_budget_s
from gcs_planner.plan import plan_mission
from gcs_planner.runner import fly
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import upload_plan
from sitl_mock import Mode
from sitl_mock.fleet import Fleet
from sitl_mock.link import FaultModel

from .harness import SimWorld

pytestmark = pytest.mark.slow  # whole flights: seconds each (the quick subset skips them)

#: With correction, every coalition of these flights arrives within (measured: < 0.01 s).
SPREAD_BOUND_S = 0.1
#: With correction, each coalition arrives this close to its planned TOT (measured: < 0.03 s).
ON_TOT_S = 0.5
#: Without correction (the aligned push and a plan made for the wind only).
OPEN_LOOP_BOUND_S = 1.0


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_scenario(), solver="exact")


def sim_flight(plan, *, wind=(0.0, 0.0), loss=0.0, loss_seed=1, airborne=True, fleet_scenario=None,
               step_s=0.2, fleet_step_s=None, on_snapshot=None, snapshot_every_s=1.0, fleet_options=None,
               upload_options=None, loiter_until_flown=False, **fly_options):
    """Upload and fly ``plan`` on a fresh in-process fleet; (report, truth, missions, world).

    ``step_s`` is the ground station's loop step (the harness's wait), ``fleet_step_s`` the
    mock's physics step (default the same). An airborne fleet flies straight on (CRUISE)
    until the flight sets AUTO; with ``loiter_until_flown`` it circles where it is (LOITER,
    once booted) instead, as an operator would leave it while the missions upload."""
    boot_s = 2.0
    fleet = Fleet(scenario=fleet_scenario or plan.scenario, realtime=False, boot_s=boot_s, wind=wind,
                  airborne=airborne, step_s=fleet_step_s or step_s, **(fleet_options or {}))
    world = SimWorld(fleet, faults=FaultModel(loss=loss, seed=loss_seed), step_s=step_s)
    if loiter_until_flown:
        world.at(boot_s + fleet.step_s, lambda: [ap.set_mode(Mode.LOITER) for ap in fleet.autopilots.values()])
    links = world.open_links()
    reports = upload_plan(plan, links, options=upload_options)
    assert all(r.verified for r in reports), [r.error for r in reports]
    by_id = {lk.vehicle_id: lk for lk in links}
    missions = {r.vehicle_id: r.mission for r in reports}
    fly_options.setdefault("stream_hz", 2.0)
    report = fly(plan, by_id, missions, on_snapshot=on_snapshot, snapshot_every_s=snapshot_every_s, **fly_options)
    return report, fleet.snapshots(), missions, world


def check_against_truth(report, truth, missions, abs_s=1.0):
    """The measured arrival agrees with the mock's own record of reaching the target, both on
    the vehicle's clock (the mock's is its acceptance radius, some tenths of a second before
    the closest approach the ground station measures)."""
    for vid, a in report.arrival_s.items():
        s, m = truth[vid], missions[vid]
        assert report.origin_s[vid] + a == pytest.approx(s.reached_at[m.target_seq], abs=abs_s), vid


def paper_flight(plan, loss_seed: int = 1, on_snapshot=None):
    """Issue 13's flight: 4 vehicles, the still-air plan, 8 m/s wind from the west the plan
    was not told of, 20 % of datagrams lost each way (``loss_seed``), telemetry at 1 Hz, the
    mock's physics in 0.5 s steps and the ground station's loop in 0.25 s steps, the vehicles
    circling where they are while the missions upload (bench/flight.py ``--loss-seeds`` flies
    it over many seeds)."""
    return sim_flight(plan, wind=(8.0, 0.0), loss=0.2, loss_seed=loss_seed, step_s=0.25, fleet_step_s=0.5,
                      stream_hz=1.0, on_snapshot=on_snapshot, snapshot_every_s=30.0, loiter_until_flown=True)


def test_the_paper_flight_in_8_mps_wind_with_20_percent_loss_arrives_together(plan) -> None:
    """The correction (wind from telemetry) keeps every coalition together, at its TOT."""
    snaps: list = []
    report, truth, missions, world = paper_flight(plan, on_snapshot=snaps.append)
    assert len(report.coalitions) == 2
    for tid, ids, tot, spread in report.coalitions:
        assert len(ids) == 2
        assert spread is not None and spread <= SPREAD_BOUND_S, (tid, spread)
        # at the planned TOT: no lost airspeed command made it learn a floor it does not have
        assert all(report.arrival_s[v] == pytest.approx(tot, abs=ON_TOT_S) for v in ids), (tid, report.arrival_s)
    check_against_truth(report, truth, missions)
    assert {"streams", "arming", "holding", "aligning", "start", "enroute", "done"} <= {s.phase for s in snaps}
    assert world.t > 600  # simulated seconds flown (the TOTs are about 600 s)


def test_coalitions_arrive_together_with_correction_in_wind_from_the_north(plan) -> None:
    report, truth, missions, _ = sim_flight(plan, wind=(0.0, -8.0), stream_hz=1.0)
    for tid, _ids, _tot, spread in report.coalitions:
        assert spread is not None and spread <= SPREAD_BOUND_S, (tid, spread)
    check_against_truth(report, truth, missions)
    d = report.to_dict()
    assert {v["id"] for v in d["vehicles"]} == {1, 2, 3, 4}
    assert all("spread_s" in t for t in d["targets"])
    # the separation actually flown keeps the plan's promise: coalition members meet over their
    # target, each on its own altitude layer (the tracking tolerance: 10 % of the minimum)
    flown, planned = d["separation"]["flown"], d["separation"]["planned"]
    assert planned is not None and planned["margin"] >= 1.0
    assert flown is not None and flown["margin"] >= 0.9, flown
    assert flown["horizontal_m"] < plan.scenario.separation.horizontal_m  # they did come close ...
    assert flown["vertical_m"] >= 0.9 * plan.scenario.separation.vertical_m  # ... one above the other


@pytest.mark.parametrize(("wind", "hold_s"), [((0.0, 0.0), 0.0), ((0.0, 8.0), 23.0)], ids=["still", "south-8"])
def test_without_correction_the_aligned_push_and_a_wind_plan_keep_them_together(wind, hold_s) -> None:
    """No correction: every vehicle leaves its hold at its start point at the push, and the
    plan (made for the wind) carries the airspeeds that hold the planned ground speeds."""
    planned = plan_mission(load_scenario(), solver="exact", wind_en=wind)
    report, truth, missions, _ = sim_flight(planned, wind=wind, correct=False, start_delay_s=hold_s,
                                            stream_hz=1.0)
    assert not report.correcting
    for tid, ids, tot, spread in report.coalitions:
        assert spread is not None and spread <= OPEN_LOOP_BOUND_S, (tid, spread)
        for vid in ids:
            s, m = truth[vid], missions[vid]
            # the start point (again, right after the speed command) is reached at the push
            assert s.reached_at[m.speed_seq + 1] - s.reached_at[m.speed_seq] <= 0.5
            assert report.arrival_s[vid] == pytest.approx(tot, abs=5.0)


#: PX4's SIH airplane as the mock flies it: on its hold circle it flies 0.7 of each commanded
#: change about 11.3 m/s (commanded 10.55 / 12 / 13: about 10.8 / 11.8 / 12.5), tops out at
#: 13.7 and is slow to accelerate (docs/px4.md).
SIH_LIKE = {"top_airspeed": 13.7, "orbit_airspeed_centre": 11.3, "orbit_airspeed_gain": 0.7,
            "airspeed_tau_s": 4.0}


def test_vehicles_that_do_not_fly_their_commanded_hold_airspeed_still_arrive_together() -> None:
    """The push is planned on what each vehicle is seen to fly (coordination.AirspeedReach),
    and its hold trims are commanded with its bias taken off."""
    from gcs_planner.upload import UploadOptions

    sih = plan_mission(load_scenario("px4-sih-4v2t"), solver="exact", reserve=0.3)
    report, truth, missions, _ = sim_flight(sih, fleet_options={"identity": "px4", "airframe": SIH_LIKE},
                                            upload_options=UploadOptions(allow_no_landing=True))
    assert len(report.coalitions) == 2
    for tid, _ids, _tot, spread in report.coalitions:
        assert spread is not None and spread <= SPREAD_BOUND_S, (tid, spread)
    check_against_truth(report, truth, missions)


@pytest.mark.parametrize(("top", "bias", "late_s"), [(12.5, -0.5, ON_TOT_S), (12.2, -0.8, 4.0)])
def test_vehicles_that_fly_short_of_every_command_still_arrive_together_on_time(top, bias, late_s) -> None:
    """PX4's SIH airplane en route flew 0.2-0.4 m/s short of its commands, and its top speed
    is short of the window's: here 0.5 short and 12.5 at most, where the coalition's faster
    member is planned at 12.25. The flight learns the bias en route (against the moving
    command, coordination.EN_ROUTE_RESPONSE_TAU_S) and commands it away; without that the
    faster member's timing stopped at what it flew (11.9, a ceiling that was a bias) and it
    was commanded only that: spreads 0.56 and 1.62 s, 9-12 s late. At 12.2 m/s at most the
    faster member cannot make its TOT (12.25): the coalition's arrival moves, together."""
    from gcs_planner.upload import UploadOptions

    sih = plan_mission(load_scenario("px4-sih-4v2t"), solver="exact", reserve=0.3)
    short = {**SIH_LIKE, "top_airspeed": top, "airspeed_bias": bias}
    report, truth, missions, _ = sim_flight(sih, fleet_options={"identity": "px4", "airframe": short},
                                            upload_options=UploadOptions(allow_no_landing=True))
    for tid, _ids, tot, spread in report.coalitions:
        assert spread is not None and spread <= SPREAD_BOUND_S, (tid, spread)
        assert all(abs(report.arrival_s[v] - tot) <= late_s for v in _ids), (tid, report.arrival_s)
    check_against_truth(report, truth, missions)


def test_a_vehicle_that_vanishes_mid_flight_is_shown_stale_and_followed_again(plan) -> None:
    fleet_ref: list = []
    snaps: list = []
    silent: list[float] = []

    def on_snapshot(snap):
        snaps.append(snap)
        fleet = fleet_ref[0]
        if snap.phase == "enroute" and snap.t_s > 100 and not silent:
            silent.append(snap.t_s)
            fleet.silence(2)
        elif silent and snap.t_s > silent[0] + 20:
            fleet.resume(2)

    original = Fleet.__init__

    def remember(self, *a, **kw):  # the fleet sim_flight makes, for the callback
        original(self, *a, **kw)
        fleet_ref.append(self)

    mp = pytest.MonkeyPatch()
    mp.setattr(Fleet, "__init__", remember)
    try:
        report, *_ = sim_flight(plan, on_snapshot=on_snapshot, stream_hz=1.0)
    finally:
        mp.undo()
    stale = [s for s in snaps if s.phase == "enroute" and next(v for v in s.vehicles if v.id == 2).stale]
    assert stale, "vehicle 2's row was never shown stale while it was silent"
    assert all(a is not None for a in report.arrival_s.values()), report.arrival_s
    assert all(spread is not None and spread <= 1.0 for *_, spread in report.coalitions)


def test_ctrl_c_tells_every_vehicle_to_loiter(plan) -> None:
    fleet = Fleet(scenario=plan.scenario, realtime=False, boot_s=1.0, airborne=True, step_s=0.2)
    world = SimWorld(fleet, step_s=0.2)
    links = world.open_links()
    reports = upload_plan(plan, links)
    by_id = {lk.vehicle_id: lk for lk in links}

    def operator(snap):
        if snap.phase == "enroute" and snap.t_s > 30:
            raise KeyboardInterrupt

    with pytest.raises(FlightInterrupted, match="LOITER"):
        fly(plan, by_id, {r.vehicle_id: r.mission for r in reports}, on_snapshot=operator, stream_hz=2.0)
    loop = links[0].loop
    assert loop.run_until(lambda: all(s.mode is Mode.LOITER for s in fleet.snapshots().values()), 5.0)


# ------------------------------------------------------------ reaching the start (issue 11)


def far_from_start(plan, vid: int, east_m: float):
    """The scenario with vehicle ``vid`` standing ``east_m`` metres off its planned start."""
    sc = plan.scenario
    return replace(sc, vehicles=tuple(replace(v, x=v.x - east_m) if v.id == vid else v for v in sc.vehicles))


def test_a_vehicle_far_from_its_start_is_given_the_time_its_distance_takes(plan) -> None:
    """Take off 8 km west of the start: far more than the old fixed 120 s (at any speedup),
    and no failure, because the limit follows from the distance, the climb and the speeds.
    The plain dashboard prints all along (issue 11: it froze at t=0.0s phase=streams)."""
    out = io.StringIO()
    dash = Dashboard(stream=out, plain_every_s=30.0)
    phases_at: dict[str, float] = {}

    def on_snapshot(snap):
        phases_at.setdefault(snap.phase, snap.elapsed_s)
        dash.show(snap)

    report, *_ = sim_flight(plan, airborne=False, fleet_scenario=far_from_start(plan, 1, 8000.0),
                            correct=False, on_snapshot=on_snapshot, stream_hz=1.0)
    assert all(a is not None for a in report.arrival_s.values())
    assert phases_at["aligning"] - phases_at["holding"] > 150.0  # 8 km: past the old fixed 120 s
    text = out.getvalue()
    assert text.count("phase=holding") >= (phases_at["aligning"] - phases_at["holding"]) // 30 - 1
    assert text.count("phase=arming") >= 1 and text.count("phase=aligning") >= 2


def test_a_vehicle_that_stops_closing_on_its_start_fails_with_the_reason(plan) -> None:
    """One that loiters elsewhere is failed once past its budget and no closer for a while."""
    fleet_ref: list = []

    def on_snapshot(snap):
        if snap.phase == "holding" and fleet_ref:
            ap = fleet_ref.pop().autopilots[1]
            ap.set_mode(Mode.LOITER)  # the vehicle stops flying its mission where it is

    original = Fleet.__init__

    def remember(self, *a, **kw):
        original(self, *a, **kw)
        fleet_ref.append(self)

    mp = pytest.MonkeyPatch()
    mp.setattr(Fleet, "__init__", remember)
    try:
        with pytest.raises(FlightError, match="did not reach its start loiter") as err:
            sim_flight(plan, airborne=False, fleet_scenario=far_from_start(plan, 1, 3000.0),
                       correct=False, on_snapshot=on_snapshot, stream_hz=1.0)
    finally:
        mp.undo()
    assert err.value.vehicle_id == 1 and "no closer for 60 s" in err.value.reason


def test_the_budget_grows_with_distance_and_climb() -> None:
    assert reach_budget_s(0.0, 0.0, 30.0) == REACH_SLACK_S
    assert reach_budget_s(6000.0, 0.0, 30.0) == pytest.approx(REACH_SLACK_S + 1.5 * 200.0)
    assert reach_budget_s(0.0, 1000.0, 30.0) > reach_budget_s(0.0, 100.0, 30.0)


def test_monitor_attaches_to_vehicles_already_flying_and_follows_them_to_arrival(plan) -> None:
    """``gcs-plan monitor``: a second ground station attaches mid-flight (time counts from
    the vehicles' progress) and reports every arrival."""
    fleet = Fleet(scenario=plan.scenario, realtime=False, boot_s=1.0, airborne=True, step_s=0.2)
    world = SimWorld(fleet, step_s=0.2)
    links = world.open_links()
    reports = upload_plan(plan, links)
    by_id = {lk.vehicle_id: lk for lk in links}
    missions = {r.vehicle_id: r.mission for r in reports}

    class Leave(Exception):
        pass

    def leave(snap):  # the first ground station goes away once they are under way
        if snap.phase == "enroute" and snap.t_s > 120:
            raise Leave

    with pytest.raises(Leave):
        fly(plan, by_id, missions, on_snapshot=leave, stream_hz=2.0)
    assert all(s.mode is Mode.AUTO for s in fleet.snapshots().values())
    report = fly(plan, by_id, missions, attach=True, correct=False, stream_hz=2.0)
    assert all(a is not None and a > 120 for a in report.arrival_s.values()), report.arrival_s
    # attached, each vehicle's clock origin is estimated from its progress at its planned
    # speed (not the push it never saw), so the spreads are estimates: a few seconds
    for _tid, ids, tot, spread in report.coalitions:
        assert spread is not None and spread <= 5.0
        assert all(abs(report.arrival_s[v] - tot) < 30 for v in ids)
