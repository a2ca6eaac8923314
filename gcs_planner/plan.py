"""The pipeline: Scenario -> routes -> candidate table -> assignment -> smoothing -> Plan.

The k best routes of every (vehicle, target) fill the candidate table with their lengths
(a smoothed path is as long as its route by construction); only the routes the solver
chooses are smoothed and checked, and a check that changes the table (a path not clear
of the keep-outs, or longer than its route) sends the table back to the solver
(:func:`plan_mission`, :func:`_check_chosen`). Pure: frozen dataclasses and numpy arrays
in and out, no I/O. ``Plan.to_dict`` gives the plan JSON of docs/design.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from .assignment import Assignment, CandidateTable, evaluate, get_solver
from .errors import InfeasibleError, UnreachableError
from .routes import (
    ExposureModel,
    Route,
    RouteGraph,
    RouteSearch,
    build_route_graph,
    prefetch_routes,
)
from .scenario import Scenario, Target, Vehicle
from .separation import SeparationReport, separate
from .smoothing import Path, elongate, smooth
from .smoothing.path import planar_norm, segment_distance, segment_points
from .timing import speeds

#: Spacing of the sampled ``path`` in the plan JSON (docs/design.md: at most 50 m).
PATH_SAMPLE_M = 50.0


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
class Candidate:
    """One of the k routes of a vehicle to a target; its path is smoothed when first asked for.

    ``length_m`` is the length the candidate table holds: the route's (a smoothed path is
    as long as its route by construction) until the path has been checked, then the
    exact length of the path.
    """

    route: Route
    turn_radius_m: float
    length_m: float

    @cached_property
    def path(self) -> Path:
        """The route smoothed for the vehicle (Eq. 6, at R for its v_max)."""
        return smooth(self.route.waypoints, self.turn_radius_m)


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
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


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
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
    #: what the approach fans changed in the objective (their re-costed routes): ``objective``
    #: less this is the assignment's own optimum over ``candidates``
    fan_objective: float = 0.0

    def vehicle(self, vehicle_id: int) -> VehiclePlan:
        for vp in self.vehicles:
            if vp.id == vehicle_id:
                return vp
        raise KeyError(vehicle_id)

    @property
    def assigned(self) -> tuple[VehiclePlan, ...]:
        return tuple(vp for vp in self.vehicles if vp.target_id is not None)

    def to_dict(self) -> dict:
        """The plan JSON contract of docs/design.md."""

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
    smoother had to collapse a very short leg that bound can fail, and every chosen path is
    checked anyway (:class:`_PairRoutes`).
    """
    return max(v.turn_radius() for v in scenario.vehicles)


#: Extra routes searched per pair, so that k flyable ones remain after the checks.
SPARE_ROUTES = 3
#: Relative tolerance within which a smoothed path counts as length-matched to its route.
LENGTH_MATCH_REL = 1e-3
#: A checked path whose length differs from the table's by more than this (relative)
#: changes the table, and the assignment is solved again.
_RESOLVE_REL = 1e-12


#: Up to this many (segment, disc) pairs :meth:`Keepouts.clear_path` measures them all;
#: beyond, only those its k-d tree finds close enough to touch (the same answer; at 4096 a
#: path of 1000 threats' 45 discs took twice as long).
_DENSE_PATH_PAIRS = 256


