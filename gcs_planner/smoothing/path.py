"""The flyable path: a chain of constant-curvature segments (Eq. 6 integrated exactly).

A :class:`Segment` is one piece of Eq. 6 flown at constant turn rate: a start point, a
heading, a length and a signed curvature (0 for a line, ``±1/R`` for an arc). A
:class:`Path` holds a chain of them as arrays, so its length is exact and its curvature
known everywhere; the builders (:mod:`.corners`, :mod:`.elongation`) assemble lists of
segments and turn them into a path with :meth:`Path.from_segments`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

TWO_PI = 2.0 * math.pi


class Segment(NamedTuple):
    """One constant-curvature piece: from ``start`` (m, east/north) at ``heading`` (rad,
    0 = east, counter-clockwise), ``length`` metres at signed ``curvature`` (1/m, positive
    = turning left, 0 = straight). Eq. 6 flown at constant speed v with ``u = v * curvature``.

    A named tuple: immutable, and cheap to build in the smoothing's inner loops.
    """

    start: np.ndarray  # (2,)
    heading: float
    length: float
    curvature: float

    @property
    def is_line(self) -> bool:
        return self.curvature == 0.0

    def end(self) -> np.ndarray:
        """The point where the segment ends."""
        return segment_end(self.start, self.heading, self.curvature, self.length)

    def distance_to(self, q: np.ndarray) -> np.ndarray:
        """Exact distance from points ``q`` (K, 2) to the segment."""
        p0 = np.asarray(self.start, float)
        th0, length, k = self.heading, self.length, self.curvature
        if k == 0.0:
            u = np.array([math.cos(th0), math.sin(th0)])
            t = np.clip((q - p0) @ u, 0.0, length)
            return np.linalg.norm(q - (p0 + t[:, None] * u), axis=1)
        rho = 1.0 / abs(k)
        c = p0 + (1.0 / k) * np.array([-math.sin(th0), math.cos(th0)])
        sweep = abs(k) * length
        phi0 = math.atan2(p0[1] - c[1], p0[0] - c[0])
        rel = q - c
        ang = (np.sign(k) * (np.arctan2(rel[:, 1], rel[:, 0]) - phi0)) % TWO_PI
        on = (ang <= sweep) | (sweep >= TWO_PI)
        p1 = segment_end(p0, th0, k, length)
        ends = np.minimum(np.linalg.norm(q - p0, axis=1), np.linalg.norm(q - p1, axis=1))
        return np.where(on, np.abs(np.linalg.norm(rel, axis=1) - rho), ends)

    def extent(self) -> np.ndarray:
        """Exact bounding box ``(xmin, ymin, xmax, ymax)`` of the segment."""
        p0 = np.asarray(self.start, float)
        th0, length, k = self.heading, self.length, self.curvature
        pts = [p0, segment_end(p0, th0, k, length)]
        if k != 0.0:
            rho = 1.0 / abs(k)
            c = p0 + (1.0 / k) * np.array([-math.sin(th0), math.cos(th0)])
            phi0 = math.atan2(p0[1] - c[1], p0[0] - c[0])
            sweep = abs(k) * length
            for axis in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
                if (math.copysign(1.0, k) * (axis - phi0)) % TWO_PI <= sweep or sweep >= TWO_PI:
                    pts.append(c + rho * np.array([math.cos(axis), math.sin(axis)]))
        a = np.array(pts)
        return np.concatenate([a.min(axis=0), a.max(axis=0)])


@dataclass(frozen=True, eq=False)
class Path:
    """A flyable path in local metres (east, north): a chain of constant-curvature segments.

    Segment ``i`` starts at ``starts[i]`` with heading ``headings[i]`` (radians,
    mathematical convention: 0 = east, counter-clockwise) and runs ``lengths[i]`` metres
    at signed curvature ``curvatures[i]`` (1/m, positive = turning left, 0 = straight).
    This is Eq. 6 flown at constant speed v with ``u = v * curvature``.
    """

    starts: np.ndarray  # (M, 2)
    headings: np.ndarray  # (M,)
    lengths: np.ndarray  # (M,)
    curvatures: np.ndarray  # (M,)

    @classmethod
    def from_segments(cls, segs: Sequence[Segment]) -> Path:
        """The path through ``segs`` in order, without its zero-length ones (all but the
        first when every one is)."""
        segs = [s for s in segs if s.length > 0.0] or list(segs[:1])
        return cls(
            starts=np.array([s.start for s in segs], dtype=float).reshape(-1, 2),
            headings=np.array([s.heading for s in segs], dtype=float),
            lengths=np.array([s.length for s in segs], dtype=float),
            curvatures=np.array([s.curvature for s in segs], dtype=float),
        )

    @classmethod
    def joined(cls, paths: Sequence[Path]) -> Path:
        """The segments of several paths as one: not a flyable chain, but what a check that
        looks at each segment on its own (a clearance check) can take all at once."""
        return cls(np.concatenate([p.starts for p in paths]), np.concatenate([p.headings for p in paths]),
                   np.concatenate([p.lengths for p in paths]), np.concatenate([p.curvatures for p in paths]))

    def select(self, keep: np.ndarray) -> Path:
        """The segments ``keep`` (a mask or indices) picks, in order (a chain only where they
        follow one another)."""
        return Path(self.starts[keep], self.headings[keep], self.lengths[keep], self.curvatures[keep])

    def without_empty(self) -> Path:
        """The path without its zero-length segments (all but the first when every one is):
        :meth:`from_segments` of :meth:`segments`, on the arrays."""
        if not np.count_nonzero(self.lengths == 0.0):  # (cheaper than .any())
            return self
        keep = self.lengths > 0.0
        if not np.count_nonzero(keep):
            keep[1:] = False
            keep[0] = True
        return self.select(keep)

    def segments(self) -> list[Segment]:
        """The path's segments, in order."""
        return [
            Segment(self.starts[i], float(self.headings[i]), float(self.lengths[i]), float(self.curvatures[i]))
            for i in range(len(self.lengths))
        ]

    @cached_property
    def length_m(self) -> float:
        """Exact length of the path (the length used for timing)."""
        return math.fsum(self.lengths.tolist())

    @property
    def start(self) -> np.ndarray:
        return self.starts[0].copy()

    @property
    def end(self) -> np.ndarray:
        return self._ends[-1].copy()

    @property
    def min_turn_radius_m(self) -> float:
        """Smallest turn radius of any segment of non-zero length (inf for a straight path)."""
        k = np.abs(self.curvatures[self.lengths > 0])
        k_max = float(k.max()) if k.size else 0.0
        return 1.0 / k_max if k_max > 0 else math.inf

    @cached_property
    def _cum(self) -> np.ndarray:
        return np.concatenate(([0.0], self.lengths.cumsum()))

    @property
    def arc_lengths(self) -> np.ndarray:
        """Arc length (m) at each segment's start, then at the end: ``(M + 1,)``."""
        return self._cum

    @cached_property
    def turned(self) -> np.ndarray:
        """How much the path has turned (rad, ``∫|κ| ds``) at each of :attr:`arc_lengths`."""
        return np.concatenate(([0.0], (np.abs(self.curvatures) * self.lengths).cumsum()))

    @cached_property
    def _ends(self) -> np.ndarray:
        return segment_points(self.starts, self.headings, self.curvatures, self.lengths)

    def locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segment holding each arc length ``s`` (clipped to the path) and how far into it."""
        cum = self._cum
        s = np.minimum(np.maximum(np.asarray(s, dtype=float), 0.0), cum[-1])
        # the last segment starting at or before s (cum[0] = 0 <= s; s = cum[-1] is in the last)
        i = cum[1:-1].searchsorted(s, side="right")
        return i, np.minimum(s - cum[i], self.lengths[i])

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """Points at arc lengths ``s`` from the start (``(..., 2)``; clipped to the path)."""
        i, t = self.locate(s)
        return segment_points(self.starts[i], self.headings[i], self.curvatures[i], t)

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Headings (rad, 0 = east, counter-clockwise, unwrapped) at arc lengths ``s``."""
        i, t = self.locate(s)
        return self.headings[i] + self.curvatures[i] * t

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature (1/m) at arc lengths ``s``; its magnitude is at most 1/R."""
        i, _ = self.locate(s)
        return self.curvatures[i]

    def sample(self, spacing_m: float = 50.0) -> np.ndarray:
        """Points along the path at most ``spacing_m`` apart, first = start, last = end.

        Each segment is cut into equal pieces no longer than ``spacing_m`` (a chord is
        never longer than its arc), vectorised over all points.
        """
        if not spacing_m > 0:
            raise ValueError(f"spacing_m must be positive, got {spacing_m}")
        return self._cut(np.ceil(self.lengths / spacing_m).astype(int))

    def sample_adaptive(self, max_error_m: float = 1.0) -> np.ndarray:
        """Few points whose polyline stays within ``max_error_m`` of the path (mission waypoints).

        A straight segment gives only its ends; an arc of radius ρ is cut into chords of
        at most ``sqrt(8 ρ e)`` (sagitta ``c² / 8ρ <= e``). First = start, last = end.
        """
        if not max_error_m > 0:
            raise ValueError(f"max_error_m must be positive, got {max_error_m}")
        k = np.abs(self.curvatures)
        chord = np.where(k > 0, np.sqrt(8.0 * max_error_m / np.where(k > 0, k, 1.0)), np.inf)
        return self._cut(np.where(self.lengths > 0, np.maximum(1, np.ceil(self.lengths / chord)), 0).astype(int))

    def _cut(self, n: np.ndarray) -> np.ndarray:
        """The start, then the ends of ``n[i]`` equal pieces of each segment ``i``; last = end."""
        seg = np.arange(len(n)).repeat(n)
        k = np.arange(seg.size) - (n.cumsum() - n).repeat(n) + 1
        t = self.lengths[seg] * k / n[seg]
        pts = segment_points(self.starts[seg], self.headings[seg], self.curvatures[seg], t)
        out = np.concatenate((self.starts[:1], pts))
        out[-1] = self.end
        return out

    def continuity_error(self) -> tuple[float, float]:
        """Largest gap (m) and heading jump (rad) between consecutive segments (G1 check)."""
        if len(self.lengths) < 2:
            return 0.0, 0.0
        gap = np.linalg.norm(self._ends[:-1] - self.starts[1:], axis=1)
        end_heading = self.headings[:-1] + self.curvatures[:-1] * self.lengths[:-1]
        jump = np.angle(np.exp(1j * (self.headings[1:] - end_heading)))
        return float(gap.max()), float(np.abs(jump).max())


def planar_norm(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=-1)`` of planar vectors (last axis east, north): the same
    sum of squares, without its general machinery (several times faster)."""
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


