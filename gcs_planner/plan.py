"""The pipeline: Scenario -> routes -> smoothing -> candidate table -> assignment -> Plan.

Pure: frozen dataclasses and numpy arrays in and out, no I/O. ``Plan.to_dict`` gives
the plan JSON of DESIGN.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .assignment import Assignment, CandidateTable, get_solver
from .errors import InfeasibleError, UnreachableError
from .routes import ExposureModel, Route, RouteGraph, build_route_graph, k_best_routes
from .scenario import Scenario, Target, Vehicle
from .separation import SeparationReport, separate
from .smoothing import Path, elongate, smooth
from .timing import speeds

#: Spacing of the sampled ``path`` in the plan JSON (DESIGN.md: at most 50 m).
PATH_SAMPLE_M = 50.0


@dataclass(frozen=True)
class Candidate:
    """One of the k routes of a vehicle to a target, smoothed for that vehicle."""

    route: Route
    path: Path

    @property
    def length_m(self) -> float:
        return self.path.length_m


@dataclass(frozen=True)
class VehiclePlan:
    """What one vehicle flies. ``target_id`` is ``None`` for a spare vehicle."""

    vehicle: Vehicle
    target_id: int | None = None
    route_index: int | None = None
    route: Route | None = None
    path: Path | None = None
    speed_mps: float | None = None
    arrival_s: float | None = None
    elongation_m: float = 0.0
    altitude_m: float | None = None  # its altitude layer (issue 15); None: the scenario's

    @property
    def id(self) -> int:
        return self.vehicle.id


@dataclass(frozen=True)
class CoalitionPlan:
    """A target, the vehicles that serve it, and their common time over target."""

    target: Target
    vehicle_ids: tuple[int, ...]
    tot_s: float


@dataclass(frozen=True)
class Plan:
    """The planner's result for a scenario."""

    scenario: Scenario
    solver: str
    objective: float
    coalitions: tuple[CoalitionPlan, ...]
    vehicles: tuple[VehiclePlan, ...]
    candidates: dict[tuple[int, int], tuple[Candidate, ...]]
    graph: RouteGraph
    timing_ms: dict[str, float] = field(default_factory=dict)
    reserve: float = 0.0
    wind_en: tuple[float, float] = (0.0, 0.0)  # the wind planned for, m/s east/north
    separation: SeparationReport | None = None  # the 4D check (issue 15)

    def vehicle(self, vehicle_id: int) -> VehiclePlan:
        for vp in self.vehicles:
            if vp.id == vehicle_id:
                return vp
        raise KeyError(vehicle_id)

    @property
    def assigned(self) -> tuple[VehiclePlan, ...]:
        return tuple(vp for vp in self.vehicles if vp.target_id is not None)

    def to_dict(self) -> dict:
        """The plan JSON contract of DESIGN.md."""

        def pts(a: np.ndarray) -> list[list[float]]:
            return np.round(np.asarray(a, dtype=float), 2).tolist()

        vehicles = []
        for vp in self.vehicles:
            d: dict = {"id": vp.id, "target": vp.target_id}
            if vp.target_id is not None:
                assert vp.route is not None and vp.path is not None
                d.update(
                    route=vp.route_index,
                    speed_mps=round(vp.speed_mps, 4),
                    route_length_m=round(vp.route.length_m, 3),
                    route_cost=round(vp.route.cost, 4),
                    elongation_m=round(vp.elongation_m, 3),
                    waypoints=pts(vp.route.waypoints),
                    path=pts(vp.path.sample(PATH_SAMPLE_M)),
                    path_length_m=round(vp.path.length_m, 3),
                    arrival_s=round(vp.arrival_s, 4),
                    turn_radius_m=round(vp.vehicle.turn_radius(), 2),
                    altitude_m=round(vp.altitude_m if vp.altitude_m is not None
                                     else self.scenario.altitude_m, 2),
                )
            vehicles.append(d)
        return {
            "scenario": self.scenario.name,
            "solver": self.solver,
            "speed_reserve": self.reserve,
            "wind_mps": list(self.wind_en),
            "objective": round(self.objective, 6),
            "targets": [
                {"id": c.target.id, "vehicles": list(c.vehicle_ids), "tot_s": round(c.tot_s, 4)}
                for c in self.coalitions
            ],
            "vehicles": vehicles,
            "unassigned": [vp.id for vp in self.vehicles if vp.target_id is None],
            "candidates": [
                {
                    "vehicle": vid,
                    "target": tid,
                    "routes": [
                        {"length_m": round(c.length_m, 3), "cost": round(c.route.cost, 4)}
                        for c in cands
                    ],
                }
                for (vid, tid), cands in self.candidates.items()
            ],
            "separation": self.separation.to_dict() if self.separation is not None else None,
            "timing_ms": {k: round(v, 3) for k, v in self.timing_ms.items()},
        }


