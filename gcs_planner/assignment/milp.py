"""Exact assignment as a mixed-integer linear programme, solved by HiGHS (``scipy.optimize.milp``).

Variables: binary ``x[v, t, r]`` for every route that exists; per target a continuous
TOT ``T_t``; per vehicle a continuous elongation ``e_v >= 0``. Constraints:

- coalition sizes: ``sum_{v,r} x[v,t,r] = required[t]``;
- one target per vehicle: ``sum_{t,r} x[v,t,r] <= 1``;
- TOT (Eq. 9, 11 with elongation): ``T_t >= sum_r (L[v,t,r] / vmax_v) x[v,t,r]`` per (v, t);
- elongation: ``e_v >= vmin_v T_t - sum_r L[v,t,r] x[v,t,r] - M[v,t] (1 - sum_r x[v,t,r])``
  per (v, t), with ``M[v,t] = vmin_v * max_{u,r} L[u,t,r] / vmax_u``, the largest value
  ``vmin_v T_t`` can take at an optimum, so the row is slack exactly when v is not on t.

The objective ``sum cost x + elongation_cost_per_m * sum e`` is then the objective of
``evaluate_swarm``: at an optimum T_t is the largest member ``L / vmax`` and ``e_v`` is
``max(0, vmin_v T_t - L_v)``, as in ``timing.elongated_tot``.

With ``elongation=False`` the paper's form is solved instead (Eq. 9-13 without
elongation): no ``T`` or ``e``, and for two routes a, b of different vehicles to one
target whose windows are disjoint (``L_a / vmax_a > L_b / vmin_b``) the exclusion
``x_a + x_b <= 1``. Its optimum is never below the elongated one.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_matrix

from ..errors import SolverTimeoutError
from .table import Assignment, CandidateTable, InfeasibleError, check_feasible, evaluate

_STATUS = {0: "optimal", 1: "limit", 2: "infeasible", 3: "unbounded", 4: "error"}


def _number(value: object) -> float:
    """A solver statistic as a float, NaN when HiGHS did not report it."""
    return float(value) if value is not None else float("nan")  # type: ignore[arg-type]


def _rows(entries: list[tuple[np.ndarray, np.ndarray, np.ndarray]], n_cols: int) -> coo_matrix:
    """Stack (row, col, value) triplets, rows numbered consecutively, into one sparse matrix."""
    rows, cols, vals = (np.concatenate(a) for a in zip(*entries, strict=True))
    return coo_matrix((vals, (rows, cols)), shape=(int(rows.max()) + 1, n_cols))


def solve_milp(
    table: CandidateTable,
    *,
    time_limit: float | None = 60.0,
    elongation: bool = True,
    mip_rel_gap: float = 1e-9,
) -> Assignment:
    """The optimum of the default objective by MILP (HiGHS); ``elongation=False`` for the paper's form.

    ``stats``: ``status`` (``optimal`` or ``limit``), ``optimal``, ``milp_objective`` (the
    solver's value, equal to ``objective`` up to tolerance), ``dual_bound``, ``mip_gap``,
    ``time_s``, ``nodes``, ``variables``, ``constraints``, ``form``. A time limit that
    ends with a feasible solution returns it with ``optimal`` false; one without raises
    :class:`~gcs_planner.errors.SolverTimeoutError`. Raises :class:`InfeasibleError` naming the target when too few
    vehicles have routes (or, without elongation, when no windows can be made to meet).
    """
    check_feasible(table)
    n_v, n_t, _ = table.shape
    vv, tt, rr = np.nonzero(table.route_exists)
    n_x = len(vv)
    length = table.length_m[vv, tt, rr]
    cost = table.cost[vv, tt, rr]
    x_cols = np.arange(n_x)
    required = np.asarray(table.required, dtype=float)

    # rows 0..T-1: coalition sizes; T..T+V-1: one target per vehicle
    entries = [(tt, x_cols, np.ones(n_x)), (n_t + vv, x_cols, np.ones(n_x))]
    lb = [required, np.zeros(n_v)]
    ub = [required, np.ones(n_v)]
    n_rows = n_t + n_v
    if elongation:
        n_cols = n_x + n_t + n_v
        col_t, col_e = n_x, n_x + n_t
        pair, pair_of = np.unique(vv * n_t + tt, return_inverse=True)  # the (v, t) with a route
        pv, pt = pair // n_t, pair % n_t
        n_pair = len(pair)
        early = length / table.v_max[vv]  # L / vmax per route
        t_max = np.zeros(n_t)
        np.maximum.at(t_max, tt, early)
        big_m = table.v_min[pv] * t_max[pt]  # (pairs,)
        # TOT: T_t - sum_r (L / vmax) x >= 0
        r0 = n_rows + np.arange(n_pair)
        entries += [(r0, col_t + pt, np.ones(n_pair)), (r0[pair_of], x_cols, -early)]
        lb.append(np.zeros(n_pair))
        ub.append(np.full(n_pair, np.inf))
        n_rows += n_pair
        # elongation: e_v - vmin_v T_t + sum_r (L - M) x >= -M
        r1 = n_rows + np.arange(n_pair)
        entries += [
            (r1, col_e + pv, np.ones(n_pair)),
            (r1, col_t + pt, -table.v_min[pv]),
            (r1[pair_of], x_cols, length - big_m[pair_of]),
        ]
        lb.append(-big_m)
        ub.append(np.full(n_pair, np.inf))
        n_rows += n_pair
        c = np.concatenate([cost, np.zeros(n_t), np.full(n_v, table.elongation_cost_per_m)])
        integrality = np.concatenate([np.ones(n_x), np.zeros(n_t + n_v)])
        bounds = Bounds(
            np.zeros(n_cols), np.concatenate([np.ones(n_x), t_max, np.full(n_v, np.inf)])
        )
    else:
        n_cols = n_x
        early = length / table.v_max[vv]
        late = length / table.v_min[vv]
        for j in range(n_t):
            at = np.flatnonzero(tt == j)
            clash = early[at][:, None] > late[at][None, :] * (1 + 1e-12)
            clash |= clash.T
            clash &= vv[at][:, None] != vv[at][None, :]
            a, b = np.nonzero(np.triu(clash, 1))
            if len(a):
                rows = n_rows + np.arange(len(a))
                entries += [(rows, at[a], np.ones(len(a))), (rows, at[b], np.ones(len(a)))]
                lb.append(np.zeros(len(a)))
                ub.append(np.ones(len(a)))
                n_rows += len(a)
        c = cost
        integrality = np.ones(n_x)
        bounds = Bounds(np.zeros(n_x), np.ones(n_x))

    a_mat = _rows(entries, n_cols)
    options: dict[str, float | bool] = {"mip_rel_gap": mip_rel_gap}
    if time_limit is not None:
        options["time_limit"] = float(time_limit)
    t0 = time.perf_counter()
    res = milp(
        c,
        constraints=LinearConstraint(a_mat.tocsr(), np.concatenate(lb), np.concatenate(ub)),
        integrality=integrality,
        bounds=bounds,
        options=options,
    )
    elapsed = time.perf_counter() - t0
    status = _STATUS.get(res.status, "error")
    if res.status == 2:
        raise InfeasibleError(
            "no assignment gives every coalition intersecting TOT windows without elongation"
            if not elongation
            else "no assignment gives every target its coalition (MILP infeasible)"
        )
    if res.x is None:
        if res.status == 1:
            raise SolverTimeoutError(f"the exact solver (MILP) found no feasible assignment within "
                                     f"{time_limit:g} s: try --solver dpso")
        raise RuntimeError(f"the MILP failed: {res.message}")
    chosen = np.flatnonzero(res.x[:n_x] > 0.5)
    target = np.full(n_v, -1)
    route = np.full(n_v, -1)
    target[vv[chosen]] = tt[chosen]
    route[vv[chosen]] = rr[chosen]
    result = evaluate(table, target, route, "milp")
    stats = {
        "status": status,
        "optimal": res.status == 0,
        "milp_objective": float(res.fun),
        "dual_bound": _number(getattr(res, "mip_dual_bound", None)),
        "mip_gap": _number(getattr(res, "mip_gap", None)),
        "time_s": elapsed,
        "nodes": int(getattr(res, "mip_node_count", None) or 0),
        "variables": n_cols,
        "constraints": n_rows,
        "form": "elongation" if elongation else "windows",
        "message": str(res.message),
    }
    return Assignment(
        result.target, result.route, result.objective, result.tot_s, result.elongation_m, "milp", stats
    )
