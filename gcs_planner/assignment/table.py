"""The candidate table every solver reads, the assignment it returns, and the objective."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
        lengths = table.length_m[members, j, route[members]]
        t, e = elongated_tot(lengths, table.v_min[members], table.v_max[members])
        tot[j] = t
        elongation[members] = e
    return Assignment(target, route, objective, tot, elongation, solver)
