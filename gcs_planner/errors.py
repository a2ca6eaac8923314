"""The planner's user-facing errors, each carrying what a user needs to fix the input.

Kept apart from the modules that raise them so that the CLI can catch them without
importing the numeric stack; the CLI turns each into one line and exit status 2.
"""

from __future__ import annotations


class PlanningError(ValueError):
    """Base of the errors caused by the scenario a user handed in (exit status 2)."""


class ScenarioError(PlanningError):
    """A scenario that cannot be planned; ``field`` is the path of the bad field."""

    def __init__(self, field: str, message: str, source: str | None = None) -> None:
        self.field = field
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        at = f"{field}: " if field else ""
        super().__init__(f"{where}{at}{message}")


class UnreachableError(PlanningError):
    """A vehicle has no threat-avoiding route to a target."""

    def __init__(self, vehicle_id: int, target_id: int, reason: str) -> None:
        self.vehicle_id = vehicle_id
        self.target_id = target_id
        super().__init__(f"vehicle {vehicle_id} cannot reach target {target_id}: {reason}")


class InfeasibleError(PlanningError):
    """No assignment satisfies the coalition sizes with the routes available."""


class SeparationError(PlanningError):
    """Two vehicles of a plan would meet, and no altitude layer allowed separates them."""

    def __init__(self, vehicle_ids: tuple[int, int], message: str) -> None:
        self.vehicle_ids = vehicle_ids
        super().__init__(message)


class ElongationError(PlanningError):
    """A path that cannot be lengthened as its coalition's TOT needs: no orbit or dogleg fits
    clear of the keep-out discs and inside the area."""


class SolverTimeoutError(PlanningError):
    """The exact solver found no feasible assignment within its time limit."""
