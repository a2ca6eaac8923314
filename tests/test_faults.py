"""Faults on the link (issue 7): a vehicle that vanishes and returns mid-upload and
mid-flight, 30 % loss with reordering, 500 ms latency; against the mock fleet.

The rule checked after every upload: a "verified" vehicle holds exactly the plan (read from
the mock's own storage, not through our download), and a vehicle whose stored mission is
neither the old one, nor the new one, nor empty, was reported as holding an invalid mission.

Every socket is on 127.0.0.1; every wait is bounded; fleets and links are closed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import pytest

from gcs_planner.link import LinkError, open_links
from gcs_planner.mission import Autopilot, MissionItem, vehicle_mission
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import MissionInvalidError, upload_plan, verified_upload

from .fleet_items import synthetic_items
from .ports import free_base_port

Fleet = pytest.importorskip("sitl_mock.fleet").Fleet
from sitl_mock.link import FaultModel  # noqa: E402

pytestmark = pytest.mark.slow
#: 20 ms each way: a 60-item upload takes about 2.5 s, so "silent from item N" lands near N
SLOW = FaultModel(latency_s=0.02)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None)


def _key(items: Sequence[MissionItem], autopilot: Autopilot) -> list[tuple]:
    """What must match, item by item (ArduPilot keeps its own home as item 0)."""
    skip = 1 if autopilot.home_item else 0
    return [(i.command, i.frame, i.x, i.y, i.z, i.param1, i.param2, i.param3, i.param4) for i in items[skip:]]


def holds(fleet, vid: int, items: Sequence[MissionItem], autopilot: Autopilot = Autopilot.ARDUPILOT) -> bool:
    got = fleet.vehicle(vid).mission
    stored = [autopilot.stored(i) for i in items]  # as the autopilot keeps them (float-twin frames)
    return len(got) == len(items) and _key(got, autopilot) == _key(stored, autopilot)


def check_upload_outcome(fleet, vid: int, new: Sequence[MissionItem], old: Sequence[MissionItem],
                         result: object, autopilot: Autopilot = Autopilot.ARDUPILOT) -> str:
    """The issue's rule for one upload; returns 'verified' / 'failed' / 'invalid'."""
    if not isinstance(result, Exception):
        assert holds(fleet, vid, new, autopilot), f"vehicle {vid}: verified but it holds something else"
        return "verified"
    assert isinstance(result, LinkError) and result.vehicle_id == vid and result.reason
    intact = holds(fleet, vid, old, autopilot) or len(fleet.vehicle(vid).mission) == 0
    if not intact and not holds(fleet, vid, new, autopilot):
        assert isinstance(result, MissionInvalidError) and "mission is now invalid" in result.reason, (
            f"vehicle {vid} holds a mixed mission but the error does not say so: {result.reason}")
    return "invalid" if isinstance(result, MissionInvalidError) else "failed"


def _upload(link, items, progress=None):
    try:
        return verified_upload(link, items, progress=progress)
    except LinkError as err:
        return err


def _upload_with_dropout(fleet, link, items, at_item: int, silent_s: float):
    """Upload ``items`` to vehicle 1, silencing it from item ``at_item`` for ``silent_s``.

    Returns (result, wall seconds the upload took, the resume timer or None if never silenced).
    """
    timers: list[threading.Timer] = []

    def progress(phase, done, total):
        if phase == "upload" and done >= at_item and not timers:
            fleet.silence(1)
            timers.append(threading.Timer(silent_s, fleet.resume, (1,)))
            timers[0].start()

    t0 = time.monotonic()
    result = _upload(link, items, progress)
    return result, time.monotonic() - t0, (timers[0] if timers else None)


def _links(fleet, ids):
    links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in ids], timeout_s=20)
    for lk in links:
        assert lk.wait_ready(20)
    return links


# ------------------------------------------------------------------ vanishing mid-upload


@pytest.mark.timeout(40)
def test_a_vehicle_that_vanishes_and_returns_mid_upload_is_verified(scenario):
    """Silent for 3 s (under the 9 s give-up) from item 20 of 60: the upload carries on."""
    old, new = synthetic_items(60, scenario.origin), synthetic_items(60, scenario.origin, salt=40)
    with Fleet(vehicles=1, base_port=free_base_port(1), speedup=20, boot_s=0, faults=SLOW) as fleet:
        links = _links(fleet, (1,))
        timer = None
        try:
            assert not isinstance(_upload(links[0], old), Exception)
            result, took, timer = _upload_with_dropout(fleet, links[0], new, at_item=20, silent_s=3.0)
        finally:
            if timer is not None:
                timer.cancel()
            fleet.resume(1)
            for lk in links:
                lk.close()
        assert timer is not None, "the vehicle was never silenced"
        assert check_upload_outcome(fleet, 1, new, old, result) == "verified"
        assert 3.0 <= took < 3.0 + 10.0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("identity", ["ardupilot", "px4"])
