"""The candidate table every solver reads, the assignment it returns, and the objective."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..errors import InfeasibleError
from ..timing import elongated_tot


@dataclass(frozen=True)
class CandidateTable:
    """Per (vehicle, target, route): cost and flyable length; ``inf`` where no route exists.

    ``cost`` and ``length_m`` have shape ``(V, T, K)``; ``required`` ``(T,)``; ``v_min``
    and ``v_max`` ``(V,)``. ``elongation_cost_per_m`` prices the metres a coalition's short
    members must add so that a common TOT exists (the length weight lambda_2 of Eq. 2, per m).
    """

    vehicle_ids: tuple[int, ...]
    target_ids: tuple[int, ...]
    required: np.ndarray
    cost: np.ndarray
    length_m: np.ndarray
    v_min: np.ndarray
    v_max: np.ndarray
    elongation_cost_per_m: float = 1e-3

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.cost.shape  # type: ignore[return-value]

    @property
    def route_exists(self) -> np.ndarray:
        """``(V, T, K)`` booleans: the route exists (finite cost and length)."""
        return np.isfinite(self.cost) & np.isfinite(self.length_m)

    @property
    def reach(self) -> np.ndarray:
        """``(V, T)`` booleans: the vehicle has at least one route to the target."""
        return self.route_exists.any(axis=2)


@dataclass(frozen=True)
class Assignment:
    """A solver's answer. ``target[v]`` and ``route[v]`` are indices, -1 for a spare vehicle."""

    target: np.ndarray
    route: np.ndarray
    objective: float
    tot_s: np.ndarray  # (T,)
    elongation_m: np.ndarray  # (V,)
    solver: str
    stats: dict | None = None


def evaluate_swarm(table: CandidateTable, target: np.ndarray, route: np.ndarray) -> np.ndarray:
    """Objective of many candidate assignments at once; ``inf`` where one is infeasible.

    ``target`` and ``route`` are integer arrays of shape ``(P, V)`` (index, -1 = spare).
    Infeasible means a coalition of the wrong size or a vehicle on a route that does not
    exist. Vectorised over P so that a whole swarm is valued in one pass.
    """
    target = np.atleast_2d(target)
    route = np.atleast_2d(route)
    n_v, n_t, _ = table.shape
    assigned = target >= 0
    t_idx = np.where(assigned, target, 0)
    r_idx = np.where(assigned, route, 0)
    v_idx = np.broadcast_to(np.arange(n_v), target.shape)
    cost = np.where(assigned, table.cost[v_idx, t_idx, r_idx], 0.0)
    length = np.where(assigned, table.length_m[v_idx, t_idx, r_idx], 0.0)
    onehot = assigned[..., None] & (target[..., None] == np.arange(n_t))  # (P, V, T)
    sizes_ok = (onehot.sum(axis=1) == table.required).all(axis=1)
    with np.errstate(invalid="ignore"):
        arrive_fast = np.where(onehot, (length / table.v_max)[..., None], 0.0)
        tot = arrive_fast.max(axis=1)  # (P, T): T* = max over members of L / v_max
        member_tot = np.take_along_axis(tot, t_idx, axis=1)
        elongation = np.where(assigned, np.maximum(0.0, member_tot * table.v_min - length), 0.0)
        total = cost.sum(axis=1) + table.elongation_cost_per_m * elongation.sum(axis=1)
    total = np.where(sizes_ok & np.isfinite(total), total, np.inf)
    return total


def evaluate(table: CandidateTable, target: np.ndarray, route: np.ndarray, solver: str) -> Assignment:
    """Build the :class:`Assignment` for one choice, with its TOTs and elongations."""
    target = np.asarray(target, dtype=int)
    route = np.asarray(route, dtype=int)
    objective = float(evaluate_swarm(table, target[None], route[None])[0])
    if not np.isfinite(objective):
        raise InfeasibleError("the chosen assignment is infeasible")
    n_t = len(table.target_ids)
    tot = np.zeros(n_t)
    elongation = np.zeros(len(target))
    for j in range(n_t):
        members = np.flatnonzero(target == j)
        if len(members) == 0:
            continue  # a target that needs no vehicle has no TOT (0)
        lengths = table.length_m[members, j, route[members]]
        t, e = elongated_tot(lengths, table.v_min[members], table.v_max[members])
        tot[j] = t
        elongation[members] = e
    return Assignment(target, route, objective, tot, elongation, solver)


