"""Threat-avoiding routes on the Voronoi diagram of the threats (Eq. 1-5), k best per pair.

The Voronoi diagram of the threat sites (Eq. 1) has edges that are as far as possible from
the two nearest threats. Its ridges, unbounded ones included, are clipped to the area (inset
by a clearance, see below) with shapely; together with the inset area's boundary they are
noded into a planar graph whose faces are the Voronoi cells. A vehicle's start and a target
are joined to the vertices of the cell that holds them (a cell is convex, so those joins stay
inside it), and to each other when they share a cell.

Edge cost, Eq. 2: ``J = lambda_1 * exposure + lambda_2 * L``, with lengths and distances in
**kilometres**, so that with the default weights (1, 1) a kilometre of flight weighs as much
as the exposure of passing 1 km from a threat of power 1. Exposure is, per Eq. 3-4,
``sum_k power_k / d_k^4`` with ``d_k`` the distance from the edge's midpoint to threat k
(``exposure="midpoint"``, the paper's), or the same integrand integrated along the edge
(``exposure="integrated"``: ``sum_k ∫ power_k / d_k(s)^4 ds`` by the midpoint rule on
sub-segments of at most 500 m; units km^-3 · km). Distances below 1 m are taken as 1 m.

Keep-out discs are hard: an edge that passes closer than ``radius + clearance`` to a disc's
centre is removed. The clearance is the largest turn radius: a smoothed path strays at most
R from its waypoint route (see ``smoothing``), so it stays out of the discs and in the area.

Routes are the k best loopless paths (Yen's algorithm over ``scipy.sparse.csgraph``'s
Dijkstra), cheapest first.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import QhullError, Voronoi, cKDTree
from shapely.geometry import LineString, MultiLineString, Point, box

from .errors import UnreachableError
from .scenario import Scenario, Target, Threat, Vehicle

ExposureModel = Literal["midpoint", "integrated"]

KM = 1000.0
#: Sub-segment length of the integrated exposure (metres).
INTEGRATION_STEP_M = 500.0
#: Distances to a threat below this are clamped, so that the cost stays finite (metres).
MIN_DISTANCE_M = 1.0


@dataclass(frozen=True)
class Route:
    """A waypoint route, start to target, with its Eq. 2 cost and its length in metres."""

    waypoints: np.ndarray
    cost: float
    length_m: float


@dataclass(frozen=True)
class RouteGraph:
    """The Voronoi route graph: nodes (metres), undirected edges and their Eq. 2 costs.

    ``cells`` are the Voronoi cells clipped to the inset area (shapely polygons);
    ``ridges`` are the clipped Voronoi edges as ``(n, 2, 2)`` segments, for plotting.
    """

    nodes: np.ndarray  # (N, 2)
    edges: np.ndarray  # (E, 2) node indices, usable edges only
    edge_cost: np.ndarray  # (E,)
    ridges: np.ndarray  # (S, 2, 2)
    cells: tuple[shapely.Polygon, ...]
    threat_xy: np.ndarray  # (M, 2)
    threat_power: np.ndarray  # (M,)
    keepouts: np.ndarray  # (D, 3): x, y, radius + clearance
    weights: tuple[float, float]
    exposure: ExposureModel
    clearance_m: float

    def cost(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Eq. 2 costs of segments ``a[i] -> b[i]`` with this graph's threats and weights."""
        return edge_costs(a, b, self.threat_xy, self.threat_power, self.weights, self.exposure)


# --------------------------------------------------------------------- exposure


def exposure_cost(
    a: np.ndarray,
    b: np.ndarray,
    threat_xy: np.ndarray,
    threat_power: np.ndarray,
    model: ExposureModel = "midpoint",
) -> np.ndarray:
    """Threat exposure of segments ``a[i] -> b[i]`` (Eq. 3-4), distances in km.

    ``midpoint``: ``sum_k p_k / d_k^4`` at the segment midpoint (Eq. 4).
    ``integrated``: ``sum_k ∫ p_k / d_k(s)^4 ds`` over the segment, midpoint rule.
    """
    a = np.atleast_2d(a) / KM
    b = np.atleast_2d(b) / KM
    if len(threat_xy) == 0:
        return np.zeros(len(a))
    p = threat_xy / KM
    floor = MIN_DISTANCE_M / KM
    if model == "midpoint":
        mid = (a + b) / 2
        d = np.maximum(np.linalg.norm(mid[:, None, :] - p[None], axis=-1), floor)
        return (threat_power / d**4).sum(axis=1)
    length = np.linalg.norm(b - a, axis=1)
    n = np.maximum(1, np.ceil(length * KM / INTEGRATION_STEP_M).astype(int)).max()
    t = (np.arange(n) + 0.5) / n  # the same n for all keeps it vectorised; n >= ceil(L/step)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (E, n, 2)
    d = np.maximum(np.linalg.norm(pts[:, :, None, :] - p[None, None], axis=-1), floor)
    return (threat_power / d**4).sum(axis=(1, 2)) * length / n


