"""Coalition assignment: which vehicles serve each target, and on which of their k routes.

The planner hands every solver the same :class:`CandidateTable` (per vehicle, target and
route: cost and flyable length) and gets back an :class:`Assignment`. A solver is a plain
function ``CandidateTable -> Assignment``; see :data:`SOLVERS`.

The objective (docs/design.md) is the sum of the assigned vehicles' route costs plus the cost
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


#: Solver names and the modules that hold them (imported only when asked for).
_SOLVERS = {
    "dpso": ("dpso", "solve_dpso"),
    "exact": ("milp", "solve_milp"),
    "milp": ("milp", "solve_milp"),
    "enumeration": ("exact", "solve_enumeration"),
}


def get_solver(name: str) -> Solver:
    """The solver registered under ``name`` (``dpso``, ``exact``, ``milp``, ``enumeration``)."""
    import importlib

    try:
        module, func = _SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; choose from {', '.join(sorted(_SOLVERS))}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), func)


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
