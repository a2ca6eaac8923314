"""The corner transitions and :func:`smooth`: a waypoint route into a path as long as it (Fig. 4).

Each corner of the waypoint route becomes the three-arc length-matching transition of
the dynamic trajectory smoother (Fig. 4): a middle arc turning the corner's way, between
two outer arcs turning the other way, all of radius R. Its middle circle's centre lies
on the corner's bisector at distance ``d`` from the waypoint, ``R <= d <= R / sin α``
(``α`` = half the interior angle): ``d = R / sin α`` is the inscribed arc (κ = 1, shorter
than the corner) and ``d = R`` the circle through the waypoint (κ = 0, longer). The ``d``
that makes the transition exactly as long as the two leg pieces it replaces is found with
``scipy.optimize.brentq``, so the smoothed path is as long as the route. Where a leg is
short, ``0 <= d < R`` (the middle circle encloses the waypoint) is used too: a longer
turn that reaches only ``√3 R`` along the legs.

Every point of a transition lies within R of the corner's legs; so a route kept R clear
of keep-out discs and of the area's edge gives a path that is out of the discs and inside
the area (see :func:`~gcs_planner.smoothing.path.max_deviation`). Corners too sharp or
legs too short: see :func:`smooth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .elongation import dogleg, dogleg_extra, dogleg_shape
from .path import Path, Segment

#: Turn angles below this (rad) get the inscribed arc: its length differs from the
#: corner's by ``R β³ / 12``, far below a nanometre.
_TINY_TURN = 1e-6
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


def _d_max(beta: float, radius: float) -> float:
    """Largest useful middle-centre distance: the inscribed circle's, ``R / sin α``."""
    sa = math.sin(0.5 * (math.pi - beta))
    return radius / sa if sa > radius / (_D_GRID_MAX * radius) else _D_GRID_MAX * radius


def _root_d(beta: float, radius: float) -> float:
    """The ``d`` whose transition is exactly as long as the corner (brentq on the excess)."""
    hi = _d_max(beta, radius)
    if beta < _TINY_TURN:
        return hi

    def excess(d: float) -> float:
        return float(_transition(np.float64(beta), radius, np.float64(d))[1])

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
class _Corner:
    beta: float  # turn angle, [0, π]
    sign: float  # +1 left turn, -1 right turn
    d_grid: np.ndarray
    foot_grid: np.ndarray
    d_root: float
    foot_root: float