def edge_costs(
    a: np.ndarray,
    b: np.ndarray,
    threat_xy: np.ndarray,
    threat_power: np.ndarray,
    weights: tuple[float, float],
    model: ExposureModel = "midpoint",
) -> np.ndarray:
    """Eq. 2 for segments ``a[i] -> b[i]``: ``lambda_1 * exposure + lambda_2 * length`` (km)."""
    length = np.linalg.norm(np.atleast_2d(b) - np.atleast_2d(a), axis=1) / KM
    return weights[0] * exposure_cost(a, b, threat_xy, threat_power, model) + weights[1] * length


# ---------------------------------------------------------------------- voronoi


def _unique_sites(threats: tuple[Threat, ...]) -> np.ndarray:
    if not threats:
        return np.zeros((0, 2))
    xy = np.array([[t.x, t.y] for t in threats], dtype=float)
    return np.unique(np.round(xy, 6), axis=0)


def voronoi_ridges(sites: np.ndarray, reach: float) -> list[LineString]:
    """The Voronoi ridges of ``sites`` as segments; unbounded ones cut at ``reach`` metres.

    Fewer than three sites, or collinear ones, have parallel ridges (the perpendicular
    bisectors of neighbouring sites), built directly since Qhull refuses flat inputs.
    """
    n = len(sites)
    if n < 2:
        return []
    centred = sites - sites.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    if n < 3 or sv[-1] <= 1e-9 * max(sv[0], 1.0):
        axis = vt[0]
        normal = np.array([-axis[1], axis[0]])
        order = np.argsort(centred @ axis)
        mids = (sites[order[:-1]] + sites[order[1:]]) / 2
        return [LineString([m - reach * normal, m + reach * normal]) for m in mids]
    try:
        vor = Voronoi(sites)
    except QhullError:  # pragma: no cover - duplicates are removed and flat sets handled above
        return []
    centre = sites.mean(axis=0)
    lines = []
    for (p0, p1), ridge in zip(vor.ridge_points, vor.ridge_vertices, strict=True):
        ridge = np.asarray(ridge)
        if (ridge >= 0).all():
            lines.append(LineString(vor.vertices[ridge]))
            continue
        finite = vor.vertices[ridge[ridge >= 0][0]]
        tangent = sites[p1] - sites[p0]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        midpoint = (sites[p0] + sites[p1]) / 2
        direction = np.sign(np.dot(midpoint - centre, normal)) * normal
        if not direction.any():
            direction = normal
        lines.append(LineString([finite, finite + direction * reach]))
    return lines


def _inset_area(area: tuple[float, float, float, float], clearance: float) -> shapely.Polygon:
    xmin, ymin, xmax, ymax = area
    c = min(clearance, 0.25 * (xmax - xmin), 0.25 * (ymax - ymin))
    return box(xmin + c, ymin + c, xmax - c, ymax - c)


