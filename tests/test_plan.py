"""The whole planner pipeline over random scenarios (docs/design.md's plan invariants)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from shapely.geometry import LineString, Point, box

from gcs_planner.plan import plan_mission
from gcs_planner.scenario import load_scenario, parse_scenario

from .strategies import scenarios


def check_plan(plan) -> None:
    sc = plan.scenario
    sizes = {c.target.id: len(c.vehicle_ids) for c in plan.coalitions}
    assert sizes == {t.id: t.uavs_required for t in sc.targets}
    served = [v for c in plan.coalitions for v in c.vehicle_ids]
    assert len(served) == len(set(served))
    area = box(*sc.area_m)
    for c in plan.coalitions:
        arrivals = []
        for vid in c.vehicle_ids:
            vp = plan.vehicle(vid)
            v = vp.vehicle
            assert v.v_min * (1 - 1e-9) <= vp.speed_mps <= v.v_max * (1 + 1e-9)
            arrivals.append(vp.path.length_m / vp.speed_mps)
            pts = vp.path.sample(20.0)
            assert np.allclose(pts[0], v.position) and np.allclose(pts[-1], c.target.position)
            line = LineString(pts)
            assert area.buffer(1e-6).covers(line)
            for t in sc.threats:
                if t.radius_m > 0:
                    assert line.distance(Point(t.x, t.y)) >= t.radius_m * (1 - 1e-9)
            if vp.elongation_m == 0:
                pair = plan.candidates[(vid, c.target.id)]
                if all(k.length_m > k.route.length_m * (1 + 1e-3) for k in pair):
                    # no route of the pair smooths to its length (a reversal on a leg too
                    # short for the turn, e.g. right at the start): the best of them is
                    # flown, longer than its route, and timed on its path's exact length
                    # (plan._PairRoutes; the arrivals below check the timing)
                    assert vp.path.length_m > vp.route.length_m
                else:
                    assert vp.path.length_m == pytest.approx(vp.route.length_m, rel=1e-3)
        assert max(arrivals) - min(arrivals) <= 1e-3  # equal within 1 ms
        # the TOT is one every member can fly: its sampled path (not the length the speed was
        # computed from) at the planned speed arrives then, inside its speed window
        assert all(LineString(plan.vehicle(v).path.sample(5.0)).length / plan.vehicle(v).speed_mps
                   == pytest.approx(c.tot_s, abs=0.5) for v in c.vehicle_ids)


@pytest.mark.parametrize("name", ["paper-4v2t", "team-8v4t", "dense-220"])
def test_bundled_scenarios_plan(name: str) -> None:
    plan = plan_mission(load_scenario(name), solver="exact")
    check_plan(plan)
    d = plan.to_dict()
    assert d["scenario"] == name and d["solver"] == "exact"
    assert {"routes", "assignment", "total"} <= set(d["timing_ms"])
    for v in d["vehicles"]:
        if v["target"] is not None:
            steps = np.linalg.norm(np.diff(np.array(v["path"]), axis=0), axis=1)
            assert steps.max() <= 50.0 + 1e-6  # docs/design.md: sampled at most 50 m apart


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_random_scenarios_plan(sc) -> None:
    check_plan(plan_mission(sc, solver="exact"))


def test_a_start_whose_every_route_reverses_on_a_short_leg_flies_a_longer_path_timed_on_it() -> None:
    """Vehicle 4 starts 296 m from the cell corner every route leaves by, behind it: the
    reversal's turn needs more room than that leg, so no route of it smooths to its length.
    The best is flown, its path 431 m longer than its route, and the coalition is timed on
    the path (hypothesis found this scenario; ``check_plan`` had assumed every unelongated
    path as long as its route)."""
    def threat(i: int, x: float, y: float, radius: float = 0.0) -> dict:
        return {"id": f"T{i}", "x": x, "y": y, "power": 1.0, "radius_m": radius}

    def vehicle(i: int, x: float, y: float, v_max: float = 26.0, rate: float = 6.0) -> dict:
        return {"id": i, "x": x, "y": y, "v_min": 18.0, "v_max": v_max, "max_turn_rate_deg_s": rate}

    sc = parse_scenario({
        "name": "reversal", "origin": {"lat": 47.4, "lon": 8.5, "alt_m": 500.0},
        "area_m": [0, 0, 20000, 20000], "altitude_m": 600.0,
        "separation": {"horizontal_m": 300.0, "vertical_m": 100.0, "layer_step_m": 120.0, "max_layers": 2},
        "threats": [threat(0, 3500.0, 10853.515625), threat(1, 3500.0, 19500.0),
                    threat(3, 5404.296875, 10319.704798372488), threat(4, 12285.15625, 500.0, 400.0),
                    threat(5, 12640.625, 2875.0)],
        "vehicles": [vehicle(1, 600.0, 19400.0), vehicle(2, 600.0, 19400.0), vehicle(3, 600.0, 600.0),
                     vehicle(4, 1650.0, 600.0, v_max=36.0, rate=13.0)],
        "targets": [{"id": 1, "x": 19400.0, "y": 600.0, "uavs_required": 2}],
    })
    plan = plan_mission(sc, solver="exact")
    check_plan(plan)
    vp = plan.vehicle(4)
    assert vp.target_id == 1 and vp.elongation_m == 0
    assert all(c.length_m > c.route.length_m * 1.001 for c in plan.candidates[(4, 1)])
    assert vp.path.length_m - vp.route.length_m > 100.0
    assert vp.arrival_s == pytest.approx(vp.path.length_m / vp.speed_mps, rel=1e-9)


def test_a_fanned_approach_keeps_the_route_length() -> None:
    """Hypothesis found it (CI, 2026-12-14): vehicle 3's route overshoots target 1 and turns
    back; its approach is fanned, and the fanned path was spliced onto a head of the original
    smoothing that was 110 m longer than the route up to the splice (the original had made
    up a mismatch there). A spliced head must be as long as the route it replaces."""
    from gcs_planner.scenario import parse_scenario

    def uav(i, x, y):
        return {"id": i, "x": x, "y": y, "heading_deg": 0.0, "v_min": 18.0, "v_max": 26.0,
                "max_turn_rate_deg_s": 6.0}

    sc = parse_scenario({
        "name": "overshoot", "origin": {"lat": 47.4, "lon": 8.5}, "area_m": [0, 0, 20000, 20000],
        "altitude_m": 600.0,
        "threats": [{"id": i, "x": x, "y": y, "power": 1.0} for i, x, y in
                    [("T0", 10000.0, 4656.25), ("T1", 3500.0, 500.0), ("T2", 3500.0, 500.0),
                     ("T3", 8375.0, 19500.0), ("T4", 16500.0, 500.0)]],
        "vehicles": [uav(1, 600.0, 19400.0), uav(2, 600.0, 600.0), uav(3, 600.0, 10000.0)],
        "targets": [{"id": 1, "x": 18000.0, "y": 10000.0, "uavs_required": 2},
                    {"id": 2, "x": 19400.0, "y": 600.0, "uavs_required": 1}],
    })
    plan = plan_mission(sc, solver="exact")
    assert plan.separation is not None and plan.separation.fans  # the approach is fanned
    check_plan(plan)


def _walled(second_vehicle_free: bool):
    from gcs_planner.scenario import parse_scenario

    # a wall of keep-out discs across the area; one gap in the north
    wall = [{"id": f"W{i}", "x": 10000.0, "y": 1000.0 + 2000 * i, "power": 1.0, "radius_m": 1100.0}
            for i in range(10 if not second_vehicle_free else 9)]
    return parse_scenario({
        "name": "walled", "origin": {"lat": 47.4, "lon": 8.5}, "area_m": [0, 0, 20000, 20000],
        "altitude_m": 500.0, "threats": wall,
        "vehicles": [{"id": 7, "x": 1000.0, "y": 3000.0, "v_min": 20.0, "v_max": 30.0,
                      "max_turn_rate_deg_s": 12.0}],
        "targets": [{"id": 3, "x": 19000.0, "y": 17000.0, "uavs_required": 1}],
    })


def test_unreachable_target_names_vehicle_and_target() -> None:
    from gcs_planner.errors import UnreachableError

    with pytest.raises(UnreachableError, match="vehicle 7 cannot reach target 3: .*, kept 143.2 m clear of both"):
        plan_mission(_walled(False), solver="exact")
    check_plan(plan_mission(_walled(True), solver="exact"))  # with a gap in the wall it plans


@pytest.mark.parametrize(("rate", "said"), [
    (0.5, "kept 5730 m clear of both (the fleet's largest turn radius, v_max / max_turn_rate_deg_s)"),
    (0.05, "kept 5.73e+04 m clear of both (the fleet's largest turn radius, v_max / max_turn_rate_deg_s; "
           "a full turn does not fit the 30000 x 30000 m area)"),
])
def test_an_unreachable_target_names_the_clearance_its_routes_kept(rate: float, said: str) -> None:
    """The paper's vehicles turning at 0.5 or 0.05 deg/s (R = 5.7 or 57 km at 50 m/s): routes
    keep R clear of the discs and the area's edge, which leaves none; the error says so, not
    only that every route failed. At 10 deg/s the paper plans (``test_bundled_scenarios_plan``)."""
    import json

    from gcs_planner.errors import UnreachableError
    from gcs_planner.scenario import DEFAULT_SCENARIO

    doc = json.loads(DEFAULT_SCENARIO.read_text())
    for v in doc["vehicles"]:
        v["max_turn_rate_deg_s"] = rate
    with pytest.raises(UnreachableError) as err:
        plan_mission(parse_scenario(doc), solver="exact")
    assert str(err.value).startswith("vehicle 1 cannot reach target 1: ")
    assert str(err.value).endswith(said)


@pytest.mark.parametrize("solver", ["exact", "dpso"])
def test_disjoint_windows_are_planned_with_elongation(solver: str) -> None:
    from gcs_planner.scenario import parse_scenario
    from gcs_planner.timing import arrival_windows, coalition_tot

    sc = parse_scenario({
        "name": "disjoint", "origin": {"lat": 47.4, "lon": 8.5}, "area_m": [0, 0, 30000, 30000],
        "altitude_m": 500.0,
        "threats": [{"id": "K", "x": 15000.0, "y": 15000.0, "power": 1.0, "radius_m": 1500.0},
                    {"id": "T2", "x": 8000.0, "y": 22000.0, "power": 1.0}],
        "vehicles": [{"id": 1, "x": 22000.0, "y": 24000.0, "v_min": 30.0, "v_max": 50.0,
                      "max_turn_rate_deg_s": 12.0},
                     {"id": 2, "x": 2000.0, "y": 3000.0, "v_min": 30.0, "v_max": 50.0,
                      "max_turn_rate_deg_s": 12.0}],
        "targets": [{"id": 1, "x": 27000.0, "y": 27000.0, "uavs_required": 2}],
    })
    plan = plan_mission(sc, solver=solver)
    near, far = plan.vehicle(1), plan.vehicle(2)
    # without elongation the two windows do not meet
    lengths = np.array([near.route.length_m, far.route.length_m])
    assert coalition_tot(arrival_windows(lengths, np.array([30.0, 30.0]), np.array([50.0, 50.0]))) is None
    assert near.elongation_m > 1000.0 and far.elongation_m == 0.0
    assert near.path.length_m == pytest.approx(near.route.length_m + near.elongation_m, rel=1e-9)
    check_plan(plan)  # sizes, speeds in windows, clear of keep-outs, arrivals equal within 1 ms
    d = plan.to_dict()
    assert next(v for v in d["vehicles"] if v["id"] == 1)["elongation_m"] > 1000.0


@pytest.mark.parametrize("wind", [(0.0, 8.0), (-5.0, -6.0)], ids=["north-8", "south-west-7.8"])
def test_plan_for_a_wind_keeps_every_leg_inside_the_airspeed_window(wind) -> None:
    """Ground speeds every heading can hold: each leg's airspeed stays in [v_min, v_max]."""
    from gcs_planner.mission import vehicle_mission
    from gcs_planner.plan import planning_window

    sc = load_scenario()
    plan = plan_mission(sc, solver="exact", wind_en=wind)
    check_plan(plan)
    w = float(np.hypot(*wind))
    assert plan.to_dict()["wind_mps"] == list(wind)
    for vp in plan.assigned:
        lo, hi = planning_window(vp.vehicle, plan.reserve, w)
        assert vp.vehicle.v_min + w <= lo <= vp.speed_mps <= hi <= vp.vehicle.v_max - w
        m = vehicle_mission(plan, vp.id)
        assert len(m.airspeeds_mps) > 1  # an airspeed per leg (where it changes)
        assert all(vp.vehicle.v_min - 1e-3 <= a <= vp.vehicle.v_max + 1e-3 for a in m.airspeeds_mps)
    # into the wind the ground window is narrower: the TOTs are no earlier than in still air
    still = plan_mission(sc, solver="exact")
    assert min(c.tot_s for c in plan.coalitions) >= min(c.tot_s for c in still.coalitions)


