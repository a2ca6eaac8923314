"""The corner transitions and :func:`smooth`: a waypoint route into a path as long as it (Fig. 4).

Each corner of the waypoint route becomes the three-arc length-matching transition of
the dynamic trajectory smoother (Fig. 4): a middle arc turning the corner's way, between
two outer arcs turning the other way, all of radius R. Its middle circle's centre lies
on the corner's bisector at distance ``d`` from the waypoint, ``R <= d <= R / sin α``
(``α`` = half the interior angle): ``d = R / sin α`` is the inscribed arc (κ = 1, shorter
than the corner) and ``d = R`` the circle through the waypoint (κ = 0, longer). The ``d``
that makes the transition exactly as long as the two leg pieces it replaces is found for
each corner (regula falsi with the Illinois step, bracketed from a table of the roots at
R = 1), so the smoothed path is as long as the route; a route of a few corners is smoothed
in scalar maths (numpy's per-call overhead is most of the cost of such tiny arrays). Where a leg is
short, ``0 <= d < R`` (the middle circle encloses the waypoint) is used too: a longer
turn that reaches only ``√3 R`` along the legs.

Every point of a transition lies within R of the corner's legs; so a route kept R clear
of keep-out discs and of the area's edge gives a path that is out of the discs and inside
the area (see :func:`~gcs_planner.smoothing.path.max_deviation`). Corners too sharp or
legs too short: see :func:`smooth`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np

from .elongation import dogleg, dogleg_extra, dogleg_shape
from .path import Path, Segment, planar_norm

#: Turn angles below this (rad) get the inscribed arc: its length differs from the
#: corner's by ``R β³ / 12``, far below a nanometre.
_TINY_TURN = 1e-6
#: Up to this many corners, per-corner work is done in scalar maths (numpy's per-call
#: overhead on tiny arrays is most of their cost).
_SCALAR_CORNERS = 8
#: Points of the ``d`` grid on which each corner's feasible transitions are looked up.
_GRID = 401
#: The ``d`` grid stops at this many R (only a nearly reversed corner reaches it).
_D_GRID_MAX = 60.0
#: Largest outward swing of the dogleg that smoothing inserts to make up length (rad):
#: a dogleg of heading swing γ leaves the leg by ``2R(1 - cos γ)``, R at γ = 60°.
_SMOOTH_DOGLEG_SWING = math.pi / 3
#: Straight pieces shorter than this many R host no dogleg (it could add almost nothing).
_MIN_DOGLEG_HOST = 0.25



def _transition(beta: np.ndarray, radius: float, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """The three-arc transition of a corner of turn angle ``beta`` with middle centre at ``d``.

    Returns ``(footprint, excess, phi)``: how far along each leg from the waypoint the
    transition starts and ends (``d cos α + s``), how much longer it is than the two leg
    pieces it replaces (``R(β + 4φ) - 2 footprint``), and the outer arcs' angle φ.
    Vectorised over ``beta`` and ``d`` (broadcast).
    """
    alpha = 0.5 * (math.pi - beta)
    h = np.minimum(d * np.sin(alpha), radius)
    s = np.sqrt(np.maximum(4.0 * radius**2 - (h + radius) ** 2, 0.0))
    phi = np.arctan2(s, h + radius)
    foot = d * np.cos(alpha) + s
    return foot, radius * (beta + 4.0 * phi) - 2.0 * foot, phi


def _footprint(beta: np.ndarray, radius: float, d: np.ndarray) -> np.ndarray:
    """:func:`_transition`'s footprint alone (the same arithmetic, without the arc angle)."""
    alpha = 0.5 * (math.pi - beta)
    h = np.minimum(d * np.sin(alpha), radius)
    return d * np.cos(alpha) + np.sqrt(np.maximum(4.0 * radius**2 - (h + radius) ** 2, 0.0))


def _transition1(beta: float, radius: float, d: float) -> tuple[float, float, float]:
    """:func:`_transition` of one corner in scalar maths (a route has a few corners: numpy's
    per-call overhead on such tiny arrays is most of their cost)."""
    alpha = 0.5 * (math.pi - beta)
    h = min(d * math.sin(alpha), radius)
    hr = h + radius
    s = math.sqrt(max(4.0 * radius * radius - hr * hr, 0.0))
    phi = math.atan2(s, hr)
    foot = d * math.cos(alpha) + s
    return foot, radius * (beta + 4.0 * phi) - 2.0 * foot, phi


def _bracketed_root(f: Callable[[float], float], a: float, b: float, xtol: float) -> float:
    """A root of ``f`` in the bracket ``[a, b]`` (``f(a)``, ``f(b)`` of opposite signs), to
    ``xtol``, from ``a``'s side (where ``f`` has ``f(a)``'s sign): regula falsi with the
    Illinois step (what ``scipy.optimize.brentq`` did here: :func:`smooth` imports no
    ``scipy.optimize``)."""
    fa, fb = f(a), f(b)
    if fa == 0.0 or fb == 0.0:
        return a if fa == 0.0 else b
    side = 0  # which end the last step moved: +1 a's, -1 b's
    for _ in range(200):
        if abs(b - a) <= xtol + 4e-16 * max(abs(a), abs(b)):
            break
        x = min(max((a * fb - b * fa) / (fb - fa), min(a, b)), max(a, b))
        fx = f(x)
        if fx == 0.0:
            return x
        if (fx > 0.0) == (fa > 0.0):
            a, fa = x, fx
            if side == 1:
                fb *= 0.5  # the same end moved twice: halve the other's value
            side = 1
        else:
            b, fb = x, fx
            if side == -1:
                fa *= 0.5
            side = -1
    return a


