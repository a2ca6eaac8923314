"""Exact assignment by enumeration, for small instances and as a test oracle.

The objective splits over coalitions (a member's elongation depends only on its own
coalition), so each target's best route choice for every possible coalition is found
first, vectorised over the K^m route combinations, and the disjoint coalitions are then
combined by a depth-first search over targets with a cost bound.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..timing import elongated_tot
from .table import Assignment, CandidateTable, InfeasibleError, check_feasible, evaluate


def best_coalitions(table: CandidateTable, j: int) -> list[tuple[float, tuple[int, ...], tuple[int, ...]]]:
    """For target ``j``: every feasible coalition with its best route choice, cheapest first.

    Returns ``(cost, members, routes)`` triples.
    """
    n_v, _, n_k = table.shape
    m = int(table.required[j])
    combos = np.array(list(itertools.product(range(n_k), repeat=m)), dtype=int)  # (C, m)
    out = []
    for members in itertools.combinations(range(n_v), m):
        idx = np.array(members)
        lengths = table.length_m[idx, j][np.arange(m), combos]  # (C, m)
        costs = table.cost[idx, j][np.arange(m), combos].sum(axis=1)
        with np.errstate(invalid="ignore"):
            _, elong = elongated_tot(lengths, table.v_min[idx], table.v_max[idx])
            total = costs + table.elongation_cost_per_m * elong.sum(axis=1)
        total = np.where(np.isfinite(total), total, np.inf)
        best = int(np.argmin(total))
        if np.isfinite(total[best]):
            out.append((float(total[best]), members, tuple(int(r) for r in combos[best])))
    out.sort()
    return out


def solve_enumeration(table: CandidateTable) -> Assignment:
    """The optimum of the default objective, by exhaustive search over coalitions."""
    n_v, n_t, _ = table.shape
    check_feasible(table)  # names the targets that cannot get their coalitions
    per_target = [best_coalitions(table, j) for j in range(n_t)]
    for j, options in enumerate(per_target):
        if not options:
            raise InfeasibleError(
                f"target {table.target_ids[j]}: no {int(table.required[j])} vehicles have routes to it"
            )
    # Search targets with the fewest options first; bound by the cheapest option of each rest.
    order = sorted(range(n_t), key=lambda j: len(per_target[j]))
    floor = np.array([per_target[j][0][0] for j in order])
    rest = np.concatenate([np.cumsum(floor[::-1])[::-1][1:], [0.0]])
    best_cost = np.inf
    best: list[tuple[int, tuple[int, ...], tuple[int, ...]]] | None = None
    chosen: list[tuple[int, tuple[int, ...], tuple[int, ...]]] = []

    def dfs(depth: int, used: frozenset[int], cost: float) -> None:
        nonlocal best_cost, best
        if depth == n_t:
            if cost < best_cost:
                best_cost, best = cost, list(chosen)
            return
        j = order[depth]
        for c, members, routes in per_target[j]:
            if cost + c + rest[depth] >= best_cost:
                break  # options are sorted: none further can do better
            if used.isdisjoint(members):
                chosen.append((j, members, routes))
                dfs(depth + 1, used | set(members), cost + c)
                chosen.pop()

    dfs(0, frozenset(), 0.0)
    if best is None:
        raise InfeasibleError(
            f"no assignment gives every target its coalition from {n_v} vehicles "
            "(too few vehicles reach the targets)"
        )
    target = np.full(n_v, -1)
    route = np.full(n_v, -1)
    for j, members, routes in best:
        target[list(members)] = j
        route[list(members)] = routes
    return evaluate(table, target, route, "exact")