class Keepouts:
    """The scenario's area and keep-out discs, with a k-d tree over the discs' centres (built
    when a check is large enough to ask it)."""

    def __init__(self, scenario: Scenario) -> None:
        self.area = scenario.area_m
        self.discs = np.array([[t.x, t.y, t.radius_m] for t in scenario.threats
                               if t.radius_m > 0]).reshape(-1, 3)
        self._lo, self._hi = np.array(self.area[:2], dtype=float), np.array(self.area[2:], dtype=float)

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.discs[:, :2])

    def clear(self, pts: np.ndarray) -> bool:
        """The points lie inside the area and out of every keep-out disc."""
        xmin, ymin, xmax, ymax = self.area
        eps = 1e-6
        if not ((pts[:, 0] >= xmin - eps).all() and (pts[:, 0] <= xmax + eps).all()
                and (pts[:, 1] >= ymin - eps).all() and (pts[:, 1] <= ymax + eps).all()):
            return False
        if not len(self.discs):
            return True
        r = self.discs[:, 2]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        near = ((self.discs[:, :2] > lo - r[:, None]) & (self.discs[:, :2] < hi + r[:, None])).all(axis=1)
        discs = self.discs[near]
        if len(pts) * len(discs) <= 1 << 20:  # few pairs: measure them all
            d2 = ((pts[:, None, :] - discs[None, :, :2]) ** 2).sum(axis=2)
            return bool((d2 >= discs[None, :, 2] ** 2).all())
        near = cKDTree(pts).sparse_distance_matrix(self.tree, float(self.discs[:, 2].max()),
                                                   output_type="ndarray")
        return bool((near["v"] >= self.discs[near["j"], 2]).all())


    def clear_path(self, path: Path, spacing_m: float = 10.0) -> bool:
        """:meth:`clear` for a path sampled ``spacing_m`` apart, sampling only what could
        reach a disc or the area's edge: a straight segment is measured exactly (inside the
        area iff its ends are, distance to each disc centre), an arc is sampled only when
        a disc or the edge lies within half its length of its middle."""
        eps = 1e-6
        starts, headings, curvatures, n = path.starts, path.headings, path.curvatures, len(path.lengths)
        line = curvatures == 0.0
        half = path.lengths / 2 + 1e-9
        # each segment's middle and its end, in one call (its ends are ``path._ends``)
        pts = segment_points(np.concatenate([starts, starts]), np.concatenate([headings, headings]),
                             np.concatenate([curvatures, curvatures]), np.concatenate([half, path.lengths]))
        mid, ends = pts[:n], pts[n:]
        lo_area, hi_area = self._lo, self._hi
        reach_lo, reach_hi = mid - half[:, None], mid + half[:, None]  # every segment lies within
        if (reach_lo.min(axis=0) >= lo_area).all() and (reach_hi.max(axis=0) <= hi_area).all():
            sample = np.zeros(n, bool)  # well inside the area (the common case: one test)
        else:
            # a segment leaves the area where its start or its end does (exact for a line)
            out = (np.minimum(ends, starts) < lo_area - eps) | (np.maximum(ends, starts) > hi_area + eps)
            if np.count_nonzero((out[:, 0] | out[:, 1]) & line):
                return False
            near_edge = (reach_lo < lo_area) | (reach_hi > hi_area)
            sample = ~line & (near_edge[:, 0] | near_edge[:, 1])
        if len(self.discs):
            c, r = self.discs[:, :2], self.discs[:, 2]
            if len(half) * len(c) <= _DENSE_PATH_PAIRS:  # few pairs: every (segment, disc), broadcast
                arc = ~line
                a = starts[line][:, None, :]
                if np.count_nonzero(segment_distance(a, ends[line][:, None, :] - a, c) < r):
                    return False
                sample[arc] |= (planar_norm(mid[arc][:, None, :] - c) < half[arc][:, None] + r).any(axis=1)
            else:  # the pairs that could touch: the disc's centre within half the segment's
                # length plus the largest radius of its middle
                hits = self.tree.query_ball_point(mid, half + float(r.max()))
                si = np.repeat(np.arange(len(half)), [len(h) for h in hits])
                di = np.fromiter((j for h in hits for j in h), dtype=np.intp, count=len(si))
                cd, rd = c[di], r[di]
                straight = line[si]
                a = starts[si[straight]]
                if (segment_distance(a, ends[si[straight]] - a, cd[straight]) < rd[straight]).any():
                    return False
                near = planar_norm(mid[si] - cd) < half[si] + rd
                sample[si[near & ~straight]] = True
        if not np.count_nonzero(sample):  # (np.count_nonzero: any() costs several times more)
            return True
        return self.clear(path.select(sample).sample(spacing_m))


