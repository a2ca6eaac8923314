"""The candidate table every solver reads, the assignment it returns, and the objective."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..errors import InfeasibleError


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

    @cached_property
    def route_exists(self) -> np.ndarray:
        """``(V, T, K)`` booleans: the route exists (finite cost and length); read-only, computed once."""
        exists = np.isfinite(self.cost) & np.isfinite(self.length_m)
        exists.flags.writeable = False
        return exists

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
    return _objective_terms(table, target, route)[0]


def _objective_terms(
    table: CandidateTable, target: np.ndarray, route: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`evaluate_swarm`'s pass: the objectives ``(P,)``, TOTs ``(P, T)`` and elongations ``(P, V)``.

    The TOT and the elongations are those of ``timing.elongated_tot`` (``T* = max L / v_max``
    over the members; a target without members gets 0), element for element.
    """
    target = np.asarray(target)
    route = np.asarray(route)
    if target.ndim == 1:
        target = target[None]
    if route.ndim == 1:
        route = route[None]
    n_v, n_t, _ = table.shape
    assigned = target >= 0
    t_idx = np.maximum(target, 0)  # a spare's -1 -> 0, masked below
    r_idx = np.where(assigned, route, 0)
    v_idx = np.arange(n_v)  # broadcast against (P, V)
    cost = np.where(assigned, table.cost[v_idx, t_idx, r_idx], 0.0)
    length = np.where(assigned, table.length_m[v_idx, t_idx, r_idx], 0.0)
    onehot = target[:, None, :] == np.arange(n_t)[:, None]  # (P, T, V); a spare's -1 matches none
    sizes_ok = (onehot.sum(axis=2) == table.required).all(axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf: a vehicle on a route that does not exist
        arrive_fast = np.where(onehot, (length / table.v_max)[:, None, :], 0.0)
        tot = arrive_fast.max(axis=2)  # (P, T): T* = max over members of L / v_max
        member_tot = tot[np.arange(len(tot))[:, None], t_idx]
        elongation = np.where(assigned, np.maximum(0.0, member_tot * table.v_min - length), 0.0)
        total = cost.sum(axis=1) + table.elongation_cost_per_m * elongation.sum(axis=1)
    total = np.where(sizes_ok & np.isfinite(total), total, np.inf)
    return total, tot, elongation


def evaluate(table: CandidateTable, target: np.ndarray, route: np.ndarray, solver: str) -> Assignment:
    """Build the :class:`Assignment` for one choice, with its TOTs and elongations (``timing.elongated_tot``)."""
    target = np.asarray(target, dtype=int)
    route = np.asarray(route, dtype=int)
    total, tot, elongation = _objective_terms(table, target[None], route[None])
    objective = float(total[0])
    if not np.isfinite(objective):
        raise InfeasibleError("the chosen assignment is infeasible")
    return Assignment(target, route, objective, tot[0], elongation[0], solver)


def _slots(table: CandidateTable) -> np.ndarray:
    """One slot per required vehicle: the target index of each of the sum(required) slots."""
    return np.arange(len(table.target_ids)).repeat(np.asarray(table.required, dtype=int))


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
    if len(slots) == 0 or (len(slots) <= n_v and np.count_nonzero(reach) == reach.size):  # reach.all(), cheaper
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


def slot_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The least-cost matching of slots (rows) to vehicles (columns) for an ``(S, V)`` cost
    matrix in which ``inf`` forbids a pair: the Hungarian method (``linear_sum_assignment``)
    on the matrix with each ``inf`` a big M. Returns the rows, the columns and the total,
    ``inf`` when the matching needs a forbidden pair."""
    finite = np.isfinite(cost)
    big = 1e6 * (1.0 + float(np.abs(cost[finite]).max(initial=0.0)))
    c = np.where(finite, cost, big)
    rows, cols = linear_sum_assignment(c)
    value = float(c[rows, cols].sum())
    return rows, cols, (value if value < big else np.inf)


def greedy_assignment(table: CandidateTable) -> tuple[np.ndarray, np.ndarray]:
    """A feasible assignment that ignores elongation: each slot gets a vehicle on its cheapest route.

    A linear assignment over (slot, vehicle) with cost ``min_r cost[v, t, r]``; a good
    starting point for the heuristics (it is the optimum whenever no coalition needs
    elongation). Call :func:`check_feasible` first.
    """
    n_v = len(table.vehicle_ids)
    slots = _slots(table)
    cost = np.where(table.route_exists, table.cost, np.inf)
    best_route = cost.argmin(axis=2)  # (V, T)
    best_cost = cost.min(axis=2)  # (V, T), inf where unreachable
    rows, cols, _ = slot_assignment(best_cost[:, slots].T)  # (S, V)
    target = np.full(n_v, -1)
    route = np.full(n_v, -1)
    target[cols] = slots[rows]
    route[cols] = best_route[cols, slots[rows]]
    return target, route
