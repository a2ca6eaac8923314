"""The DPSO's operators and loop: invariants, determinism, stopping, local search."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.assignment import check_feasible, evaluate, evaluate_swarm
from gcs_planner.assignment.dpso import (
    DPSOParams,
    _Swarm,
    coalition_best_routes,
    local_search,
    replacement_values,
    solve_dpso,
)
from gcs_planner.assignment.exact import best_coalitions
from gcs_planner.assignment.milp import solve_milp
from gcs_planner.assignment.synthetic import random_instance, random_table
from gcs_planner.assignment.table import greedy_assignment
from gcs_planner.timing import elongated_tot


def label_counts(x: np.ndarray, n_labels: int) -> np.ndarray:
    return (x[:, :, None] == np.arange(n_labels)).sum(axis=1)


def random_swarm(seed: int, n_p: int = 12):
    rng = np.random.default_rng(seed)
    table = random_table(rng, 9, 3, 3, required=np.array([3, 2, 1]), partial=0.3, missing=0.2)
    swarm = _Swarm(table, rng)
    labels = np.array([0, 0, 0, 1, 1, 2, 3, 3, 3])
    x = labels[np.argsort(rng.random((n_p, 9)), axis=1)]
    r = rng.integers(0, 3, (n_p, 9))
    return table, swarm, x, r


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_operators_keep_the_label_multiset(seed, rate):
    """Transpositions never change coalition sizes: every particle stays size-feasible."""
    table, swarm, x, r = random_swarm(seed)
    counts = label_counts(x, 4)
    target_x = x[::-1].copy()
    swarm.approach(x, r, target_x, r[::-1].copy(), rate)
    swarm.random_transpositions(x, r, 2.0 * rate)
    swarm.repair(x, r)
    assert np.array_equal(label_counts(x, 4), counts)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_full_approach_reaches_the_attractor(seed):
    """``x + 1 (x) (p - x)`` is ``p``: the swap sequence is complete."""
    _, swarm, x, r = random_swarm(seed)
    px, pr = x[::-1].copy(), r[::-1].copy()
    swarm.approach(x, r, px, pr, 1.0)
    assert np.array_equal(x, px) and np.array_equal(r, pr)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_repair_leaves_only_existing_routes(seed):
    table, swarm, x, r = random_swarm(seed)
    stuck = swarm.repair(x, r)
    target, route = swarm.to_assignment(x, r)
    value = evaluate_swarm(table, target, route)
    assert np.isfinite(value[~stuck]).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_best_routes_gives_every_coalition_its_best_routes(seed):
    """Every particle's coalitions get the lookup's best routes; spares keep theirs."""
    _, swarm, x, r = random_swarm(seed)
    before = r.copy()
    swarm.best_routes(x, r)
    for p in range(len(x)):
        for j in range(3):
            members = np.flatnonzero(x[p] == j)
            _, best = swarm.tots.coalitions(j, members[None])
            assert np.array_equal(r[p, members], best[0])
        spare = x[p] == 3
        assert np.array_equal(r[p, spare], before[p, spare])


@pytest.mark.parametrize("seed", range(20))
def test_evaluate_times_every_coalition_as_elongated_tot(seed):
    """``evaluate``'s TOTs and elongations are ``elongated_tot``'s of each coalition, exactly;
    0 for spares and for a target that needs no vehicle."""
    rng = np.random.default_rng(seed)
    if seed % 4 == 3:  # a target that needs nobody
        table = random_table(rng, 6, 3, 3, required=np.array([2, 0, 3]), heterogeneous=True, partial=0.3)
        check_feasible(table)
    else:
        table = random_instance(seed)
    target, route = greedy_assignment(table)
    for v in np.flatnonzero(target >= 0):  # any existing route, so that coalitions need elongation
        route[v] = rng.choice(np.flatnonzero(table.route_exists[v, target[v]]))
    result = evaluate(table, target, route, "test")
    for j in range(len(table.target_ids)):
        members = np.flatnonzero(target == j)
        if len(members) == 0:
            assert result.tot_s[j] == 0.0
            continue
        tot, extra = elongated_tot(table.length_m[members, j, route[members]], table.v_min[members],
                                   table.v_max[members])
        assert result.tot_s[j] == tot
        assert np.array_equal(result.elongation_m[members], extra)
    assert (result.elongation_m[target < 0] == 0.0).all()
    assert result.objective == evaluate_swarm(table, target[None], route[None])[0]


def test_best_routes_matches_enumeration_of_coalitions():
    table = random_instance(5)
    for j in range(len(table.target_ids)):
        for cost, members, _ in best_coalitions(table, j)[:5]:
            value, _ = coalition_best_routes(table, j, np.array([members]))
            assert value[0] == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_route_scan_equals_route_enumeration(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 5))
    table = random_table(rng, 7, 2, k, required=np.array([4, 3]), heterogeneous=True, partial=0.4, missing=0.1)
    members = np.array([rng.choice(7, 4, replace=False) for _ in range(30)])
    scan_v, scan_r = coalition_best_routes(table, 0, members, method="scan")
    enum_v, _ = coalition_best_routes(table, 0, members, method="enumerate")
    assert np.array_equal(np.isfinite(scan_v), np.isfinite(enum_v))
    finite = np.isfinite(enum_v)
    np.testing.assert_allclose(scan_v[finite], enum_v[finite], rtol=1e-12)
    # the routes returned realise the value
    target = np.full((30, 7), -1)
    route = np.full((30, 7), -1)
    np.put_along_axis(target, members, 0, axis=1)
    np.put_along_axis(route, members, scan_r, axis=1)
    others = np.array([np.setdiff1d(np.arange(7), m)[:3] for m in members])
    np.put_along_axis(target, others, 1, axis=1)
    _, best1 = coalition_best_routes(table, 1, others, method="enumerate")
    np.put_along_axis(route, others, best1, axis=1)
    value1, _ = coalition_best_routes(table, 1, others, method="enumerate")
    total = evaluate_swarm(table, target, route)
    np.testing.assert_allclose(total[finite & np.isfinite(value1)], (scan_v + value1)[finite & np.isfinite(value1)], rtol=1e-12)


@pytest.mark.parametrize("seed", range(40))
def test_replacement_values_match_enumerating_route_choices(seed):
    """The candidate-TOT scan equals the K**m enumeration for every one-member replacement."""
    table = random_instance(seed)
    rng = np.random.default_rng(seed)
    n_v = table.shape[0]
    for j, m in enumerate(table.required):
        members = rng.choice(n_v, int(m), replace=False)
        fast = replacement_values(table, j, members)
        cand = np.repeat(members[None, None, :], n_v, axis=1).repeat(m, axis=0)
        cand[np.arange(m), :, np.arange(m)] = np.arange(n_v)
        slow, _ = coalition_best_routes(table, j, cand.reshape(-1, m), method="enumerate")
        slow = slow.reshape(m, n_v)
        slow[:, members] = np.inf
        assert np.array_equal(np.isfinite(fast), np.isfinite(slow))
        finite = np.isfinite(slow)
        np.testing.assert_allclose(fast[finite], slow[finite], rtol=1e-12)


def test_local_search_never_worsens_and_keeps_sizes():
    for seed in range(10):
        table = random_instance(seed + 50)
        target, route = greedy_assignment(table)
        before = evaluate_swarm(table, target[None], route[None])[0]
        t, rt, moves, _ = local_search(table, target, route)
        after = evaluate_swarm(table, t[None], rt[None])[0]
        assert after <= before + 1e-12
        assert np.array_equal(np.bincount(t[t >= 0], minlength=len(table.required)), table.required)
        assert moves >= 0


def polished_value(table, target: np.ndarray) -> float:
    """Objective of a label vector with every coalition at its best route choice (enumerated)."""
    route = np.full(len(target), -1)
    for j in range(len(table.target_ids)):
        members = np.flatnonzero(target == j)
        _, best = coalition_best_routes(table, j, members[None], method="enumerate")
        route[members] = best[0]
    return float(evaluate_swarm(table, target[None], route[None])[0])


@pytest.mark.parametrize("seed", range(8))
def test_local_search_ends_in_a_swap_and_cycle_local_optimum(seed):
    """No transposition and no 3-cycle of labels improves the local search's answer."""
    table = random_instance(seed + 300)
    n_v = table.shape[0]
    rng = np.random.default_rng(seed)
    start = rng.permutation(np.where(np.arange(n_v) < table.required.sum(), 0, -1))
    start[start == 0] = np.repeat(np.arange(len(table.required)), table.required)
    route = np.zeros(n_v, dtype=int)
    t, rt, _, _ = local_search(table, start, route)
    value = float(evaluate_swarm(table, t[None], rt[None])[0])
    if not np.isfinite(value):
        return  # the random start had no feasible neighbourhood to descend in
    assert value == pytest.approx(polished_value(table, t), rel=1e-12)
    for a in range(n_v):
        for b in range(n_v):
            swapped = t.copy()
            swapped[a], swapped[b] = t[b], t[a]
            assert polished_value(table, swapped) >= value - 1e-9 * value
            for c in range(n_v):
                if len({a, b, c}) == 3:
                    cyc = t.copy()
                    cyc[a], cyc[b], cyc[c] = t[c], t[a], t[b]
                    assert polished_value(table, cyc) >= value - 1e-9 * value