def _d_max(beta: float, radius: float) -> float:
    """Largest useful middle-centre distance: the inscribed circle's, ``R / sin α``."""
    sa = math.sin(0.5 * (math.pi - beta))
    return radius / sa if sa > 1.0 / _D_GRID_MAX else _D_GRID_MAX * radius


def _root_d(beta: float, radius: float) -> float:
    """The ``d`` whose transition is exactly as long as the corner (brentq on the excess)."""
    hi = _d_max(beta, radius)
    if beta < _TINY_TURN:
        return hi

    def excess(d: float) -> float:
        return float(_transition(np.float64(beta), radius, np.float64(d))[1])

    from scipy.optimize import brentq  # here only: smooth() needs no scipy.optimize

    f_lo, f_hi = excess(radius), excess(hi)
    if f_hi >= 0.0:
        return hi
    if f_lo <= 0.0:
        return radius
    return brentq(excess, radius, hi, xtol=1e-13 * radius, rtol=1e-15, maxiter=200)


def transition_footprint(turn_angle_rad: float, turn_radius_m: float) -> float:
    """How far along each leg from its waypoint the length-matched transition reaches (m).

    A route whose every leg is at least as long as the footprints at its two ends is
    smoothed with every corner at its root, so with the route's exact length: e.g. 0.54 R
    at 30°, 1.66 R at 90°, 3.67 R for a reversal (180°).
    """
    beta = float(np.clip(abs(turn_angle_rad), 0.0, math.pi))
    d = _root_d(beta, float(turn_radius_m))
    return float(_transition(np.float64(beta), float(turn_radius_m), np.float64(d))[0])


