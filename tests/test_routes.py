"""Voronoi route graph and k-best routes (Eq. 1-5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from gcs_planner.errors import UnreachableError
from gcs_planner.plan import clearance_m
from gcs_planner.routes import (
    _nearest_sites,
    _nearly_flat,
    build_route_graph,
    edge_costs,
    exposure_cost,
    k_best_routes,
)
from gcs_planner.scenario import load_scenario, parse_scenario

from .strategies import scenarios


def scenario_with(threats: list[dict], vehicles: int = 1, area: float = 20000.0):
    return parse_scenario({
        "name": "t", "origin": {"lat": 47.4, "lon": 8.5}, "area_m": [0, 0, area, area],
        "altitude_m": 500.0,
        "threats": [{"id": f"T{i}", "power": 1.0, **t} for i, t in enumerate(threats)],
        "vehicles": [{"id": i + 1, "x": 1000.0, "y": 3000.0 + 4000 * i, "v_min": 20.0, "v_max": 30.0,
                      "max_turn_rate_deg_s": 12.0} for i in range(vehicles)],
        "targets": [{"id": 1, "x": area - 1000.0, "y": area - 3000.0, "uavs_required": 1}],
    })


@settings(max_examples=300, deadline=None)
@given(n=st.integers(3, 30), seed=st.integers(0, 2**32 - 1), offset_exp=st.floats(-14.0, 1.0),
       angle=st.floats(0.0, math.pi))
def test_the_flat_sites_test_agrees_with_the_singular_values(n, seed, offset_exp, angle) -> None:
    """``_nearly_flat`` (closed form, SVD near the threshold) decides as the SVD rule it
    stands for, from collinear sites to well spread ones, at every orientation."""
    rng = np.random.default_rng(seed)
    along = rng.uniform(-15000.0, 15000.0, n)
    across = rng.normal(0.0, 1.0, n) * 10.0 ** offset_exp * 1000.0
    u = np.array([math.cos(angle), math.sin(angle)])
    sites = 10000.0 + along[:, None] * u + across[:, None] * np.array([-u[1], u[0]])
    centred = sites - sites.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    assert _nearly_flat(centred) == bool(sv[-1] <= 1e-9 * max(sv[0], 1.0))


def test_the_nearest_site_is_the_same_measured_by_every_pair_or_by_the_k_d_tree(monkeypatch) -> None:
    """``_nearest_sites`` measures every (point, site) pair below ``_DENSE_SITE_PAIRS`` and asks
    the k-d tree above it: the two give the same site for every point."""
    from scipy.spatial import cKDTree

    import gcs_planner.routes as routes_module

    rng = np.random.default_rng(3)
    for n_sites, n_points in ((1, 5), (22, 40), (300, 200)):
        sites = rng.uniform(0.0, 30000.0, (n_sites, 2))
        points = rng.uniform(-1000.0, 31000.0, (n_points, 2))
        found = []
        for pairs in (0, 1 << 30):
            monkeypatch.setattr(routes_module, "_DENSE_SITE_PAIRS", pairs)
            found.append(_nearest_sites(sites, points, lambda sites=sites: cKDTree(sites)))
        assert (found[0] == found[1]).all()
        d = cdist(points, sites)
        assert (d[np.arange(n_points), found[0]] == d.min(axis=1)).all()


def routes_of(sc, k=3):
    g = build_route_graph(sc, clearance_m(sc))
    return g, k_best_routes(g, sc.vehicles[0], sc.targets[0], k)


@pytest.mark.parametrize("threats", [
    [],
    [{"x": 10000.0, "y": 10000.0}],
    [{"x": 8000.0, "y": 10000.0}, {"x": 12000.0, "y": 9000.0}],
    [{"x": 4000.0 + 3000 * i, "y": 4000.0 + 3000 * i} for i in range(5)],  # collinear, diagonal
    [{"x": 5000.0 * i + 2500, "y": 10000.0} for i in range(4)],  # collinear, horizontal
    [{"x": 10000.0, "y": 10000.0}, {"x": 10000.0, "y": 10000.0}, {"x": 6000.0, "y": 15000.0}],  # duplicate
], ids=["none", "one", "two", "collinear-diagonal", "collinear-horizontal", "duplicate"])
def test_degenerate_threat_sets_still_plan(threats: list[dict]) -> None:
    sc = scenario_with(threats)
    _, routes = routes_of(sc)
    assert routes
    for r in routes:
        assert np.allclose(r.waypoints[0], sc.vehicles[0].position)
        assert np.allclose(r.waypoints[-1], sc.targets[0].position)
        assert r.length_m >= math.dist(sc.vehicles[0].position, sc.targets[0].position) - 1e-6


def test_no_threats_flies_straight() -> None:
    sc = scenario_with([])
    _, routes = routes_of(sc, k=1)
    assert len(routes[0].waypoints) == 2  # start and target share the one cell


def test_ridges_are_equidistant_from_their_two_nearest_threats() -> None:
    sc = load_scenario()
    g = build_route_graph(sc, clearance_m(sc))
    mids = g.ridges.mean(axis=1)
    d = np.sort(cdist(mids, g.threat_xy), axis=1)
    assert len(mids) > 30
    assert np.allclose(d[:, 0], d[:, 1], rtol=1e-6, atol=1e-3)  # Eq. 1: the cell boundary


def test_graph_stays_inside_the_inset_area() -> None:
    sc = load_scenario()
    c = clearance_m(sc)
    g = build_route_graph(sc, c)
    xmin, ymin, xmax, ymax = sc.area_m
    assert (g.nodes[:, 0] >= xmin + c - 1e-6).all() and (g.nodes[:, 0] <= xmax - c + 1e-6).all()
    assert (g.nodes[:, 1] >= ymin + c - 1e-6).all() and (g.nodes[:, 1] <= ymax - c + 1e-6).all()


def test_midpoint_exposure_is_eq_3_4_in_km() -> None:
    # a 2 km edge whose midpoint is 1 km from a power-2 threat and 2 km from a power-1 threat
    a, b = np.array([[0.0, 0.0]]), np.array([[2000.0, 0.0]])
    xy = np.array([[1000.0, 1000.0], [1000.0, -2000.0]])
    power = np.array([2.0, 1.0])
    assert exposure_cost(a, b, xy, power)[0] == pytest.approx(2.0 / 1**4 + 1.0 / 2**4)
    j = edge_costs(a, b, xy, power, (0.5, 3.0))[0]
    assert j == pytest.approx(0.5 * (2.0 + 1 / 16) + 3.0 * 2.0)  # Eq. 2


def test_integrated_exposure_matches_the_integral() -> None:
    # threat 1 km off the middle of a long edge: ∫ dx / (1 + x^2)^2 over [-L/2, L/2]
    half = 10.0
    a, b = np.array([[-half * 1000, 0.0]]), np.array([[half * 1000, 0.0]])
    xy, power = np.array([[0.0, 1000.0]]), np.array([1.0])
    exact = half / (1 + half**2) + math.atan(half)
    assert exposure_cost(a, b, xy, power, "integrated")[0] == pytest.approx(exact, rel=2e-3)


def test_keepout_wall_is_unreachable_with_a_clear_error() -> None:
    wall = [{"x": 10000.0, "y": 1000.0 + 2000 * i, "radius_m": 1100.0} for i in range(10)]
    sc = scenario_with(wall)
    with pytest.raises(UnreachableError, match="vehicle 1 cannot reach target 1"):
        routes_of(sc)


def _simple_path_costs(g, sc, limit: int) -> list[float]:
    """All loopless start->target paths by depth-first search (small graphs only)."""
    from gcs_planner.routes import _query_matrix

    m, _, s, t = _query_matrix(g, sc.vehicles[0].position, sc.targets[0].position)
    m = m.tocsr()
    adj = {i: list(zip(m.indices[m.indptr[i]:m.indptr[i + 1]], m.data[m.indptr[i]:m.indptr[i + 1]],
                       strict=True)) for i in range(m.shape[0])}
    costs: list[float] = []

    def dfs(node: int, seen: set, cost: float) -> None:
        if node == t:
            costs.append(cost)
            return
        for nxt, w in adj[node]:
            if nxt not in seen:
                dfs(nxt, seen | {nxt}, cost + w)

    dfs(s, {s}, 0.0)
    return sorted(costs)[:limit]


def test_yen_matches_brute_force_enumeration() -> None:
    sc = scenario_with([{"x": 7000.0, "y": 9000.0}, {"x": 12000.0, "y": 13000.0},
                        {"x": 13000.0, "y": 6000.0}, {"x": 9000.0, "y": 15500.0, "power": 2.0}])
    g, routes = routes_of(sc, k=6)
    brute = _simple_path_costs(g, sc, 6)
    assert [r.cost for r in routes] == pytest.approx(brute, rel=1e-9)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_k_best_routes_are_loopless_distinct_sorted_and_clear(sc) -> None:
    c = clearance_m(sc)
    g = build_route_graph(sc, c)
    for v in sc.vehicles:
        for t in sc.targets:
            routes = k_best_routes(g, v, t, 3)
            assert 1 <= len(routes) <= 3
            costs = [r.cost for r in routes]
            assert costs == sorted(costs)
            keys = {tuple(map(tuple, np.round(r.waypoints, 3))) for r in routes}
            assert len(keys) == len(routes)
            for r in routes:
                w = r.waypoints
                assert len(np.unique(np.round(w, 3), axis=0)) == len(w)  # loopless
                assert r.length_m == pytest.approx(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
                for threat in sc.threats:
                    if threat.radius_m > 0:
                        assert _segments_distance(w, threat.position).min() >= threat.radius_m - 1e-6


def _segments_distance(w: np.ndarray, p: np.ndarray) -> np.ndarray:
    a, b = w[:-1], w[1:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def test_yen_matches_brute_force_with_keepouts_and_joins_near_discs() -> None:
    # a disc next to the start (the join relaxation) and one in the middle
    sc = scenario_with([{"x": 2400.0, "y": 3000.0, "radius_m": 600.0}, {"x": 7000.0, "y": 9000.0},
                        {"x": 11000.0, "y": 12500.0, "radius_m": 500.0}, {"x": 13000.0, "y": 6000.0},
                        {"x": 8500.0, "y": 15500.0, "power": 2.0}, {"x": 15500.0, "y": 11000.0}])
    g, routes = routes_of(sc, k=8)
    brute = _simple_path_costs(g, sc, 8)
    assert len(routes) == len(brute)
    assert [r.cost for r in routes] == pytest.approx(brute, rel=1e-9)


def test_route_search_continues_where_it_stopped() -> None:
    from gcs_planner.routes import RouteSearch

    sc = load_scenario()
    g = build_route_graph(sc, clearance_m(sc))
    v, t = sc.vehicles[0], sc.targets[0]
    search = RouteSearch(g, v.position, t.position)
    first = search.routes(2)
    more = search.routes(6)
    fresh = RouteSearch(g, v.position, t.position).routes(6)
    assert more[:2] == first
    assert [r.cost for r in more] == [r.cost for r in fresh]
    assert all(np.array_equal(a.waypoints, b.waypoints) for a, b in zip(more, fresh, strict=True))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(max_vehicles=4, max_targets=2))
def test_prefetched_routes_are_the_routes_of_each_search(sc) -> None:
    """The spur sets of all vehicles of a target computed together find the same routes."""
    from gcs_planner.routes import RouteSearch, prefetch_routes

    g = build_route_graph(sc, clearance_m(sc))
    alone = [RouteSearch(g, v.position, t.position) for v in sc.vehicles for t in sc.targets]
    together = [RouteSearch(g, v.position, t.position) for v in sc.vehicles for t in sc.targets]
    prefetch_routes(together, 3)
    for a, b in zip(alone, together, strict=True):
        ra, rb = a.routes(5), b.routes(5)
        assert [r.cost for r in ra] == pytest.approx([r.cost for r in rb], rel=1e-12)
        assert all(np.array_equal(x.waypoints, y.waypoints) for x, y in zip(ra, rb, strict=True))


def test_a_start_in_the_cell_of_a_nearly_collinear_site_is_reached() -> None:
    """Found by the property test above (hypothesis); kept as a regression test: the start
    is joined to the corners of its own cell (before the fix the cell had no ridges)."""
    doc = {"name": "collinear", "origin": {"lat": 47.4, "lon": 8.5, "alt_m": 500.0},
           "area_m": [0, 0, 20000, 20000], "altitude_m": 600.0,
           "threats": [{"id": f"T{i}", "x": x, "y": y, "power": 1.0}
                       for i, (x, y) in enumerate([(3500, 19500), (3500, 17125), (3906.25, 500),
                                                   (3500, 500), (3500, 10000)])],
           "vehicles": [{"id": 1, "x": 600.0, "y": 14700.0, "heading_deg": 0.0, "v_min": 18.0,
                         "v_max": 26.0, "max_turn_rate_deg_s": 6.0}],
           "targets": [{"id": 1, "x": 19400.0, "y": 600.0, "uavs_required": 1}]}
    sc = parse_scenario(doc)
    g = build_route_graph(sc, clearance_m(sc))
    # Qhull puts the finite ends of the bisectors y = 13562.5 and y = 18312.5 (the start's
    # cell is the strip between them) 200-400 km east: their rays must still cross the area
    assert len(g.cells) == 5 and all(len(c) for c in g.cell_nodes)  # every site has its cell
    routes = k_best_routes(g, sc.vehicles[0], sc.targets[0], 3)
    assert routes
    assert all(r.waypoints[1][1] in (pytest.approx(13562.5), pytest.approx(18312.5)) for r in routes)
    assert [r.cost for r in routes] == pytest.approx(_simple_path_costs(g, sc, 3), rel=1e-9)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(max_vehicles=4, max_targets=2))
def test_located_joins_are_the_joins_found_one_by_one(sc) -> None:
    """RouteGraph.locate finds, for all starts and targets at once, the cells, discs and
    joins that each search would find on its own: the same routes come out."""
    from gcs_planner.routes import RouteSearch

    points = np.array([v.position for v in sc.vehicles] + [t.position for t in sc.targets])
    lazy = build_route_graph(sc, clearance_m(sc))
    eager = build_route_graph(sc, clearance_m(sc))
    eager.locate(points)
    assert len(eager._join_cache) >= 1
    for p in points:
        assert eager.cell_index(p) == lazy.cell_index(p)
        (i, d), (j, e) = eager.discs_around(p), lazy.discs_around(p)
        assert np.array_equal(i, j) and np.array_equal(d, e)
    for v in sc.vehicles:
        for t in sc.targets:
            ra = RouteSearch(lazy, v.position, t.position).routes(3)
            rb = RouteSearch(eager, v.position, t.position).routes(3)
            assert [r.cost for r in ra] == [r.cost for r in rb]
            assert all(np.array_equal(x.waypoints, y.waypoints) for x, y in zip(ra, rb, strict=True))


def test_small_tree_intervals_are_the_vectorised_ones(monkeypatch) -> None:
    """The pre-order intervals of a small shortest-path tree (one walk in Python) are the
    arrays the vectorised way (depth_first_order, a pass per level) gives."""
    import gcs_planner.routes as routes

    sc = load_scenario(None)
    g = build_route_graph(sc, clearance_m(sc))
    for t in sc.targets:
        small = routes._TargetTree(g, t.position)
        monkeypatch.setattr(routes, "_SMALL_TREE", 0)
        big = routes._TargetTree(g, t.position)
        monkeypatch.setattr(routes, "_SMALL_TREE", 512)
        assert np.array_equal(small.tin, big.tin) and np.array_equal(small.size, big.size)
        assert (small.size[small.tin >= 0] >= 1).all()


def test_unique_rows_is_numpys_unique_over_rows() -> None:
    from gcs_planner.routes import _unique_rows

    rng = np.random.default_rng(3)
    for a in (np.round(rng.uniform(-2, 2, (60, 2)), 0), rng.integers(0, 5, (40, 2)), np.zeros((1, 2))):
        rows, inverse = _unique_rows(a, return_inverse=True)
        ref, ref_inverse = np.unique(a, axis=0, return_inverse=True)
        assert np.array_equal(rows, ref) and np.array_equal(inverse, ref_inverse.ravel())
        assert np.array_equal(rows[inverse], a)


def test_a_dropped_graph_and_its_trees_are_freed_without_the_cycle_collector() -> None:
    """The graph keeps its targets' trees and a tree refers back to it only weakly: nothing
    of the graph is left for the cycle collector once its last user drops it."""
    import gc

    from gcs_planner.routes import RouteGraph, RouteSearch, _TargetTree, prefetch_routes

    sc = load_scenario()
    graph = build_route_graph(sc, clearance_m(sc))
    searches = [RouteSearch(graph, v.position, t.position) for v in sc.vehicles for t in sc.targets]
    prefetch_routes(searches, 3)
    assert searches[0].routes(6)  # spur searches too: the trees' adjacency lists
    gc.collect()
    gc.disable()
    try:
        gc.set_debug(gc.DEBUG_SAVEALL)
        del graph, searches
        gc.collect()
        left = [o for o in gc.garbage if isinstance(o, RouteGraph | _TargetTree)]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
    assert left == []


def test_clear_of_finds_the_same_with_every_pair_or_the_k_d_trees(monkeypatch) -> None:
    """Whether ``_clear_of`` measures every (segment, disc) pair or only those its k-d trees
    find close enough to touch, the same segments are clear: the graph's own segments and
    random ones across the discs, some of them touching one."""
    from gcs_planner import routes

    sc = load_scenario("missions/dense-220.json")
    graph = build_route_graph(sc, clearance_m(sc))
    rng = np.random.default_rng(3)
    (x0, y0, x1, y1) = sc.area_m
    a = np.vstack([graph.nodes[graph.all_segments[:, 0]], rng.uniform((x0, y0), (x1, y1), (400, 2))])
    b = np.vstack([graph.nodes[graph.all_segments[:, 1]], a[-400:] + rng.normal(0.0, 2000.0, (400, 2))])
    found = {}
    for pairs in (0, 1 << 30):
        monkeypatch.setattr(routes, "_DENSE_EDGE_PAIRS", pairs)
        found[pairs] = routes._clear_of(a, b, graph.keepouts)
    assert np.array_equal(found[0], found[1 << 30])
    assert 0 < found[0].sum() < len(a)


def test_route_costs_are_each_routes_own_sum_of_leg_costs() -> None:
    """``RouteGraph.route_costs`` costs many routes' legs in one call: each route's cost is
    still the sum of its own legs' Eq. 2 costs, to the bit."""
    sc = load_scenario("paper-4v2t")
    g = build_route_graph(sc, clearance_m(sc))
    routes = [r.waypoints for v in sc.vehicles for r in k_best_routes(g, v, sc.targets[0], 3)]
    routes.append(np.array([[1000.0, 1000.0], [25000.0, 3000.0]]))  # a single leg
    assert g.route_costs(routes) == [float(g.cost(w[:-1], w[1:]).sum()) for w in routes]


