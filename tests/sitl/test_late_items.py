"""What real autopilots answer to a mission item when no upload runs: the ground station
re-sends the last item when the final MISSION_ACK is lost, and the answer lands on whatever it
does next. The mock answers the same (tests/sitl_mock/test_mission_server.py); the ground
station's handling is in tests/link/test_transfer.py."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link import Upload, open_links
from gcs_planner.link.transfer import item_message
from gcs_planner.mission import Autopilot
from gcs_planner.scenario import load_scenario

from ..fleet_items import synthetic_items
from .conftest import px4_free_ids

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(180)]

ERROR, ACCEPTED = mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_ACCEPTED


def late_answers(url: str, autopilot: Autopilot, origin) -> tuple[int, int, list[str]]:
    """Upload 5 items, then send the last one again, then another: the two ACK results, and
    the texts the vehicle sent meanwhile."""
    (link,) = open_links([url], timeout_s=60)
    try:
        assert link.wait_ready(60)
        ident = link.identity
        items = synthetic_items(5, origin, autopilot)
        acks: list[int] = []
        link.add_listener(lambda m, now: acks.append(m.type) if m.get_type() == "MISSION_ACK" else None)
        assert link.run(Upload(items, ident.system_id, ident.component_id)).ok
        answers = []
        for item in (items[-1], items[1]):
            acks.clear()
            seen = len(link.statustext)
            link.send(item_message(item, ident.system_id, ident.component_id))
            assert link.loop.run_until(lambda: bool(acks), 5), "no MISSION_ACK"
            answers.append(acks[0])
        link.loop.run_until(lambda: any("MISSION_ITEM" in t for _, _, t in list(link.statustext)[seen:]), 2)
        return answers[0], answers[1], [t for _, _, t in list(link.statustext)[seen:]]
    finally:
        link.close()


def test_arduplane_refuses_any_item_once_the_upload_is_done(arduplane):
    sc = load_scenario(ROOT / "missions" / "sitl-4v2t.json")
    fleet = arduplane(sc, speedup=1, vehicle_ids=[1])
    last, other, _ = late_answers(fleet.urls[0], Autopilot.ARDUPILOT, sc.origin)
    assert (last, other) == (ERROR, ERROR)


def test_px4_repeats_its_accept_for_the_last_item_and_refuses_another(px4, tmp_path):
    doc = json.loads((ROOT / "missions" / "px4-sih-4v2t.json").read_text())
    doc["vehicles"] = [dict(doc["vehicles"][0], id=px4_free_ids(1)[0])]
    doc["targets"] = [dict(doc["targets"][0], uavs_required=1)]
    path = tmp_path / "px4-1.json"
    path.write_text(json.dumps(doc))
    sc = load_scenario(path)
    fleet = px4(sc)
    last, other, texts = late_answers(fleet.urls[0], Autopilot.PX4, sc.origin)
    assert (last, other) == (ACCEPTED, ERROR)
    assert "IGN MISSION_ITEM: No transfer" in texts
