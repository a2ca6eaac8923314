"""Shared helpers for the assignment tests: tiny tables and a brute-force oracle."""

from __future__ import annotations

import itertools

import numpy as np

from gcs_planner.assignment import CandidateTable, evaluate_swarm


def brute_force(table: CandidateTable, no_elongation: bool = False) -> float:
    """The optimum over the full product of (target or spare) x route per vehicle.

    Independent of the solvers' shortcuts: every combination is valued by
    ``evaluate_swarm``. With ``no_elongation`` only combinations needing no elongation
    count (the paper's TOT feasibility, Eq. 11-13). ``inf`` when nothing is feasible.
    """
    n_v, n_t, n_k = table.shape
    targets = np.array(list(itertools.product(range(-1, n_t), repeat=n_v)))
    sizes = (targets[:, :, None] == np.arange(n_t)).sum(axis=1)
    targets = targets[(sizes == table.required).all(axis=1)]
    routes = np.array(list(itertools.product(range(n_k), repeat=n_v)))
    tt = np.repeat(targets, len(routes), axis=0)
    rr = np.where(tt >= 0, np.tile(routes, (len(targets), 1)), -1)
    values = evaluate_swarm(table, tt, rr)
    if no_elongation:
        zero = np.ones(len(tt), bool)
        for j in range(n_t):
            on = tt == j
            length = np.where(on, table.length_m[np.arange(n_v), np.maximum(tt, 0), np.maximum(rr, 0)], np.nan)
            with np.errstate(invalid="ignore"):
                early = np.nanmax(length / table.v_max, axis=1)
                late = np.nanmin(length / table.v_min, axis=1)
            zero &= early <= late * (1 + 1e-12)
        values = np.where(zero, values, np.inf)
    return float(values.min()) if len(values) else np.inf


def make_table(
    cost: np.ndarray,
    length: np.ndarray,
    required: list[int],
    v_min: list[float] | None = None,
    v_max: list[float] | None = None,
) -> CandidateTable:
    """A hand-built table; speeds default to the paper's 30-50 m/s."""
    cost = np.asarray(cost, dtype=float)
    n_v, n_t, _ = cost.shape
    return CandidateTable(
        vehicle_ids=tuple(range(1, n_v + 1)),
        target_ids=tuple(range(1, n_t + 1)),
        required=np.array(required),
        cost=cost,
        length_m=np.asarray(length, dtype=float),
        v_min=np.array(v_min if v_min is not None else [30.0] * n_v),
        v_max=np.array(v_max if v_max is not None else [50.0] * n_v),
    )
