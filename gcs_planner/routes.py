"""Threat-avoiding routes on the Voronoi diagram of the threats (Eq. 1-5), k best per pair.

The Voronoi diagram of the threat sites (Eq. 1) has edges that are as far as possible from
the two nearest threats. Its ridges, unbounded ones included, are clipped to the area (inset
by a clearance, see below); together with the inset area's boundary, cut where the ridges
meet it, they form a planar graph whose faces are the Voronoi cells. A vehicle's start and a
target are joined to the vertices of the cell that holds them (a cell is convex, so those
joins stay inside it), and to each other when they share a cell.

Edge cost, Eq. 2: ``J = lambda_1 * exposure + lambda_2 * L``, with lengths and distances in
**kilometres**, so that with the default weights (1, 1) a kilometre of flight weighs as much
as the exposure of passing 1 km from a threat of power 1. Exposure is, per Eq. 3-4,
``sum_k power_k / d_k^4`` with ``d_k`` the distance from the edge's midpoint to threat k
(``exposure="midpoint"``, the paper's), or the same integrand integrated along the edge
(``"integrated"``: ``sum_k ∫ power_k / d_k(s)^4 ds`` by the midpoint rule on
sub-segments of at most 500 m; units km^-3 · km). Distances below 1 m are taken as 1 m.

Keep-out discs are hard: an edge that passes closer than ``radius + clearance`` to a disc's
centre is removed. The clearance is the largest turn radius: a smoothed path strays at most
R from its waypoint route (see ``smoothing``), so it stays out of the discs and in the area.

Routes are the k best loopless paths (Yen's algorithm), cheapest first. All vehicles share
one shortest-path tree per target (``scipy.sparse.csgraph.dijkstra`` from the target);
Yen's spur paths are read off that tree whenever the tree path leaves the spur's root
untouched (an O(1) test on the tree's pre-order intervals), which makes it exact, and
only the rare spur whose cheapest continuation would loop back is searched afresh.
"""

from __future__ import annotations

import heapq
import math
import weakref
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from itertools import chain
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import depth_first_order, dijkstra
from scipy.spatial import QhullError, Voronoi, cKDTree

from .errors import UnreachableError
from .scenario import Scenario, Target, Vehicle
from .smoothing.path import planar_norm, segment_distance

if TYPE_CHECKING:
    import shapely

ExposureModel = Literal["midpoint", "integrated"]

KM = 1000.0
#: Sub-segment length of the integrated exposure (metres).
INTEGRATION_STEP_M = 500.0
#: Distances to a threat below this are clamped, so that the cost stays finite (metres).
MIN_DISTANCE_M = 1.0
#: Pairs (segment, threat) per block of the dense exposure sum: bounds its memory (256 kB, so
#: that a block's passes run in the cache: a fifth faster than 8 MB blocks at 1000 threats).
_BLOCK = 1 << 15
#: Up to this many (segment, disc) pairs :func:`_clear_of` measures them all; beyond, only
#: those its k-d trees find close enough to touch (the same answer; the two take as long at
#: about 800 pairs, and at 4096 the k-d trees took half the time).
_DENSE_EDGE_PAIRS = 1 << 10


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
class Route:
    """A waypoint route, start to target, with its Eq. 2 cost and its length in metres."""

    waypoints: np.ndarray
    cost: float
    length_m: float