def _slots(table: CandidateTable) -> np.ndarray:
    """One slot per required vehicle: the target index of each of the sum(required) slots."""
    return np.repeat(np.arange(len(table.target_ids)), np.asarray(table.required, dtype=int))


def check_feasible(table: CandidateTable) -> None:
    """Raise :class:`InfeasibleError` unless every target can get its coalition at once.

    With elongation every coalition has a common TOT (see ``timing.elongated_tot``), so an
    assignment exists iff a b-matching of vehicles to targets over existing routes does
    (Hall's condition). On failure the message names the targets of a Hall violator: a set
    whose coalitions need more vehicles than can reach any of them.
    """
    n_v = len(table.vehicle_ids)
    reach = table.reach
    slots = _slots(table)
    if len(slots) == 0 or (len(slots) <= n_v and reach.all()):
        return  # nothing required, or every vehicle reaches every target: any vehicles do
    adj = csr_matrix(reach[:, slots].T.astype(np.int8))  # (S, V)
    match = maximum_bipartite_matching(adj, perm_type="column")  # per slot: its vehicle or -1
    unmatched = np.flatnonzero(match < 0)
    if len(unmatched) == 0:
        return
    # Alternating search from one unmatched slot (Konig): the targets visited form a set
    # whose neighbours are all matched inside it, so they are fewer than it needs.
    owner = np.full(n_v, -1)
    owner[match[match >= 0]] = np.flatnonzero(match >= 0)
    seen_t: set[int] = set()
    seen_v: set[int] = set()
    stack = [int(slots[unmatched[0]])]
    while stack:
        j = stack.pop()
        if j in seen_t:
            continue
        seen_t.add(j)
        for v in np.flatnonzero(reach[:, j]):
            if v not in seen_v:
                seen_v.add(int(v))
                if owner[v] >= 0:
                    stack.append(int(slots[owner[v]]))
    targets = sorted(seen_t)
    need = int(np.asarray(table.required)[targets].sum())
    have = sorted(table.vehicle_ids[v] for v in seen_v)
    names = ", ".join(str(table.target_ids[j]) for j in targets)
    with_routes = f" ({', '.join(map(str, have))})" if have else ""
    if len(targets) == 1:
        only = f"only {len(have)} {'has a route' if len(have) == 1 else 'have routes'}"
        raise InfeasibleError(f"target {names}: needs {need} vehicles but {only} to it{with_routes}")
    raise InfeasibleError(
        f"targets {names}: need {need} vehicles together but only {len(have)} vehicles "
        f"have routes to any of them{with_routes}"
    )


def greedy_assignment(table: CandidateTable) -> tuple[np.ndarray, np.ndarray]:
    """A feasible assignment that ignores elongation: each slot gets a vehicle on its cheapest route.

    A linear assignment over (slot, vehicle) with cost ``min_r cost[v, t, r]``; a good
    starting point for the heuristics (it is the optimum whenever no coalition needs
    elongation). Call :func:`check_feasible` first.
    """
    n_v = len(table.vehicle_ids)
    slots = _slots(table)
    exists = table.route_exists
    cost = np.where(exists, table.cost, np.inf)
    best_route = np.argmin(cost, axis=2)  # (V, T)
    best_cost = cost.min(axis=2)  # (V, T), inf where unreachable
    big = 1e6 * (1.0 + np.nanmax(np.where(np.isfinite(best_cost), np.abs(best_cost), 0.0)))
    c = np.where(np.isfinite(best_cost), best_cost, big)[:, slots].T  # (S, V)
    rows, cols = linear_sum_assignment(c)
    target = np.full(n_v, -1)
    route = np.full(n_v, -1)
    target[cols] = slots[rows]
    route[cols] = best_route[cols, slots[rows]]
    return target, route