def segment_distance(a: np.ndarray, ab: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to the straight segments ``a -> a + ab`` (last axis east,
    north; the three broadcast against one another): to the foot of the perpendicular,
    clamped to the segment (a segment of no length: its point)."""
    ca, ax, ay = c - a, ab[..., 0], ab[..., 1]
    # the dot products spelt out (a sum over an axis of 2 costs more, most on big arrays)
    t = (ca[..., 0] * ax + ca[..., 1] * ay) / np.maximum(ax * ax + ay * ay, 1e-300)
    t = np.minimum(np.maximum(t, 0.0), 1.0)  # np.clip(t, 0, 1), without its overhead
    return planar_norm(a + t[..., None] * ab - c)


def segment_points(p0: np.ndarray, th0: np.ndarray, k: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Point at distance ``t`` along constant-curvature segments (Eq. 6 integrated exactly)."""
    p0 = np.asarray(p0, dtype=float)
    th0, k, t = np.asarray(th0, float), np.asarray(k, float), np.asarray(t, float)
    if not th0.shape == k.shape == t.shape:
        th0, k, t = np.broadcast_arrays(th0, k, t)
    straight = k == 0.0
    n_straight = np.count_nonzero(straight)  # (cheaper than .all() and .any())
    s0, c0 = np.sin(th0), np.cos(th0)
    d = np.empty(th0.shape + (2,))
    if n_straight == straight.size:  # lines only (the same values, without the arcs' trigonometry)
        d[..., 0], d[..., 1] = t * c0, t * s0
        return p0 + d
    th1 = th0 + k * t
    if not n_straight:  # arcs only
        d[..., 0], d[..., 1] = (np.sin(th1) - s0) / k, (c0 - np.cos(th1)) / k
        return p0 + d
    ks = np.where(straight, 1.0, k)
    d[..., 0] = np.where(straight, t * c0, (np.sin(th1) - s0) / ks)
    d[..., 1] = np.where(straight, t * s0, (c0 - np.cos(th1)) / ks)
    return p0 + d


def segment_end(p0: np.ndarray, th0: float, k: float, t: float) -> np.ndarray:
    """:func:`segment_points` for one point (scalar maths: the chaining in builders is hot)."""
    if k == 0.0:
        return np.array([p0[0] + t * math.cos(th0), p0[1] + t * math.sin(th0)])
    th1 = th0 + k * t
    return np.array(
        [p0[0] + (math.sin(th1) - math.sin(th0)) / k, p0[1] + (math.cos(th0) - math.cos(th1)) / k]
    )


def max_deviation(path: Path, waypoints: np.ndarray, spacing_m: float | None = None) -> float:
    """Largest distance from the path (densely sampled) to the waypoint polyline (m).

    For :func:`~gcs_planner.smoothing.smooth` this is at most R whenever no waypoint had
    to be dropped: the bound the planner's keep-out and area clearance rests on.
    """
    w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    if spacing_m is None:
        spacing_m = max(path.length_m / 20000.0, 0.25)
    pts = path.sample(spacing_m)
    if len(w) == 1:
        return float(np.linalg.norm(pts - w[0], axis=1).max())
    a, b = w[:-1], w[1:]
    ab = b - a
    ll = np.maximum((ab**2).sum(axis=1), 1e-300)
    best = np.full(len(pts), np.inf)
    for chunk in range(0, len(pts), 4096):
        q = pts[chunk : chunk + 4096, None, :]
        t = np.clip(((q - a) * ab).sum(axis=2) / ll, 0.0, 1.0)
        dist = np.linalg.norm(q - (a + t[..., None] * ab), axis=2).min(axis=1)
        best[chunk : chunk + 4096] = dist
    return float(best.max())