def clearance_m(scenario: Scenario) -> float:
    """How far routes keep from keep-out discs and the area's edge: the largest turn radius.

    A smoothed turn stays within R of its corner's legs (see ``smoothing``), so routes kept
    R clear give paths that stay out of keep-out discs and inside the area; where the
    smoother had to collapse a very short leg that bound can fail, and
    :func:`flyable_candidates` checks every sampled path anyway.
    """
    return max(v.turn_radius() for v in scenario.vehicles)


#: Extra routes searched per pair, so that k flyable ones remain after :func:`flyable_candidates`.
SPARE_ROUTES = 3
#: Relative tolerance within which a smoothed path counts as length-matched to its route.
LENGTH_MATCH_REL = 1e-3


def path_is_clear(scenario: Scenario, path: Path, spacing_m: float = 10.0) -> bool:
    """The sampled path stays inside the area and out of every keep-out disc."""
    pts = path.sample(spacing_m)
    xmin, ymin, xmax, ymax = scenario.area_m
    eps = 1e-6
    if not ((pts[:, 0] >= xmin - eps).all() and (pts[:, 0] <= xmax + eps).all()
            and (pts[:, 1] >= ymin - eps).all() and (pts[:, 1] <= ymax + eps).all()):
        return False
    discs = np.array([[t.x, t.y, t.radius_m] for t in scenario.threats if t.radius_m > 0])
    if len(discs) == 0:
        return True
    d = np.linalg.norm(pts[:, None, :] - discs[None, :, :2], axis=-1)
    return bool((d >= discs[None, :, 2]).all())


def flyable_candidates(
    scenario: Scenario, graph: RouteGraph, vehicle: Vehicle, target: Target, k: int
) -> tuple[Candidate, ...]:
    """The k cheapest routes whose smoothed paths are clear and length-matched.

    A route whose smoothed path would enter a keep-out disc or leave the area (possible when
    the smoother has to collapse a very short leg) is dropped. So is one whose path cannot be
    made as long as the route (a sharp reversal on a short leg), unless no route of the pair
    can: then the best of those stays, timed on its path's exact length as every path is.
    Raises :class:`UnreachableError` when no route has a clear path.
    """
    radius = vehicle.turn_radius()
    clear = [
        c
        for r in k_best_routes(graph, vehicle, target, k + SPARE_ROUTES)
        if path_is_clear(scenario, (c := Candidate(r, smooth(r.waypoints, radius))).path)
    ]
    if not clear:
        raise UnreachableError(vehicle.id, target.id,
                               "no route leaves room to smooth it clear of the keep-out discs")
    matched = [c for c in clear
               if abs(c.path.length_m - c.route.length_m) <= LENGTH_MATCH_REL * c.route.length_m]
    return tuple((matched or clear)[:k])


#: Default share of each speed window held back for in-flight correction (see plan_mission).
DEFAULT_RESERVE = 0.1


