"""Seeded random candidate tables, for tests and benchmarks of the solvers.

The numbers imitate what the planner produces for a 30 km x 30 km area: route lengths are
the start-target distance times a detour factor that grows with the route's rank, costs
are Eq. 2 with lambda_2 = 1 per km (length in km plus a threat-exposure term), the k
routes of a pair are sorted by cost (k-best), and speed windows are the paper's
30-50 m/s or, for heterogeneous teams, drawn per vehicle. Some pairs have fewer than k
routes or none at all (``inf``), as when a keep-out disc blocks the way.
"""

from __future__ import annotations

import numpy as np

from .table import CandidateTable, InfeasibleError, check_feasible


def random_table(
    rng: np.random.Generator,
    n_vehicles: int,
    n_targets: int,
    k: int = 3,
    *,
    required: np.ndarray | None = None,
    heterogeneous: bool = False,
    missing: float = 0.0,
    partial: float = 0.0,
    area_m: float = 30000.0,
) -> CandidateTable:
    """A random table of ``n_vehicles x n_targets x k`` candidate routes.

    ``missing`` is the probability that a (vehicle, target) pair has no route, ``partial``
    that it has fewer than k. ``required`` defaults to 1-4 vehicles per target, at most
    ``n_vehicles`` in all. The table may be infeasible when ``missing`` is high: see
    :func:`random_instance` for one that is not.
    """
    if required is None:
        if n_targets > n_vehicles:
            raise ValueError(f"{n_targets} targets need more than {n_vehicles} vehicles")
        required = rng.integers(1, 5, n_targets)
        while required.sum() > n_vehicles:
            required[int(np.argmax(required))] -= 1
    required = np.asarray(required, dtype=int)
    starts = np.column_stack([rng.uniform(0, 0.45, n_vehicles), rng.uniform(0, 1, n_vehicles)]) * area_m
    goals = np.column_stack([rng.uniform(0.55, 1, n_targets), rng.uniform(0, 1, n_targets)]) * area_m
    dist = np.linalg.norm(starts[:, None, :] - goals[None, :, :], axis=2)  # (V, T)
    rank = np.arange(k)
    detour = 1.0 + rng.uniform(0.02, 0.15, (n_vehicles, n_targets, k)) + 0.08 * rank * rng.uniform(
        0.5, 1.5, (n_vehicles, n_targets, k)
    )
    length = dist[..., None] * detour
    exposure = rng.exponential(4.0, (n_vehicles, n_targets, k)) / (1.0 + 0.5 * rank)
    cost = length / 1000.0 + exposure
    order = np.argsort(cost, axis=2)  # k-best: route 0 is the cheapest
    cost = np.take_along_axis(cost, order, axis=2)
    length = np.take_along_axis(length, order, axis=2)
    n_routes = np.full((n_vehicles, n_targets), k)
    few = rng.random((n_vehicles, n_targets)) < partial
    n_routes[few] = rng.integers(1, max(k, 2), few.sum())
    n_routes[rng.random((n_vehicles, n_targets)) < missing] = 0
    absent = rank >= n_routes[..., None]
    cost[absent] = np.inf
    length[absent] = np.inf
    if heterogeneous:
        v_min = rng.uniform(20.0, 32.0, n_vehicles)
        v_max = v_min + rng.uniform(8.0, 25.0, n_vehicles)
    else:
        v_min = np.full(n_vehicles, 30.0)
        v_max = np.full(n_vehicles, 50.0)
    return CandidateTable(
        vehicle_ids=tuple(range(1, n_vehicles + 1)),
        target_ids=tuple(range(1, n_targets + 1)),
        required=required,
        cost=cost,
        length_m=length,
        v_min=v_min,
        v_max=v_max,
        elongation_cost_per_m=1e-3,
    )


def random_instance(
    seed: int, max_vehicles: int = 8, max_targets: int = 4, k: int = 3
) -> CandidateTable:
    """A feasible random instance of at most the given size, fixed by ``seed``.

    Sizes, coalition sizes (1-4), heterogeneity and missing routes are all drawn: about
    half the teams are heterogeneous and about half the instances lack some routes.
    """
    rng = np.random.default_rng(seed)
    while True:
        n_t = int(rng.integers(1, max_targets + 1))
        required = rng.integers(1, 5, n_t)
        while required.sum() > max_vehicles:
            required[int(np.argmax(required))] -= 1
        n_v = int(rng.integers(required.sum(), max_vehicles + 1))
        gaps = rng.random() < 0.5
        table = random_table(
            rng,
            n_v,
            n_t,
            k,
            required=required,
            heterogeneous=bool(rng.random() < 0.5),
            missing=0.15 if gaps else 0.0,
            partial=0.3 if gaps else 0.0,
        )
        try:
            check_feasible(table)
        except InfeasibleError:
            continue
        return table