class _PairRoutes:
    """The candidates of one (vehicle, target): the k cheapest routes not yet found unflyable.

    Routes come from Yen's search on demand; a route's path is smoothed and checked only
    when the solver chooses it (:meth:`check`). A route whose path enters a keep-out disc
    or leaves the area is dropped, and so is one whose path cannot be made as long as the
    route (a sharp reversal on a short leg) unless no route of the pair can: then the best
    of those stays, timed on its path's exact length as every path is. Up to
    ``k + SPARE_ROUTES`` routes are searched.
    """

    def __init__(self, search: RouteSearch, vehicle: Vehicle, target: Target, k: int,
                 keepouts: Keepouts) -> None:
        self.search, self.vehicle, self.target, self.k = search, vehicle, target, k
        self.keepouts = keepouts
        self.radius = vehicle.turn_radius()
        self.status: dict[int, str] = {}  # route index -> "ok", "long" (not matched), "blocked"
        self._cands: dict[int, Candidate] = {}
        self.indices: tuple[int, ...] = ()

    def candidates(self) -> tuple[Candidate, ...]:
        """The current k candidates (``indices`` says which routes they are)."""
        n = self.k
        while True:
            routes = self.search.routes(n)
            usable = [i for i in range(len(routes)) if self.status.get(i) not in ("blocked", "long")]
            if len(usable) >= self.k or len(routes) < n or n >= self.k + SPARE_ROUTES:
                break
            n += 1
        if not usable:  # clear but longer than their routes: the best of those
            usable = sorted(i for i, st in self.status.items() if st == "long")
        self.indices = tuple(usable[: self.k])
        return tuple(self._candidate(i, routes) for i in self.indices)

    def _candidate(self, i: int, routes: list[Route] | None = None) -> Candidate:
        """Route ``i``'s candidate, made once (from ``routes``, the search's, when at hand)."""
        if i not in self._cands:
            r = (routes if routes is not None else self.search.routes(i + 1))[i]
            self._cands[i] = Candidate(r, self.radius, r.length_m)
        return self._cands[i]

    def check(self, i: int, clear: bool = False) -> None:
        """Smooth route ``i`` and record whether its path is clear (known to be, if ``clear``)
        and length-matched."""
        if i in self.status:
            return
        c = self._candidate(i)
        path = c.path
        if not clear and not self.keepouts.clear_path(path):
            self.status[i] = "blocked"
            return
        matched = abs(path.length_m - c.route.length_m) <= LENGTH_MATCH_REL * c.route.length_m
        self.status[i] = "ok" if matched else "long"
        checked = Candidate(c.route, c.turn_radius_m, path.length_m)
        checked.__dict__["path"] = path  # the cached smoothing
        self._cands[i] = checked

    def unreachable(self) -> UnreachableError:
        """The pair's error, naming the clearance the routes kept (:func:`clearance_m`): a
        large turn radius insets the area and widens the discs until no route is left."""
        if self.status and all(st == "blocked" for st in self.status.values()):
            why = "no route leaves room to smooth it clear of the keep-out discs"
        else:
            why = "every route is blocked by keep-out discs or leaves the area"
        clear = self.search.graph.clearance_m
        if clear > 0:
            xmin, ymin, xmax, ymax = self.keepouts.area
            why += (f", kept {clear:.4g} m clear of both (the fleet's largest turn radius, "
                    "v_max / max_turn_rate_deg_s")
            if 2.0 * clear > min(xmax - xmin, ymax - ymin):
                why += f"; a full turn does not fit the {xmax - xmin:g} x {ymax - ymin:g} m area"
            why += ")"
        return UnreachableError(self.vehicle.id, self.target.id, why)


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
    at: list[int] = []  # flat indices of the (vehicle, target, route) cells, filled at once
    costs: list[float] = []
    lengths: list[float] = []
    for i, v in enumerate(scenario.vehicles):
        for j, t in enumerate(scenario.targets):
            first = (i * n_t + j) * k
            for r, c in enumerate(candidates[(v.id, t.id)]):
                at.append(first + r)
                costs.append(c.route.cost)
                lengths.append(c.length_m)
    cost.ravel()[at] = costs
    length.ravel()[at] = lengths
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
    """Plan a scenario end to end (the whole pipeline of docs/design.md).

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
    if not 0.0 <= reserve < 0.5:
        raise ValueError(f"reserve must be in [0, 0.5), not {reserve}")
    wind = (float(wind_en[0]), float(wind_en[1]))
    t0 = time.perf_counter()
    graph = build_route_graph(scenario, clearance_m(scenario), exposure=exposure)
    t_graph = time.perf_counter()
    keepouts = Keepouts(scenario)
    graph.locate(np.array([v.position for v in scenario.vehicles] + [t.position for t in scenario.targets]))
    pairs = {
        (v.id, t.id): _PairRoutes(RouteSearch(graph, v.position, t.position), v, t, k, keepouts)
        for v in scenario.vehicles
        for t in scenario.targets
    }
    prefetch_routes([pr.search for pr in pairs.values()], k)  # all vehicles of a target at once
    candidates = {key: pr.candidates() for key, pr in pairs.items()}
    t1 = time.perf_counter()
    t_solve = t_check = 0.0
    rounds = 0
    while True:  # solve, check the chosen paths; again if that changed the table
        rounds += 1
        ta = time.perf_counter()
        result = _solve(scenario, solver, solve, seed, candidates, pairs, k, reserve, wind)
        tb = time.perf_counter()
        changed = _check_chosen(scenario, result, pairs, candidates, keepouts)
        t_solve += tb - ta
        t_check += time.perf_counter() - tb
        if not changed:
            break
    # the checked paths' exact lengths (equal to the table's to 1e-12) time the chosen ones
    final = candidate_table(scenario, candidates, k, reserve, float(np.hypot(*wind)))
    timed = evaluate(final, result.target, result.route, result.solver)
    result = replace(timed, stats=result.stats)
    t2 = time.perf_counter()
    windows = {v.id: planning_window(v, reserve, float(np.hypot(*wind))) for v in scenario.vehicles}
    vehicles, coalitions = _build(scenario, candidates, result, windows)
    t3 = time.perf_counter()
    sep = separate(scenario, vehicles, coalitions, windows,
                   keepouts.clear_path,
                   route_costs=graph.route_costs,
                   allow_conflicts=allow_conflicts)
    t4 = time.perf_counter()
    return Plan(
        scenario=scenario,
        solver=solver,
        objective=result.objective + sep.objective_change,
        fan_objective=sep.objective_change,
        coalitions=sep.coalitions,
        vehicles=sep.vehicles,
        candidates=candidates,
        graph=graph,
        reserve=reserve,
        wind_en=wind,
        separation=sep.report,
        timing_ms={
            "graph": (t_graph - t0) * 1e3,
            "routes": (t1 - t0) * 1e3,
            "assignment": t_solve * 1e3,
            "smoothing": t_check * 1e3,
            "paths": (t3 - t2) * 1e3,
            "separation": sep.elapsed_ms,
            "total": (t4 - t0) * 1e3,
            "rounds": float(rounds),
        },
    )


def _check_chosen(scenario: Scenario, result: Assignment, pairs: dict[tuple[int, int], _PairRoutes],
                  candidates: dict[tuple[int, int], tuple[Candidate, ...]], keepouts: Keepouts) -> bool:
    """Smooth and check every chosen candidate (:meth:`_PairRoutes.check`) and update the
    table; returns whether it changed, so that the assignment is solved again.

    A further check of the chosen paths belongs here as well: a pair whose chosen route
    fails it drops that route (``_PairRoutes.status``), and the loop solves again.
    """
    chosen = []
    for i, v in enumerate(scenario.vehicles):
        j = int(result.target[i])
        if j >= 0:
            key = (v.id, scenario.targets[j].id)
            chosen.append((key, pairs[key].indices[int(result.route[i])]))
    # the new paths' clearance in one check of all their segments (as most often, all are
    # clear); each path on its own only if not
    new = [pairs[key]._candidate(r).path for key, r in chosen if r not in pairs[key].status]
    all_clear = len(new) > 1 and keepouts.clear_path(Path.joined(new))
    changed = False
    for key, r in chosen:
        pr = pairs[key]
        pr.check(r, clear=all_clear)
        now = pr.candidates()
        changed |= _differs(now, candidates[key])
        candidates[key] = now
    return changed


def _differs(now: tuple[Candidate, ...], before: tuple[Candidate, ...]) -> bool:
    """Whether the table's entries of a pair changed by more than rounding."""
    if len(now) != len(before):
        return True
    return any(a.route is not b.route or abs(a.length_m - b.length_m) > _RESOLVE_REL * b.length_m
               for a, b in zip(now, before, strict=True))


def _solve(scenario: Scenario, solver: str, solve, seed: int,
           candidates: dict[tuple[int, int], tuple[Candidate, ...]],
           pairs: dict[tuple[int, int], _PairRoutes], k: int, reserve: float,
           wind: tuple[float, float]) -> Assignment:
    table = candidate_table(scenario, candidates, k, reserve, float(np.hypot(*wind)))
    try:
        if solver == "dpso":
            return solve(table, seed=seed)  # type: ignore[call-arg]
        return solve(table)
    except InfeasibleError as err:
        blocked = [pr for key, pr in pairs.items() if not candidates[key]]
        if blocked:  # the reason is a blocked route: name it
            raise blocked[0].unreachable() from err
        raise


def _build(
    scenario: Scenario,
    candidates: dict[tuple[int, int], tuple[Candidate, ...]],
    result: Assignment,
    windows: dict[int, tuple[float, float]],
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
                # L / TOT is inside the window; the rounding of the two divisions is not always
                speed_mps=float(np.clip(speeds(path.length_m, tot), *windows[v.id])),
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
