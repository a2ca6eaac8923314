"""Faults on the link (issue 7) on the simulated clock: a vehicle that vanishes and returns
mid-upload, one gone past the give-up, loss with reordering and duplicates, latency, four
long uploads at 20 % loss, a vehicle that stops answering while the others go on.

The ground station's loop and the mock fleet run in one process (tests/harness): every
duration below is the protocol's own time, exact and the same on every run, so the
documented bounds (9 s of silence, 3 s clearing) are asserted as they are documented.
The rule checked after every upload is test_faults.py's: "verified" means the vehicle holds
exactly the plan (read from the mock's own storage), and a mixed mission is reported so.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link import LinkError
from gcs_planner.mission import Autopilot
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import verified_upload, verified_upload_task
from sitl_mock.fleet import Fleet
from sitl_mock.link import FaultModel

from .fleet_items import synthetic_items
from .harness import SimWorld
from .test_faults import check_upload_outcome, holds

#: 20 ms each way: a 60-item upload takes about 2.5 s, so "silent from item N" lands near N
SLOW = FaultModel(latency_s=0.02)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None)


def world_of(n: int, faults: FaultModel | None = None, **fleet_kw) -> tuple[SimWorld, list]:
    fleet = Fleet(vehicles=n, realtime=False, boot_s=0, step_s=0.05, **fleet_kw)
    world = SimWorld(fleet, faults=faults, step_s=0.025)
    links = world.open_links()
    for lk in links:
        assert lk.wait_ready(20)
    return world, links


def upload(link, items, progress=None):
    try:
        return verified_upload(link, items, progress=progress)
    except LinkError as err:
        return err


def upload_all(links, items, progress=None) -> list:
    """Every link's verified upload, all at once on the one loop (results or LinkErrors)."""

    def task(lk):
        try:
            return (yield from verified_upload_task(
                lk, items, progress=None if progress is None else (lambda p, d, t: progress(lk.vehicle_id, p, d, t))))
        except LinkError as err:
            return err

    return links[0].loop.run_tasks([task(lk) for lk in links])


def dropout(world: SimWorld, at_item: int, silent_s: float, log: list):
    """A progress callback that silences vehicle 1 from item ``at_item`` for ``silent_s``."""

    def progress(phase, done, total):
        if phase == "upload" and done >= at_item and not log:
            log.append(world.t)
            world.fleet.silence(1)
            world.at(world.t + silent_s, lambda: world.fleet.resume(1))

    return progress


# ------------------------------------------------------------------ vanishing mid-upload


def test_a_vehicle_that_vanishes_and_returns_mid_upload_is_verified(scenario):
    """Silent for 3 s (under the 9 s give-up) from item 20 of 60: the upload carries on."""
    old, new = synthetic_items(60, scenario.origin), synthetic_items(60, scenario.origin, salt=40)
    world, (link,) = world_of(1, SLOW)
    assert not isinstance(upload(link, old), Exception)
    silenced: list[float] = []
    t0 = world.t
    result = upload(link, new, dropout(world, 20, 3.0, silenced))
    took = world.t - t0
    assert silenced, "the vehicle was never silenced"
    assert check_upload_outcome(world.fleet, 1, new, old, result) == "verified"
    assert 3.0 <= took < 3.0 + 10.0


@pytest.mark.parametrize("identity", ["ardupilot", "px4"])
def test_a_vehicle_gone_past_the_give_up_is_reported_and_its_mission_never_silently_mixed(scenario, identity):
    """Silent from item 25 of 60 for 11 s: the upload fails after its 9 s silence. In place
    (ArduPilot) the vehicle now holds new items then old ones: the error says the mission is
    invalid. Atomic (PX4) keeps the old mission and says nothing of the kind. Once back, a
    new upload verifies."""
    ap = Autopilot(identity)
    old = synthetic_items(60, scenario.origin, ap)
    new = synthetic_items(60, scenario.origin, ap, salt=40)
    world, (link,) = world_of(1, SLOW, identity=identity)
    assert not isinstance(upload(link, old), Exception)
    silenced: list[float] = []
    result = upload(link, new, dropout(world, 25, 11.0, silenced))
    failed_at = world.t
    assert silenced
    outcome = check_upload_outcome(world.fleet, 1, new, old, result, ap)
    if identity == "ardupilot":
        assert outcome == "invalid" and "do not start it" in result.reason
        assert not holds(world.fleet, 1, old, ap) and not holds(world.fleet, 1, new, ap)  # really mixed
    else:
        assert outcome == "failed" and "invalid" not in result.reason
        assert holds(world.fleet, 1, old, ap)  # PX4: the old mission stays until a new one completes
    # the documented bound, exactly: 9 s of silence, then at most 3 s trying to clear
    assert 9.0 <= failed_at - silenced[0] <= 9.0 + 3.0 + 0.1
    link.loop.run_until(lambda: world.t >= silenced[0] + 11.0)  # the vehicle is back
    assert check_upload_outcome(world.fleet, 1, new, old, upload(link, new), ap) == "verified"


