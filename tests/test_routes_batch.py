"""The batched k-best search (``prefetch_routes``): every target's searches in one numpy
pass per round find the routes each search finds on its own."""

from __future__ import annotations

import numpy as np
import pytest

from bench.scenarios import random_scenario
from gcs_planner.plan import clearance_m
from gcs_planner.routes import RouteSearch, build_route_graph, prefetch_routes


@pytest.mark.parametrize("seed", [1, 2])
def test_routes_prefetched_over_many_targets_are_each_searchs_own(seed: int) -> None:
    """Six vehicles, three targets, keep-out discs: the spur sets of all 18 searches computed
    together, their trees stacked, give the routes (nodes, costs) of each search alone, and
    asking a prefetched search for more continues it as it would alone."""
    sc = random_scenario(seed, 150, 6, 3, 2)
    assert any(t.radius_m > 0 for t in sc.threats)
    g = build_route_graph(sc, clearance_m(sc))
    pairs = [(v.position, t.position) for v in sc.vehicles for t in sc.targets]
    alone = [RouteSearch(g, a, b) for a, b in pairs]
    together = [RouteSearch(g, a, b) for a, b in pairs]
    prefetch_routes(together, 3)
    assert all(len(q._routes) == min(3, len(q._paths)) for q in together)  # made before being asked
    for a, b in zip(alone, together, strict=True):
        ra, rb = a.routes(5), b.routes(5)
        assert len(ra) == len(rb) == 5
        assert [r.cost for r in rb] == pytest.approx([r.cost for r in ra], rel=1e-12)
        assert [r.length_m for r in rb] == [r.length_m for r in ra]
        assert all(np.array_equal(x.waypoints, y.waypoints) for x, y in zip(ra, rb, strict=True))


def test_a_large_trees_intervals_are_those_of_a_depth_first_walk() -> None:
    """Above ``_SMALL_TREE`` nodes the pre-order intervals are vectorised (subtree ends by
    binary lifting): they are those of the plain walk, and each subtree holds exactly the
    nodes whose tree path passes its root."""
    from gcs_planner.routes import _SMALL_TREE, _intervals_small, _TargetTree

    sc = random_scenario(3, 400, 4, 2, 2)
    g = build_route_graph(sc, clearance_m(sc))
    assert len(g.nodes) >= _SMALL_TREE
    tree = _TargetTree(g, np.asarray(sc.targets[0].position, dtype=float))
    tin, size = _intervals_small(tree.parent, tree.g)
    assert np.array_equal(tree.tin, tin) and np.array_equal(tree.size, size)
    reached = [u for u in range(len(g.nodes)) if tree.tin[u] >= 0]
    assert len(reached) > len(g.nodes) // 2
    for v in reached[::97]:  # v's subtree: the nodes whose tree path passes v
        lo, hi = tree.tin[v], tree.tin[v] + tree.size[v]
        assert {u for u in reached if v in tree.tree_path(u)} == {u for u in reached if lo <= tree.tin[u] < hi}


@pytest.mark.parametrize("seed", [4, 5])
def test_a_searchs_start_joins_are_ascending(seed: int) -> None:
    """The start's joins (cell corners, then the goal when it shares the cell) come in
    ascending node order: its edge weights are looked up by bisection."""
    sc = random_scenario(seed, 60, 8, 4, 2)
    g = build_route_graph(sc, clearance_m(sc))
    points = [v.position for v in sc.vehicles] + [t.position for t in sc.targets]
    for a in points:
        for b in [t.position for t in sc.targets]:
            if a is b:
                continue
            q = RouteSearch(g, a, b)
            assert (np.diff(q.s_nodes) > 0).all()