@dataclass(frozen=True)
class _Corners:
    """Every corner of a route (arrays over corners): turn angle β in [0, π], side (+1 left,
    -1 right), the length-matched ``d`` and its footprint. The ``d`` grid on which each
    corner's feasible transitions are looked up is built only when a leg is too short for
    the roots (:attr:`grid`): most routes never need it."""

    beta: np.ndarray
    sign: np.ndarray
    d_max: np.ndarray
    d_root: np.ndarray
    foot_root: np.ndarray
    radius: float

    def __len__(self) -> int:
        return len(self.beta)

    @cached_property
    def root_shape(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`_transition` at the roots: ``(footprint, excess, phi)``. For a few corners
        in scalar maths (:func:`_root_shape1`)."""
        if len(self.beta) > _SCALAR_CORNERS:
            return _transition(self.beta, self.radius, self.d_root)
        foot, excess, phi = _root_shape1(self.beta.tolist(), self.d_root.tolist(), self.radius)
        return np.array(foot), np.array(excess), np.array(phi)

    @cached_property
    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """``(d_grid, foot_grid)``, ``(n, _GRID)`` each: ``d`` from 0 to ``d_max`` (a quarter
        of the points below R) and the footprint at each."""
        radius, d_max = self.radius, self.d_max
        # d < R (κ < 0: the middle circle encloses the waypoint) is longer still but reaches
        # only √3 R along the legs at d = 0: the room-saving turn for sharp corners
        n_lo = _GRID // 4
        f_lo = np.arange(n_lo) / n_lo  # linspace(0, R, n_lo, endpoint=False)
        f_hi = np.linspace(0.0, 1.0, _GRID - n_lo)
        d_grid = np.concatenate([np.broadcast_to(radius * f_lo, (len(self.beta), n_lo)),
                                 radius + (d_max - radius)[:, None] * f_hi[None]], axis=1)
        d_grid[:, n_lo:][:, -1] = d_max  # exact end points, as linspace gives them
        return d_grid, _footprint(self.beta[:, None], radius, d_grid)

    @cached_property
    def least(self) -> list[float]:
        """The smallest footprint on the grid, per corner (never above ``foot_root``)."""
        return self.grid[1].min(axis=1).tolist()


def _illinois(beta: np.ndarray, radius: float, a: np.ndarray, c: np.ndarray, fa: np.ndarray,
              fc: np.ndarray) -> np.ndarray:
    """Roots of the excess (decreasing in ``d``) bracketed by ``[a, c]`` (``fa > 0 > fc``):
    regula falsi with the Illinois step, all corners at once, to ``1e-13 R`` as
    :func:`_root_d`'s brentq."""
    x = a.copy()
    side = np.zeros(len(beta))  # which end the last step moved: +1 the lower, -1 the upper
    for _ in range(100):
        prev = x
        x = np.clip((a * fc - c * fa) / (fc - fa), a, c)
        fx = _transition(beta, radius, x)[1]
        right = fx > 0.0  # the root lies above x: x becomes the lower end
        halve_c = right & (side == 1.0)  # the same end moved twice: halve the other's value
        halve_a = ~right & (side == -1.0)
        a, fa = np.where(right, x, a), np.where(right, fx, np.where(halve_a, 0.5 * fa, fa))
        c, fc = np.where(right, c, x), np.where(right, np.where(halve_c, 0.5 * fc, fc), fx)
        side = np.where(right, 1.0, -1.0)
        if ((c - a) <= 1e-13 * radius).all() or (np.abs(x - prev) <= 1e-14 * np.maximum(x, radius)).all():
            break
    return x


def _d_max_of(beta: np.ndarray, radius: float) -> np.ndarray:
    """:func:`_d_max` over an array of turn angles."""
    sa = np.sin(0.5 * (math.pi - beta))
    return np.where(sa > 1.0 / _D_GRID_MAX, radius / np.maximum(sa, 1e-300), _D_GRID_MAX * radius)


#: Turn angles of the table of length-matched ``d / R`` that brackets each corner's root.
_ROOT_TABLE_N = 4097
#: Half-width of that bracket, in R (far above the table's interpolation error).
_ROOT_BRACKET = 1e-6


@cache
def _root_table() -> tuple[np.ndarray, np.ndarray]:
    """``(β, d / R)``: the length-matched ``d`` at R = 1 on a grid of turn angles (found
    once, on the whole bracket ``[R, d_max]``), interpolated to start each root's search
    close to it; NaN where the root is an end of the bracket."""
    beta = np.linspace(0.0, math.pi, _ROOT_TABLE_N)
    hi = _d_max_of(beta, 1.0)
    lo = np.ones_like(beta)
    e_lo, e_hi = _transition(beta, 1.0, lo)[1], _transition(beta, 1.0, hi)[1]
    inner = (beta >= _TINY_TURN) & (e_hi < 0.0) & (e_lo > 0.0)
    root = np.full_like(beta, np.nan)
    root[inner] = _illinois(beta[inner], 1.0, lo[inner], hi[inner], e_lo[inner], e_hi[inner])
    return beta, root


def _corners(u: np.ndarray, radius: float) -> _Corners:
    """Every corner of a route at once (unit legs ``u``, ``(n, 2)``).

    Each root of the excess is bracketed within ``1e-6 R`` from :func:`_root_table` (or on
    the whole ``[R, d_max]`` where that bracket misses it) and found by regula falsi with
    the Illinois step (:func:`_illinois1`, one corner at a time in scalar maths).
    """
    if len(u) - 1 <= _SCALAR_CORNERS:
        return _Corners(*(np.array(x) for x in _corners1(u.tolist(), radius)), radius)
    u1, u2 = u[:-1], u[1:]
    cross = u1[:, 0] * u2[:, 1] - u1[:, 1] * u2[:, 0]
    dot = np.minimum(np.maximum((u1 * u2).sum(axis=1), -1.0), 1.0)  # (np.clip's overhead)
    beta = np.arctan2(np.abs(cross), dot)
    sign = np.where(cross >= 0.0, 1.0, -1.0)
    d_max = _d_max_of(beta, radius)
    d_root, foot_root = _roots(beta, beta.tolist(), d_max.tolist(), radius)
    return _Corners(beta, sign, d_max, np.array(d_root), np.array(foot_root), radius)


def _corners1(ul: list[list[float]], radius: float) -> tuple[list[float], ...]:
    """:func:`_corners` of a few corners in scalar maths, with the same arithmetic (numpy's
    ``arctan2``, which math's differs from): ``(beta, sign, d_max, d_root, foot_root)`` lists."""
    pairs = list(zip(ul[:-1], ul[1:], strict=True))
    cross = [x1 * y2 - y1 * x2 for (x1, y1), (x2, y2) in pairs]
    dot = [min(max(x1 * x2 + y1 * y2, -1.0), 1.0) for (x1, y1), (x2, y2) in pairs]
    beta = np.arctan2(np.abs(cross), dot)
    betas = beta.tolist()
    d_maxs = [_d_max(b, radius) for b in betas]
    signs = [1.0 if c >= 0.0 else -1.0 for c in cross]
    return betas, signs, d_maxs, *_roots(beta, betas, d_maxs, radius)


def _roots(beta: np.ndarray, betas: list[float], d_maxs: list[float],
           radius: float) -> tuple[list[float], list[float]]:
    """Each corner's length-matched ``d`` in ``[R, d_max]`` (the excess decreases in ``d``,
    as :func:`_root_d`) and its footprint, from the table's guess (:func:`_root1`)."""
    guess = (radius * np.interp(beta, *_root_table())).tolist()
    found = [_root1(b, radius, hi, g) for b, hi, g in zip(betas, d_maxs, guess, strict=True)]
    return [d for d, _ in found], [foot for _, foot in found]


def _root_shape1(betas: list[float], ds: list[float],
                 radius: float) -> tuple[list[float], list[float], list[float]]:
    """:func:`_transition` of a few corners (at their roots, or any ``ds``) in scalar maths,
    with the vectorised one's arithmetic (its ``4 R**2``, numpy's ``arctan2``;
    :func:`_transition1`'s footprints may differ from it in the last digits):
    ``(footprint, excess, phi)`` lists."""
    r4 = 4.0 * radius**2
    foot, s, hr = [], [], []
    for b, d in zip(betas, ds, strict=True):
        alpha = 0.5 * (math.pi - b)
        hr.append(min(d * math.sin(alpha), radius) + radius)
        s.append(math.sqrt(max(r4 - hr[-1] * hr[-1], 0.0)))
        foot.append(d * math.cos(alpha) + s[-1])
    phi = np.arctan2(s, hr).tolist()
    excess = [radius * (b + 4.0 * p) - 2.0 * f for b, p, f in zip(betas, phi, foot, strict=True)]
    return foot, excess, phi


def _root1(b: float, radius: float, hi: float, g: float) -> tuple[float, float]:
    """One corner's length-matched ``d`` in ``[R, hi]`` and its footprint (scalar maths,
    :func:`_transition1`'s arithmetic), from the table's guess ``g`` (NaN: none)."""
    if b < _TINY_TURN:
        return hi, _transition1(b, radius, hi)[0]
    alpha = 0.5 * (math.pi - b)
    sa, ca = math.sin(alpha), math.cos(alpha)
    r4 = 4.0 * radius * radius
    sqrt, atan2 = math.sqrt, math.atan2

    def excess(d: float) -> float:  # (min and max spelt out: the builtins' calls cost more)
        h = d * sa
        hr = (radius if radius < h else h) + radius
        q = r4 - hr * hr
        s = sqrt(0.0 if q < 0.0 else q)
        return radius * (b + 4.0 * atan2(s, hr)) - 2.0 * (d * ca + s)

    bracket = None
    if math.isfinite(g):  # the narrow bracket, where it holds the root
        ga = min(max(g - _ROOT_BRACKET * radius, radius), hi)
        gc = min(max(g + _ROOT_BRACKET * radius, radius), hi)
        fga, fgc = excess(ga), excess(gc)
        if fga > 0.0 and fgc < 0.0:  # then (decreasing) the excess is > 0 at R, < 0 at d_max
            bracket = ga, gc, fga, fgc
    if bracket is not None:
        d = _illinois1(excess, radius, *bracket)
    else:
        e_hi = excess(hi)
        e_lo = excess(radius)
        if e_hi >= 0.0:
            d = hi
        elif e_lo <= 0.0:
            d = radius
        else:
            d = _illinois1(excess, radius, radius, hi, e_lo, e_hi)
    hr = min(d * sa, radius) + radius
    return d, d * ca + sqrt(max(r4 - hr * hr, 0.0))


def _illinois1(excess: Callable[[float], float], radius: float, a: float, c: float, fa: float,
               fc: float) -> float:
    """:func:`_illinois` for one corner (scalar maths, the same steps and tolerances):
    ``excess`` is its excess in ``d`` (:func:`_root1`)."""
    x = a
    side = 0.0
    tol = 1e-13 * radius
    for _ in range(100):
        prev = x
        x = (a * fc - c * fa) / (fc - fa)
        x = a if a > x else x  # min(max(x, a), c), spelt out
        x = c if c < x else x
        if abs(x - prev) <= 1e-14 * (radius if radius > x else x):
            break  # converged: the new end points would not change x (no excess needed)
        fx = excess(x)
        if fx > 0.0:  # the root lies above x: x becomes the lower end
            if side == 1.0:
                fc *= 0.5  # the same end moved twice: halve the other's value
            a, fa, side = x, fx, 1.0
        else:
            if side == -1.0:
                fa *= 0.5
            c, fc, side = x, fx, -1.0
        if c - a <= tol:
            break
    return x


def _fit(c: _Corners, i: int, cap: float, radius: float) -> tuple[float, float, float]:
    """Choose ``d`` of corner ``i`` with footprint ``<= cap`` closest in length to the corner.

    Returns ``(d, d_lo, d_hi)``: the choice and the feasible interval around it (used to
    move this corner off its root to make up another corner's mismatch).
    """
    d_grid, foot_grid = c.grid[0][i], c.grid[1][i]
    ok = foot_grid <= cap * (1.0 + 1e-12) + 1e-12 * radius
    if not np.count_nonzero(ok):  # (not .any(): cheaper) the cap is the smallest footprint, up to rounding
        ok = foot_grid <= foot_grid.min()
    if c.foot_root[i] <= cap:
        d = float(c.d_root[i])
    else:
        exc = _transition(np.float64(c.beta[i]), radius, d_grid)[1]
        g = int(np.where(ok, np.abs(exc), np.inf).argmin())
        d = float(d_grid[g])
        # refine towards the root, up to where the footprint reaches the cap
        nb = g + (1 if exc[g] > 0 else -1)

        b = float(c.beta[i])

        def over(x: float) -> float:
            return _transition1(b, radius, float(x))[0] - cap

        if 0 <= nb < _GRID and not ok[nb] and over(d_grid[g]) <= 0.0 < over(d_grid[nb]):
            d = _bracketed_root(over, float(d_grid[g]), float(d_grid[nb]), 1e-12 * radius)
            if over(d) > 0:  # keep the feasible side of the bracket
                d = float(d_grid[g])
    g = min(max(int(d_grid.searchsorted(d)), 0), _GRID - 1)
    # the run of feasible grid points around g
    below = (~ok[:g]).nonzero()[0]
    lo_i = int(below[-1]) + 1 if len(below) else 0
    lo_i = min(lo_i, g)
    above = (~ok[g + 1:]).nonzero()[0]
    hi_i = g + int(above[0]) if len(above) else _GRID - 1
    d_lo = min(d, float(d_grid[lo_i])) if ok[lo_i] else d
    d_hi = max(d, float(d_grid[hi_i])) if ok[hi_i] else d
    return d, d_lo, d_hi


def _clean(w: np.ndarray, scale: float, lens: np.ndarray | None = None) -> np.ndarray:
    """Drop repeated waypoints (legs shorter than ``1e-9 * scale``; ``lens``: the legs'
    lengths, when known)."""
    if ((planar_norm(w[1:] - w[:-1]) if lens is None else lens) > 1e-9 * scale).all():
        return w  # none repeated
    keep = [0]
    for i in range(1, len(w)):
        if np.linalg.norm(w[i] - w[keep[-1]]) > 1e-9 * scale:
            keep.append(i)
    if len(keep) > 1 and keep[-1] != len(w) - 1:
        keep[-1] = len(w) - 1  # the end point is exact
    return w[keep]


def _plan(w: np.ndarray, radius: float, legs: tuple[np.ndarray, np.ndarray] | None = None,
          corners: _Corners | None = None) -> tuple[_Corners, list[float], int | None]:
    """Per-corner caps on the footprint from the leg lengths; or a leg too short for them.

    Each leg is shared by the transitions at its two ends. A leg long enough for both
    root transitions gives each what it needs; otherwise the leg is split between them
    above their smallest possible footprints, in proportion to what each lacks. When
    even the smallest footprints do not fit, returns the index of that leg. (The smallest
    footprints are never above the roots', so a leg with room to spare for both roots
    needs no look at them.) ``legs``: the legs and their lengths, and ``corners`` the
    route's corners, when known.
    """
    d, lens = (w[1:] - w[:-1], None) if legs is None else legs
    if lens is None:
        lens = planar_norm(d)
    if corners is None:
        corners = _corners(d / lens[:, None], radius)
    want = [0.0, *corners.foot_root.tolist(), 0.0]
    spare = 1e-9 * radius  # far above the rounding of the sums below
    cap_end = [0.0] * len(w)  # room for waypoint i's transition on the leg before it
    cap_start = [0.0] * len(w)  # room for waypoint i's transition on the leg after it
    for j, length in enumerate(lens.tolist()):
        a, b = j, j + 1
        fits = want[a] + want[b] <= length
        if not fits or length - want[a] - want[b] < spare:
            least = [0.0, *corners.least, 0.0]
            slack = length - least[a] - least[b]
            if slack < 0.0:
                return corners, [], j
        if fits:
            share = 0.5 if a and b < len(w) - 1 else (1.0 if b == len(w) - 1 else 0.0)
            cap_start[a] = want[a] + share * (length - want[a] - want[b])
        else:
            lack_a, lack_b = want[a] - least[a], want[b] - least[b]
            share = lack_a / (lack_a + lack_b) if lack_a + lack_b > 0 else 0.5
            cap_start[a] = least[a] + slack * share
        cap_end[b] = length - cap_start[a]
    caps = [min(cap_end[i], cap_start[i]) for i in range(1, len(w) - 1)]
    return corners, caps, None


def _collapse(w: np.ndarray, j: int, scale: float) -> np.ndarray:
    """Remove leg ``j``: an inner leg shrinks to its midpoint, a first or last leg to its end."""
    w = w.copy()
    if j == 0:
        w = np.delete(w, 1, axis=0)
    elif j == len(w) - 2:
        w = np.delete(w, j, axis=0)
    else:
        w[j] = 0.5 * (w[j] + w[j + 1])
        w = np.delete(w, j + 1, axis=0)
    return _clean(w, scale)


def smooth(waypoints: np.ndarray, turn_radius_m: float) -> Path:
    """Smooth a waypoint route into a flyable path of the same length (Eq. 6, Fig. 4).

    ``turn_radius_m`` is R = v / c at the vehicle's ``v_max`` (a path flyable at the
    fastest speed of the window is flyable at every slower one). The path starts at the
    first waypoint along the first leg and ends at the last waypoint along the last leg;
    every arc has radius exactly R; heading is continuous (G1).

    Each corner gets the three-arc transition whose length equals the corner's (the root
    of the length mismatch in ``d``, by regula falsi). Where a leg is too short for the
    transitions at its two ends, the leg is shared between them and each takes the
    feasible ``d`` (in ``[0, R / sin α]``) closest to its root; the length this loses or gains is made up by
    moving all corners off their roots together (longer or shorter swings, one scalar
    found by regula falsi), and any shortfall that remains by gentle doglegs (outward swing
    <= R) on straight pieces of at least R / 4. Where a leg is shorter than even the
    smallest transitions at its ends, it is collapsed (an inner leg to its midpoint, a
    first or last leg into its end point) and the route re-planned: the path is still
    flyable but may then leave the original route by more than R (by up to half of each
    collapsed inner leg, or the whole of a collapsed end leg). Only when there is
    no room to make up the length (short legs everywhere) or a corner set can only be
    longer may the path's length differ from the route's; ``length_m`` is always the
    exact length of the path returned, which is what the timing uses.
    """
    w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    radius = float(turn_radius_m)
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"turn_radius_m must be positive and finite, got {turn_radius_m}")
    corners = None  # the route's corners, where the scalar attempt found them
    if 2 <= len(w) <= _SCALAR_CORNERS + 2:  # first the common case, in scalar maths
        found = _smooth_at_roots(w.tolist(), radius)  # (None for a waypoint not finite: see below)
        if isinstance(found, Path):
            return found
        corners = found
    if len(w) == 0 or not np.isfinite(w).all():
        raise ValueError("waypoints must be a non-empty (n, 2) array of finite numbers")
    legs = w[1:] - w[:-1]
    lens = planar_norm(legs)
    route_length = math.fsum(lens.tolist())
    scale = max(radius, float(np.abs(w).max()), route_length)
    cleaned = _clean(w, scale, lens)
    if cleaned is not w:  # the legs and corners, unless _clean dropped some waypoints
        known = corners = None
    else:
        known = legs, lens
    w = cleaned
    if len(w) == 1:
        return Path.from_segments([Segment(w[0], 0.0, 0.0, 0.0)])
    while True:
        corners, caps, short_leg = _plan(w, radius, known, corners)
        if short_leg is None:
            break
        w = _collapse(w, short_leg, scale)
        known = corners = None
    if len(w) == 1:  # a route back to its start with legs shorter than any turn
        return Path.from_segments([Segment(w[0], 0.0, 0.0, 0.0)])
    d, shape = _choose(corners, caps, radius)
    path = _build(w, corners, d, radius, known, shape)
    short = route_length - math.fsum(path.lengths.tolist())
    if short > 1e-9 * route_length:
        return Path.from_segments(_make_up(path.segments(), short, radius))
    return path.without_empty()


