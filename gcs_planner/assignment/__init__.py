"""Coalition assignment: which vehicles serve each target, and on which of their k routes.

The planner hands every solver the same :class:`CandidateTable` (per vehicle, target and
route: cost and flyable length) and gets back an :class:`Assignment`. A solver is a plain
function ``CandidateTable -> Assignment``; see :data:`SOLVERS`.

The objective (DESIGN.md) is the sum of the assigned vehicles' route costs plus the cost
of the elongation their coalitions need, subject to: every target gets exactly
``uavs_required`` vehicles and a vehicle serves at most one target.
"""

from __future__ import annotations

from collections.abc import Callable

from .table import (
    Assignment,
    CandidateTable,
    InfeasibleError,
    check_feasible,
    evaluate,
    evaluate_swarm,
)

Solver = Callable[[CandidateTable], Assignment]


def _solvers() -> dict[str, Solver]:
    from .exact import solve_enumeration

    solvers: dict[str, Solver] = {"enumeration": solve_enumeration, "exact": solve_enumeration}
    try:  # the MILP and DPSO solvers register themselves when present
        from .milp import solve_milp

        solvers["milp"] = solvers["exact"] = solve_milp
    except ImportError:
        pass
    try:
        from .dpso import solve_dpso

        solvers["dpso"] = solve_dpso
    except ImportError:
        pass
    return solvers


def get_solver(name: str) -> Solver:
    """The solver registered under ``name`` (``dpso``, ``exact``, ``milp``, ``enumeration``)."""
    solvers = _solvers()
    try:
        return solvers[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; choose from {', '.join(sorted(solvers))}") from None


__all__ = [
    "Assignment",
    "CandidateTable",
    "InfeasibleError",
    "Solver",
    "check_feasible",
    "evaluate",
    "evaluate_swarm",
    "get_solver",
]