def planning_window(vehicle: Vehicle, reserve: float, wind_mps: float = 0.0) -> tuple[float, float]:
    """The ground-speed window the plan uses (Eq. 9-10's ``[v_min, v_max]`` in still air).

    In a wind of ``wind_mps`` a ground speed ``g`` can be held along every heading only if
    ``g + |w| <= v_max`` (into the wind) and ``g - |w| >= v_min`` (with it), so the window
    is ``[v_min + |w|, v_max - |w|]``: each leg of a path is then flown at the airspeed that
    gives the planned ground speed along it (the mission's per-leg speed commands), and the
    vehicle keeps the constant ground speed ``v = L / TOT`` the timing assumes. ``reserve``
    of the window's width is held back at each end. Raises :class:`InfeasibleError` when the
    wind leaves no window.
    """
    lo, hi = vehicle.v_min + wind_mps, vehicle.v_max - wind_mps
    if hi <= lo:
        raise InfeasibleError(
            f"vehicle {vehicle.id}: a {wind_mps:g} m/s wind leaves no ground speed that every heading "
            f"allows with airspeeds {vehicle.v_min:g}-{vehicle.v_max:g} m/s")
    margin = reserve * (hi - lo)
    return lo + margin, hi - margin


def candidate_table(
    scenario: Scenario, candidates: dict[tuple[int, int], tuple[Candidate, ...]], k: int,
    reserve: float = 0.0, wind_mps: float = 0.0,
) -> CandidateTable:
    """Arrange the candidates as the ``(V, T, K)`` arrays the solvers read."""
    windows = np.array([planning_window(v, reserve, wind_mps) for v in scenario.vehicles])
    n_v, n_t = len(scenario.vehicles), len(scenario.targets)
    cost = np.full((n_v, n_t, k), np.inf)
    length = np.full((n_v, n_t, k), np.inf)
    for i, v in enumerate(scenario.vehicles):
        for j, t in enumerate(scenario.targets):
            for r, c in enumerate(candidates[(v.id, t.id)]):
                cost[i, j, r] = c.route.cost
                length[i, j, r] = c.length_m
    return CandidateTable(
        vehicle_ids=tuple(v.id for v in scenario.vehicles),
        target_ids=tuple(t.id for t in scenario.targets),
        required=np.array([t.uavs_required for t in scenario.targets]),
        cost=cost,
        length_m=length,
        v_min=windows[:, 0],
        v_max=windows[:, 1],
        # lambda_2 of Eq. 2 prices length per km (see routes): per metre it is lambda_2 / 1000
        elongation_cost_per_m=scenario.weights.length / 1000.0,
    )