def test_a_vehicle_gone_past_the_give_up_is_reported_and_its_mission_never_silently_mixed(scenario, identity):
    """Silent from item 25 of 60 for 11 s: the upload fails after its 9 s silence. In place
    (ArduPilot) the vehicle now holds new items then old ones: the error says the mission is
    invalid. Atomic (PX4) keeps the old mission and says nothing of the kind. Once back, a
    new upload verifies."""
    ap = Autopilot(identity)
    old = synthetic_items(60, scenario.origin, ap)
    new = synthetic_items(60, scenario.origin, ap, salt=40)
    with Fleet(vehicles=1, base_port=free_base_port(1), speedup=20, boot_s=0, identity=identity,
               faults=SLOW) as fleet:
        links = _links(fleet, (1,))
        timer = None
        try:
            assert not isinstance(_upload(links[0], old), Exception)
            result, took, timer = _upload_with_dropout(fleet, links[0], new, at_item=25, silent_s=11.0)
            assert timer is not None and timer.finished.wait(15)  # the vehicle is back
            outcome = check_upload_outcome(fleet, 1, new, old, result, ap)
            if identity == "ardupilot":
                assert outcome == "invalid" and "do not start it" in result.reason
                assert not holds(fleet, 1, old, ap) and not holds(fleet, 1, new, ap)  # really mixed
            else:
                assert outcome == "failed" and "invalid" not in result.reason
                assert "keeps its previous mission" in result.reason
                assert holds(fleet, 1, old, ap)  # PX4: the old mission stays until a new one completes
            assert took < 9.0 + 3.0 + 2.0  # the documented bound: 9 s silence, 3 s clearing
            again = _upload(links[0], new)
        finally:
            if timer is not None:
                timer.cancel()
            fleet.resume(1)
            for lk in links:
                lk.close()
        assert check_upload_outcome(fleet, 1, new, old, again, ap) == "verified", str(again)


# ------------------------------------------------------------------ loss, reordering, latency


def _concurrent(fleet, ids, items):
    links = _links(fleet, ids)
    try:
        with ThreadPoolExecutor(len(links)) as pool:
            return dict(zip(ids, pool.map(lambda lk: _upload(lk, items), links), strict=True))
    finally:
        for lk in links:
            lk.close()


@pytest.mark.timeout(60)
def test_30_percent_loss_with_reordering_and_duplicates(scenario):
    """Each lost request costs the vehicle's 1 s re-request timer (ArduPilot's): 12 items
    each way take 10-20 s at 30 % loss."""
    items = synthetic_items(12, scenario.origin)
    faults = FaultModel(loss=0.3, reorder=0.3, duplicate=0.05, seed=11)
    with Fleet(vehicles=2, base_port=free_base_port(2), speedup=20, boot_s=0, faults=faults) as fleet:
        results = _concurrent(fleet, (1, 2), items)
        stats = [fleet._endpoints[k].inbound for k in (1, 2)]
        assert all(s.dropped > 0 and s.reordered > 0 for s in stats)  # the faults were real
        outcomes = [check_upload_outcome(fleet, k, items, [], results[k]) for k in (1, 2)]
    assert outcomes == ["verified", "verified"], [str(r) for r in results.values()]
    assert all(r > 0 for r in results.values())  # resends happened


@pytest.mark.timeout(60)
def test_500_ms_latency_each_way(scenario):
    """A one-second round trip: every exchange waits for it, re-sends stay harmless."""
    items = synthetic_items(6, scenario.origin)
    with Fleet(vehicles=2, base_port=free_base_port(2), speedup=20, boot_s=0,
               faults=FaultModel(latency_s=0.5)) as fleet:
        t0 = time.monotonic()
        results = _concurrent(fleet, (1, 2), items)
        took = time.monotonic() - t0
        outcomes = [check_upload_outcome(fleet, k, items, [], results[k]) for k in (1, 2)]
    assert outcomes == ["verified", "verified"], [str(r) for r in results.values()]
    assert took > 2 * 6 * 1.0  # the latency was real: at least one round trip per item each way


# ------------------------------------------------------------------ vanishing mid-flight


@pytest.mark.timeout(90)
def test_a_vehicle_that_vanishes_mid_flight_is_shown_stale_and_followed_again(scenario):
    from gcs_planner.flight import Flight

    plan = plan_mission(scenario, solver="exact")
    snaps = []
    silenced: list[float] = []
    with Fleet(scenario=scenario, base_port=free_base_port(4), speedup=60, boot_s=1.0) as fleet:
        links = open_links([f"udpout:127.0.0.1:{fleet.port(v.id)}" for v in scenario.vehicles])
        timer: threading.Timer | None = None
        try:
            reports = upload_plan(plan, links)
            assert all(r.verified for r in reports), [r.error for r in reports]
            by_id = {lk.vehicle_id: lk for lk in links}
            missions = {r.vehicle_id: vehicle_mission(plan, r.vehicle_id, Autopilot(r.autopilot),
                                                      on_ground=by_id[r.vehicle_id].on_ground) for r in reports}

            def on_snapshot(snap):
                nonlocal timer
                snaps.append(snap)
                if snap.phase == "enroute" and not silenced:
                    silenced.append(time.monotonic())
                    fleet.silence(2)
                    timer = threading.Timer(3.0, fleet.resume, (2,))
                    timer.start()

            report = Flight(plan, by_id, missions, on_snapshot=on_snapshot).run()
        finally:
            if timer is not None:
                timer.cancel()
            fleet.resume(2)
            for lk in links:
                lk.close()
    assert silenced
    stale = [s for s in snaps if s.phase == "enroute" and next(v for v in s.vehicles if v.id == 2).stale]
    assert stale, "vehicle 2's row was never shown stale while it was silent"
    assert all(a is not None for a in report.arrival_s.values()), report.arrival_s
    assert all(spread is not None for *_, spread in report.coalitions)