def build_route_graph(
    scenario: Scenario, clearance_m: float, exposure: ExposureModel = "midpoint"
) -> RouteGraph:
    """Build the Voronoi route graph of a scenario's threats (Eq. 1), with Eq. 2 edge costs.

    The diagram is clipped to the area inset by ``clearance_m``; edges closer than
    ``radius + clearance_m`` to a keep-out disc are dropped.
    """
    inner = _inset_area(scenario.area_m, clearance_m)
    sites = _unique_sites(scenario.threats)
    xmin, ymin, xmax, ymax = scenario.area_m
    reach = 4.0 * float(np.hypot(xmax - xmin, ymax - ymin)) + 1.0
    ridges = [r.intersection(inner) for r in voronoi_ridges(sites, reach)]
    ridges = [g for g in ridges if not g.is_empty and g.length > 0]
    noded = shapely.unary_union([inner.boundary, *ridges])
    cells = tuple(shapely.get_parts(shapely.polygonize(shapely.get_parts(noded))))
    segments = _segments(noded)

    nodes, inverse = np.unique(np.round(segments.reshape(-1, 2), 6), axis=0, return_inverse=True)
    edges = inverse.reshape(-1, 2)
    edges = edges[edges[:, 0] != edges[:, 1]]
    edges = np.unique(np.sort(edges, axis=1), axis=0)

    keepouts = np.array(
        [[t.x, t.y, t.radius_m + clearance_m] for t in scenario.threats if t.radius_m > 0]
    ).reshape(-1, 3)
    ok = _clear_of(nodes[edges[:, 0]], nodes[edges[:, 1]], keepouts)
    edges = edges[ok]

    threat_xy = np.array([[t.x, t.y] for t in scenario.threats]).reshape(-1, 2)
    threat_power = np.array([t.power for t in scenario.threats])
    weights = (scenario.weights.exposure, scenario.weights.length)
    cost = edge_costs(nodes[edges[:, 0]], nodes[edges[:, 1]], threat_xy, threat_power, weights, exposure)
    ridge_segs = np.concatenate([_segments(r) for r in ridges]) if ridges else np.zeros((0, 2, 2))
    return RouteGraph(
        nodes=nodes,
        edges=edges,
        edge_cost=cost,
        ridges=ridge_segs,
        cells=cells,
        threat_xy=threat_xy,
        threat_power=threat_power,
        keepouts=keepouts,
        weights=weights,
        exposure=exposure,
        clearance_m=clearance_m,
    )


