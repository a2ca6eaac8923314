"""Voronoi route graph and k-best routes (Eq. 1-5). PLACEHOLDER: straight lines until the routes work lands."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .scenario import Scenario, Target, Vehicle

ExposureModel = Literal["midpoint", "integrated"]


class UnreachableError(ValueError):
    """A vehicle has no threat-avoiding route to a target."""


@dataclass(frozen=True)
class Route:
    """A waypoint route, start to target, with its Eq. 2 cost and its length in metres."""

    waypoints: np.ndarray
    cost: float
    length_m: float


@dataclass(frozen=True)
class RouteGraph:
    scenario: Scenario


def build_route_graph(scenario: Scenario, clearance_m: float, exposure: ExposureModel = "midpoint") -> RouteGraph:
    return RouteGraph(scenario)


def k_best_routes(graph: RouteGraph, vehicle: Vehicle, target: Target, k: int = 3) -> list[Route]:
    w = np.array([vehicle.position, target.position])
    L = float(np.linalg.norm(w[1] - w[0]))
    return [Route(w, L / 1000.0, L)]
