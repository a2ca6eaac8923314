"""DPSO and MILP against the enumeration oracle and a brute force over the full product."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.assignment import InfeasibleError, evaluate_swarm, get_solver
from gcs_planner.assignment.dpso import solve_dpso
from gcs_planner.assignment.exact import solve_enumeration
from gcs_planner.assignment.milp import solve_milp
from gcs_planner.assignment.synthetic import random_instance, random_table
from gcs_planner.errors import SolverTimeoutError

from .oracle import brute_force, make_table

REL = 1e-9


def same(a: float, b: float) -> bool:
    return abs(a - b) <= REL * max(1.0, abs(b))


def check_assignment(table, result) -> None:
    """Sizes right, one target per vehicle, spares marked, objective = evaluate_swarm's."""
    assert np.array_equal(np.bincount(result.target[result.target >= 0], minlength=len(table.target_ids)), table.required)
    spare = result.target < 0
    assert (result.route[spare] == -1).all() and (result.elongation_m[spare] == 0).all()
    assert same(result.objective, float(evaluate_swarm(table, result.target[None], result.route[None])[0]))


def test_registry_picks_the_new_solvers():
    assert get_solver("dpso") is solve_dpso
    assert get_solver("exact") is solve_milp
    assert get_solver("milp") is solve_milp
    assert get_solver("enumeration") is solve_enumeration


@pytest.mark.parametrize("seed", range(20))
def test_tiny_instances_agree_with_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_v = int(rng.integers(2, 6))
    n_t = int(rng.integers(1, 3))
    k = int(rng.integers(1, 4)) if n_v <= 4 else 2
    required = rng.integers(1, 3, n_t)
    while required.sum() > n_v:
        required[int(np.argmax(required))] -= 1
    required = np.maximum(required, 1)
    table = random_table(rng, n_v, n_t, k, required=required, heterogeneous=seed % 2 == 1, partial=0.3, missing=0.1)
    best = brute_force(table)
    if not np.isfinite(best):
        with pytest.raises(InfeasibleError):
            solve_milp(table)
        with pytest.raises(InfeasibleError):
            solve_dpso(table)
        return
    for result in (solve_milp(table), solve_dpso(table, seed=seed), solve_enumeration(table)):
        check_assignment(table, result)
        assert same(result.objective, best), result.solver


@pytest.mark.parametrize("seed", range(12))
def test_milp_without_elongation_is_the_papers_optimum(seed):
    rng = np.random.default_rng(100 + seed)
    table = random_table(rng, 5, 2, 2, required=np.array([2, 2]), heterogeneous=seed % 2 == 0)
    best = brute_force(table, no_elongation=True)
    if not np.isfinite(best):
        with pytest.raises(InfeasibleError, match="without elongation"):
            solve_milp(table, elongation=False)
        return
    result = solve_milp(table, elongation=False)
    check_assignment(table, result)
    assert same(result.objective, best)
    assert (result.elongation_m == 0).all()
    assert result.stats["form"] == "windows"
    assert result.objective >= solve_milp(table).objective - 1e-9


def test_milp_matches_enumeration_on_random_instances():
    for seed in range(40):
        table = random_instance(seed)
        milp = solve_milp(table)
        exact = solve_enumeration(table)
        assert milp.stats["optimal"] and milp.stats["status"] == "optimal"
        check_assignment(table, milp)
        assert same(milp.objective, exact.objective), seed
        # the linear elongation model prices the solution exactly as evaluate_swarm does
        assert abs(milp.stats["milp_objective"] - milp.objective) <= 1e-6 * milp.objective


def test_dpso_finds_the_optimum_on_a_seeded_subset():
    """The issue's bar (>= 98 % exact, all within 2 %) on 30 of the 200 benchmark instances."""
    gaps = []
    for seed in range(1000, 1030):
        table = random_instance(seed)
        exact = solve_enumeration(table)
        result = solve_dpso(table, seed=seed)
        check_assignment(table, result)
        gaps.append((result.objective - exact.objective) / exact.objective)
    gaps = np.array(gaps)
    assert (gaps >= -REL).all()  # never better than the optimum
    assert (gaps <= REL).sum() >= 29
    assert gaps.max() <= 0.02


