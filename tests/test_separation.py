"""Separation (issue 15): the 4D check against brute force, layers, fans, refusals, in flight."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gcs_planner.errors import SeparationError
from gcs_planner.plan import plan_mission
from gcs_planner.scenario import Separation, load_scenario
from gcs_planner.separation import (
    FAN_STEP_DEG,
    Trajectory,
    _block_ends,
    _stray_share,
    altitude_layers,
    closest_approaches,
    current,
    flown_minimum,
    positions,
    time_step,
    trajectories_of,
)
from gcs_planner.smoothing import smooth

from .cli_runs import gcs_plan
from .strategies import scenarios
from .test_plan import check_plan

ROOT = Path(__file__).resolve().parents[1]
#: The check samples so that a chord strays at most 1 m from its arc: 2 m per pair.
SAMPLING_TOLERANCE_M = 2.0
#: The brute force's time step, and how far its grid can miss a minimum between two of its
#: samples: what the fastest of the random vehicles (50 m/s) flies in one step (a loiter starts
#: just after a sample, and the other vehicle flies on until the next).
BRUTE_DT_S = 0.05
BRUTE_MISS_M = 50.0 * BRUTE_DT_S


def straight(a, b, speed, vid, alt=100.0, loiter=0.0) -> Trajectory:
    return Trajectory(vid, smooth(np.array([a, b], dtype=float), 100.0), speed, alt, loiter)


def brute_force(trajs: list[Trajectory], dt: float = BRUTE_DT_S) -> dict[tuple[int, int], tuple[float, float]]:
    """Per pair, the smallest horizontal distance (loiterers anywhere on their circle) and when,
    on a grid 20x finer than the check's, straight from ``Path.point_at``."""
    end = max(t.arrival_s for t in trajs)
    times = np.arange(0.0, end + dt, dt)
    out = {}
    for a in range(len(trajs)):
        for b in range(a + 1, len(trajs)):
            ta, tb = trajs[a], trajs[b]
            pa = ta.path.point_at(np.minimum(ta.speed_mps * times, ta.path.length_m))
            pb = tb.path.point_at(np.minimum(tb.speed_mps * times, tb.path.length_m))
            d = np.linalg.norm(pa - pb, axis=1)
            d -= (times >= ta.arrival_s) * ta.loiter_radius_m + (times >= tb.arrival_s) * tb.loiter_radius_m
            d = np.maximum(d, 0.0)
            k = int(np.argmin(d))
            out[(ta.vehicle_id, tb.vehicle_id)] = (float(d[k]), float(times[k]))
    return out


def assert_separated_at_every_instant(plan) -> None:
    """Independently of the check: at every instant every pair is apart horizontally or vertically."""
    sep = plan.scenario.separation
    trajs = trajectories_of(plan.assigned)
    z = {t.vehicle_id: t.altitude_m for t in trajs}
    for (a, b), (h, t) in brute_force(trajs, dt=0.1).items():
        assert h >= sep.horizontal_m - SAMPLING_TOLERANCE_M or abs(z[a] - z[b]) >= sep.vertical_m, \
            f"vehicles {a} and {b}: {h:.0f} m, {abs(z[a] - z[b]):.0f} m at {t:.1f} s"


# --------------------------------------------------------------------------- the check


def test_crossing_straight_paths_closest_approach_is_exact() -> None:
    # A flies east from the origin, B north from (2000, -2400), both at 40 m/s: r(t) =
    # (40t - 2000, 2400 - 40t), smallest at 40 t = 2200, |r| = 200 sqrt 2, midpoint (2100, -100)
    a = straight((0, 0), (5000, 0), 40.0, 1)
    b = straight((2000, -2400), (2000, 2600), 40.0, 2)
    ca = closest_approaches([a, b])
    assert ca.horizontal_m[0] == pytest.approx(200 * math.sqrt(2), abs=1e-6)
    assert ca.t_s[0] == pytest.approx(55.0, abs=1e-6)
    assert ca.at_en[0] == pytest.approx([2100.0, -100.0], abs=1e-6)
    assert ca.exact[0]