def test_a_wind_too_strong_for_the_speed_window_is_one_clear_error() -> None:
    from gcs_planner.errors import InfeasibleError

    with pytest.raises(InfeasibleError, match="12 m/s wind leaves no ground speed"):
        plan_mission(load_scenario(), wind_en=(12.0, 0.0))


def test_a_chosen_route_whose_path_is_not_clear_is_replaced(monkeypatch) -> None:
    """Paths are smoothed only when chosen; one that fails its check leaves the table."""
    from gcs_planner.plan import Keepouts

    sc = load_scenario()
    first = plan_mission(sc, solver="exact")
    vp = first.assigned[0]
    candidate = first.candidates[(vp.id, vp.target_id)][vp.route_index]
    chosen = candidate.route  # before any approach fan
    bad = chosen.waypoints
    bad_segments = {(tuple(p), h, n) for p, h, n in zip(candidate.path.starts.tolist(), candidate.path.headings.tolist(),
                                                       candidate.path.lengths.tolist(), strict=True)}
    check = Keepouts.clear_path

    def refuse_that_route(self, path, spacing_m=10.0):
        """Not clear: that path, and any check of several paths' segments that holds it."""
        segments = zip(path.starts.tolist(), path.headings.tolist(), path.lengths.tolist(), strict=True)
        if any((tuple(p), h, n) in bad_segments for p, h, n in segments):
            return False
        return check(self, path, spacing_m)

    monkeypatch.setattr(Keepouts, "clear_path", refuse_that_route)
    plan = plan_mission(sc, solver="exact")
    check_plan(plan)
    assert plan.timing_ms["rounds"] >= 2  # solved again without it
    assert all(not np.array_equal(c.route.waypoints, bad) for c in plan.candidates[(vp.id, vp.target_id)])
    again = plan.vehicle(vp.id)
    assert again.route is None or not np.array_equal(again.route.waypoints, bad)