def plan_mission(
    scenario: Scenario,
    solver: str = "dpso",
    k: int = 3,
    seed: int = 0,
    exposure: ExposureModel = "midpoint",
    reserve: float = DEFAULT_RESERVE,
    wind_en: tuple[float, float] = (0.0, 0.0),
    allow_conflicts: bool = False,
) -> Plan:
    """Plan a scenario end to end (the whole pipeline of DESIGN.md).

    ``reserve`` is the share of every speed window held back at each end (default 10 %):
    TOTs and speeds are planned inside ``[v_min + r w, v_max - r w]`` (w the window's width)
    so that the in-flight correction has authority left to make up the loiter exit, wind
    and tracking error; ``reserve=0`` plans exactly Eq. 9-12's earliest common TOT.
    ``wind_en`` (m/s east, north: where the air moves to) is the wind to plan for: speeds and
    TOTs are then ground speeds every heading can hold (:func:`planning_window`) and the
    missions carry an airspeed per leg. The plan is then separated by design
    (``separation.separate``: approach fans, altitude layers, the 4D check); a pair that
    cannot be separated raises ``errors.SeparationError`` unless ``allow_conflicts``.

    Raises ``routes.UnreachableError`` when a vehicle cannot reach a target and
    ``assignment.InfeasibleError`` when no coalition assignment exists.
    """
    solve = get_solver(solver)
    t0 = time.perf_counter()
    graph = build_route_graph(scenario, clearance_m(scenario), exposure=exposure)
    candidates: dict[tuple[int, int], tuple[Candidate, ...]] = {}
    unreachable: list[UnreachableError] = []
    for v in scenario.vehicles:
        for t in scenario.targets:
            try:
                candidates[(v.id, t.id)] = flyable_candidates(scenario, graph, v, t, k)
            except UnreachableError as err:  # other vehicles may still serve the target
                unreachable.append(err)
                candidates[(v.id, t.id)] = ()
    t1 = time.perf_counter()
    if not 0.0 <= reserve < 0.5:
        raise ValueError(f"reserve must be in [0, 0.5), not {reserve}")
    wind = (float(wind_en[0]), float(wind_en[1]))
    table = candidate_table(scenario, candidates, k, reserve, float(np.hypot(*wind)))
    try:
        if solver == "dpso":
            result: Assignment = solve(table, seed=seed)  # type: ignore[call-arg]
        else:
            result = solve(table)
    except InfeasibleError as err:
        if unreachable:  # the reason is a blocked route: name it
            raise unreachable[0] from err
        raise
    t2 = time.perf_counter()
    vehicles, coalitions = _build(scenario, candidates, result)
    t3 = time.perf_counter()
    sep = separate(scenario, vehicles, coalitions,
                   {v.id: planning_window(v, reserve, float(np.hypot(*wind))) for v in scenario.vehicles},
                   lambda path: path_is_clear(scenario, path),
                   route_cost=lambda w: float(graph.cost(w[:-1], w[1:]).sum()),
                   allow_conflicts=allow_conflicts)
    t4 = time.perf_counter()
    return Plan(
        scenario=scenario,
        solver=solver,
        objective=result.objective + sep.objective_change,
        coalitions=sep.coalitions,
        vehicles=sep.vehicles,
        candidates=candidates,
        graph=graph,
        reserve=reserve,
        wind_en=wind,
        separation=sep.report,
        timing_ms={
            "routes": (t1 - t0) * 1e3,
            "assignment": (t2 - t1) * 1e3,
            "paths": (t3 - t2) * 1e3,
            "separation": sep.elapsed_ms,
            "total": (t4 - t0) * 1e3,
        },
    )


def _build(
    scenario: Scenario,
    candidates: dict[tuple[int, int], tuple[Candidate, ...]],
    result: Assignment,
) -> tuple[tuple[VehiclePlan, ...], tuple[CoalitionPlan, ...]]:
    keepouts = [(t.x, t.y, t.radius_m) for t in scenario.threats if t.radius_m > 0]
    vehicles = []
    for i, v in enumerate(scenario.vehicles):
        j = int(result.target[i])
        if j < 0:
            vehicles.append(VehiclePlan(v))
            continue
        t = scenario.targets[j]
        r = int(result.route[i])
        cand = candidates[(v.id, t.id)][r]
        path = cand.path
        extra = float(result.elongation_m[i])
        if extra > 1e-6:
            path = elongate(path, extra, v.turn_radius(), keepouts, scenario.area_m)
        tot = float(result.tot_s[j])
        vehicles.append(
            VehiclePlan(
                vehicle=v,
                target_id=t.id,
                route_index=r,
                route=cand.route,
                path=path,
                speed_mps=float(speeds(path.length_m, tot)),
                arrival_s=tot,
                elongation_m=extra,
            )
        )
    coalitions = tuple(
        CoalitionPlan(
            t,
            tuple(int(scenario.vehicles[i].id) for i in np.flatnonzero(result.target == j)),
            float(result.tot_s[j]),
        )
        for j, t in enumerate(scenario.targets)
    )
    return tuple(vehicles), coalitions