# ------------------------------------------------------------------ loss, reordering, latency


def test_30_percent_loss_with_reordering_and_duplicates(scenario):
    items = synthetic_items(12, scenario.origin)
    world, links = world_of(2, FaultModel(loss=0.3, reorder=0.3, duplicate=0.05, seed=11))
    results = upload_all(links, items)
    stats = world.line_stats()
    assert stats["dropped"] > 0 and stats["reordered"] > 0 and stats["duplicated"] > 0  # the faults were real
    outcomes = [check_upload_outcome(world.fleet, k, items, [], r) for k, r in zip((1, 2), results, strict=True)]
    assert outcomes == ["verified", "verified"], [str(r) for r in results]
    assert all(r > 0 for r in results)  # resends happened


def test_500_ms_latency_each_way(scenario):
    """A one-second round trip: every exchange waits for it, re-sends stay harmless."""
    items = synthetic_items(6, scenario.origin)
    world, links = world_of(2, FaultModel(latency_s=0.5))
    t0 = world.t
    results = upload_all(links, items)
    took = world.t - t0
    outcomes = [check_upload_outcome(world.fleet, k, items, [], r) for k, r in zip((1, 2), results, strict=True)]
    assert outcomes == ["verified", "verified"], [str(r) for r in results]
    assert took > 2 * 6 * 1.0  # at least one round trip per item each way


@pytest.mark.parametrize("n_items", [50, pytest.param(300, marks=pytest.mark.slow)])
def test_four_concurrent_uploads_verify_at_20_percent_loss(scenario, n_items):
    """At 20 % loss each lost request costs the vehicle's own 1 s re-request timer (ArduPilot's,
    which the mock follows): 50 items take about 30 s, 300 items about 150 s (docs/upload.md)."""
    items = synthetic_items(n_items, scenario.origin)
    world, links = world_of(4, FaultModel(loss=0.2, seed=7))
    t0 = world.t
    results = upload_all(links, items)
    assert all(isinstance(r, int) for r in results), results  # int: resends; else a LinkError
    assert all(r > 0 for r in results)  # the loss was real
    for k in (1, 2, 3, 4):
        got = list(world.fleet.autopilots[k].server.items)
        assert [(g.x, g.y, g.z) for g in got[1:]] == [(i.x, i.y, i.z) for i in items[1:]]
    print(f"\n{n_items} items x 4 at 20 % loss: {world.t - t0:.1f} s of protocol time")


def test_the_same_lossy_run_gives_the_same_result(scenario):
    """Deterministic: the loss, the fleet and the ground station all run on the seeded clock
    (a whole flight is as deterministic; this is the cheap check)."""

    def run():
        world, links = world_of(4, FaultModel(loss=0.2, reorder=0.1, seed=5))
        results = upload_all(links, synthetic_items(30, scenario.origin))
        return results, world.t, world.line_stats()

    assert run() == run()


def test_a_vehicle_that_stops_answering_fails_within_the_timeout_while_the_others_verify(scenario):
    items = synthetic_items(300, scenario.origin)
    world, links = world_of(4)
    silenced: list[float] = []

    def progress(vid, phase, done, total):
        if vid == 2 and phase == "upload" and done >= 100 and not silenced:
            world.fleet.silence(2)
            silenced.append(world.t)

    failed: dict[int, float] = {}

    def task(lk):
        try:
            return (yield from verified_upload_task(lk, items, progress=lambda p, d, t: progress(lk.vehicle_id, p, d, t)))
        except LinkError as err:
            failed[lk.vehicle_id] = world.t
            return err

    results = links[0].loop.run_tasks([task(lk) for lk in links])
    assert silenced
    err = results[1]
    assert isinstance(err, LinkError) and err.vehicle_id == 2
    assert "no answer to the mission upload for 9 s" in err.reason
    assert "mission is now invalid" in err.reason and "do not start it" in err.reason
    assert str(err).startswith("vehicle 2: ")
    # documented bound: 9 s of silence, plus at most 3 s trying to clear the invalid mission
    assert 9.0 <= failed[2] - silenced[0] <= 9.0 + 3.0 + 0.1
    assert all(isinstance(r, int) for i, r in enumerate(results) if i != 1), results


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [500, 2000])
def test_a_spoofing_flood_cannot_starve_a_signed_upload(scenario, rate_hz):
    """Issue 13: one of five signed uploads once failed over UDP while a peer spoofed the
    vehicle at 500 Hz. On the simulated clock the flood (unsigned frames claiming the
    vehicle's id, and garbage) is delivered in full between the vehicle's answers, at four
    times that rate too: every upload verifies, so the protocol side cannot be starved (over
    UDP only a ground station out of CPU could drop answers, and it reads every link each
    step, a bounded batch at a time)."""
    import random

    from gcs_planner.link import SigningKey
    from tests.link.hostile import random_datagram

    key = SigningKey(bytes(range(32)))
    fleet = Fleet(vehicles=1, realtime=False, boot_s=0, signing_key=key.secret)
    world = SimWorld(fleet, faults=FaultModel(loss=0.1, seed=3), step_s=0.025)
    (link,) = world.open_links(signing_key=key)
    rng = random.Random(5)
    per_step = rate_hz * world.step_s

    def flood():
        for _ in range(int(per_step)):
            world.pipes[1].deliver(random_datagram(rng, (1, 1, 250)))
        world.at(world.t + world.step_s, flood)

    world.at(world.step_s, flood)
    for n in (5, 12, 25, 8, 30):
        items = synthetic_items(n, scenario.origin)
        assert not isinstance(upload(link, items), Exception)
        assert holds(world.fleet, 1, items)
    assert link.signing.good > 0 and link.signing.unsigned_refused > 100