@dataclass(frozen=True, eq=False)  # it holds arrays, which have no ==: compared by identity
class RouteGraph:
    """The Voronoi route graph: nodes (metres), undirected edges and their Eq. 2 costs.

    ``cells`` are the Voronoi cells clipped to the inset area (shapely polygons, built on
    first use); ``ridges`` are the clipped Voronoi edges as ``(n, 2, 2)`` segments, for
    plotting. ``sites`` are the distinct threat sites and ``cell_nodes[i]`` the corners of
    site i's clipped cell (node indices).
    """

    nodes: np.ndarray  # (N, 2)
    edges: np.ndarray  # (E, 2) node indices, usable edges only
    edge_cost: np.ndarray  # (E,)
    ridges: np.ndarray  # (S, 2, 2)
    threat_xy: np.ndarray  # (M, 2)
    threat_power: np.ndarray  # (M,)
    keepouts: np.ndarray  # (D, 3): x, y, radius + clearance
    weights: tuple[float, float]
    exposure: ExposureModel
    clearance_m: float
    inner: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # the inset area
    sites: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cell_nodes: tuple[np.ndarray, ...] = ()
    all_segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int), repr=False)

    def cost(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Eq. 2 costs of segments ``a[i] -> b[i]`` with this graph's threats and weights."""
        return edge_costs(a, b, self.threat_xy, self.threat_power, self.weights, self.exposure)

    def route_costs(self, routes: list[np.ndarray]) -> list[float]:
        """Eq. 2 costs of waypoint routes ``(n_i, 2)``: each the sum of its legs' (all the
        legs costed in one call)."""
        a = np.concatenate([w[:-1] for w in routes])
        b = np.concatenate([w[1:] for w in routes])
        legs = self.cost(a, b)
        ends = np.cumsum([len(w) - 1 for w in routes]).tolist()
        return [float(legs[lo:hi].sum()) for lo, hi in zip([0, *ends[:-1]], ends, strict=True)]

    @cached_property
    def cells(self) -> tuple[shapely.Polygon, ...]:
        """The faces of the graph (every noded segment, usable or not): the clipped cells."""
        import shapely

        lines = shapely.linestrings(self.nodes[self.all_segments])
        return tuple(shapely.get_parts(shapely.polygonize(lines)))

    @cached_property
    def _site_tree(self) -> cKDTree:
        return cKDTree(self.sites)

    def nearest_sites(self, points: np.ndarray) -> np.ndarray:
        """Index of the site nearest each point (``(n, 2)``; the graph has sites)."""
        return _nearest_sites(self.sites, points, lambda: self._site_tree)

    @cached_property
    def _csr(self) -> csr_matrix:
        """The usable edges, both ways, as a CSR matrix over the graph nodes."""
        u, v = self.edges[:, 0], self.edges[:, 1]
        w = np.maximum(self.edge_cost, 1e-12)  # csgraph reads an explicit 0 as no edge
        return _csr(np.concatenate([u, v]), np.concatenate([v, u]), np.concatenate([w, w]), len(self.nodes))

    @cached_property
    def _adjacency(self) -> list[list[tuple[int, float]]]:
        """Per node, its ``(neighbour, weight)`` pairs of :attr:`_csr` (sorted by neighbour)."""
        m = self._csr
        pairs, ptr = list(zip(m.indices.tolist(), m.data.tolist(), strict=True)), m.indptr.tolist()
        return [pairs[lo:hi] for lo, hi in zip(ptr[:-1], ptr[1:], strict=True)]

    def discs_around(self, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The keep-out discs (indices) whose ``radius + clearance`` holds ``point``, and its
        distances to their centres (cached per point)."""
        key = (float(point[0]), float(point[1]))
        if key not in self._disc_cache:
            d = planar_norm(self.keepouts[:, :2] - np.asarray(point, dtype=float))
            idx = (d < self.keepouts[:, 2]).nonzero()[0]
            self._disc_cache[key] = (idx, d[idx])
        return self._disc_cache[key]

    @cached_property
    def _disc_cache(self) -> dict[tuple[float, float], tuple[np.ndarray, np.ndarray]]:
        return {}

    def cell_index(self, point: np.ndarray) -> int:
        """The clipped cell holding ``point`` (outside the inset area: the nearest cell)."""
        if not len(self.sites):
            return 0
        key = (float(point[0]), float(point[1]))
        if key not in self._cell_cache:
            x0, y0, x1, y1 = self.inner
            q = np.array([[min(max(key[0], x0), x1), min(max(key[1], y0), y1)]])
            self._cell_cache[key] = int(self.nearest_sites(q)[0])
        return self._cell_cache[key]

    @cached_property
    def _cell_cache(self) -> dict[tuple[float, float], int]:
        return {}

    def locate(self, points: np.ndarray) -> None:
        """Find the cells of many points, their keep-out discs and their joins at once, for
        :meth:`cell_index`, :meth:`discs_around` and :func:`_joins` to look up: one k-d tree
        query and one cost evaluation instead of one per start and target."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        keys = [(float(x), float(y)) for x, y in pts.tolist()]
        if len(self.sites):
            x0, y0, x1, y1 = self.inner
            q = np.minimum(np.maximum(pts, (x0, y0)), (x1, y1))
            for key, cell in zip(keys, self.nearest_sites(q).tolist(), strict=True):
                self._cell_cache.setdefault(key, cell)
        d = self.keepouts[None, :, :2] - pts[:, None, :]
        d = np.sqrt((d * d).sum(axis=2))  # np.linalg.norm's sums
        rows, cols = np.nonzero(d < self.keepouts[:, 2])
        near, split = d[rows, cols], rows.searchsorted(np.arange(len(keys) + 1)).tolist()
        for key, lo, hi in zip(keys, split[:-1], split[1:], strict=True):
            self._disc_cache.setdefault(key, (cols[lo:hi], near[lo:hi]))
        # and their joins to their cells' corners (:func:`_joins`) where no disc is relaxed,
        # measured and costed all together (the integrated exposure's sub-segments depend on
        # the batch: those are costed per point, as _joins does)
        plain = self.keepouts[:, 2].tobytes()
        todo = [i for i, key in enumerate(keys) if (*key, plain) not in self._join_cache]
        if not todo or self.exposure != "midpoint":
            return
        corners = [self.corners(self.cell_index(pts[i])) for i in todo]
        owner = np.arange(len(todo)).repeat([len(c) for c in corners])
        ends = np.concatenate(corners)
        a, b = pts[todo][owner], self.nodes[ends]
        ok = _clear_of(a, b, self.keepouts)
        cost = self.cost(a[ok], b[ok])
        owner, ends = owner[ok], ends[ok]
        split = owner.searchsorted(np.arange(len(todo) + 1))
        for j, i in enumerate(todo):
            self._join_cache.setdefault((*keys[i], plain), (ends[split[j]: split[j + 1]],
                                                           cost[split[j]: split[j + 1]]))

    @cached_property
    def _join_cache(self) -> dict[tuple, tuple[np.ndarray, np.ndarray]]:
        return {}

    def corners(self, cell: int) -> np.ndarray:
        """Node indices of a cell's corners."""
        return self.cell_nodes[cell] if self.cell_nodes else np.arange(len(self.nodes))

    @cached_property
    def _trees(self) -> dict[tuple[float, float], _TargetTree]:
        return {}

    def target_tree(self, goal: np.ndarray) -> _TargetTree:
        """The shortest-path tree towards ``goal`` (built once per target, shared by all vehicles)."""
        key = (float(goal[0]), float(goal[1]))
        if key not in self._trees:
            self._trees[key] = _TargetTree(self, np.asarray(goal, dtype=float))
        return self._trees[key]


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
    The sum over every threat is dense (exact), in blocks that bound its memory.
    """
    return _exposure(*np.atleast_2d(a, b), threat_xy, threat_power, model)


def _exposure(
    a: np.ndarray, b: np.ndarray, threat_xy: np.ndarray, threat_power: np.ndarray, model: ExposureModel
) -> np.ndarray:
    """:func:`exposure_cost` of segments given as ``(E, 2)`` arrays."""
    a = a / KM
    b = b / KM
    if len(threat_xy) == 0 or len(a) == 0:
        return np.zeros(len(a))
    p = np.asarray(threat_xy, dtype=float) / KM
    power = np.asarray(threat_power, dtype=float)
    if model == "midpoint":
        return _inverse_fourth_sums((a + b) / 2, p, power)
    length = planar_norm(b - a)
    n = int(np.maximum(1, np.ceil(length * KM / INTEGRATION_STEP_M).astype(int)).max())
    t = (np.arange(n) + 0.5) / n  # the same n for all keeps it vectorised; n >= ceil(L/step)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (E, n, 2)
    sums = _inverse_fourth_sums(pts.reshape(-1, 2), p, power).reshape(len(a), n)
    return sums.sum(axis=1) * length / n


def _inverse_fourth_sums(q: np.ndarray, p: np.ndarray, power: np.ndarray) -> np.ndarray:
    """``sum_k power_k / max(|q_i - p_k|, floor)^4`` per point (km), blocked over points."""
    floor2 = (MIN_DISTANCE_M / KM) ** 2
    out = np.empty(len(q))
    step = max(1, _BLOCK // max(1, len(p)))
    px, py = p[:, 0], p[:, 1]
    for i in range(0, len(q), step):
        qq = q[i : i + step]
        d2 = qq[:, 0, None] - px
        d2 *= d2  # (squares in place: no temporaries)
        dy = qq[:, 1, None] - py
        dy *= dy
        d2 += dy
        np.maximum(d2, floor2, out=d2)
        d2 *= d2
        out[i : i + step] = (power / d2).sum(axis=1)
    return out


def edge_costs(
    a: np.ndarray,
    b: np.ndarray,
    threat_xy: np.ndarray,
    threat_power: np.ndarray,
    weights: tuple[float, float],
    model: ExposureModel = "midpoint",
) -> np.ndarray:
    """Eq. 2 for segments ``a[i] -> b[i]``: ``lambda_1 * exposure + lambda_2 * length`` (km)."""
    a, b = np.atleast_2d(a, b)
    length = planar_norm(b - a) / KM
    return weights[0] * _exposure(a, b, threat_xy, threat_power, model) + weights[1] * length


# ---------------------------------------------------------------------- voronoi


def _unique_rows(a: np.ndarray, return_inverse: bool = False):
    """The distinct rows of an ``(n, 2)`` array of coordinates, sorted (``np.unique(a, axis=0)``,
    which sorts a structured view: many times slower on the few hundred rows of a graph).

    Each row is sorted and compared as one complex number ``x + iy``: numpy orders complex
    numbers by real part, then imaginary part, as a lexsort on the two columns would.
    """
    z = np.ascontiguousarray(a, dtype=float).view(complex).ravel()
    order = z.argsort(kind="stable")  # stable: of equal rows (0.0 and -0.0), the first is kept
    z = z[order]
    first = np.empty(len(z), bool)
    first[:1] = True
    np.not_equal(z[1:], z[:-1], out=first[1:])
    rows = a[order[first]]
    if not return_inverse:
        return rows
    inverse = np.empty(len(a), dtype=np.intp)
    inverse[order] = first.cumsum() - 1
    return rows, inverse


def _unique_pairs(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """:func:`_unique_rows` of the non-negative integer pairs ``(first[i], second[i])``, sorted
    by one key per pair."""
    if len(first) == 0:
        return np.zeros((0, 2), np.int64)
    m = int(second.max()) + 1
    key = first.astype(np.int64) * m + second
    key.sort()
    key = key[np.concatenate(([True], key[1:] != key[:-1]))]
    pairs = np.empty((len(key), 2), np.int64)
    np.divmod(key, m, out=(pairs[:, 0], pairs[:, 1]))
    return pairs


def _unique_sites(threat_xy: np.ndarray) -> np.ndarray:
    """The distinct threat positions ``(M, 2)``, to the micrometre, sorted."""
    if len(threat_xy) == 0:
        return np.zeros((0, 2))
    return _unique_rows(threat_xy.round(6))


def voronoi_segments(sites: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The Voronoi ridges of ``sites`` as segments ``(S, 2, 2)``, with their two sites ``(S, 2)``.

    Unbounded ridges are cut ``reach`` metres beyond the midpoint of their two sites (their
    finite vertex may lie far outside: nearly collinear sites). Fewer than three sites, or
    collinear ones, have parallel ridges (the perpendicular bisectors of neighbouring
    sites), built directly since Qhull refuses flat inputs.
    """
    n = len(sites)
    if n < 2:
        return np.zeros((0, 2, 2)), np.zeros((0, 2), int)
    mean = sites.sum(axis=0) / n  # sites.mean(axis=0), the same sum, without np.mean's overhead
    centred = sites - mean
    if n < 3 or _nearly_flat(centred):
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        normal = np.array([-axis[1], axis[0]])
        order = (centred @ axis).argsort()
        mids = (sites[order[:-1]] + sites[order[1:]]) / 2
        segs = np.stack([mids - reach * normal, mids + reach * normal], axis=1)
        return segs, np.column_stack([order[:-1], order[1:]])
    try:
        vor = Voronoi(sites)
    except QhullError:  # pragma: no cover - duplicates are removed and flat sets handled above
        return np.zeros((0, 2, 2)), np.zeros((0, 2), int)
    rp = vor.ridge_points
    # in the plane, a ridge has two vertices (-1: the one at infinity); a list of pairs
    rv = np.fromiter(chain.from_iterable(vor.ridge_vertices), np.intp, 2 * len(rp)).reshape(-1, 2)
    segs = vor.vertices[rv]  # (an unbounded ridge's -1 takes the last vertex: replaced below)
    inf = (rv.min(axis=1) < 0).nonzero()[0]
    if len(inf):  # the rays: one per edge of the sites' convex hull
        segs[inf] = _rays(sites.tolist(), mean.tolist(), vor.vertices[rv[inf].max(axis=1)].tolist(),
                          rp[inf].tolist(), reach)
    return segs, rp


def _rays(
    sites: list[list[float]], mean: list[float], starts: list[list[float]], pairs: list[list[int]],
    reach: float,
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The unbounded ridges as segments (:func:`voronoi_segments`'s, in plain floats: a
    diagram has a handful). Each leaves its finite vertex ``starts[i]`` along the normal of its
    two sites ``pairs[i]``, away from the sites' ``mean``, and reaches ``reach`` beyond the
    point where it passes the two sites' midpoint (its vertex can lie far outside the area:
    nearly collinear sites)."""
    out = []
    for (sx, sy), (i, j) in zip(starts, pairs, strict=True):
        (ax, ay), (bx, by) = sites[i], sites[j]
        nx, ny = -(by - ay), bx - ax  # the normal of the tangent a -> b
        norm = math.sqrt(nx * nx + ny * ny)
        nx, ny = nx / norm, ny / norm
        mx, my = (ax + bx) / 2, (ay + by) / 2
        if (mx - mean[0]) * nx + (my - mean[1]) * ny < 0:  # outwards (level with the mean: as is)
            nx, ny = -nx, -ny
        length = max((mx - sx) * nx + (my - sy) * ny, 0.0) + reach
        out.append(((sx, sy), (sx + nx * length, sy + ny * length)))
    return out


def _nearly_flat(centred: np.ndarray) -> bool:
    """Whether centred sites lie on a line, to Qhull's taste: the smaller singular value at
    most ``1e-9`` of the larger (or of 1). The singular values' squares are the eigenvalues
    of the 2 x 2 Gram matrix, in closed form; only where that puts the ratio near the
    threshold (its rounding is ~1e-8 of the larger value) is the SVD taken."""
    (a, b), (_, c) = (centred.T @ centred).tolist()
    mid, rad = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    big, small = math.sqrt(mid + rad), math.sqrt(max(mid - rad, 0.0))
    if small > 1e-4 * max(big, 1.0):
        return False
    sv = np.linalg.svd(centred, compute_uv=False)
    return bool(sv[-1] <= 1e-9 * max(sv[0], 1.0))


def voronoi_ridges(sites: np.ndarray, reach: float) -> list[shapely.LineString]:
    """The Voronoi ridges of ``sites`` as shapely segments (see :func:`voronoi_segments`)."""
    import shapely

    return list(shapely.linestrings(voronoi_segments(sites, reach)[0]))


def _clip_segments(seg: np.ndarray, box: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Liang-Barsky clipping of segments ``(S, 2, 2)`` to a box; returns the clipped and which remain."""
    x0, y0, x1, y1 = box
    low, high = np.array((x0, y0)), np.array((x1, y1))  # (a tuple is converted at every use)
    a, d = seg[:, 0], seg[:, 1] - seg[:, 0]
    # the four sides at once: p * t <= q keeps a point a + t d on the inner side of each
    p = np.concatenate([-d, d], axis=1)
    q = np.concatenate([a - low, high - a], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = q / p  # (where p == 0, r is not used)
    lo = np.where(p < 0, r, 0.0).max(axis=1)  # entering, leaving
    hi = np.where(p > 0, r, 1.0).min(axis=1)
    keep = lo < hi
    parallel = p == 0
    if np.count_nonzero(parallel):  # (rare: a ridge parallel to a side) outside it: dropped
        keep &= ~(parallel & (q < 0)).any(axis=1)
    out = np.empty_like(seg)
    out[:, 0] = a + lo[:, None] * d
    out[:, 1] = a + hi[:, None] * d
    np.minimum(np.maximum(out, low, out=out), high, out=out)  # np.clip's, without its overhead
    # snap to the box what clipping put on it (within it now: no abs needed for the distance)
    tol = 1e-9 * max(abs(x1 - x0), abs(y1 - y0), 1.0)
    np.copyto(out, low, where=out - low <= tol)
    np.copyto(out, high, where=high - out <= tol)
    return out[keep], keep


def _inset_area(area: tuple[float, float, float, float], clearance: float) -> tuple[float, float, float, float]:
    xmin, ymin, xmax, ymax = area
    c = min(clearance, 0.25 * (xmax - xmin), 0.25 * (ymax - ymin))
    return (xmin + c, ymin + c, xmax - c, ymax - c)


def _boundary_segments(points: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """The box's boundary cut at ``points`` (on it) and at its corners, as segments ``(B, 2, 2)``."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0

    def around(p: tuple[float, float]) -> tuple[float, float, float]:
        """How far round the boundary ``p`` lies, anticlockwise from ``(x0, y0)`` (then ``p``)."""
        x, y = p
        if y == y0:  # (the points are snapped: exactly on the box)
            s = x - x0
        elif x == x1:
            s = w + y - y0
        elif y == y1:
            s = w + h + x1 - x
        else:
            s = 2 * w + h + y1 - y
        return s, x, y

    # the few points in plain Python: cheaper than numpy's calls on arrays this small
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    p = sorted(set(chain(corners, map(tuple, points.tolist()))), key=around)
    return np.array(list(zip(p, p[1:] + p[:1], strict=True)), dtype=float).reshape(-1, 2, 2)


def build_route_graph(
    scenario: Scenario, clearance_m: float, exposure: ExposureModel = "midpoint"
) -> RouteGraph:
    """Build the Voronoi route graph of a scenario's threats (Eq. 1), with Eq. 2 edge costs.

    The diagram is clipped to the area inset by ``clearance_m``; edges closer than
    ``radius + clearance_m`` to a keep-out disc are dropped.
    """
    inner = _inset_area(scenario.area_m, clearance_m)
    threats = np.array(
        [(t.x, t.y, t.power, t.radius_m) for t in scenario.threats], dtype=float
    ).reshape(-1, 4)
    threat_xy, threat_power = threats[:, :2], threats[:, 2]
    sites = _unique_sites(threat_xy)
    xmin, ymin, xmax, ymax = scenario.area_m
    reach = 4.0 * float(np.hypot(xmax - xmin, ymax - ymin)) + 1.0
    raw, ridge_sites = voronoi_segments(sites, reach)
    ridges, kept = _clip_segments(raw, inner)
    ridge_sites = ridge_sites[kept]
    long_enough = planar_norm(ridges[:, 1] - ridges[:, 0]) > 0
    if np.count_nonzero(long_enough) < len(long_enough):
        ridges, ridge_sites = ridges[long_enough], ridge_sites[long_enough]
    x0, y0, x1, y1 = inner
    ends = ridges.reshape(-1, 2)
    on_box = (ends[:, 0] == x0) | (ends[:, 0] == x1) | (ends[:, 1] == y0) | (ends[:, 1] == y1)
    boundary = _boundary_segments(ends[on_box], inner)
    if len(sites):  # each boundary piece lies in the cell of the site nearest its midpoint
        boundary_sites = _nearest_sites(sites, 0.5 * (boundary[:, 0] + boundary[:, 1]), lambda: cKDTree(sites))
    else:
        boundary_sites = np.zeros(len(boundary), int)
    segments = np.concatenate([ridges, boundary])

    nodes, inverse = _unique_rows(segments.reshape(-1, 2).round(6), return_inverse=True)
    seg_nodes = inverse.reshape(-1, 2)
    # the corners of each site's cell: the ends of the segments on its boundary (a ridge
    # bounds the cells of both its sites: its ends are listed once for each)
    owner = np.concatenate((ridge_sites.T, boundary_sites), axis=None)  # (flattened, in order)
    ends_of = np.concatenate([seg_nodes[: len(ridges)], seg_nodes])
    n_cells = max(len(sites), 1)
    pairs = _unique_pairs(owner.repeat(2), ends_of.ravel())
    split = pairs[:, 0].searchsorted(np.arange(n_cells + 1)).tolist()
    corner = pairs[:, 1]
    cell_nodes = tuple(corner[lo:hi] for lo, hi in zip(split[:-1], split[1:], strict=True))

    u, v = seg_nodes[seg_nodes[:, 0] != seg_nodes[:, 1]].T
    edges = _unique_pairs(np.minimum(u, v), np.maximum(u, v))
    all_segments = edges
    keepouts = threats[threats[:, 3] > 0][:, (0, 1, 3)]
    keepouts[:, 2] += clearance_m
    edge_ends = nodes[edges]
    a, b = edge_ends[:, 0], edge_ends[:, 1]
    ok = _clear_of(a, b, keepouts)
    if np.count_nonzero(ok) < len(ok):
        edges, a, b = edges[ok], a[ok], b[ok]

    weights = (scenario.weights.exposure, scenario.weights.length)
    cost = edge_costs(a, b, threat_xy, threat_power, weights, exposure)
    graph = RouteGraph(
        nodes=nodes,
        edges=edges,
        edge_cost=cost,
        ridges=ridges,
        threat_xy=threat_xy,
        threat_power=threat_power,
        keepouts=keepouts,
        weights=weights,
        exposure=exposure,
        clearance_m=clearance_m,
        inner=inner,
        sites=sites,
        cell_nodes=cell_nodes,
        all_segments=all_segments,
    )
    return graph


#: Up to this many (point, site) pairs :func:`_nearest_sites` measures them all (a k-d
#: tree's construction and query cost more than that on a small scenario's few sites).
_DENSE_SITE_PAIRS = 1 << 12


def _nearest_sites(sites: np.ndarray, points: np.ndarray, tree: Callable[[], cKDTree]) -> np.ndarray:
    """Index of the site nearest each point: by every distance where the pairs are few, else
    by the k-d tree ``tree()`` gives (the same nearest site, ties aside)."""
    if len(points) * len(sites) > _DENSE_SITE_PAIRS:
        return tree().query(points)[1]
    dx = points[:, 0, None] - sites[:, 0]
    dy = points[:, 1, None] - sites[:, 1]
    return (dx * dx + dy * dy).argmin(axis=1)


def _clear_of(a: np.ndarray, b: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Which segments ``a[i] -> b[i]`` keep outside every disc ``(x, y, r)`` (vectorised).

    Only the (segment, disc) pairs a k-d tree finds close enough to touch are measured.
    """
    if len(discs) == 0 or len(a) == 0:
        return np.ones(len(a), dtype=bool)
    if len(a) * len(discs) <= _DENSE_EDGE_PAIRS:  # few pairs: measure them all
        return (segment_distance(a[:, None, :], (b - a)[:, None, :], discs[:, :2]) >= discs[:, 2]).all(axis=1)
    mid = (a + b) / 2
    half = planar_norm(b - a) / 2
    reach = float(half.max() + discs[:, 2].max())
    pairs = cKDTree(mid).sparse_distance_matrix(cKDTree(discs[:, :2]), reach, output_type="ndarray")
    i, j = pairs["i"], pairs["j"]
    near = pairs["v"] < half[i] + discs[j, 2]
    i, j = i[near], j[near]
    d = segment_distance(a[i], b[i] - a[i], discs[j, :2])
    clear = np.ones(len(a), dtype=bool)
    clear[i[d < discs[j, 2]]] = False
    return clear


# ----------------------------------------------------------------------- k-best


def _joins(graph: RouteGraph, point: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nodes that ``point`` is joined to (the corners of its cell, ascending) and the joins'
    Eq. 2 costs.

    A join may start inside the clearance band of a disc that ``point`` (or ``other``,
    the far end of the query) is near: there, it only has to stay out of the disc itself.
    """
    discs = _relaxed(graph, point, other)
    key = (float(point[0]), float(point[1]), discs[:, 2].tobytes())
    if key not in graph._join_cache:
        corners = graph.corners(graph.cell_index(point))
        a = np.broadcast_to(point, (len(corners), 2))
        ok = _clear_of(a, graph.nodes[corners], discs)
        corners = corners[ok]
        graph._join_cache[key] = (corners, graph.cost(a[: len(corners)], graph.nodes[corners]))
    return graph._join_cache[key]


def _relaxed(graph: RouteGraph, *points: np.ndarray) -> np.ndarray:
    """The keep-out discs with the clearance taken off those each point lies within (in
    turn); the graph's own array (not to be written to) when no point is near a disc."""
    discs = graph.keepouts
    for p in points:
        idx, dist = graph.discs_around(p)  # those whose radius + clearance holds p
        near = idx if discs is graph.keepouts else idx[dist < discs[idx, 2]]
        if len(near):
            if discs is graph.keepouts:
                discs = discs.copy()
            discs[near, 2] = np.maximum(discs[near, 2] - graph.clearance_m, 0.0)
    return discs


def _direct(graph: RouteGraph, start: np.ndarray, goal: np.ndarray) -> float:
    """Cost of the start-goal join when both lie in one cell and it is clear, else inf."""
    if graph.cell_index(start) != graph.cell_index(goal):
        return np.inf
    if not _clear_of(start[None], goal[None], _relaxed(graph, start, goal))[0]:
        return np.inf
    return float(graph.cost(start[None], goal[None])[0])


class _TargetTree:
    """The graph with the goal joined in, and its shortest-path tree towards the goal.

    Node ``g = N`` is the goal. ``dist`` and ``parent`` give every node's cheapest way to
    the goal; ``tin`` / ``size`` are the tree's pre-order intervals: ``v`` lies in the
    subtree of ``x`` (its tree path passes ``x``) iff ``tin[x] <= tin[v] < tin[x] + size[x]``.
    """

    def __init__(self, graph: RouteGraph, goal: np.ndarray) -> None:
        n = len(graph.nodes)
        # the graph keeps its trees (:meth:`RouteGraph.target_tree`): a weak reference back,
        # so that a dropped graph is freed at once rather than by the cycle collector
        self._graph, self.goal, self.g = weakref.ref(graph), goal, n
        self._paths: dict[int, list[int]] = {}  # tree_path's answers, by node
        corners, w = _joins(graph, goal, goal)
        # the graph's CSR matrix with the goal's joins: each corner's row ends with the goal
        # (the last node), and the goal's row follows
        base = graph._csr
        order = corners.argsort(kind="stable")
        c, wc = corners[order], np.maximum(w[order], 1e-12)
        indptr = np.empty(n + 2, dtype=np.int32)
        indptr[: n + 1] = base.indptr
        indptr[1: n + 1] += np.bincount(c, minlength=n).cumsum().astype(np.int32)
        indptr[n + 1] = indptr[n] + len(c)
        # (what np.insert at the rows' ends gives, and the goal's row after them)
        nnz, k = len(base.data), len(c)
        at = base.indptr[c + 1] + np.arange(k)
        old = np.ones(nnz + k, bool)
        old[at] = False
        data, indices = np.empty(nnz + 2 * k), np.empty(nnz + 2 * k, dtype=np.int32)
        data[: nnz + k][old], data[at], data[nnz + k:] = base.data, wc, wc
        indices[: nnz + k][old], indices[at], indices[nnz + k:] = base.indices, n, c
        m = csr_matrix((data, indices, indptr), shape=(n + 1, n + 1))
        self.m = m
        self.keys = np.arange(n + 1).repeat(np.diff(m.indptr)) * (n + 2) + m.indices
        dist, pred = dijkstra(m, indices=n, return_predecessors=True)
        self.dist, self.parent = dist, pred
        # pre-order intervals of the tree
        if n < _SMALL_TREE:
            self.tin, self.size = _intervals_small(pred, n)
            return
        reached = (pred >= 0).nonzero()[0]
        tree = _csr(pred[reached], reached, np.ones(len(reached)), n + 1)
        order = depth_first_order(tree, n, directed=True, return_predecessors=False)
        tin = np.full(n + 2, -1, dtype=np.int64)
        tin[order] = np.arange(len(order))
        size = np.zeros(n + 2, dtype=np.int64)
        size[order] = _subtree_ends(_depths(pred, n)[order]) - np.arange(len(order))
        self.tin, self.size = tin, size

    @cached_property
    def adjacency(self) -> list[list[tuple[int, float]]]:
        """Per node, its ``(neighbour, weight)`` pairs (for the spur searches): the graph's
        lists, shared by every target, with the goal's joins appended (the goal is the last
        node, so each list stays sorted as the CSR rows are)."""
        adj = list(self._graph()._adjacency)
        row = self.m.indptr[self.g], self.m.indptr[self.g + 1]
        corners, w = self.m.indices[row[0]: row[1]].tolist(), self.m.data[row[0]: row[1]].tolist()
        for c, wc in zip(corners, w, strict=True):
            adj[c] = [*adj[c], (self.g, wc)]
        adj.append(list(zip(corners, w, strict=True)))
        return adj

    @cached_property
    def dist_list(self) -> list[float]:
        return self.dist.tolist()

    @cached_property
    def tin_list(self) -> list[int]:
        return self.tin.tolist()

    @cached_property
    def size_list(self) -> list[int]:
        return self.size.tolist()

    def weight(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge weights ``a[i] -> b[i]`` (edges of this graph)."""
        return self.m.data[self.keys.searchsorted(a * (self.g + 2) + b)]

    def tree_path(self, v: int) -> list[int]:
        """The nodes from ``v`` to the goal along the tree (kept: the searches of one target
        share them; not to be changed)."""
        path = self._paths.get(v)
        if path is None:
            out = [v]
            parent, g = self.parent_list, self.g
            while out[-1] != g:
                out.append(parent[out[-1]])
            path = self._paths[v] = out
        return path

    @cached_property
    def parent_list(self) -> list[int]:
        return self.parent.tolist()


def _csr(rows: np.ndarray, cols: np.ndarray, data: np.ndarray, n: int) -> csr_matrix:
    """The ``(n, n)`` CSR matrix of distinct entries ``(rows[i], cols[i]) = data[i]``, its
    indices sorted, built from its three arrays (what ``csr_matrix((data, (rows, cols)))``
    then ``sort_indices`` give, without scipy's COO conversion: most of a small graph's cost)."""
    order = np.lexsort((cols, rows))
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.bincount(rows, minlength=n).cumsum(out=indptr[1:])
    return csr_matrix((data[order], cols[order].astype(np.int32), indptr), shape=(n, n))


#: Below this many nodes a shortest-path tree's pre-order intervals come from one walk in
#: Python (the vectorised way's fixed cost, a CSR matrix and a pass per tree level, is more).
_SMALL_TREE = 512


def _intervals_small(pred: np.ndarray, root: int) -> tuple[np.ndarray, np.ndarray]:
    """``(tin, size)`` of :class:`_TargetTree` by a depth-first walk (children in increasing
    order, as ``depth_first_order`` visits them): the same arrays, for small trees."""
    parent = pred.tolist()
    children: list[list[int]] = [[] for _ in parent]
    for v, u in enumerate(parent):
        if u >= 0:
            children[u].append(v)
    order: list[int] = []
    stack = [root]
    while stack:
        v = stack.pop()
        order.append(v)
        stack.extend(reversed(children[v]))
    size_l = [0] * (len(parent) + 1)
    for v in order:
        size_l[v] = 1
    for v in reversed(order):  # children before their parent
        if parent[v] >= 0:
            size_l[parent[v]] += size_l[v]
    tin = np.full(len(parent) + 1, -1, dtype=np.int64)
    tin[order] = np.arange(len(order))
    return tin, np.array(size_l, dtype=np.int64)


def _subtree_ends(depth: np.ndarray) -> np.ndarray:
    """Per position ``i`` of a tree's pre-order (``depth`` of its nodes in that order), where
    its subtree ends: the first later position at a depth no greater (or the end), found by
    binary lifting over a sparse table of the depths' running minima."""
    n = len(depth)
    tables = [depth]
    while 2 << (len(tables) - 1) <= n:  # tables[k][j] = min(depth[j : j + 2^k])
        half, prev = 1 << (len(tables) - 1), tables[-1]
        tables.append(np.minimum(prev[:-half], prev[half:]))
    pos = np.arange(1, n + 1)
    for k in range(len(tables) - 1, -1, -1):
        table = tables[k]
        ok = (pos <= n - (1 << k)).nonzero()[0]
        ok = ok[table[pos[ok]] > depth[ok]]
        pos[ok] += 1 << k
    return pos


def _depths(pred: np.ndarray, root: int) -> np.ndarray:
    """Hops from every node to the root along ``pred`` (pointer jumping; -1 where unreached)."""
    idx = np.arange(len(pred))
    p = np.where(pred >= 0, pred, idx)
    d = (p != idx).astype(np.int64)
    while True:
        nxt = p[p]
        if (nxt == p).all():
            return np.where((pred >= 0) | (idx == root), d, -1)
        d = d + d[p]
        p = nxt


class RouteSearch:
    """The k best loopless routes from a start to a goal, produced on demand (Yen's algorithm).

    ``routes(k)`` returns the k cheapest (fewer when fewer exist), cheapest first; asking
    for more later continues the search where it stopped. Lawler's rule applies: a path's
    spurs start at the node where it left its parent. A candidate is ``(cost, count,
    path index, spur index, kind, data)``, its root being that found path up to the spur:
    kind ``"tree"`` continues from node ``data`` along the target's tree, ``"tail"`` by
    the explicit nodes ``data``, and ``"bound"`` is a lower bound whose spur (``data``:
    the banned next nodes) is searched only when it comes to the top; ``"block"`` is the
    head of a batch's rows (:func:`_batch_spurs`), which stand for one of the others.
    """

    def __init__(self, graph: RouteGraph, start: np.ndarray, goal: np.ndarray) -> None:
        self.graph = graph
        self.tree = tree = graph.target_tree(goal)
        n = len(graph.nodes)
        self.s, self.g = n + 1, n
        self.start = np.asarray(start, dtype=float)
        corners, w = _joins(graph, self.start, tree.goal)
        direct = _direct(graph, self.start, tree.goal)
        if math.isfinite(direct):
            corners, w = np.append(corners, n), np.append(w, direct)
        # ascending: a cell's corners are, and the goal is the last node
        self.s_nodes, self.s_w = corners, np.maximum(w, 1e-12)
        self.found: list[tuple[float, list[int], int]] = []  # cost, nodes, deviation index
        self._heap: list[tuple] = []
        self._seen: set[tuple[int, ...]] = set()
        self._count = 0
        self._pending = False  # the spurs of the last found path are still to be queued
        self._paths: list[tuple[float, list[int]]] = []  # the routes found: cost, nodes
        self._routes: list[Route] = []  # those made routes
        self._done = False
        self._weights: dict[int, np.ndarray] = {}  # found path -> its edge weights
        total = self.s_w + tree.dist[self.s_nodes]
        if len(total):
            first = int(total.argmin())
            best = float(total[first])
            if math.isfinite(best):
                self._heap.append((best, 0, -1, 0, "tree", int(self.s_nodes[first])))

    def _edge_weights(self, path: list[int] | np.ndarray) -> np.ndarray:
        p = np.asarray(path)
        w = np.empty(len(p) - 1)
        first = int(p[0] == self.s)
        if first:
            w[0] = self.s_w[self.s_nodes.searchsorted(p[1])]
        w[first:] = self.tree.weight(p[first:-1], p[first + 1:])
        return w

    def routes(self, k: int) -> list[Route]:
        """The ``k`` cheapest routes found so far or now (fewer when fewer exist)."""
        self._advance(k)
        if len(self._routes) < len(self._paths):
            _make_routes([self])
        return self._routes[:k]

    def _advance(self, k: int) -> None:
        """Find the ``k`` cheapest paths (the queue's key is a path's cost: they come sorted)."""
        while len(self._paths) < k and not self._done:
            nxt = self._next()
            if nxt is None:
                self._done = True
                break
            self._paths.append(nxt)

    def _found_weights(self, fid: int) -> np.ndarray:
        """The edge weights of found path ``fid`` (kept from :func:`_batch_spurs`, or looked up)."""
        if fid not in self._weights:
            self._weights[fid] = self._edge_weights(self.found[fid][1])
        return self._weights[fid]

    def _root(self, fid: int, i: int) -> list[int]:
        return [self.s] if fid < 0 else self.found[fid][1][: i + 1]

    def _next(self) -> tuple[float, list[int]] | None:
        if self._pending:
            self._pending = False
            self._spurs(len(self.found) - 1)
        while self._heap:
            cost, _, fid, i, kind, data = heapq.heappop(self._heap)
            if kind == "block":  # the head of a batch's rows: queue the next one, take this
                block, j, hi = data
                if j + 1 < hi:
                    heapq.heappush(self._heap, (block.cost[j + 1], block.count[j + 1], fid, block.spur[j + 1],
                                                "block", (block, j + 1, hi)))
                kind, data = ("tree", block.node[j]) if block.valid[j] else ("bound", (fid + 1, np.inf))
            root = self._root(fid, i)
            if kind == "bound":  # search the spur for real, and queue the result
                spur = self._spur(root, self._bans(fid, i, data[0]), data[1])
                if spur is not None:
                    rc = float(self._found_weights(fid)[:i].sum()) if i > 0 else 0.0
                    self._count += 1
                    heapq.heappush(self._heap, (rc + spur[0], self._count, fid, i, "tail", spur[1]))
                continue
            path = root + (self.tree.tree_path(data) if kind == "tree" else list(data))
            key = tuple(path)
            if key in self._seen:
                continue
            self._seen.add(key)
            self.found.append((cost, path, len(root) - 1))
            self._pending = True
            return cost, path
        return None

    def _spurs(self, fid: int) -> None:
        """Queue, for every spur node of found path ``fid`` from its deviation on, its cheapest
        continuation: the best first edge by ``edge + tree distance``, exact when the tree
        path from there leaves the root alone, a lower bound otherwise."""
        tree, m = self.tree, self.tree.m
        _, path, dev = self.found[fid]
        p = np.asarray(path)
        n_spur = len(p) - 1
        if dev >= n_spur:
            return
        cum = np.concatenate([[0.0], self._edge_weights(p).cumsum()])
        # neighbours of every spur node, gathered from the CSR rows (the start has its own)
        spur_idx = np.arange(dev, n_spur)
        graph_spurs = spur_idx[p[spur_idx] != self.s]
        a = p[graph_spurs]
        lo, cnt = m.indptr[a], m.indptr[a + 1] - m.indptr[a]
        offs = _ranges(lo, cnt)
        row, u, w = graph_spurs.repeat(cnt), m.indices[offs], m.data[offs]
        if dev == 0:
            row = np.concatenate([np.zeros(len(self.s_nodes), int), row])
            u = np.concatenate([self.s_nodes, u])
            w = np.concatenate([self.s_w, w])
        # banned first edges: the next node of every found path sharing the root
        banned = u == p[row + 1]
        for j, (_, other, _) in enumerate(self.found):
            if j == fid:
                continue
            o = np.asarray(other)
            k = min(len(o) - 1, n_spur)
            diff = (o[:k] != p[:k]).nonzero()[0]
            lcp = int(diff[0]) if len(diff) else k  # they share p[:lcp]
            if lcp > dev:
                banned |= (row < lcp) & (u == o[np.minimum(row + 1, len(o) - 1)])
        # not a root node
        order = p.argsort()
        at = np.minimum(p[order].searchsorted(u), len(p) - 1)
        in_path = p[order][at] == u
        allowed = ~banned & ~(in_path & (order[at] <= row))
        lb = cum[row] + w + tree.dist[u]
        allowed &= np.isfinite(lb)
        if not allowed.any():
            return
        row, u, lb = row[allowed], u[allowed], lb[allowed]
        # the tree path from u avoids the root p[:i+1] iff u lies in no root node's subtree
        tin_u = tree.tin[u][:, None]
        tin_r, size_r = tree.tin[p[:-1]][None], tree.size[p[:-1]][None]
        inside = (tin_r <= tin_u) & (tin_u < tin_r + size_r) & (np.arange(n_spur)[None] <= row[:, None])
        valid = ~inside.any(axis=1)
        # per spur: the best valid continuation (an exact path, an upper bound on the spur)
        ub = np.full(n_spur, np.inf)
        np.minimum.at(ub, row[valid], lb[valid])
        best = np.lexsort((lb, row))
        best = best[np.concatenate(([True], row[best][1:] != row[best][:-1]))]
        row, u, lb, valid = row[best], u[best], lb[best], valid[best]
        for i, uu, c, ok in zip(row.tolist(), u.tolist(), lb.tolist(), valid.tolist(), strict=True):
            self._count += 1
            if ok:
                self._heap.append((c, self._count, fid, i, "tree", uu))
            else:  # the spur's search needs to look no further than its best valid one
                self._heap.append((c, self._count, fid, i, "bound", (len(self.found), ub[i] - cum[i])))
        heapq.heapify(self._heap)

    def _bans(self, fid: int, i: int, n_found: int) -> tuple[int, ...]:
        """The next nodes, after the root ``found[fid][:i+1]``, of the first ``n_found``
        found paths that share it (those found when the candidate was made)."""
        root = self.found[fid][1][: i + 1]
        return tuple(sorted({other[i + 1] for _, other, _ in self.found[:n_found]
                             if len(other) > i + 1 and other[: i + 1] == root}))

    def _spur(self, root: list[int], banned: tuple, limit: float = np.inf) -> tuple[float, tuple[int, ...]] | None:
        """The cheapest continuation from ``root[-1]`` to the goal avoiding the root's other
        nodes and the banned next nodes: its cost and its nodes after ``root[-1]``.

        A* with the tree's distances to the goal as the heuristic (exact distances in the
        whole graph, so a lower bound in the restricted one, and consistent): the search
        keeps to the few nodes near the best detour, and ends at the first node whose tree
        path avoids the root (that path is then shortest in the restricted graph too, and
        with positive weights it cannot cross the search's own path: a node of it would
        have been taken first). ``limit`` is an upper bound of the cost (a valid
        continuation is known at that cost): nothing beyond it is expanded.
        """
        tree = self.tree
        adj, h, tin = tree.adjacency, tree.dist_list, tree.tin_list
        a = root[-1]
        blocked = set(root[:-1])
        first_banned = set(banned)
        # the root's subtrees as merged pre-order intervals: a node inside one leads back to the
        # root. Along a run of tree edges (r' the parent of r) the subtrees grow: only the last
        # node of each run counts (the start, root[0], is in no tree)
        par, size = tree.parent_list, tree.size_list
        last = [r for r, nxt in zip(root[1:-1], root[2:], strict=True) if par[r] != nxt]
        last.append(a)
        spans = sorted((tin[r], tin[r] + size[r]) for r in last if tin[r] >= 0)
        starts: list[int] = []
        ends: list[int] = []
        for lo, hi in spans:
            if ends and lo <= ends[-1]:
                ends[-1] = max(ends[-1], hi)
            else:
                starts.append(lo)
                ends.append(hi)
        bound = limit * (1 + 1e-9) + 1e-9
        if bound < 0.0:
            return None
        inf = np.inf
        # the root's other nodes are never entered: they start at a cost nothing is below
        best = dict.fromkeys(blocked, -inf)
        best[a] = 0.0
        parent: dict[int, int] = {}
        heap: list[tuple[float, float, int]] = []
        push, pop, get = heapq.heappush, heapq.heappop, best.get
        # the spur node itself, popped first (it cannot be reached again at a cost above 0)
        for u, w in (self._start_adjacency if a == self.s else adj[a]):
            if u not in first_banned and w < get(u, inf) and h[u] != inf:
                best[u] = w
                parent[u] = a
                push(heap, (w + h[u], w, u))
        while heap:
            f, g, v = pop(heap)
            if g > best[v]:
                continue
            if f > bound:
                return None
            tv = tin[v]
            at = bisect_right(starts, tv) - 1
            if at < 0 or tv >= ends[at]:  # the tree path from v avoids the root
                tail = [v]
                while tail[-1] != a:
                    tail.append(parent[tail[-1]])
                return f, (*tail[-2::-1], *tree.tree_path(v)[1:])
            for u, w in adj[v]:
                ng = g + w
                if ng < get(u, inf):
                    hu = h[u]
                    if hu == inf:
                        continue
                    best[u] = ng
                    parent[u] = v
                    push(heap, (ng + hu, ng, u))
        return None

    @cached_property
    def _start_adjacency(self) -> list[tuple[int, float]]:
        return list(zip(self.s_nodes.tolist(), self.s_w.tolist(), strict=True))


def prefetch_routes(searches: list[RouteSearch], k: int) -> None:
    """Find the first ``k`` routes of many searches of one graph, the spur sets of all of
    them computed together, round by round (:func:`_batch_spurs`), and their routes made
    together (:func:`_make_routes`): the same routes as asking each search on its own, with
    one numpy pass per round instead of one per pair."""
    groups: dict[int, list[RouteSearch]] = {}
    for search in searches:
        groups.setdefault(id(search.tree), []).append(search)
    ordered = [q for group in groups.values() for q in group]  # the searches of a target together
    if not ordered:
        return
    stack = _SearchStack(ordered)
    for r in range(1, k + 1):
        _batch_spurs([q for q in ordered if q._pending and len(q._paths) < r and not q._done], stack)
        for q in ordered:
            q._advance(r)
    _make_routes(ordered)


def _make_routes(searches: list[RouteSearch]) -> None:
    """Make :class:`Route` s of the paths the searches (of one graph) found since they last
    did, with their waypoints and lengths computed for all of them at once (each length
    summed on its own, as one route's legs are)."""
    todo = [(q, cost, path) for q in searches for cost, path in q._paths[len(q._routes):]]
    if not todo:
        return
    lens = np.fromiter((len(p) for _, _, p in todo), np.intp, len(todo))
    off = np.zeros(len(todo) + 1, np.intp)
    lens.cumsum(out=off[1:])
    flat = np.fromiter(chain.from_iterable(p for _, _, p in todo), np.intp, int(off[-1]))
    inner = np.ones(len(flat), bool)
    inner[off[:-1]] = inner[off[1:] - 1] = False
    xy = np.empty((len(flat), 2))
    xy[inner] = todo[0][0].graph.nodes[flat[inner]]
    xy[off[:-1]] = np.array([q.start for q, _, _ in todo])
    xy[off[1:] - 1] = np.array([q.tree.goal for q, _, _ in todo])
    d = xy[1:] - xy[:-1]
    leg = np.sqrt((d * d).sum(axis=1))  # a path's legs, then one across to the next path
    total = np.add.reduce  # what ndarray.sum calls
    for (q, cost, _), lo, hi in zip(todo, off[:-1].tolist(), off[1:].tolist(), strict=True):
        q._routes.append(Route(xy[lo:hi], float(cost), float(total(leg[lo: hi - 1]))))


class _SearchStack:
    """The target trees and start joins of many searches of one graph as flat arrays, for
    :func:`_batch_spurs`: tree ``t``'s node ``v`` is row ``t * B + v`` (``B = N + 2``: the
    graph, the goal and the start), its CSR rows, distances and pre-order intervals stacked."""

    def __init__(self, searches: list[RouteSearch]) -> None:
        trees = list({id(q.tree): q.tree for q in searches}.values())
        index = {id(t): i for i, t in enumerate(trees)}
        self.stride = b = trees[0].g + 2
        self.position = {id(q): i for i, q in enumerate(searches)}
        self.tree_of = np.array([index[id(q.tree)] for q in searches], dtype=np.intp)
        nnz = np.cumsum([0] + [len(t.m.indices) for t in trees])
        # a tree's N + 2 row starts: its N + 1 rows, then the start's (empty) row
        self.indptr = np.concatenate([t.m.indptr + nnz[i] for i, t in enumerate(trees)] + [nnz[-1:]])
        self.indices = np.concatenate([t.m.indices for t in trees])
        self.data = np.concatenate([t.m.data for t in trees])
        self.keys = np.concatenate([t.keys + i * b * b for i, t in enumerate(trees)])
        # the start's row: unreached, no parent
        self.dist = np.full((len(trees), b), np.inf)
        self.dist[:, :-1] = [t.dist for t in trees]
        self.dist = self.dist.ravel()
        self.tin = np.concatenate([t.tin for t in trees])
        self.size = np.concatenate([t.size for t in trees])
        self.parent = np.full((len(trees), b), -9999, dtype=np.int64)
        self.parent[:, :-1] = [t.parent for t in trees]
        self.parent = self.parent.ravel()
        lens = [len(q.s_nodes) for q in searches]
        self.s_ptr = np.cumsum([0] + lens)
        self.s_nodes = np.concatenate([q.s_nodes for q in searches])
        self.s_w = np.concatenate([q.s_w for q in searches])
        self.s_keys = np.arange(len(searches)).repeat(lens) * b + self.s_nodes

    def weight(self, tree: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge weights ``a[i] -> b[i]`` in trees ``tree[i]`` (:meth:`_TargetTree.weight`)."""
        s = self.stride
        return self.data[self.keys.searchsorted((tree * s + a) * s + b)]


def _ranges(lo: np.ndarray, cnt: np.ndarray) -> np.ndarray:
    """The indices ``lo[i], ..., lo[i] + cnt[i] - 1``, all ranges one after another."""
    return (lo - cnt.cumsum() + cnt).repeat(cnt) + np.arange(int(cnt.sum()))


def _batch_spurs(searches: list[RouteSearch], stack: _SearchStack) -> None:
    """:meth:`RouteSearch._spurs` of the last found path of every search, vectorised over
    the searches (of any targets: their trees are ``stack``'s; those of one target come
    together, in the order of their own batch).

    Only each spur's cheapest first edge is tested for a tree path that avoids the root; a
    spur whose cheapest is not is queued as a bound without a limit (``_spur``'s limit
    never cuts a search that a valid continuation bounds: the search reaches that one
    first, and the routes are the same)."""
    if not searches:
        return
    b = stack.stride
    big = b + 1
    n_q = len(searches)
    qs = np.fromiter(map(stack.position.__getitem__, map(id, searches)), np.intp, n_q)
    base = stack.tree_of[qs] * b  # the row of node 0 of each search's tree
    paths = [q.found[-1][1] for q in searches]
    lens = np.fromiter(map(len, paths), np.intp, n_q)
    devs = np.fromiter((q.found[-1][2] for q in searches), np.intp, n_q)
    off = np.zeros(n_q + 1, np.intp)
    lens.cumsum(out=off[1:])
    flat = np.fromiter(chain.from_iterable(paths), np.intp, int(off[-1]))
    # prefix costs along every path: the first edge leaves the start, the others are graph edges
    q_of = np.arange(n_q).repeat(lens)
    w_flat = np.zeros(len(flat))
    inner = np.ones(len(flat), bool)
    inner[off[1:] - 1] = False  # the last node has no next edge
    inner[off[:-1]] = False  # the start's edge is looked up per search
    idx = inner.nonzero()[0]
    w_flat[idx + 1] = stack.weight(stack.tree_of[qs[q_of[idx]]], flat[idx], flat[idx + 1])
    w_flat[off[:-1] + 1] = stack.s_w[stack.s_keys.searchsorted(qs * b + flat[off[:-1] + 1])]
    # the cost from the start, as one cumulative sum per target (as each target's own batch)
    cum = np.empty(len(flat))
    new_tree = np.ones(n_q + 1, bool)
    new_tree[1:-1] = base[1:] != base[:-1]
    cuts = off[new_tree]
    for lo, hi in zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True):
        w_flat[lo:hi].cumsum(out=cum[lo:hi])
    cum -= cum[off[:-1]].repeat(lens)  # per path, cost from its start
    # spur nodes: graph nodes from max(dev, 1) to the second last; the start when dev == 0
    pos_in = np.arange(len(flat)) - off[q_of]
    sp = ((pos_in >= np.maximum(devs[q_of], 1)) & (pos_in < lens[q_of] - 1)).nonzero()[0]
    rows = base[q_of[sp]] + flat[sp]
    cnt = stack.indptr[rows + 1] - stack.indptr[rows]
    offs = _ranges(stack.indptr[rows], cnt)
    eq, ei = q_of[sp].repeat(cnt), pos_in[sp].repeat(cnt)
    u, w = stack.indices[offs], stack.data[offs]
    starts = (devs == 0).nonzero()[0]
    if len(starts):
        lo = stack.s_ptr[qs[starts]]
        scnt = stack.s_ptr[qs[starts] + 1] - lo
        soffs = _ranges(lo, scnt)
        eq = np.concatenate([eq, starts.repeat(scnt)])
        ei = np.concatenate([ei, np.zeros(len(soffs), int)])
        u = np.concatenate([u, stack.s_nodes[soffs]])
        w = np.concatenate([w, stack.s_w[soffs]])
    # by search and spur (the graph nodes' entries are, the starts' follow them: two sorted runs)
    order = (eq.astype(np.int64) * big + ei).argsort(kind="stable")
    eq, ei, u, w = eq[order], ei[order], u[order], w[order]
    # banned first edges: the next node of every found path sharing the root
    banned = u == flat[off[eq] + ei + 1]
    others = [(qi, other) for qi, q in enumerate(searches) for _, other, _ in q.found[:-1]]
    if others:
        o_q = np.fromiter((qi for qi, _ in others), np.intp, len(others))
        o_len = np.fromiter((len(o) for _, o in others), np.intp, len(others))
        o_off = np.zeros(len(others) + 1, np.intp)
        o_len.cumsum(out=o_off[1:])
        o_flat = np.fromiter(chain.from_iterable(o for _, o in others), np.intp, int(o_off[-1]))
        # their longest common prefix with their search's path, within min(len) - 1 nodes
        k = np.minimum(o_len, lens[o_q]) - 1
        o_of = np.arange(len(others)).repeat(k)
        at = _ranges(np.zeros(len(others), np.intp), k)
        differ = o_flat[o_off[o_of] + at] != flat[off[o_q[o_of]] + at]
        lcp = k.copy()
        first = differ.nonzero()[0]
        np.minimum.at(lcp, o_of[first], at[first])
        keep = (lcp > devs[o_q]).nonzero()[0]
        bounds = eq.searchsorted(np.arange(n_q + 1))
        lo = bounds[o_q[keep]]
        ent = _ranges(lo, bounds[o_q[keep] + 1] - lo)
        oj = keep.repeat(bounds[o_q[keep] + 1] - lo)
        row = ei[ent]
        hit = (row < lcp[oj]) & (u[ent] == o_flat[o_off[oj] + np.minimum(row + 1, o_len[oj] - 1)])
        banned[ent[hit]] = True
    # not a root node of its own path
    keys = q_of.astype(np.int64) * big + flat
    key_order = keys.argsort(kind="stable")
    sorted_keys = keys[key_order]
    ek = eq.astype(np.int64) * big + u
    at = np.minimum(sorted_keys.searchsorted(ek), len(sorted_keys) - 1)
    in_path = sorted_keys[at] == ek
    root_node = in_path & (pos_in[key_order[at]] <= ei)
    lb = cum[off[eq] + ei] + w + stack.dist[base[eq] + u]
    allowed = ~banned & ~root_node & np.isfinite(lb)
    eq, ei, u, lb = eq[allowed], ei[allowed], u[allowed], lb[allowed]
    if len(eq) == 0:
        for q in searches:
            q._pending = False
        return
    # per spur, its cheapest first edge
    spur_id = off[eq] + ei  # sorted: the entries are by search and spur
    new_spur = np.ones(len(spur_id), bool)
    new_spur[1:] = spur_id[1:] != spur_id[:-1]
    least = np.minimum.reduceat(lb, new_spur.nonzero()[0])[new_spur.cumsum() - 1]
    best = (lb == least).nonzero()[0]  # the first of each spur's cheapest
    best = best[np.concatenate(([True], spur_id[best][1:] != spur_id[best][:-1]))]
    qb, ib, ub, lbb = eq[best], ei[best], u[best], lb[best]
    # the tree path from u avoids its root p[:i+1] iff u lies in no root node's subtree. Along
    # a run of tree edges (p[j+1] the parent of p[j]) the subtrees grow, so the root's are
    # those of p[i] and of the last node of every run that ends before i
    root = (pos_in < lens[q_of] - 1).nonzero()[0]
    run_end = root[stack.parent[base[q_of[root]] + flat[root]] != flat[root + 1]]
    n_end = np.bincount(q_of[run_end], minlength=n_q)
    width = int(n_end.max())
    pad_tin = np.full((n_q, width), -1, dtype=np.int64)
    pad_size = np.zeros((n_q, width), dtype=np.int64)
    pad_pos = np.zeros((n_q, width), dtype=np.intp)
    col = np.arange(len(run_end)) - (n_end.cumsum() - n_end).repeat(n_end)
    pad_tin[q_of[run_end], col] = stack.tin[base[q_of[run_end]] + flat[run_end]]
    pad_size[q_of[run_end], col] = stack.size[base[q_of[run_end]] + flat[run_end]]
    pad_pos[q_of[run_end], col] = pos_in[run_end]
    tin_u = stack.tin[base[qb] + ub]
    node_i = base[qb] + flat[off[qb] + ib]
    tin_i = stack.tin[node_i]
    inside = (tin_i <= tin_u) & (tin_u < tin_i + stack.size[node_i])
    rt, rs = pad_tin[qb], pad_size[qb]
    inside |= ((rt <= tin_u[:, None]) & (tin_u[:, None] < rt + rs) & (pad_pos[qb] < ib[:, None])).any(axis=1)
    valid = ~inside
    # queue them as RouteSearch._spurs does, one search after another (``best`` is sorted
    # by search): the k-th entry of a search gets its counter plus k. Most are never popped,
    # so they stay in lists, sorted by (cost, counter) per search: each search's heap holds
    # only their head (:class:`_Block`), and pops them in the order a heap of all would
    group = qb.searchsorted(np.arange(n_q + 1))
    sizes = group[1:] - group[:-1]
    counts = (np.fromiter((q._count for q in searches), np.int64, n_q) - group[:-1]).repeat(sizes) \
        + np.arange(1, len(best) + 1)
    order = np.lexsort((lbb, qb))  # stable: by counter among equal costs
    block = _Block(lbb[order].tolist(), counts[order].tolist(), ib[order].tolist(), ub[order].tolist(),
                   valid[order].tolist())
    for qi, q, lo, hi, size in zip(range(n_q), searches, group[:-1].tolist(), group[1:].tolist(),
                                   sizes.tolist(), strict=True):
        q._weights[len(q.found) - 1] = w_flat[off[qi] + 1: off[qi + 1]]  # the spur searches' root costs
        if hi > lo:
            heapq.heappush(q._heap, (block.cost[lo], block.count[lo], len(q.found) - 1, block.spur[lo],
                                     "block", (block, lo, hi)))
        q._count += size
        q._pending = False


class _Block:
    """Queued spur candidates of a batch (:func:`_batch_spurs`), one list per field, each
    search's rows together and sorted by (cost, counter): ``node`` continues along the
    tree when ``valid``, else the spur is to be searched (its cost a lower bound)."""

    __slots__ = ("cost", "count", "spur", "node", "valid")

    def __init__(self, cost: list, count: list, spur: list, node: list, valid: list) -> None:
        self.cost, self.count, self.spur, self.node, self.valid = cost, count, spur, node, valid


def _query_matrix(
    graph: RouteGraph, start: np.ndarray, goal: np.ndarray
) -> tuple[csr_matrix, np.ndarray, int, int]:
    """The graph plus a start and a goal node joined into their cells, as a CSR matrix
    (the graph :class:`RouteSearch` searches; nodes ``s = N + 1``, ``g = N``)."""
    search = RouteSearch(graph, start, goal)
    t = search.tree.m
    n1 = t.shape[0]
    rows = np.concatenate([np.arange(n1).repeat(np.diff(t.indptr)),
                           np.full(len(search.s_nodes), search.s), search.s_nodes])
    cols = np.concatenate([t.indices, search.s_nodes, np.full(len(search.s_nodes), search.s)])
    data = np.concatenate([t.data, search.s_w, search.s_w])
    m = csr_matrix((data, (rows, cols)), shape=(n1 + 1, n1 + 1))
    nodes = np.vstack([graph.nodes, goal, start])
    return m, nodes, search.s, search.g


def k_best_routes(graph: RouteGraph, vehicle: Vehicle, target: Target, k: int = 3) -> list[Route]:
    """The ``k`` cheapest loopless routes from a vehicle's start to a target (Yen's algorithm).

    Fewer than ``k`` come back when fewer exist. Raises :class:`UnreachableError` when none does.
    """
    routes = RouteSearch(graph, vehicle.position, target.position).routes(k)
    if not routes:
        raise UnreachableError(
            vehicle.id, target.id, "every route is blocked by keep-out discs or leaves the area"
        )
    return routes