def _smooth_at_roots(wl: list[list[float]], radius: float) -> Path | _Corners | None:
    """:func:`smooth` of a route of a few corners (up to ``_SCALAR_CORNERS``) where every
    leg has room to spare for the root transitions at its two ends and their excesses
    cancel: the common case, in scalar maths with the same steps and arithmetic as
    :func:`_plan`, :func:`_choose` and :func:`_build` (numpy's per-call overhead is most of
    their cost on so few corners). For any other route, its corners (:func:`_corners`) for
    the general path; ``None`` for a repeated waypoint or one not finite."""
    legs = [(x2 - x1, y2 - y1) for (x1, y1), (x2, y2) in zip(wl[:-1], wl[1:], strict=True)]
    lens = [math.sqrt(x * x + y * y) for x, y in legs]  # planar_norm's arithmetic
    if not sum(lens) < math.inf:
        return None  # a waypoint not finite
    route_length = math.fsum(lens)
    scale = max(radius, max(abs(c) for p in wl for c in p), route_length)
    if min(lens) <= 1e-9 * scale:
        return None  # a repeated waypoint (_clean)
    ul = [(x / length, y / length) for (x, y), length in zip(legs, lens, strict=True)]
    found = _corners1(ul, radius)
    path = _path_at_roots(wl, ul, lens, route_length, found, radius)
    return path if path is not None else _Corners(*(np.array(x) for x in found), radius)