def _segments(geom: shapely.Geometry) -> np.ndarray:
    """All two-point segments of a (multi)line geometry, shape ``(n, 2, 2)``."""
    out = []
    for part in shapely.get_parts(geom):
        if isinstance(part, (LineString, MultiLineString)) or part.geom_type == "LinearRing":
            c = np.asarray(part.coords)
            if len(c) >= 2:
                out.append(np.stack([c[:-1], c[1:]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2, 2))


def _clear_of(a: np.ndarray, b: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Which segments ``a[i] -> b[i]`` keep outside every disc ``(x, y, r)`` (vectorised)."""
    if len(discs) == 0 or len(a) == 0:
        return np.ones(len(a), dtype=bool)
    c = discs[None, :, :2]
    ab = (b - a)[:, None, :]
    t = np.einsum("ijk,ijk->ij", c - a[:, None, :], ab) / np.maximum(
        np.einsum("ijk,ijk->ij", ab, ab), 1e-12
    )
    closest = a[:, None, :] + np.clip(t, 0, 1)[..., None] * ab
    d = np.linalg.norm(closest - c, axis=-1)
    return (d >= discs[None, :, 2]).all(axis=1)


# ----------------------------------------------------------------------- k-best


def _cell_of(graph: RouteGraph, point: np.ndarray) -> shapely.Polygon | None:
    """The Voronoi cell holding ``point`` (or, outside the inset area, the nearest cell)."""
    p = Point(point)
    best, best_d = None, np.inf
    for cell in graph.cells:
        d = cell.distance(p)
        if d == 0:
            return cell
        if d < best_d:
            best, best_d = cell, d
    return best


def _join_edges(graph: RouteGraph, point: np.ndarray, index: int) -> list[tuple[int, int]]:
    """Edges from ``point`` (node ``index``) to every corner of the cell that holds it."""
    cell = _cell_of(graph, point)
    if cell is None:
        return []
    corners = np.asarray(cell.exterior.coords)[:-1]
    # the corners are graph nodes: cells and edges come from the same noding
    dist, idx = cKDTree(graph.nodes).query(corners, distance_upper_bound=1e-3)
    return [(index, int(i)) for i in np.unique(idx[np.isfinite(dist)])]


def _query_matrix(
    graph: RouteGraph, start: np.ndarray, goal: np.ndarray
) -> tuple[csr_matrix, np.ndarray, int, int]:
    """The graph plus a start and a goal node joined into their cells, as a CSR matrix."""
    n = len(graph.nodes)
    s, g = n, n + 1
    nodes = np.vstack([graph.nodes, start, goal])
    joins = _join_edges(graph, start, s) + _join_edges(graph, goal, g)
    if _cell_of(graph, start) is _cell_of(graph, goal):
        joins.append((s, g))
    joins_arr = np.array(joins, dtype=int).reshape(-1, 2)
    # a join may start inside the clearance band of a disc its endpoint is near: there, it only
    # has to stay out of the disc itself
    discs = graph.keepouts.copy()
    for p in (start, goal):
        if len(discs):
            near = np.linalg.norm(discs[:, :2] - p, axis=1) < discs[:, 2]
            discs[near, 2] = np.maximum(discs[near, 2] - graph.clearance_m, 0.0)
    a, b = nodes[joins_arr[:, 0]], nodes[joins_arr[:, 1]]
    joins_arr = joins_arr[_clear_of(a, b, discs)]
    join_cost = graph.cost(nodes[joins_arr[:, 0]], nodes[joins_arr[:, 1]])
    u = np.concatenate([graph.edges[:, 0], joins_arr[:, 0]])
    v = np.concatenate([graph.edges[:, 1], joins_arr[:, 1]])
    w = np.concatenate([graph.edge_cost, join_cost])
    w = np.maximum(w, 1e-12)  # csgraph reads an explicit 0 as no edge
    m = csr_matrix((np.concatenate([w, w]), (np.concatenate([u, v]), np.concatenate([v, u]))),
                   shape=(n + 2, n + 2))
    m.sum_duplicates()
    return m, nodes, s, g


def _shortest(m: csr_matrix, data: np.ndarray, src: int, dst: int) -> tuple[float, list[int]] | None:
    mm = csr_matrix((data, m.indices, m.indptr), shape=m.shape)
    dist, pred = dijkstra(mm, indices=src, return_predecessors=True)
    if not np.isfinite(dist[dst]):
        return None
    path = [dst]
    while path[-1] != src:
        path.append(int(pred[path[-1]]))
    return float(dist[dst]), path[::-1]


def _positions(m: csr_matrix, a: int, b: int) -> np.ndarray:
    row = slice(m.indptr[a], m.indptr[a + 1])
    return m.indptr[a] + np.flatnonzero(m.indices[row] == b)


def k_best_routes(graph: RouteGraph, vehicle: Vehicle, target: Target, k: int = 3) -> list[Route]:
    """The ``k`` cheapest loopless routes from a vehicle's start to a target (Yen's algorithm).

    Fewer than ``k`` come back when fewer exist. Raises :class:`UnreachableError` when none does.
    """
    start, goal = vehicle.position, target.position
    m, nodes, s, g = _query_matrix(graph, start, goal)
    base = m.data.copy()
    first = _shortest(m, base, s, g)
    if first is None:
        raise UnreachableError(
            vehicle.id, target.id, "every route is blocked by keep-out discs or leaves the area"
        )
    found: list[tuple[float, list[int]]] = [first]
    pending: list[tuple[float, list[int]]] = []
    seen = {tuple(first[1])}
    col_of = {}

    def cut_node(data: np.ndarray, a: int) -> None:
        data[m.indptr[a]: m.indptr[a + 1]] = np.inf
        if a not in col_of:
            col_of[a] = np.flatnonzero(m.indices == a)
        data[col_of[a]] = np.inf

    while len(found) < k:
        _, prev = found[-1]
        for i in range(len(prev) - 1):
            spur, root = prev[i], prev[: i + 1]
            data = base.copy()
            for _, p in found:
                if p[: i + 1] == root and len(p) > i + 1:
                    data[_positions(m, p[i], p[i + 1])] = np.inf
                    data[_positions(m, p[i + 1], p[i])] = np.inf
            for a in root[:-1]:
                cut_node(data, a)
            spur_path = _shortest(m, data, spur, g)
            if spur_path is None:
                continue
            path = root[:-1] + spur_path[1]
            if tuple(path) in seen:
                continue
            seen.add(tuple(path))
            cost = sum(base[_positions(m, a, b)].min() for a, b in zip(path[:-1], path[1:], strict=True))
            heapq.heappush(pending, (cost, path))
        if not pending:
            break
        found.append(heapq.heappop(pending))
    routes = []
    for _, path in found:
        w = nodes[path]
        cost = float(graph.cost(w[:-1], w[1:]).sum())
        length = float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
        routes.append(Route(w, cost, length))
    return routes