def test_heterogeneous_team_needs_elongation_and_is_priced():
    # vehicle 1 is slow and near, vehicle 2 fast and far: their windows are disjoint
    length = np.array([[[10000.0]], [[40000.0]], [[41000.0]]])
    cost = length / 1000.0
    table = make_table(cost, length, [2], v_min=[20.0, 30.0, 40.0], v_max=[25.0, 50.0, 60.0])
    for solve in (solve_milp, solve_dpso, solve_enumeration):
        result = solve(table)
        check_assignment(table, result)
        members = np.flatnonzero(result.target == 0)
        flown = table.length_m[members, 0, 0] + result.elongation_m[members]
        speed = flown / result.tot_s[0]
        assert (speed >= table.v_min[members] - 1e-9).all() and (speed <= table.v_max[members] + 1e-9).all()
        # the cheapest coalition pairs the near slow vehicle with vehicle 3 and elongates it
        assert list(members) == [0, 2] and result.elongation_m[0] > 1000.0
    assert same(solve_milp(table).objective, brute_force(table))
    with pytest.raises(InfeasibleError):
        solve_milp(make_table(cost[:2], length[:2], [2], [20.0, 30.0], [25.0, 50.0]), elongation=False)


def test_spare_vehicles_stay_unassigned():
    rng = np.random.default_rng(7)
    table = random_table(rng, 6, 2, 2, required=np.array([1, 2]))
    for result in (solve_milp(table), solve_dpso(table, seed=1)):
        assert (result.target == -1).sum() == 3
        check_assignment(table, result)


def test_infeasible_instances_name_the_target():
    length = np.full((3, 2, 2), 20000.0)
    length[1:, 1] = np.inf  # only vehicle 1 reaches target 2, which needs two
    cost = length / 1000.0
    table = make_table(cost, length, [1, 2])
    for solve in (solve_milp, solve_dpso, solve_enumeration):
        with pytest.raises(InfeasibleError, match=r"target 2: needs 2 vehicles but only 1 has a route to it \(1\)"):
            solve(table)


def test_infeasible_set_of_targets_is_named():
    # each target alone is reachable by 2 vehicles, but together they need 4 of the same 2
    length = np.full((4, 3, 1), 20000.0)
    length[2:, :2] = np.inf
    table = make_table(length / 1000.0, length, [2, 2, 1])
    with pytest.raises(InfeasibleError, match=r"targets 1, 2: need 4 vehicles together but only 2"):
        solve_dpso(table)
    with pytest.raises(InfeasibleError, match="targets 1, 2"):
        solve_milp(table)


@st.composite
def tiny_tables(draw):
    """Arbitrary small tables: coarse lengths (many ties), missing routes, any speed windows."""
    n_v = draw(st.integers(1, 4))
    n_t = draw(st.integers(1, min(2, n_v)))
    k = draw(st.integers(1, 2))
    required = [draw(st.integers(1, 2)) for _ in range(n_t)]
    lengths = draw(st.lists(st.sampled_from([np.inf, 8000.0, 12000.0, 20000.0, 30000.0]), min_size=n_v * n_t * k, max_size=n_v * n_t * k))
    exposure = draw(st.lists(st.sampled_from([0.0, 1.0, 5.0]), min_size=n_v * n_t * k, max_size=n_v * n_t * k))
    v_min = [draw(st.sampled_from([15.0, 25.0, 30.0])) for _ in range(n_v)]
    v_max = [v + draw(st.sampled_from([5.0, 20.0, 40.0])) for v in v_min]
    length = np.array(lengths).reshape(n_v, n_t, k)
    cost = length / 1000.0 + np.array(exposure).reshape(n_v, n_t, k)
    return make_table(cost, length, required, v_min, v_max)


@settings(max_examples=60, deadline=None)
@given(tiny_tables())
def test_arbitrary_tiny_tables_agree_with_brute_force(table):
    best = brute_force(table)
    solvers = (solve_milp, lambda t: solve_dpso(t, seed=0, max_iter=40), solve_enumeration)
    if not np.isfinite(best):
        for solve in solvers:
            with pytest.raises(InfeasibleError):
                solve(table)
        return
    for solve in solvers:
        result = solve(table)
        check_assignment(table, result)
        assert same(result.objective, best)


def test_milp_time_limit_reports_its_status():
    table = random_table(np.random.default_rng(3), 40, 10, 3, required=np.full(10, 4), heterogeneous=True)
    try:
        result = solve_milp(table, time_limit=0.05)
    except SolverTimeoutError as err:  # a planning error: one line at the CLI
        assert "0.05" in str(err)
        return
    assert result.stats["status"] in ("optimal", "limit")
    assert result.stats["optimal"] == (result.stats["status"] == "optimal")
    check_assignment(table, result)
    assert result.objective >= result.stats["dual_bound"] - 1e-6 * result.objective


def test_a_target_needing_no_vehicle_gets_none():
    length = np.random.default_rng(0).uniform(1e4, 3e4, (4, 3, 2))
    table = make_table(length / 1000.0, length, [2, 0, 1])
    best = brute_force(table)
    for result in (solve_milp(table), solve_dpso(table, seed=0)):
        check_assignment(table, result)
        assert (result.target != 1).all()
        assert same(result.objective, best)