def _path_at_roots(wl: list[list[float]], ul: list[tuple[float, float]], lens: list[float], route_length: float,
                   corners: tuple[list[float], ...], radius: float) -> Path | None:
    """:func:`_smooth_at_roots`' path from the route's legs (unit vectors ``ul`` and
    lengths) and corners (:func:`_corners1`), or ``None`` where it is not at the roots."""
    betas, signs, _, d_root, foot_root = corners
    # _plan's caps on the footprints, and _choose's test that the roots are within them
    want = [0.0, *foot_root, 0.0]
    spare = 1e-9 * radius
    last = len(lens) - 1
    cap_end = 0.0  # the room left on the leg before waypoint j
    for j, length in enumerate(lens):
        a, b = want[j], want[j + 1]
        if not a + b <= length or length - a - b < spare:
            return None  # no room to spare for both roots: a look at the smallest footprints
        share = 0.5 if 0 < j < last else (1.0 if j == last else 0.0)
        cap_start = a + share * (length - a - b)
        if j and not a <= min(cap_end, cap_start):
            return None
        cap_end = length - cap_start
    foot, excess, phi = _root_shape1(betas, d_root, radius)
    if not abs(math.fsum(excess)) <= 1e-12 * radius * len(betas):
        return None  # the corners to be moved off their roots together (_balance)
    th = np.arctan2([y for _, y in ul], [x for x, _ in ul]).tolist()
    xy, headings, lengths, curvatures = _build1(wl, ul, lens, th, signs, betas, foot, phi, radius)
    if route_length - math.fsum(lengths) > 1e-9 * route_length:
        return None  # length to be made up by doglegs
    path = Path(np.array(xy).reshape(-1, 2), np.array(headings), np.array(lengths), np.array(curvatures))
    return path.without_empty() if 0.0 in lengths else path


