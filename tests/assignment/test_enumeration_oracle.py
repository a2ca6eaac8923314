"""The exact enumeration solver against a naive enumeration of every assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs_planner.assignment import CandidateTable, evaluate_swarm
from gcs_planner.assignment.exact import solve_enumeration
from gcs_planner.errors import InfeasibleError


def random_table(rng: np.random.Generator, n_v: int, n_t: int, k: int) -> CandidateTable:
    required = rng.integers(1, 3, n_t)
    while required.sum() > n_v:
        required[rng.integers(n_t)] = 1
        if required.sum() > n_v:
            required = required[:-1]
            n_t -= 1
    length = rng.uniform(15000, 45000, (n_v, n_t, k))
    length.sort(axis=2)
    cost = length / 1000 + rng.uniform(0, 8, (n_v, n_t, k))
    missing = rng.random((n_v, n_t, k)) < 0.1
    missing[..., 0] = False
    cost[missing] = np.inf
    length[missing] = np.inf
    v_min = rng.uniform(18, 32, n_v)
    return CandidateTable(tuple(range(1, n_v + 1)), tuple(range(1, n_t + 1)), required, cost, length,
                          v_min, v_min + rng.uniform(5, 25, n_v))


def naive(table: CandidateTable) -> float:
    n_v, n_t, k = table.shape
    choices = [(-1, -1)] + [(t, r) for t in range(n_t) for r in range(k)]
    combos = np.array(list(itertools.product(range(len(choices)), repeat=n_v)))
    ch = np.array(choices)
    return float(evaluate_swarm(table, ch[combos, 0], ch[combos, 1]).min())


@pytest.mark.parametrize("seed", range(25))
def test_enumeration_equals_naive(seed: int) -> None:
    rng = np.random.default_rng(seed)
    table = random_table(rng, int(rng.integers(2, 6)), int(rng.integers(1, 3)), int(rng.integers(1, 4)))
    best = naive(table)
    if not np.isfinite(best):
        with pytest.raises(InfeasibleError):
            solve_enumeration(table)
        return
    a = solve_enumeration(table)
    assert a.objective == pytest.approx(best, rel=1e-12)
    # the answer itself is feasible and valued as claimed
    assert evaluate_swarm(table, a.target[None], a.route[None])[0] == pytest.approx(a.objective)
    for j, n in enumerate(table.required):
        assert (a.target == j).sum() == n


def test_infeasible_names_the_target() -> None:
    rng = np.random.default_rng(0)
    table = random_table(rng, 3, 1, 2)
    cost = table.cost.copy()
    cost[:, 0, :] = np.inf
    bad = CandidateTable(table.vehicle_ids, table.target_ids, np.array([2]), cost, table.length_m,
                         table.v_min, table.v_max)
    with pytest.raises(InfeasibleError, match="target 1"):
        solve_enumeration(bad)
