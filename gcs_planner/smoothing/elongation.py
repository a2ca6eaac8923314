"""Lengthening a flyable path by an exact amount: holding orbits and doglegs (issue 3).

A dogleg swings off a straight piece by γ and back (arcs of R, straights ``t`` between):
``4R(γ - sin γ) + 2t(1 - cos γ)`` extra metres, continuous from 0. :func:`elongate` adds
a coalition's missing distance with orbits and doglegs placed clear of the keep-outs;
:func:`~gcs_planner.smoothing.smooth` uses the same doglegs to make up the length a
corner too tight for its length-matched transition loses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ElongationError
from .path import TWO_PI, Path, Segment

#: Where along a straight piece a dogleg or orbit is tried, in turn (fraction of the room).
_POSITIONS = np.array([0.5, 0.25, 0.75, 0.1, 0.9, 0.0, 1.0, 0.375, 0.625, 0.05, 0.95])


def dogleg(p: np.ndarray, th: float, side: float, gamma: float, t: float, radius: float) -> list[Segment]:
    """A symmetric dogleg off a straight: arcs ±γ with straights ``t`` between, back on the line.

    Adds ``4R(γ - sin γ) + 2t(1 - cos γ)`` metres over the ``4R sin γ + 2t cos γ`` of line it
    replaces and leaves the line by ``2R(1 - cos γ) + t sin γ``.
    """
    k = side / radius
    plan = [
        (radius * gamma, k),
        (t, 0.0),
        (radius * gamma, -k),
        (radius * gamma, -k),
        (t, 0.0),
        (radius * gamma, k),
    ]
    segs = []
    q, h = np.asarray(p, float), th
    for length, kk in plan:
        if length <= 0.0:
            continue
        seg = Segment(q, h, length, kk)
        segs.append(seg)
        q = seg.end()
        h = h + kk * length
    return segs


def dogleg_shape(extra: float, radius: float, gamma_max: float) -> tuple[float, float, float]:
    """``(γ, t, footprint)`` of a dogleg adding exactly ``extra`` metres (continuous from 0)."""
    g_extra = 4.0 * radius * (gamma_max - math.sin(gamma_max))
    if extra <= g_extra:
        gamma = _swing(extra / (4.0 * radius), gamma_max)
        t = 0.0
    else:
        gamma = gamma_max
        t = (extra - g_extra) / (2.0 * (1.0 - math.cos(gamma)))
    return gamma, t, 4.0 * radius * math.sin(gamma) + 2.0 * t * math.cos(gamma)


def _swing(y: float, gamma_max: float) -> float:
    """The γ in ``[0, gamma_max]`` with ``γ - sin γ = y`` (``0 <= y <= gamma_max - sin gamma_max``).

    Newton's method: ``γ - sin γ`` is increasing and convex on ``[0, π]``, so from the
    series' guess ``∛(6y)`` (never above the root) the first step lands above it and
    the rest descend to it monotonically, to the last bits: a step that no longer
    descends, or a residual that no longer shrinks, is rounding (``γ - sin γ - y``
    cancels), and ends the search. (At y = 0.000997 the residual stalled at 1.7e-18 while
    steps of 4 ulps walked on for a dozen more.)
    """
    if y <= 0.0:
        return 0.0
    g = min(math.cbrt(6.0 * y), gamma_max)
    before = math.inf  # the last step's residual
    for k in range(100):
        slope = 2.0 * math.sin(0.5 * g) ** 2  # 1 - cos γ, without its cancellation
        if slope <= 0.0:
            break
        residual = g - math.sin(g) - y
        if k > 1 and abs(residual) >= before:  # descending since step 1: it should shrink
            return g
        before = abs(residual)
        step = residual / slope
        g_next = min(max(g - step, 0.0), gamma_max)
        if abs(g_next - g) <= 4e-16 * g:
            return g_next
        if k and g_next >= g:
            return g  # (else the rounding can wander in the last bits for all 100 steps)
        g = g_next
    return g


def dogleg_extra(gamma: float, t: float, radius: float) -> float:
    """How many metres a dogleg of swing ``gamma`` and straights ``t`` adds."""
    return 4.0 * radius * (gamma - math.sin(gamma)) + 2.0 * t * (1.0 - math.cos(gamma))


def _clear(segs: list[Segment], keepouts: np.ndarray, area, margin: float) -> bool:
    """Whether every segment stays out of the keep-out discs and inside the area (exactly)."""
    for seg in segs:
        if seg.length <= 0.0:
            continue
        if area is not None:
            box = seg.extent()
            if (box[:2] < np.asarray(area[:2]) + margin).any() or (
                box[2:] > np.asarray(area[2:]) - margin
            ).any():
                return False
        if len(keepouts) and (seg.distance_to(keepouts[:, :2]) < keepouts[:, 2] + margin).any():
            return False
    return True


def elongate(
    path: Path,
    extra_m: float,
    turn_radius_m: float,
    keepouts: Sequence[tuple[float, float, float]] = (),
    area: tuple[float, float, float, float] | None = None,
) -> Path:
    """Lengthen ``path`` by exactly ``extra_m`` metres, flyably (issue 3; docs/design.md timing).

    Used when a coalition's TOT windows (Eq. 9-13) are disjoint: the short member flies
    a known extra distance. Three shapes are tried, in this order:

    1. ``extra >= 2πR``: ``k = floor(extra / 2πR)`` loops of one circle of radius
       ``ρ = extra / (2πk) >= R``, tangent to a straight piece of the path (a holding
       orbit: zero footprint along the path, at most ``2ρ <= 4R`` to one side);
    2. whole orbits of radius R plus a dogleg for the remainder;
    3. one dogleg for the whole amount.

    A dogleg swings off a straight piece by γ and back (arcs of R, straights ``t``):
    ``4R(γ - sin γ) + 2t(1 - cos γ)`` extra metres, continuous from 0, over at most 4R
    of the straight (γ = 90°). Each is placed where it stays out of every keep-out disc
    ``(x, y, r)`` and inside ``area = (xmin, ymin, xmax, ymax)`` (exact arc and segment
    distances): on every straight piece, the last first (an orbit before the final
    approach), at several positions, on both sides, tall and low dogleg shapes. The rest
    of the path is unchanged. Raises ``ValueError`` on bad arguments and
    :class:`~gcs_planner.errors.ElongationError` when nothing fits.
    """
    extra = float(extra_m)
    radius = float(turn_radius_m)
    if not (math.isfinite(extra) and extra >= 0):
        raise ValueError(f"extra_m must be a finite non-negative length, got {extra_m}")
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"turn_radius_m must be positive and finite, got {turn_radius_m}")
    if extra == 0.0:
        return path
    ko = np.asarray(list(keepouts), dtype=float).reshape(-1, 3)
    margin = 1e-6 * radius
    orbit = TWO_PI * radius
    k = int(extra // orbit)
    segs = path.segments()
    plans: list[tuple[tuple[float, float] | None, float]] = []
    if k:
        plans.append(((extra, extra / (TWO_PI * k)), 0.0))
        plans.append(((k * orbit, radius), extra - k * orbit))
    plans.append((None, extra))
    for loops, rest in plans:
        placed = _place(segs, loops, rest, radius, ko, area, margin)
        if placed is not None:
            return Path.from_segments(placed)
    raise ElongationError(
        f"cannot elongate the path by {extra:.1f} m: no orbit of radius >= {radius:.1f} m "
        "or dogleg fits on any straight piece clear of the keep-out discs and inside the area"
    )


#: A planned insertion: (index of the straight segment, distance along it, footprint, segments).
_Insert = tuple[int, float, float, list[Segment]]


def _place(
    segs: list[Segment], loops, rest: float, radius: float, ko, area, margin: float
) -> list[Segment] | None:
    """Insert ``loops = (length, radius)`` of orbit and a dogleg adding ``rest`` metres, or ``None``."""
    lines = [i for i, s in enumerate(segs) if s.curvature == 0.0 and s.length > 0.0][::-1]
    inserts: list[_Insert] = []
    if rest > 0.0:
        # one dogleg, or the amount split over up to 8 doglegs on different straight
        # pieces (a smaller dogleg needs less of the straight: 4R sin γ)
        for m in range(1, min(8, len(lines)) + 1):
            dogs: list[_Insert] = []
            for piece in range(m):
                amount = rest / m if piece < m - 1 else rest - (m - 1) * (rest / m)
                used = {d[0] for d in dogs}
                dog = _find_dogleg(segs, lines, amount, radius, ko, area, margin, used)
                if dog is None:
                    break
                dogs.append(dog)
            if len(dogs) == m:
                inserts.extend(dogs)
                break
        else:
            return None
    if loops is not None:
        orb = _find_orbit(segs, lines, loops, ko, area, margin, inserts)
        if orb is None:
            return None
        inserts.append(orb)
    out: list[Segment] = []
    for i, s in enumerate(segs):
        here = sorted((x for x in inserts if x[0] == i), key=lambda x: (x[1], x[2]))
        if not here:
            out.append(s)
            continue
        p, th, length = s.start, s.heading, s.length
        u = np.array([math.cos(th), math.sin(th)])
        pos = 0.0
        for _, a, fp, cand in here:
            out.append(Segment(p + pos * u, th, a - pos, 0.0))
            out.extend(cand)
            pos = a + fp
        out.append(Segment(p + pos * u, th, length - pos, 0.0))
    return out


def _find_dogleg(segs, lines, rest, radius, ko, area, margin, used=frozenset()) -> _Insert | None:
    """First clear dogleg adding ``rest`` metres: taller shapes first, then lower, longer ones."""
    for gamma_max in (0.5 * math.pi, math.pi / 3, math.pi / 6):
        gamma, t, fp = dogleg_shape(rest, radius, gamma_max)
        for i in lines:
            p, th, length = segs[i].start, segs[i].heading, segs[i].length
            if fp > length or i in used:
                continue
            u = np.array([math.cos(th), math.sin(th)])
            for f in _POSITIONS:
                a = f * (length - fp)
                for side in (1.0, -1.0):
                    cand = dogleg(p + a * u, th, side, gamma, t, radius)
                    if _clear(cand, ko, area, margin):
                        return i, a, fp, cand
    return None


def _find_orbit(segs, lines, loops, ko, area, margin, taken) -> _Insert | None:
    """First clear spot for the orbit (one circle tangent to a straight), off any dogleg."""
    length_loops, rho = loops
    for i in lines:
        p, th, length = segs[i].start, segs[i].heading, segs[i].length
        u = np.array([math.cos(th), math.sin(th)])
        for f in _POSITIONS:
            a = f * length
            if any(j == i and b < a < b + fp for j, b, fp, _ in taken):
                continue
            for side in (1.0, -1.0):
                cand = [Segment(p + a * u, th, length_loops, side / rho)]
                if _clear(cand, ko, area, margin):
                    return i, a, 0.0, cand
    return None