@pytest.mark.parametrize("name", ["paper-4v2t", "team-8v4t"])
def test_objective_is_the_optimum_over_the_reported_candidates(name: str) -> None:
    """The exact plan's objective is the enumeration's optimum over the table it reports."""
    from gcs_planner.assignment.exact import solve_enumeration
    from gcs_planner.plan import candidate_table

    plan = plan_mission(load_scenario(name), solver="exact")
    table = candidate_table(plan.scenario, plan.candidates, 3, plan.reserve)
    # the approach fans (separation) re-cost their routes after the assignment: that change apart
    assert plan.objective - plan.fan_objective == pytest.approx(solve_enumeration(table).objective, rel=1e-9)
    fanned = {vid for f in (plan.separation.fans if plan.separation else ()) for vid in f.courses_deg}
    for vp in plan.assigned:  # the chosen candidates carry their checked paths' lengths
        chosen = plan.candidates[(vp.id, vp.target_id)][vp.route_index]
        if vp.elongation_m == 0 and vp.id not in fanned:
            assert chosen.length_m == vp.path.length_m


def test_clear_path_finds_the_same_with_every_pair_or_the_k_d_trees(monkeypatch) -> None:
    """Whether ``clear_path`` measures every (segment, disc) pair or only those its k-d tree
    finds close enough to touch, a path is found clear or not alike: the candidates' paths
    moved about, and long straight legs that cross discs anywhere along them."""
    import gcs_planner.plan as plan_module
    from gcs_planner.plan import Keepouts
    from gcs_planner.smoothing import Path

    sc = load_scenario("missions/dense-220.json")
    keepouts = Keepouts(sc)
    rng = np.random.default_rng(7)
    paths = []
    for cands in plan_mission(sc, solver="exact").candidates.values():
        for c in cands:
            p = c.path
            for _ in range(4):
                shift = rng.normal(0.0, 400.0, 2)
                paths.append(Path(p.starts + shift, p.headings, p.lengths, p.curvatures))
    (x0, y0, x1, y1), n = sc.area_m, 3
    for _ in range(300):
        pts = rng.uniform((x0, y0), (x1, y1), (n + 1, 2))
        d = np.diff(pts, axis=0)
        paths.append(Path(pts[:-1], np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1]), np.zeros(n)))
    found = {}
    for pairs in (0, 1 << 30):
        monkeypatch.setattr(plan_module, "_DENSE_PATH_PAIRS", pairs)
        found[pairs] = [keepouts.clear_path(p) for p in paths]
    assert found[0] == found[1 << 30]
    assert 0 < sum(found[0]) < len(paths)