def _corner(u1: np.ndarray, u2: np.ndarray, radius: float) -> _Corner:
    cross = float(u1[0] * u2[1] - u1[1] * u2[0])
    dot = float(np.clip(u1 @ u2, -1.0, 1.0))
    beta = math.atan2(abs(cross), dot)
    sign = 1.0 if cross >= 0.0 else -1.0
    # d < R (κ < 0: the middle circle encloses the waypoint) is longer still but reaches
    # only √3 R along the legs at d = 0: the room-saving turn for sharp corners
    d_grid = np.concatenate(
        [
            np.linspace(0.0, radius, _GRID // 4, endpoint=False),
            np.linspace(radius, _d_max(beta, radius), _GRID - _GRID // 4),
        ]
    )
    foot_grid = _transition(np.float64(beta), radius, d_grid)[0]
    d_root = _root_d(beta, radius)
    foot_root = float(_transition(np.float64(beta), radius, np.float64(d_root))[0])
    return _Corner(beta, sign, d_grid, foot_grid, d_root, foot_root)


def _corners(u: np.ndarray, radius: float) -> list[_Corner]:
    """:func:`_corner` for every corner of a route at once (unit legs ``u``, ``(n, 2)``).

    The roots are found by bisection on all corners together, to the same tolerance as
    :func:`_root_d`'s brentq (``1e-13 R``).
    """
    u1, u2 = u[:-1], u[1:]
    if len(u1) == 0:
        return []
    cross = u1[:, 0] * u2[:, 1] - u1[:, 1] * u2[:, 0]
    dot = np.clip((u1 * u2).sum(axis=1), -1.0, 1.0)
    beta = np.arctan2(np.abs(cross), dot)
    sign = np.where(cross >= 0.0, 1.0, -1.0)
    sa = np.sin(0.5 * (math.pi - beta))
    d_max = np.where(sa > 1.0 / _D_GRID_MAX, radius / np.maximum(sa, 1e-300), _D_GRID_MAX * radius)
    n_lo = _GRID // 4
    f_lo = np.arange(n_lo) / n_lo  # linspace(0, R, n_lo, endpoint=False)
    f_hi = np.linspace(0.0, 1.0, _GRID - n_lo)
    d_grid = np.concatenate([np.broadcast_to(radius * f_lo, (len(beta), n_lo)),
                             radius + (d_max - radius)[:, None] * f_hi[None]], axis=1)
    d_grid[:, n_lo:][:, -1] = d_max  # exact end points, as linspace gives them
    foot_grid = _transition(beta[:, None], radius, d_grid)[0]
    # roots of the excess in [R, d_max] (decreasing in d), as _root_d
    lo = np.full(len(beta), radius)
    hi = d_max.copy()
    e_lo = _transition(beta, radius, lo)[1]
    e_hi = _transition(beta, radius, hi)[1]
    root = np.where(beta < _TINY_TURN, d_max, np.where(e_hi >= 0.0, d_max, np.where(e_lo <= 0.0, radius, np.nan)))
    todo = np.isnan(root)
    if todo.any():  # regula falsi with the Illinois step: a few passes over all corners
        b, a, c = beta[todo], lo[todo], hi[todo]
        fa, fc = e_lo[todo], e_hi[todo]
        x = a.copy()
        side = np.zeros(len(b))  # which end the last step moved: +1 the lower, -1 the upper
        for _ in range(100):
            prev = x
            x = np.clip((a * fc - c * fa) / (fc - fa), a, c)
            fx = _transition(b, radius, x)[1]
            right = fx > 0.0  # the root lies above x: x becomes the lower end
            halve_c = right & (side == 1.0)  # the same end moved twice: halve the other's value
            halve_a = ~right & (side == -1.0)
            a, fa = np.where(right, x, a), np.where(right, fx, np.where(halve_a, 0.5 * fa, fa))
            c, fc = np.where(right, c, x), np.where(right, np.where(halve_c, 0.5 * fc, fc), fx)
            side = np.where(right, 1.0, -1.0)
            if ((c - a) <= 1e-13 * radius).all() or (np.abs(x - prev) <= 1e-14 * np.maximum(x, radius)).all():
                break
        root[todo] = x
    foot_root = _transition(beta, radius, root)[0]
    return [_Corner(float(beta[i]), float(sign[i]), d_grid[i], foot_grid[i], float(root[i]), float(foot_root[i]))
            for i in range(len(beta))]


def _fit(c: _Corner, cap: float, radius: float) -> tuple[float, float, float]:
    """Choose ``d`` with footprint ``<= cap`` closest in length to the corner.

    Returns ``(d, d_lo, d_hi)``: the choice and the feasible interval around it (used to
    move this corner off its root to make up another corner's mismatch).
    """
    beta = np.float64(c.beta)
    ok = c.foot_grid <= cap * (1.0 + 1e-12) + 1e-12 * radius
    if not ok.any():  # the cap is the smallest footprint, up to rounding
        ok = c.foot_grid <= c.foot_grid.min()
    if c.foot_root <= cap:
        d = c.d_root
    else:
        exc = _transition(beta, radius, c.d_grid)[1]
        g = int(np.argmin(np.where(ok, np.abs(exc), np.inf)))
        d = float(c.d_grid[g])
        # refine towards the root, up to where the footprint reaches the cap
        nb = g + (1 if exc[g] > 0 else -1)

        def over(x: float) -> float:
            return float(_transition(beta, radius, np.float64(x))[0]) - cap

        if 0 <= nb < _GRID and not ok[nb] and over(c.d_grid[g]) <= 0.0 < over(c.d_grid[nb]):
            d = brentq(over, c.d_grid[g], c.d_grid[nb], xtol=1e-12 * radius)
            if over(d) > 0:  # keep the feasible side of the bracket
                d = float(c.d_grid[g])
    g = int(np.clip(np.searchsorted(c.d_grid, d), 0, _GRID - 1))
    # the run of feasible grid points around g
    below = np.flatnonzero(~ok[:g])
    lo_i = int(below[-1]) + 1 if len(below) else 0
    lo_i = min(lo_i, g)
    above = np.flatnonzero(~ok[g + 1:])
    hi_i = g + int(above[0]) if len(above) else _GRID - 1
    d_lo = min(d, float(c.d_grid[lo_i])) if ok[lo_i] else d
    d_hi = max(d, float(c.d_grid[hi_i])) if ok[hi_i] else d
    return d, d_lo, d_hi


def _clean(w: np.ndarray, scale: float) -> np.ndarray:
    """Drop repeated waypoints (legs shorter than ``1e-9 * scale``)."""
    keep = [0]
    for i in range(1, len(w)):
        if np.linalg.norm(w[i] - w[keep[-1]]) > 1e-9 * scale:
            keep.append(i)
    if len(keep) > 1 and keep[-1] != len(w) - 1:
        keep[-1] = len(w) - 1  # the end point is exact
    return w[keep]


def _plan(w: np.ndarray, radius: float) -> tuple[list[_Corner], list[float], int | None]:
    """Per-corner caps on the footprint from the leg lengths; or a leg too short for them.

    Each leg is shared by the transitions at its two ends. A leg long enough for both
    root transitions gives each what it needs; otherwise the leg is split between them
    above their smallest possible footprints, in proportion to what each lacks. When
    even the smallest footprints do not fit, returns the index of that leg.
    """
    legs = np.diff(w, axis=0)
    lens = np.linalg.norm(legs, axis=1)
    u = legs / lens[:, None]
    corners = _corners(u, radius)
    want = [0.0] + [c.foot_root for c in corners] + [0.0]
    least = [0.0] + [float(c.foot_grid.min()) for c in corners] + [0.0]
    cap_end = [0.0] * len(w)  # room for waypoint i's transition on the leg before it
    cap_start = [0.0] * len(w)  # room for waypoint i's transition on the leg after it
    for j, length in enumerate(lens):
        a, b = j, j + 1
        slack = length - least[a] - least[b]
        if slack < 0.0:
            return corners, [], j
        lack_a, lack_b = want[a] - least[a], want[b] - least[b]
        if want[a] + want[b] <= length:
            share = 0.5 if a and b < len(w) - 1 else (1.0 if b == len(w) - 1 else 0.0)
            cap_start[a] = want[a] + share * (length - want[a] - want[b])
        else:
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
    of the length mismatch in ``d``, by brentq). Where a leg is too short for the
    transitions at its two ends, the leg is shared between them and each takes the
    feasible ``d`` (in ``[0, R / sin α]``) closest to its root; the length this loses or gains is made up by
    moving all corners off their roots together (longer or shorter swings, one scalar
    found by brentq), and any shortfall that remains by gentle doglegs (outward swing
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
    if len(w) == 0 or not np.isfinite(w).all():
        raise ValueError("waypoints must be a non-empty (n, 2) array of finite numbers")
    route_length = math.fsum(np.linalg.norm(np.diff(w, axis=0), axis=1).tolist())
    scale = max(radius, float(np.abs(w).max()), route_length)
    w = _clean(w, scale)
    if len(w) == 1:
        return Path.from_segments([Segment(w[0], 0.0, 0.0, 0.0)])
    while True:
        corners, caps, short_leg = _plan(w, radius)
        if short_leg is None:
            break
        w = _collapse(w, short_leg, scale)
    if len(w) == 1:  # a route back to its start with legs shorter than any turn
        return Path.from_segments([Segment(w[0], 0.0, 0.0, 0.0)])
    fits = [_fit(c, cap, radius) for c, cap in zip(corners, caps, strict=True)]
    d = _balance(corners, fits, radius)
    segs = _build(w, corners, d, radius)
    short = route_length - math.fsum(s.length for s in segs)
    if short > 1e-9 * route_length:
        segs = _make_up(segs, short, radius)
    return Path.from_segments(segs)


def _balance(
    corners: list[_Corner], fits: list[tuple[float, float, float]], radius: float
) -> list[float]:
    """Move all corners off their roots together so the excesses sum to zero, if they can."""
    if not corners:
        return []
    beta = np.array([c.beta for c in corners])
    d0 = np.array([f[0] for f in fits])
    lo = np.array([f[1] for f in fits])
    hi = np.array([f[2] for f in fits])

    def at(lam: float) -> np.ndarray:
        return d0 + lam * (lo - d0) if lam >= 0 else d0 + lam * (d0 - hi)

    def total(lam: float) -> float:
        return math.fsum(_transition(beta, radius, at(lam))[1].tolist())

    if abs(total(0.0)) <= 1e-12 * radius * len(corners):
        return d0.tolist()
    if total(1.0) <= 0.0:
        return at(1.0).tolist()  # longest feasible swings; the rest by doglegs
    if total(-1.0) >= 0.0:
        return at(-1.0).tolist()  # shortest feasible swings: the path stays a bit long
    lam = brentq(total, -1.0, 1.0, xtol=1e-15, rtol=1e-15, maxiter=200)
    return at(lam).tolist()


def _build(w: np.ndarray, corners: list[_Corner], d: list[float], radius: float) -> list[Segment]:
    """Segments: straight leg pieces and each corner's three arcs (Fig. 4)."""
    legs = np.diff(w, axis=0)
    lens = np.linalg.norm(legs, axis=1)
    u = legs / lens[:, None]
    th = np.arctan2(u[:, 1], u[:, 0])
    feet = [0.0]
    trans = []
    for i, (c, di) in enumerate(zip(corners, d, strict=True)):
        foot, _, phi = _transition(np.float64(c.beta), radius, np.float64(di))
        foot, phi = float(foot), float(phi)
        feet.append(foot)
        # chained from the tangent point by Eq. 6 integrated exactly: only the lengths
        # and headings come from the geometry (well conditioned even for tiny turns)
        sg, th1 = c.sign, float(th[i])
        plan = [
            (th1, radius * phi, -sg / radius),
            (th1 - sg * phi, radius * (c.beta + 2.0 * phi), sg / radius),
            (th1 + sg * (c.beta + phi), radius * phi, -sg / radius),
        ]
        q = w[i + 1] - foot * u[i]
        arcs = []
        for h0, length, k in plan:
            arc = Segment(q, h0, length, k)
            arcs.append(arc)
            q = arc.end()
        trans.append(arcs)
    feet.append(0.0)
    segs: list[Segment] = []
    for j in range(len(lens)):
        p = w[j] + feet[j] * u[j]
        segs.append(Segment(p, float(th[j]), max(0.0, float(lens[j] - feet[j] - feet[j + 1])), 0.0))
        if j < len(trans):
            segs.extend(trans[j])
    return segs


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
