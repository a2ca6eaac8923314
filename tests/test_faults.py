"""Faults on the link (issue 7) over real UDP: 15 % loss with reordering and duplicates,
applied by the mock fleet's own endpoints. The other faults (vanishing mid-upload and
mid-flight, past the give-up, latency, long lossy uploads) run on the simulated clock in
test_faults_sim.py and test_flight_sim.py, with this file's rule (check_upload_outcome).

The rule checked after every upload: a "verified" vehicle holds exactly the plan (read from
the mock's own storage, not through our download), and a vehicle whose stored mission is
neither the old one, nor the new one, nor empty, was reported as holding an invalid mission.

Every socket is on 127.0.0.1; every wait is bounded; fleets and links are closed.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import pytest

from gcs_planner.link import LinkError, open_links
from gcs_planner.mission import Autopilot, MissionItem
from gcs_planner.scenario import load_scenario
from gcs_planner.upload import MissionInvalidError, verified_upload

from .fleet_items import synthetic_items
from .ports import free_base_port

Fleet = pytest.importorskip("sitl_mock.fleet").Fleet
from sitl_mock.link import FaultModel  # noqa: E402

pytestmark = pytest.mark.slow
@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None)


def _key(items: Sequence[MissionItem], autopilot: Autopilot, sent: bool = False) -> list[tuple]:
    """What must match, item by item (ArduPilot keeps its own home as item 0); items sent are
    taken as the autopilot stores them (ArduPilot: INT frames as their twins, radii whole)."""
    skip = 1 if autopilot.home_item else 0
    form = autopilot.stored if sent else (lambda i: i)
    return [(i.command, i.frame, i.x, i.y, i.z, i.param1, i.param2, i.param3, i.param4)
            for i in map(form, items[skip:])]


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


def _links(fleet, ids):
    links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in ids], timeout_s=20)
    for lk in links:
        assert lk.wait_ready(20)
    return links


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
def test_15_percent_loss_with_reordering_and_duplicates(scenario):
    """Each lost request costs the vehicle's 1 s re-request timer (ArduPilot's). 30 % loss is
    flown on the simulated clock (test_faults_sim.py), where it is the same on every run: over
    UDP the datagrams lost depend on timing, and at 30 % each way one request in fifty went
    unanswered six times running (the download's give-up) once in a few runs."""
    items = synthetic_items(12, scenario.origin)
    faults = FaultModel(loss=0.15, reorder=0.3, duplicate=0.05, seed=11)
    with Fleet(vehicles=2, base_port=free_base_port(2), speedup=20, boot_s=0, faults=faults) as fleet:
        results = _concurrent(fleet, (1, 2), items)
        stats = [fleet._endpoints[k].inbound for k in (1, 2)]
        assert all(s.dropped > 0 and s.reordered > 0 for s in stats)  # the faults were real
        outcomes = [check_upload_outcome(fleet, k, items, [], results[k]) for k in (1, 2)]
    assert outcomes == ["verified", "verified"], [str(r) for r in results.values()]
    assert all(r > 0 for r in results.values())  # resends happened