def test_clear_path_agrees_with_a_dense_sampling_of_the_path() -> None:
    """``clear_path`` (lines measured exactly, arcs sampled only near a disc or the edge)
    finds a path clear exactly when a 2 m sampling of it keeps out of every disc and inside
    the area: smoothed random routes over the dense scenario, some crossing its edge, some
    grazing discs (those within 3 m of touching are left out: the sampling cannot tell)."""
    from gcs_planner.plan import Keepouts
    from gcs_planner.smoothing import smooth

    sc = load_scenario("missions/dense-220.json")
    keepouts = Keepouts(sc)
    (x0, y0, x1, y1), discs = sc.area_m, keepouts.discs
    rng = np.random.default_rng(11)
    verdicts = []
    for _ in range(200):
        centre = rng.uniform((x0 - 2000, y0 - 2000), (x1 + 2000, y1 + 2000))
        w = centre + rng.uniform(-6000.0, 6000.0, (int(rng.integers(2, 6)), 2))
        path = smooth(w, float(rng.uniform(60.0, 400.0)))
        pts = path.sample(2.0)
        gap = np.sqrt(((pts[:, None, :] - discs[None, :, :2]) ** 2).sum(axis=2)) - discs[:, 2]
        edge = np.minimum(np.minimum(pts[:, 0] - x0, x1 - pts[:, 0]), np.minimum(pts[:, 1] - y0, y1 - pts[:, 1]))
        margin = min(float(gap.min()), float(edge.min()))
        if abs(margin) < 3.0:
            continue
        assert keepouts.clear_path(path) == (margin > 0), margin
        verdicts.append(margin > 0)
    assert 10 < sum(verdicts) < len(verdicts) - 10  # both kinds, many of each