def test_clipping_to_the_box_is_shapelys_intersection() -> None:
    """Liang-Barsky clipping: each segment's part inside the box, ends on the box snapped to
    it; a segment outside (those parallel to a side included) or touching it at one point is
    dropped."""
    import shapely

    from gcs_planner.routes import _clip_segments

    box = (1000.0, 2000.0, 9000.0, 7000.0)
    rng = np.random.default_rng(5)
    seg = rng.uniform(-2000.0, 12000.0, (300, 2, 2))
    seg[:20, 1, 0] = seg[:20, 0, 0]  # vertical ones
    seg[20:40, 1, 1] = seg[20:40, 0, 1]  # horizontal ones
    seg[40:45, :, 0] = 500.0  # vertical, left of the box
    seg[45:50, :, 1] = 7500.0  # horizontal, above it
    seg[50] = [[1000.0, 0.0], [1000.0, 9000.0]]  # along its left side
    seg[51] = [[0.0, 3000.0], [2000.0, 1000.0]]  # through its corner only
    clipped, kept = _clip_segments(seg, box)
    area = shapely.box(*box)
    for s, k in zip(seg, kept, strict=True):
        part = shapely.LineString(s).intersection(area)
        assert bool(k) == (part.length > 1e-6), s
    assert np.count_nonzero(~kept[40:50]) == 10 and not kept[51] and kept[50]
    assert kept[:40].any() and not kept.all()
    for c, s in zip(clipped, seg[kept], strict=True):
        part = shapely.LineString(s).intersection(area)
        assert np.isclose(shapely.LineString(c).length, part.length, rtol=1e-9, atol=1e-6)
        assert shapely.LineString(c).distance(shapely.LineString(s)) < 1e-6
    x, y = clipped[..., 0], clipped[..., 1]
    assert ((x >= box[0]) & (x <= box[2]) & (y >= box[1]) & (y <= box[3])).all()
    near = np.isclose(x, box[0], rtol=0, atol=1e-5)  # an end on the box lies exactly on it
    assert near.any() and (x[near] == box[0]).all()


def test_the_boundary_is_cut_at_its_points_once_round() -> None:
    from gcs_planner.routes import _boundary_segments

    box = (0.0, 0.0, 4.0, 3.0)
    points = np.array([[2.0, 0.0], [4.0, 1.0], [1.0, 3.0], [0.0, 2.0], [2.0, 0.0], [4.0, 3.0], [0.0, 0.5]])
    seg = _boundary_segments(points, box)
    expect = [(0, 0), (2, 0), (4, 0), (4, 1), (4, 3), (1, 3), (0, 3), (0, 2), (0, 0.5)]  # anticlockwise
    assert seg.shape == (len(expect), 2, 2) and seg.dtype == float
    assert np.array_equal(seg[:, 0], np.array(expect, float))
    assert np.array_equal(seg[:, 1], np.roll(seg[:, 0], -1, axis=0))  # a closed loop
    assert np.array_equal(_boundary_segments(np.zeros((0, 2)), box)[:, 0], [[0, 0], [4, 0], [4, 3], [0, 3]])