def test_seed_determines_the_result():
    table = random_instance(3, max_vehicles=8)
    a = solve_dpso(table, seed=11)
    b = solve_dpso(table, seed=11)
    assert np.array_equal(a.target, b.target) and np.array_equal(a.route, b.route)
    assert a.objective == b.objective and a.stats == b.stats


def test_stops_at_the_iteration_cap_or_on_stagnation():
    table = random_table(np.random.default_rng(2), 16, 5, 3)
    # quiet iterations allowed at the bound, so that the cap and the stall rule are what stop it
    capped = solve_dpso(table, seed=0, max_iter=3, proven_stall_iter=10)
    assert capped.stats["iterations"] == 3 and capped.stats["stop"] == "max_iter"
    free = solve_dpso(table, seed=0, params=DPSOParams(stall_iter=5, restarts=0, max_iter=500, proven_stall_iter=10))
    assert free.stats["stop"] in {"stagnation", "proven"} and free.stats["iterations"] < 500
    assert free.stats["evaluations"] >= free.stats["iterations"] * free.stats["particles"]
    # the best was found before the last stall_iter iterations
    assert 0 <= free.stats["best_at"] <= free.stats["iterations"] - 5


def test_a_best_at_the_lower_bound_ends_the_search_at_once():
    """A best that meets the bound is optimal: no iteration runs after it (the default)."""
    table = random_table(np.random.default_rng(2), 16, 5, 3)
    res = solve_dpso(table, seed=0)
    assert res.stats["proven_optimal"] and res.stats["stop"] == "proven"
    assert res.stats["iterations"] == res.stats["best_at"] == 0
    assert res.objective == pytest.approx(solve_milp(table).objective, rel=1e-9)
    longer = solve_dpso(table, seed=0, proven_stall_iter=4)
    assert longer.stats["iterations"] == 4 and longer.stats["stop"] == "proven"
    assert longer.objective == res.objective


def test_swarm_alone_without_local_search_is_feasible_and_near():
    """The plain DPSO of the paper (no memetic step) still returns a valid, close answer."""
    table = random_instance(21)
    plain = solve_dpso(table, seed=0, local_search=False, route_polish=False, max_iter=100)
    best = solve_dpso(table, seed=0)
    assert np.isfinite(plain.objective)
    assert plain.objective >= best.objective - 1e-9
    assert plain.objective <= 1.1 * best.objective
