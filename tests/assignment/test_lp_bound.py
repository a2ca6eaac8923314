"""DPSO's LP-relaxation bound: below the optimum always, and a stop by proof is the optimum."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.assignment import evaluate_swarm
from gcs_planner.assignment.dpso import (
    PROOF_GAP,
    TotTable,
    _lagrangian,
    _Swarm,
    assign_at_tots,
    lp_bound,
    solve_dpso,
)
from gcs_planner.assignment.exact import solve_enumeration
from gcs_planner.assignment.synthetic import random_instance


def greedy_labels(table) -> np.ndarray:
    """One feasible position (label T = spare) to start the column generation from."""
    from gcs_planner.assignment.table import greedy_assignment

    target, _ = greedy_assignment(table)
    return np.where(target < 0, len(table.target_ids), target)[None]


@pytest.mark.parametrize("seed", range(30))
def test_lagrangian_bound_is_below_the_optimum_for_any_prices(seed):
    table = random_instance(seed)
    best = solve_enumeration(table).objective
    tots = TotTable(table)
    rng = np.random.default_rng(seed)
    req = np.asarray(table.required)
    for scale in (0.0, 1.0, 10.0, 100.0):
        bound, _, _ = _lagrangian(tots, req, scale * rng.random(table.shape[0]))
        assert bound <= best + 1e-9 * best


@pytest.mark.parametrize("seed", range(40))
def test_lp_bound_is_below_the_optimum_and_an_integral_lp_is_an_assignment_at_it(seed):
    table = random_instance(seed + 1000)
    best = solve_enumeration(table).objective
    tots = TotTable(table)
    bound, stats = lp_bound(table, tots, greedy_labels(table))
    assert bound <= best + PROOF_GAP * best
    assert stats["stop"] in {"lp_optimal", "rounds"}  # no upper bound given: never "proven"
    if stats["labels"] is not None:
        x = stats["labels"][None]
        r = np.zeros_like(x)
        swarm = _Swarm(table, np.random.default_rng(0), tots)
        swarm.best_routes(x, r)
        value = float(evaluate_swarm(table, *swarm.to_assignment(x, r))[0])
        assert value == pytest.approx(bound, rel=1e-9)
        assert value == pytest.approx(best, rel=1e-9)  # at a lower bound: optimal


def test_lp_bound_stops_when_it_reaches_the_upper_bound():
    table = random_instance(7)
    best = solve_enumeration(table).objective
    bound, stats = lp_bound(table, TotTable(table), greedy_labels(table), upper=best)
    if stats["stop"] == "proven":
        assert bound >= best - PROOF_GAP * best
    else:  # an LP with a gap: it ran to the LP optimum below the optimum
        assert stats["stop"] == "lp_optimal" and bound < best


def test_a_stop_by_proof_returns_the_optimum():
    proven = 0
    for seed in range(40):
        table = random_instance(seed + 2000)
        result = solve_dpso(table, seed=seed)
        if result.stats["proven_optimal"]:
            proven += 1
            best = solve_enumeration(table).objective
            assert result.objective <= best + PROOF_GAP * best
            assert result.stats["bound"] <= best + PROOF_GAP * best
    assert proven >= 20  # the bound does prove most of them


def test_without_the_lp_the_bound_is_the_assignment_one_and_results_agree():
    table = random_instance(11)
    with_lp = solve_dpso(table, seed=3)
    without = solve_dpso(table, seed=3, lp_bound=False)
    assert without.stats["lp_stop"] == "not_run" and without.stats["lp_rounds"] == 0
    assert without.stats["bound"] <= with_lp.stats["bound"] + 1e-12
    assert with_lp.objective == pytest.approx(without.objective, rel=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_assignment_at_the_optimums_tots_is_the_optimum_and_no_tots_beat_it(seed):
    """``min_q assign_at_tots(q)`` is the optimum: exact at the optimum's own TOTs, never below."""
    table = random_instance(seed + 3000)
    best = solve_enumeration(table)
    tots = TotTable(table)
    q = np.array([min(int(np.searchsorted(t, best.tot_s[j] * (1 - 1e-12))), max(len(t) - 1, 0))
                  for j, t in enumerate(tots.times)])
    value, target = assign_at_tots(table, tots, q)
    assert value == pytest.approx(best.objective, rel=1e-9)
    assert np.array_equal(np.bincount(target[target >= 0], minlength=len(table.required)), table.required)
    rng = np.random.default_rng(seed)
    for _ in range(10):
        other = np.array([rng.integers(len(t)) if len(t) else 0 for t in tots.times])
        value, _ = assign_at_tots(table, tots, other)
        assert value >= best.objective - 1e-9 * best.objective