def _choose(corners: _Corners, caps: list[float], radius: float) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
    """Each corner's ``d``: its root where the cap allows, else the closest feasible, all
    then moved off together (:func:`_balance`) where the excesses do not sum to zero; and
    the transitions at those ``d`` (:func:`_transition`) when they were computed here."""
    if not len(corners):
        return np.zeros(0), None
    at_root = corners.foot_root <= np.array(caps)
    if at_root.all():  # the common case: no grid, no search
        d0 = corners.d_root
        shape = corners.root_shape
        if abs(math.fsum(shape[1].tolist())) <= 1e-12 * radius * len(corners):
            return d0, shape
    fits = [_fit(corners, i, cap, radius) for i, cap in enumerate(caps)]
    return np.array(_balance(corners, fits, radius), dtype=float), None


def _balance(corners: _Corners, fits: list[tuple[float, float, float]], radius: float) -> list[float]:
    """Move all corners off their roots together so the excesses sum to zero, if they can."""
    beta = corners.beta
    d0 = np.array([f[0] for f in fits])
    lo = np.array([f[1] for f in fits])
    hi = np.array([f[2] for f in fits])

    def at(lam: float) -> np.ndarray:
        return d0 + lam * (lo - d0) if lam >= 0 else d0 + lam * (d0 - hi)

    if len(beta) <= _SCALAR_CORNERS:  # the same sums, the transitions in scalar maths
        betas = beta.tolist()

        def total(lam: float) -> float:
            return math.fsum(_root_shape1(betas, at(lam).tolist(), radius)[1])
    else:
        def total(lam: float) -> float:
            return math.fsum(_transition(beta, radius, at(lam))[1].tolist())

    if abs(total(0.0)) <= 1e-12 * radius * len(corners):
        return d0.tolist()
    if total(1.0) <= 0.0:
        return at(1.0).tolist()  # longest feasible swings; the rest by doglegs
    if total(-1.0) >= 0.0:
        return at(-1.0).tolist()  # shortest feasible swings: the path stays a bit long
    lam = _bracketed_root(total, -1.0, 1.0, 1e-15)
    return at(lam).tolist()