def test_px4_busy_sending_its_list_to_another_ground_station_is_waited_out_not_failed(scenario):
    """PX4 answers MISSION_COUNT with MAV_MISSION_ERROR while it is still sending its list to
    someone (another ground station's download it never finished) until its 5 s protocol
    timeout: the upload is tried again after PX4_BUSY_WAIT_S and verifies."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from gcs_planner.upload import PX4_BUSY_WAIT_S
    from sitl_mock.mission_server import ServerOutcome

    world, links = world_of(1, identity="px4")
    items = synthetic_items(20, scenario.origin, Autopilot.PX4)
    assert not isinstance(upload(links[0], items), LinkError)  # something to list
    other = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)  # a second ground station
    world.fleet.exchange(1, [other.mission_request_list_encode(1, 1).pack(other)], world.t)
    phases, t0 = [], world.t
    result = upload(links[0], items, progress=lambda p, d, t: phases.append(p))
    assert not isinstance(result, LinkError), result
    assert "busy" in phases and world.t - t0 >= PX4_BUSY_WAIT_S
    assert world.fleet.autopilots[1].server.outcomes.count(ServerOutcome.UPLOAD_REFUSED) == 1
    assert holds(world.fleet, 1, items, Autopilot.PX4)


# ------------------------------------------------------------------ every first message lost

def drop_up(world: SimWorld, vehicle_id: int, msg_id: int, count: int | None) -> list[float]:
    """Lose the first ``count`` (None: every) datagram of MAVLink message ``msg_id`` sent up to
    ``vehicle_id``; returns the times of those sent (lost or not)."""
    line, sent = world._up[vehicle_id], []
    push = line.push

    def lossy(datagram, now):
        if datagram[0] == 0xFD and int.from_bytes(datagram[7:10], "little") == msg_id:
            sent.append(now)
            if count is None or len(sent) <= count:
                return
        push(datagram, now)

    line.push = lossy
    return sent


@pytest.mark.parametrize("what", ["MISSION_COUNT", "MISSION_REQUEST_LIST"])
def test_a_transfer_whose_first_message_is_lost_six_times_is_tried_once_more_while_the_vehicle_is_heard(
        scenario, what):
    """Six tries over the 9 s give-up all fail once in 500 transfers at 20 % loss each way
    (seen in the paper flight): with the vehicle's heartbeat still coming, the upload (or the
    verifying download) starts again once, and verifies."""
    items = synthetic_items(8, scenario.origin)
    world, (link,) = world_of(1)
    sent = drop_up(world, 1, getattr(mavlink, f"MAVLINK_MSG_ID_{what}"), 6)
    result = upload(link, items)
    assert check_upload_outcome(world.fleet, 1, items, [], result) == "verified", result
    assert len(sent) >= 7  # the six lost, then the next try's


def test_a_vehicle_that_never_answers_a_download_fails_after_the_second(scenario):
    items = synthetic_items(8, scenario.origin)
    world, (link,) = world_of(1)
    sent = drop_up(world, 1, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, None)
    t0 = world.t
    result = upload(link, items)
    assert isinstance(result, LinkError) and "no answer to the mission download for 9 s" in result.reason
    assert len(sent) == 12 and 18.0 <= world.t - t0 < 18.0 + 2.0  # two downloads of six tries