def test_a_vehicle_over_its_target_counts_anywhere_on_its_loiter_circle() -> None:
    # A arrives at (1000, 0) at t = 25 and circles within 300 m; B passes 500 m north of it
    a = straight((0, 0), (1000, 0), 40.0, 1, loiter=300.0)
    b = straight((-3000, 500), (5000, 500), 40.0, 2)
    ca = closest_approaches([a, b])
    assert ca.horizontal_m[0] == pytest.approx(200.0, abs=1e-6)
    assert ca.t_s[0] == pytest.approx(100.0, abs=1e-6)  # B abeam the target


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 7))
@example(574, 2)  # a loiter starting between two of the brute force's samples: 2.08 m missed
def test_closest_approaches_match_brute_force(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    trajs = []
    for vid in range(1, n + 1):
        w = rng.uniform(0, 8000, (int(rng.integers(2, 5)), 2))
        trajs.append(Trajectory(vid, smooth(w, 150.0), float(rng.uniform(20, 50)), 100.0,
                                float(rng.choice([0.0, 160.0]))))
    ca = closest_approaches(trajs)
    brute = brute_force(trajs)
    for (i, j), h in zip(ca.pairs.tolist(), ca.horizontal_m.tolist(), strict=True):
        bh, _ = brute[(trajs[i].vehicle_id, trajs[j].vehicle_id)]
        # the check's minimum is a true minimum of the sampled motion: never above the
        # brute force's (it looks between samples too), never further below than its chords
        # and the brute force's grid can miss
        assert bh - SAMPLING_TOLERANCE_M - BRUTE_MISS_M <= h <= bh + 0.05 * 100.0
    assert ca.exact.all()
    # a cap on exactness only ever reports a distance at or above the exact one
    capped = closest_approaches(trajs, exact_below_m=500.0)
    assert (capped.horizontal_m >= ca.horizontal_m - 1e-6).all()
    assert np.allclose(capped.horizontal_m[ca.horizontal_m < 400], ca.horizontal_m[ca.horizontal_m < 400])


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_the_fleet_is_located_as_each_path_is(seed: int, n: int) -> None:
    """The check locates all paths at once: the same points as each ``Path.point_at`` (to the
    bit), at the start before t = 0 and at the target after the arrival; the same time step
    as each path's tightest turn gives."""
    rng = np.random.default_rng(seed)
    trajs = [Trajectory(vid, smooth(rng.uniform(0, 8000, (int(rng.integers(2, 6)), 2)), float(rng.uniform(80, 300))),
                        float(rng.uniform(20, 50)), 100.0) for vid in range(n)]
    t = np.concatenate([[-5.0, 0.0], rng.uniform(0.0, 1.2 * max(tr.arrival_s for tr in trajs), 40),
                        *[tr.path.arc_lengths / tr.speed_mps for tr in trajs]])  # (and on segment ends)
    xy = positions(trajs, t)
    for k, tr in enumerate(trajs):
        expected = tr.path.point_at(np.minimum(tr.speed_mps * np.maximum(t, 0.0), tr.path.length_m))
        assert np.array_equal(xy[k], expected)
    assert np.allclose(xy[:, 0], [tr.path.start for tr in trajs])
    dt = min([math.sqrt(8.0 * tr.path.min_turn_radius_m) / tr.speed_mps for tr in trajs
              if math.isfinite(tr.path.min_turn_radius_m)] + [1.0])
    assert time_step(trajs) == dt


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_block_bounds_how_far_a_vehicle_strays_from_its_chord(seed: int) -> None:
    """The branch and bound's finer bound: in a block of duration D a vehicle at speed v
    strays from the time-linear interpolation of its end positions by at most
    ``v D _stray_share(turn)`` (``turn``: how much it turns there), never more than v D / 2."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(0, 6000, (int(rng.integers(2, 7)), 2))
    tr = Trajectory(1, smooth(w, float(rng.uniform(80, 400))), float(rng.uniform(20, 50)), 100.0)
    edges = np.sort(rng.uniform(0.0, tr.arrival_s * 1.2, 12))
    _, _, turn = _block_ends([tr], edges)
    share = _stray_share(turn[0])
    assert (share <= 0.5).all() and (share >= 0.0).all()
    for b in range(len(edges) - 1):
        t = np.linspace(edges[b], edges[b + 1], 400)
        pts = tr.path.point_at(np.minimum(tr.speed_mps * t, tr.path.length_m))
        f = np.linspace(0.0, 1.0, t.size)[:, None]
        chord = pts[0] + f * (pts[-1] - pts[0])
        stray = float(np.linalg.norm(pts - chord, axis=1).max())
        assert stray <= tr.speed_mps * (edges[b + 1] - edges[b]) * share[b] + 1e-6
    # a straight flight does not stray, a U-turn may by v D / 2 at most
    assert _stray_share(np.array([0.0]))[0] == 0.0 and _stray_share(np.array([math.pi]))[0] == 0.5


def test_fanned_tails_are_checked_at_once_then_by_coalition_then_one_by_one() -> None:
    from gcs_planner.separation import _clear_each

    tails = [smooth(np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0]]) + [0.0, 3000.0 * k], 100.0)
             for k in range(4)]
    calls = []

    def clear_below(y: float):
        def clear(p):  # clear unless a segment starts above y
            calls.append(len(p.lengths))
            return bool((p.starts[:, 1] <= y).all())
        return clear

    groups = [tails[:2], [], tails[2:]]
    assert _clear_each(groups, clear_below(1e9)) == [[True, True], [], [True, True]]
    assert calls == [sum(len(t.lengths) for t in tails)]  # one call for all
    calls.clear()
    assert _clear_each(groups, clear_below(7000.0)) == [[True, True], [], [True, False]]
    assert len(calls) == 5  # all, each coalition, then each of the one that failed
    calls.clear()
    assert _clear_each([tails[2:]], clear_below(7000.0)) == [[True, False]]
    assert len(calls) == 3  # one coalition: no check of all first
    assert _clear_each([], clear_below(1e9)) == []


# --------------------------------------------------------------------------- layers


def test_altitude_layers_colour_the_conflict_graph() -> None:
    triangle = np.array([[0, 1], [1, 2], [0, 2]])
    close = np.array([10.0, 20.0, 30.0])
    layers, failed = altitude_layers(4, triangle, close, max_layers=3)
    assert failed is None and len(set(layers[:3].tolist())) == 3 and layers[3] == 0
    layers, failed = altitude_layers(4, triangle, close, max_layers=2)
    assert failed is not None and set(failed) < {0, 1, 2}
    layers, failed2 = altitude_layers(4, triangle, close, max_layers=2, allow_conflicts=True)
    assert failed2 == failed and (layers >= 0).all() and layers.max() <= 1


# --------------------------------------------------------------------------- by design


@pytest.mark.parametrize("name", ["paper-4v2t", "team-8v4t", "dense-220"])
def test_bundled_scenarios_are_separated_at_every_instant(name: str) -> None:
    plan = plan_mission(load_scenario(name), solver="exact")
    check_plan(plan)  # re-timed fans still arrive together, inside the windows, clear of keep-outs
    rep = plan.separation
    assert rep.separated and not rep.conflicts_accepted and rep.worst.margin >= 1.0
    assert_separated_at_every_instant(plan)
    for c in plan.coalitions:  # every member of a coalition on its own layer
        alts = [plan.vehicle(v).altitude_m for v in c.vehicle_ids]
        assert len(set(alts)) == len(alts)
    sc = plan.scenario
    assert all((vp.altitude_m - sc.altitude_m) % sc.separation.layer_step_m == pytest.approx(0.0)
               for vp in plan.assigned)
    d = plan.to_dict()["separation"]
    assert d["separated"] and d["worst"]["margin"] >= 1.0
    assert len(d["pairs"]) == len(plan.assigned) * (len(plan.assigned) - 1) // 2


def test_paper_coalitions_enter_their_targets_on_fanned_courses() -> None:
    """Vehicles 1 and 2 shared their last edges into target 2: now each has its own last leg."""
    plan = plan_mission(load_scenario("paper-4v2t"), solver="exact")
    assert {f.target_id for f in plan.separation.fans} == {1, 2}
    for c in plan.coalitions:
        courses = []
        for vid in c.vehicle_ids:
            w = plan.vehicle(vid).route.waypoints
            u = w[-1] - w[-2]
            courses.append(math.atan2(u[1], u[0]))
        gap = abs(math.remainder(courses[0] - courses[1], 2 * math.pi))
        assert math.degrees(gap) == pytest.approx(FAN_STEP_DEG, abs=1e-6)
        # the last legs are apart except near the target: the fixes are >= horizontal_m apart
        fixes = [plan.vehicle(v).route.waypoints[-2] for v in c.vehicle_ids]
        assert np.linalg.norm(fixes[0] - fixes[1]) >= plan.scenario.separation.horizontal_m


def _with(sc, **kw):
    return dataclasses.replace(sc, separation=dataclasses.replace(sc.separation, **kw))


def test_a_plan_that_cannot_be_separated_is_refused_naming_the_pair() -> None:
    sc = _with(load_scenario("paper-4v2t"), max_layers=1)  # coalition members must share a layer
    with pytest.raises(SeparationError) as err:
        plan_mission(sc, solver="exact")
    msg = str(err.value)
    a, b = err.value.vehicle_ids
    assert f"vehicles {a} and {b}" in msg and "--allow-conflicts" in msg and "\n" not in msg
    accepted = plan_mission(sc, solver="exact", allow_conflicts=True)
    rep = accepted.separation
    assert rep.conflicts_accepted and not rep.separated
    assert (a, b) in {p.vehicles for p in rep.conflicts}
    assert accepted.to_dict()["separation"]["conflicts_accepted"] is True


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(max_threats=12), st.sampled_from([1, 2, 3]), st.sampled_from([300.0, 2500.0]))
def test_random_scenarios_are_separated_or_refused_naming_the_pair(sc, max_layers, horizontal) -> None:
    sc = _with(sc, max_layers=max_layers, horizontal_m=horizontal)
    try:
        plan = plan_mission(sc, solver="exact")
    except SeparationError as err:
        a, b = err.vehicle_ids
        assert f"vehicles {a} and {b}" in str(err)
        accepted = plan_mission(sc, solver="exact", allow_conflicts=True)
        pair = next(p for p in accepted.separation.pairs if p.vehicles == (a, b))
        assert pair.horizontal_m < horizontal  # they do come that close
        assert accepted.separation.conflicts and accepted.separation.conflicts_accepted
        return
    check_plan(plan)
    assert plan.separation.separated
    assert_separated_at_every_instant(plan)


def test_cli_refuses_an_inseparable_plan_in_one_line_unless_allowed(tmp_path: Path) -> None:
    data = json.loads((ROOT / "gcs_planner" / "missions" / "paper-4v2t.json").read_text())
    data["separation"] = {"max_layers": 1}
    f = tmp_path / "one-layer.json"
    f.write_text(json.dumps(data))
    run = ["plan", str(f), "--solver", "exact"]  # in-process (tests/cli_runs.py)
    proc = gcs_plan(*run)
    assert proc.returncode == 2 and proc.stdout == ""
    line, = proc.stderr.strip().splitlines()
    assert line.startswith("gcs-plan: error: vehicles ") and "--allow-conflicts" in line
    proc = gcs_plan(*run, "--allow-conflicts", "--json")
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)["separation"]
    assert d["conflicts_accepted"] and d["conflicts"] and not d["separated"]
    proc = gcs_plan(*run, "--allow-conflicts")
    assert proc.returncode == 0 and "accepted (--allow-conflicts)" in proc.stdout
    assert "separation: minimum 300 m horizontally or 100 m vertically" in proc.stdout


def test_fig5_marks_where_the_closest_pairs_meet() -> None:
    from gcs_planner.plots import plan_figure

    plan = plan_mission(load_scenario("paper-4v2t"), solver="exact")
    fig = plan_figure(plan)
    texts = [t.get_text() for t in fig.axes[0].texts]
    worst = plan.separation.worst
    assert f"{worst.vehicles[0]}-{worst.vehicles[1]}: 0 m h, 120 m v" in " ".join(texts)
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "closest pairs (separated by altitude)" in labels
    import matplotlib.pyplot as plt

    plt.close(fig)


# --------------------------------------------------------------------------- in flight


MIN = Separation(horizontal_m=300.0, vertical_m=100.0)


def test_current_names_the_closest_pair_by_margin() -> None:
    now = {1: (0.0, 0.0, 1000.0), 2: (50.0, 0.0, 1120.0), 3: (400.0, 0.0, 1000.0), 4: (0.0, 250.0, 1010.0)}
    c = current(now, MIN)
    # 1-2 is 50 m apart but 120 m above: margin 1.2; 1-4 250 m and 10 m: margin 0.83
    assert c.vehicles == (1, 4) and c.horizontal_m == pytest.approx(250.0)
    assert c.vertical_m == pytest.approx(10.0) and not c.separated
    assert current({1: (0, 0, 0)}, MIN) is None


def test_flown_minimum_from_irregular_tracks() -> None:
    # 1 flies east at 40 m/s at 1000 m; 2 north at 40 m/s through (2000, 0) at t = 50, climbing
    # from 950 m at 1 m/s: horizontally they meet at t = 50 (0 m), 0 m vertically there.
    t1 = np.arange(0.0, 100.0, 0.2)
    t2 = np.sort(np.random.default_rng(1).uniform(10.0, 90.0, 300))
    track1 = (t1, np.stack([40 * t1, 0 * t1, 1000 + 0 * t1], axis=1))
    track2 = (t2, np.stack([2000 + 0 * t2, 40 * (t2 - 50), 950 + (t2 - 0)], axis=1))
    worst = flown_minimum({1: track1, 2: track2}, MIN)
    assert worst.vehicles == (1, 2) and worst.t_s == pytest.approx(50.0, abs=0.3)
    assert worst.horizontal_m < 20.0 and worst.vertical_m < 1.0 and not worst.separated
    # 100 m higher throughout: separated vertically, the worst instant still near t = 50
    track2_up = (t2, track2[1] + np.array([0.0, 0.0, 200.0]))
    assert flown_minimum({1: track1, 2: track2_up}, MIN).separated
    # tracks that never overlap in time give no pair
    later = (t1 + 500.0, track1[1])
    assert flown_minimum({1: track1, 2: later}, MIN) is None


def test_upload_verifies_the_layered_missions_and_reports_the_separation() -> None:
    """The embedded mock stores each vehicle's layer (a verified upload compares every z)."""
    proc = gcs_plan("upload", "--vehicles", "4", "--json")  # in-process, its fleet embedded as ever
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["verified"] and d["separation"]["separated"] and d["separation"]["layers"] == 2
    assert not d["separation"]["conflicts_accepted"] and d["separation"]["worst"]["margin"] >= 1.0


def test_vehicles_whose_holds_come_closer_than_the_minimum_fly_on_different_layers() -> None:
    """Before the synchronised start each vehicle circles its hold, at any phase: two holds
    nearer than the minimum are a conflict even when the paths from the starts never are."""
    from gcs_planner.hold import hold_centre, hold_radius

    sc = load_scenario("sitl-4v2t")  # starts 1.5 km apart, holds of about 370 m
    vehicles = tuple(dataclasses.replace(v, x=300.0, y=500.0 + 600.0 * k)
                     for k, v in enumerate(sc.vehicles))  # starts 600 m apart: the holds overlap
    plan = plan_mission(dataclasses.replace(sc, vehicles=vehicles), solver="exact")
    holds = {}
    for vp in plan.assigned:
        r = hold_radius(vp.vehicle.turn_radius())
        holds[vp.id] = (hold_centre(vp.path.start, float(vp.path.heading_at(0.0)), r), r)
    minimum = sc.separation.horizontal_m
    near = [(a, b) for a in holds for b in holds if a < b
            and np.linalg.norm(holds[a][0] - holds[b][0]) - holds[a][1] - holds[b][1] < minimum]
    assert len(near) >= 3
    for a, b in near:
        assert plan.vehicle(a).altitude_m != plan.vehicle(b).altitude_m, (a, b)
    rep = plan.separation
    assert rep.separated
    by_pair = {p.vehicles: p for p in rep.pairs}
    for a, b in near:  # reported at their holds' gap (or closer, in flight)
        gap = max(0.0, np.linalg.norm(holds[a][0] - holds[b][0]) - holds[a][1] - holds[b][1])
        assert by_pair[(a, b)].horizontal_m <= gap + 1e-6
    in_hold = [p for p in rep.pairs if p.in_hold]
    assert in_hold and all("in their hold loiters" in p.describe() for p in in_hold)
    pairs = plan.to_dict()["separation"]["pairs"]
    assert sum(p["t_s"] is None for p in pairs) == len(in_hold)
    json.dumps(plan.to_dict(), allow_nan=False)  # valid JSON: no NaN for the time of a hold pair