def _build(w: np.ndarray, corners: _Corners, d: np.ndarray, radius: float,
           legs: tuple[np.ndarray, np.ndarray] | None = None,
           shape: tuple[np.ndarray, ...] | None = None) -> Path:
    """The path: straight leg pieces and each corner's three arcs (Fig. 4), vectorised
    over the corners (zero-length pieces kept). ``legs``: the legs and their lengths, when
    known; ``shape``: the transitions at ``d`` (:func:`_transition`), when known."""
    diff, lens = (w[1:] - w[:-1], None) if legs is None else legs
    if lens is None:
        lens = planar_norm(diff)
    u = diff / lens[:, None]
    th = np.arctan2(u[:, 1], u[:, 0])
    foot, _, phi = _transition(corners.beta, radius, d) if shape is None else shape
    if len(foot) <= _SCALAR_CORNERS:
        xy, headings, lengths, curvatures = _build1(
            w.tolist(), u.tolist(), lens.tolist(), th.tolist(), corners.sign.tolist(), corners.beta.tolist(),
            foot.tolist(), phi.tolist(), radius)
        return Path(np.array(xy).reshape(-1, 2), np.array(headings), np.array(lengths), np.array(curvatures))
    feet = np.concatenate([[0.0], foot, [0.0]])
    n = len(lens)
    starts = np.empty((4 * n - 3, 2))
    headings = np.empty(4 * n - 3)
    lengths = np.empty(4 * n - 3)
    curvatures = np.empty(4 * n - 3)
    starts[0::4] = w[:-1] + feet[:-1, None] * u
    headings[0::4] = th
    lengths[0::4] = np.maximum(0.0, lens - feet[:-1] - feet[1:])
    curvatures[0::4] = 0.0
    if n > 1:
        # chained from the tangent point by Eq. 6 integrated exactly: only the lengths
        # and headings come from the geometry (well conditioned even for tiny turns)
        sg, beta, th1 = corners.sign, corners.beta, th[:-1]
        q = w[1:-1] - foot[:, None] * u[:-1]
        for m, (h0, arc_len, k) in enumerate(((th1, radius * phi, -sg / radius),
                                              (th1 - sg * phi, radius * (beta + 2.0 * phi), sg / radius),
                                              (th1 + sg * (beta + phi), radius * phi, -sg / radius))):
            starts[1 + m::4], headings[1 + m::4], lengths[1 + m::4], curvatures[1 + m::4] = q, h0, arc_len, k
            if m < 2:  # the arc's end (segment_points' arithmetic, for arcs only)
                th_end = h0 + k * arc_len
                end = np.empty_like(q)
                end[:, 0] = q[:, 0] + (np.sin(th_end) - np.sin(h0)) / k
                end[:, 1] = q[:, 1] + (np.cos(h0) - np.cos(th_end)) / k
                q = end
    return Path(starts, headings, lengths, curvatures)


def _build1(wl: list[list[float]], ul: list[list[float]], lens: list[float], th: list[float],
            signs: list[float], betas: list[float], foot: list[float], phi: list[float],
            radius: float) -> tuple[list, list, list, list]:
    """:func:`_build` for a few corners, in scalar maths with the same arithmetic (numpy's
    per-call overhead is most of the cost of so few): the path's starts (flat: east, north,
    east, ...), headings, lengths and curvatures, as lists."""
    sin, cos = math.sin, math.cos
    feet = [0.0, *foot, 0.0]
    last = len(lens) - 1
    xy, headings, lengths, curvatures = [], [], [], []
    for j, ((x, y), (ux, uy), length, heading) in enumerate(zip(wl[:-1], ul, lens, th, strict=True)):
        f, f_next = feet[j], feet[j + 1]
        lengths.append(max(0.0, length - f - f_next))
        if j == last:
            xy.extend((x + f * ux, y + f * uy))
            headings.append(heading)
            curvatures.append(0.0)
            break
        # the leg's straight piece, then the corner's three arcs (out, middle, out), each
        # starting where the one before ends (segment_points' arithmetic)
        sg, beta, p = signs[j], betas[j], phi[j]
        k_out, k_mid = -sg / radius, sg / radius
        h2, h3 = heading - sg * p, heading + sg * (beta + p)
        len_out, len_mid = radius * p, radius * (beta + 2.0 * p)
        qx, qy = wl[j + 1][0] - f_next * ux, wl[j + 1][1] - f_next * uy
        th_end = heading + k_out * len_out
        q2x, q2y = qx + (sin(th_end) - sin(heading)) / k_out, qy + (cos(heading) - cos(th_end)) / k_out
        th_end = h2 + k_mid * len_mid
        q3x, q3y = q2x + (sin(th_end) - sin(h2)) / k_mid, q2y + (cos(h2) - cos(th_end)) / k_mid
        xy.extend((x + f * ux, y + f * uy, qx, qy, q2x, q2y, q3x, q3y))
        headings.extend((heading, heading, h2, h3))
        lengths.extend((len_out, len_mid, len_out))
        curvatures.extend((0.0, k_out, k_mid, k_out))
    return xy, headings, lengths, curvatures


def _make_up(segs: list[Segment], short: float, radius: float) -> list[Segment]:
    """Insert doglegs (outward swing <= R) on straight pieces to add up to ``short`` metres.

    As few as needed: full-size doglegs (swing 60°, so they leave the leg by at most R;
    ``4R sin 60°`` of straight each) on the longest straight pieces first, the last one
    only as tall as the remainder needs; a piece too short for a full one takes the
    tallest that fits. Straight pieces shorter than R / 4 take none.
    """
    g_max = _SMOOTH_DOGLEG_SWING
    fp_max = 4.0 * radius * math.sin(g_max)
    hosts = sorted(
        (i for i, s in enumerate(segs) if s.curvature == 0.0 and s.length >= _MIN_DOGLEG_HOST * radius),
        key=lambda i: -segs[i].length,
    )
    plan: dict[int, list[float]] = {}
    left = short
    for i in hosts:
        if left <= 0.0:
            break
        length = segs[i].length
        k = int(length // fp_max)
        if k == 0:
            caps = [dogleg_extra(math.asin(length / (4.0 * radius)), 0.0, radius)]
        else:
            caps = [dogleg_extra(g_max, 0.0, radius)] * k
        amounts = []
        for cap in caps:
            if left <= 0.0:
                break
            amounts.append(min(cap, left))
            left -= amounts[-1]
        plan[i] = amounts
    out: list[Segment] = []
    for idx, s in enumerate(segs):
        if idx not in plan:
            out.append(s)
            continue
        p, th, length = s.start, s.heading, s.length
        u = np.array([math.cos(th), math.sin(th)])
        shapes = [dogleg_shape(x, radius, g_max) for x in plan[idx]]
        gap = max(0.0, (length - sum(sh[2] for sh in shapes)) / (len(shapes) + 1))
        pos = 0.0
        for gamma, t, fp in shapes:
            out.append(Segment(p + pos * u, th, gap, 0.0))
            pos += gap
            out.extend(dogleg(p + pos * u, th, 1.0, gamma, t, radius))
            pos += fp
        out.append(Segment(p + pos * u, th, max(0.0, length - pos), 0.0))
    return out
