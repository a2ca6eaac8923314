"""Separation: a plan in which no two vehicles ever meet (issue 15).

Two vehicles are *separated* at an instant when they are at least ``horizontal_m`` apart
horizontally or ``vertical_m`` apart vertically (the scenario's :class:`~.scenario.Separation`);
a plan is separated when every pair is, at every instant of the flight planned from the
synchronised start (t = 0, every vehicle at its start point) to the last arrival and the
loiters over the targets after it.

**The 4D check** (:func:`closest_approaches`). Vehicle k flies its smoothed path at its
constant planned ground speed ``v_k = L_k / TOT`` (Eq. 13) at its altitude, and after its
arrival circles its target within its loiter radius. Every trajectory is sampled on one
time grid (step ``dt`` chosen so that a chord of the tightest arc flown in ``dt`` strays at
most 1 m from it); between samples both vehicles move on straight lines, so a pair's
closest horizontal approach in each step is the exact minimum of a quadratic, vectorised
over pairs and steps, with a branch and bound over blocks of steps (a block in which both
fly straight is exact from its ends; only the others are sampled). A vehicle loitering over its target counts as anywhere
on its loiter circle (its distance to the others is reduced by the circle's radius).
Altitudes are constant per vehicle (the mission holds each layer from takeoff to the
target), so a pair's separation is ``max(h_min / horizontal_m, |Δz| / vertical_m)``: its
*margin*, separated when ≥ 1.

**Separation by design** (:func:`separate`), after the assignment:

1. *approach fan*: in a coalition whose members come in on courses less than
   ``FAN_STEP_DEG`` apart (routes sharing their final edges), each member's last leg is
   replaced by one entering the target on its own course, ``FAN_STEP_DEG`` apart,
   from an approach fix ``fan_radius`` out; the new route is smoothed again and the
   coalition re-timed exactly as elongation is: ``T* = max L_k / v_max_k``, the short
   members lengthened, ``v_k = L_k / T*`` (:func:`~.timing.elongated_tot`);
2. *altitude layers*: the pairs that come closer than ``horizontal_m`` horizontally (every
   two members of a coalition do, over their target) must fly on different layers; the
   layers are a greedy (DSatur) colouring of that conflict graph with at most
   ``max_layers`` colours, layer i at ``altitude_m + i * layer_step_m``. This resolves
   conflicts between coalitions by the same means;
3. a pair that no layer separates is a :class:`~.errors.SeparationError` naming the pair,
   when and where they meet, unless ``allow_conflicts``: then the plan carries the
   conflict, and the report says it was accepted.

**In flight**: :func:`current` (the closest pair among positions now) and
:func:`flown_minimum` (the minimum over timestamped tracks, from telemetry) use the same
margin.

Pure: numpy in and out, no I/O.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from itertools import accumulate
from typing import TYPE_CHECKING

import numpy as np

from .errors import SeparationError
from .hold import hold_centre, hold_radius
from .scenario import Scenario, Separation
from .smoothing import Path, elongate, smooth
from .smoothing.path import planar_norm, segment_points
from .timing import elongated_tot

if TYPE_CHECKING:  # the plan's types; plan.py calls this module, not the other way round
    from .plan import CoalitionPlan, VehiclePlan

#: Courses of the members of a coalition on their last leg are fanned this far apart (deg).
FAN_STEP_DEG = 30.0
#: The approach fix lies at least this many turn radii from the target (room for the turn
#: onto the last leg, and a straight final approach).
FAN_RADIUS_TURNS = 4.0
#: ... and at least this share of the shortest last leg of the coalition out, so that a
#: long shared final edge is split early (the fixes are then far apart).
FAN_LEG_SHARE = 0.5
#: Largest distance from a chord of the tightest arc to the arc, per time step of the check (m).
CHORD_ERROR_M = 1.0
#: Longest time step of the check (s).
MAX_STEP_S = 1.0
#: A loiter circle is at most this much wider than the turn radius (ArduPilot stores a
#: radius above 255 m in 10 m units, rounded up: see ``mission.loiter_radius``).
LOITER_ROUNDING_M = 10.0
#: Steps per block of the branch and bound in :func:`closest_approaches`.
BLOCK_STEPS = 32
#: Pairs that never come closer than this many horizontal minima may be reported from the
#: check's block samples (at or above their minimum, ``exact`` false) rather than step by step.
EXACT_WITHIN_MINIMA = 3.0
#: Pairs whose steps are evaluated at once (bounds the memory of the pairwise arrays).
_PAIR_BLOCK_ELEMENTS = 1 << 20


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One vehicle's planned flight: its path at a constant speed from t = 0, at one altitude.

    After the arrival (``path.length_m / speed_mps``) it circles its target within
    ``loiter_radius_m``.
    """

    vehicle_id: int
    path: Path
    speed_mps: float
    altitude_m: float
    loiter_radius_m: float = 0.0

    @property
    def arrival_s(self) -> float:
        return self.path.length_m / self.speed_mps


def _upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``i < j`` of ``n`` indices, row by row (``np.triu_indices(n, 1)``, whose
    general machinery costs more than the rest of a small plan's check)."""
    k = np.arange(n)
    return np.nonzero(k[:, None] < k[None, :])


@dataclass(frozen=True, eq=False)
class _Fleet:
    """The trajectories' paths end to end (fleet-wide segment indices), so that locating
    them and Eq. 6 take one numpy call for all vehicles (what ``Path.locate`` and
    ``Path.point_at`` give, vehicle by vehicle)."""

    arc_lengths: list[np.ndarray]  # per vehicle, its path's arc_lengths
    offsets: np.ndarray  # (N,) fleet index of each path's first segment
    starts: np.ndarray  # (Σ, 2)
    headings: np.ndarray  # (Σ,)
    curvatures: np.ndarray  # (Σ,)
    lengths: np.ndarray  # (Σ,)
    into_path: np.ndarray  # (Σ,) arc length of each segment's start along its own path
    reach: np.ndarray  # (N,) the end of each path's arc lengths (where Path.locate clips)
    speed: np.ndarray  # (N,)
    length: np.ndarray  # (N,) each path's length_m
    arrival: np.ndarray  # (N,)

    @classmethod
    def of(cls, trajectories: Sequence[Trajectory]) -> _Fleet:
        paths = [tr.path for tr in trajectories]
        cums = [p.arc_lengths for p in paths]
        offsets = np.array([0, *accumulate(len(c) - 1 for c in cums[:-1])])
        speed = np.array([tr.speed_mps for tr in trajectories], dtype=float)
        length = np.array([p.length_m for p in paths], dtype=float)
        return cls(cums, offsets, np.concatenate([p.starts for p in paths]),
                   np.concatenate([p.headings for p in paths]), np.concatenate([p.curvatures for p in paths]),
                   np.concatenate([p.lengths for p in paths]), np.concatenate([c[:-1] for c in cums]),
                   np.array([c[-1] for c in cums]), speed, length, length / speed)

    def flown(self, rows: np.ndarray, times_s: np.ndarray) -> np.ndarray:
        """How far vehicle ``rows[r]`` has flown along its path at ``times_s[r]`` (row by row)."""
        return np.minimum(self.speed[rows, None] * times_s, self.length[rows, None])

    def locate(self, rows: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Path.locate`` of arc lengths ``s[r] ≥ 0`` on the path of vehicle ``rows[r]``
        (``rows`` sorted): the fleet index of the segment holding each, and how far into it."""
        s = np.minimum(s, self.reach[rows, None])  # (s ≥ 0: flown)
        seg = np.empty(s.shape, dtype=np.intp)
        bounds = rows.searchsorted(np.arange(len(self.arc_lengths) + 1)).tolist()
        for cum, a, b in zip(self.arc_lengths, bounds[:-1], bounds[1:], strict=True):
            if b > a:  # the last segment starting at or before s, as Path.locate finds it
                seg[a:b] = cum[1:-1].searchsorted(s[a:b], side="right")
        seg += self.offsets[rows, None]
        return seg, np.minimum(s - self.into_path[seg], self.lengths[seg])

    def points(self, seg: np.ndarray, into: np.ndarray) -> np.ndarray:
        """Eq. 6 at ``into`` metres along fleet segments ``seg`` (``(..., 2)``)."""
        return segment_points(self.starts[seg], self.headings[seg], self.curvatures[seg], into)


def time_step(trajectories: Sequence[Trajectory], chord_error_m: float = CHORD_ERROR_M) -> float:
    """The check's time step: a chord of the tightest arc flown in it strays ≤ ``chord_error_m``.

    An arc of radius ρ flown at v for dt has the sagitta ``(v dt)^2 / 8ρ``.
    """
    dt = MAX_STEP_S
    for tr in trajectories:
        rho = tr.path.min_turn_radius_m
        if math.isfinite(rho) and tr.speed_mps > 0:
            dt = min(dt, math.sqrt(8.0 * rho * chord_error_m) / tr.speed_mps)
    return dt


def positions(trajectories: Sequence[Trajectory], times_s: np.ndarray) -> np.ndarray:
    """Planned positions ``(N, K, 2)`` at ``times_s`` (at the target after each arrival)."""
    t = np.asarray(times_s, dtype=float)
    if not trajectories:
        return np.zeros((0, t.size, 2))
    fleet = _Fleet.of(trajectories)
    rows = np.arange(len(trajectories))
    flown = fleet.flown(rows, np.maximum(t.ravel(), 0.0)[None, :])  # (before t = 0: at the start)
    return fleet.points(*fleet.locate(rows, flown)).reshape(len(trajectories), *t.shape, 2)


@dataclass(frozen=True, eq=False)
class ClosestApproaches:
    """Per pair ``(i, j)`` of trajectory indices (``i < j``): the closest horizontal approach
    over the plan, when, and where (the midpoint of the two)."""

    pairs: np.ndarray  # (P, 2) indices into the trajectories
    horizontal_m: np.ndarray  # (P,)
    t_s: np.ndarray  # (P,)
    at_en: np.ndarray  # (P, 2)
    exact: np.ndarray  # (P,) bool: the exact minimum (see closest_approaches)


def _block_ends(trajectories: Sequence[Trajectory], edges_s: np.ndarray,
                fleet: _Fleet | None = None) -> tuple[np.ndarray, ...]:
    """Each vehicle at the blocks' edges ``edges_s`` (:func:`positions`, ``(N, B+1, 2)``),
    whether it moves on one straight segment at constant speed (or stays over its target)
    through the whole block between ``edges_s[b]`` and ``edges_s[b + 1]`` (``(N, B)``), and
    how much it turns in the block (rad, ``∫|κ| ds``, at least its range of headings there;
    ``(N, B)``). The paths located once for all three (``fleet``: the trajectories')."""
    f = _Fleet.of(trajectories) if fleet is None else fleet
    rows = np.arange(len(f.arc_lengths))
    s = f.flown(rows, edges_s[None, :])  # (N, B+1)
    seg, into = f.locate(rows, s)  # the segment holding each edge
    last = np.empty((len(rows), len(edges_s) - 1), dtype=np.intp)  # ... and holding each block's end
    for k, cum in enumerate(f.arc_lengths):
        last[k] = cum[1:].searchsorted(s[k, 1:], side="left")
    last = np.minimum(last, [[len(c) - 2] for c in f.arc_lengths]) + f.offsets[:, None]
    xy = f.points(seg, into)
    # how much the fleet has turned, path after path: its differences along a row are the
    # vehicle's
    bend = np.abs(f.curvatures)
    turned = np.concatenate(([0.0], (bend * f.lengths).cumsum()))[seg] + bend[seg] * into
    first = seg[:, :-1]  # the segment holding each block's start
    arrival = f.arrival[:, None]
    over = edges_s[None, :-1] >= arrival - 1e-9  # already over the target
    inside = ~over & (edges_s[None, 1:] > arrival + 1e-9)
    straight = over | ((first == last) & (f.curvatures[first] == 0.0) & ~inside)
    # it stops in the block: the bound of _stray_share does not hold
    turn = np.where(inside, math.inf, turned[:, 1:] - turned[:, :-1])
    return xy, straight, turn


def _stray_share(turn_rad: np.ndarray) -> np.ndarray:
    """How far (in ``v D``) a vehicle flying at speed v for D in a block may stray from the
    time-linear interpolation of its two end positions, having turned ``turn_rad`` there.

    With every heading within ``W / 2`` of a mid course (W ≤ turn < π), the deviation at
    time t has components at most ``t (D - t) / D`` times the spread of the velocity's: ``v
    (1 - cos W/2)`` along the course and ``2 v sin W/2`` across it, so at most ``v D / 4 *
    sqrt((1 - cos W/2)^2 + 4 sin^2 W/2)``; never more than ``v D / 2`` (``|p(t) - p(0)| ≤
    v t``). The bound holds as well for the chords between samples (a convex combination).
    """
    w = np.minimum(np.asarray(turn_rad, dtype=float), math.pi) / 2.0
    return np.minimum(0.25 * np.sqrt((1.0 - np.cos(w)) ** 2 + 4.0 * np.sin(w) ** 2), 0.5)


def _segment_closest(r0: np.ndarray, r1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ``|r0 + τ (r1 - r0)|`` over ``τ ∈ [0, 1]`` and its τ (vectorised, last axis xy)."""
    dx, dy = r1[..., 0] - r0[..., 0], r1[..., 1] - r0[..., 1]
    x0, y0 = r0[..., 0], r0[..., 1]
    dd = dx * dx + dy * dy
    rd = x0 * dx + y0 * dy
    # (no motion: rd = 0, τ = 0; np.clip's bounds, without its overhead)
    tau = np.minimum(np.maximum(-rd / np.maximum(dd, 1e-300), 0.0), 1.0)
    x, y = x0 + tau * dx, y0 + tau * dy
    return np.sqrt(x * x + y * y), tau


def closest_approaches(trajectories: Sequence[Trajectory], dt: float | None = None,
                       exact_below_m: float = math.inf) -> ClosestApproaches:
    """The closest horizontal approach of every pair of planned trajectories (vectorised).

    Sampled on one time grid of step ``dt`` (default :func:`time_step`) from 0 to the last
    arrival, every arrival a sample of its own; within a step both vehicles move on straight
    lines, so the relative position is ``r(τ) = r_k + τ (r_{k+1} - r_k)`` and its smallest
    norm over ``τ ∈ [0, 1]`` is exact. A vehicle that has arrived counts as anywhere on its
    loiter circle (from the first step that starts after its arrival).

    Branch and bound over blocks of ``BLOCK_STEPS`` steps. In a block where both vehicles
    fly one straight segment at constant speed (or stay over their targets) the relative
    motion is linear and the block's minimum is exact from its two end samples alone. In
    any other block each vehicle strays from the time-linear interpolation of its end
    samples by at most ``v D / 2`` (D the block's duration), less where it turns little
    (:func:`_stray_share`), which bounds the pair's distance there from below; only blocks
    whose bound reaches below the pair's best known value (and below ``exact_below_m``) are
    sampled and evaluated step by step. The result is the exact minimum of the sampled
    motion for every pair that comes closer than ``exact_below_m``; a pair that never does
    may get a value above its minimum (``exact`` false: some block the coarse bound
    ``v D / 2`` could not rule out was not evaluated).
    """
    n = len(trajectories)
    iu, ju = _upper_pairs(n)
    pairs = np.empty((len(iu), 2), dtype=iu.dtype)
    pairs[:, 0], pairs[:, 1] = iu, ju  # (np.stack's, without its overhead)
    if n < 2:
        return ClosestApproaches(pairs, np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros(0, bool))
    fleet = _Fleet.of(trajectories)
    dt = time_step(trajectories) if dt is None else dt
    m = BLOCK_STEPS
    arrival, speed = fleet.arrival, fleet.speed
    end = float(arrival.max())
    rho = np.array([tr.loiter_radius_m for tr in trajectories])
    # the grid, with every arrival a sample of its own (the circle counts from there on),
    # and a last step that starts with everyone over the target; padded to whole blocks
    steps = max(1, int(math.ceil(end / dt)))
    ts = np.arange(steps + 1.0) * (end / steps)  # (np.linspace's values, without its overhead)
    ts[-1] = end
    ts = np.concatenate([ts, arrival])
    ts.sort()
    new = ts[1:] != ts[:-1]  # (np.unique's steps, without its overhead)
    size = 1 + np.count_nonzero(new)
    n_blocks = int(math.ceil(size / m))
    grid = np.empty(n_blocks * m + 1)
    grid[0] = ts[0]
    grid[1:size] = ts[1:][new]
    grid[size:] = end
    edges = grid[::m]  # (B+1,)
    arrived = arrival[:, None] - 1e-9  # (N, 1): over the target from then on

    xy_e, straight, turn = _block_ends(trajectories, edges, fleet)  # (N, B+1, 2), (N, B), (N, B)
    slack = (edges[None, :] >= arrived) * rho[:, None]  # (N, B+1): loitering at each edge
    slack_i, slack_j = slack[iu], slack[ju]
    # at each block's start: loitering through the whole block; at its end: by its end (the bound's side)
    s_start_i, s_start_j, s_end_i, s_end_j = slack_i[:, :-1], slack_j[:, :-1], slack_i[:, 1:], slack_j[:, 1:]
    r = xy_e[iu] - xy_e[ju]  # (P, B+1, 2) at the edges
    r0, r1 = r[:, :-1], r[:, 1:]  # at each block's start and end
    d_lin, tau_lin = _segment_closest(r0, r1)  # (P, B)
    both = straight[iu] & straight[ju]
    at_edges = np.maximum(planar_norm(r) - slack_i - slack_j, 0.0)  # (P, B+1) true values
    # (and the end sample, where one may just have arrived: the next step's start)
    end_val = at_edges[:, 1:]
    lin_val = np.maximum(d_lin - s_start_i - s_start_j, 0.0)
    tau_lin = np.where(end_val < lin_val, 1.0, tau_lin)
    exact_val = np.where(both, np.minimum(lin_val, end_val), np.inf)
    # true values at every block's start sample, for the pairs' upper bounds
    start_val = at_edges[:, :-1]
    known = np.minimum(exact_val, start_val)
    best_b = known.argmin(axis=1)
    rows = np.arange(len(pairs))
    upper = known[rows, best_b]
    # two lower bounds: the coarse one (v D / 2) picks the blocks evaluated below
    # ``exact_below_m`` (so which pairs are exact, and the values of those that are not, are
    # the coarse bound's), the finer one (:func:`_stray_share`) drops among them the blocks
    # that cannot beat the pair's best sample
    flown = speed[:, None] * (edges[1:] - edges[:-1])[None, :]  # (N, B): v D
    dev = np.where(straight, 0.0, 0.5 * flown)
    fine_dev = np.where(straight, 0.0, flown * _stray_share(turn))
    lower = d_lin - dev[iu] - dev[ju] - s_end_i - s_end_j
    reach = upper[:, None] + 1e-9
    curved = ~both & (lower <= reach)
    beatable = d_lin - fine_dev[iu] - fine_dev[ju] - s_end_i - s_end_j <= reach
    coarse = lower <= exact_below_m + 1e-9
    sel_p, sel_b = np.nonzero(curved & beatable & coarse)
    exact = ~np.logical_or.reduce(curved & ~coarse, axis=1)
    # the best value so far: exact straight blocks (inf elsewhere), else a block start sample
    h = upper
    bt = np.where(exact_val[rows, best_b] <= start_val[rows, best_b], tau_lin[rows, best_b], 0.0)
    e0, e1 = edges[best_b], edges[best_b + 1]
    when = e0 + bt * (e1 - e0)
    ends = best_b[:, None] + np.array([0, 1])  # the best block's start and end
    mid = 0.5 * (xy_e[iu[:, None], ends] + xy_e[ju[:, None], ends])  # (P, 2, 2)
    at = mid[:, 0] + bt[:, None] * (mid[:, 1] - mid[:, 0])
    if len(sel_p) == 0:
        return ClosestApproaches(pairs, h, when, at, exact)
    # the fine samples of the blocks needed, per vehicle (rows by vehicle, then block)
    need = np.zeros((n, n_blocks), bool)
    need[iu[sel_p], sel_b] = True
    need[ju[sel_p], sel_b] = True
    fv, fb = need.nonzero()
    ks = np.arange(m + 1)
    fine = fleet.points(*fleet.locate(fv, fleet.flown(fv, grid[fb[:, None] * m + ks])))  # (Q, m+1, 2)
    slot = np.zeros((n, n_blocks), dtype=np.intp)  # the row of fine of a vehicle's block
    slot[fv, fb] = np.arange(len(fv))
    per = max(1, _PAIR_BLOCK_ELEMENTS // m)
    for c in range(0, len(sel_p), per):
        p, bk = sel_p[c:c + per], sel_b[c:c + per]
        i, j = iu[p], ju[p]
        fi, fj = fine[slot[i, bk]], fine[slot[j, bk]]  # (S, m+1, 2)
        r = fi - fj
        dist, tau = _segment_closest(r[:, :-1], r[:, 1:])  # (S, m)
        t0 = grid[bk[:, None] * m + ks[None, :-1]]  # loitering from the step after the arrival
        loiter = (t0 >= arrived[i]) * rho[i, None] + (t0 >= arrived[j]) * rho[j, None]
        dist = np.maximum(dist - loiter, 0.0)
        best = dist.argmin(axis=1)
        srow = np.arange(len(p))
        val = dist[srow, best]
        # per pair, the smallest over its selected blocks
        order = np.lexsort((val, p))
        po = p[order]
        first = order[np.concatenate(([True], po[1:] != po[:-1]))]
        f = first[val[first] < h[p[first]]]
        q, bf, tq = p[f], best[f], tau[f, best[f]]
        h[q] = val[f]
        kq = bk[f] * m + bf
        when[q] = grid[kq] + tq * (grid[kq + 1] - grid[kq])
        mid_f = 0.5 * (fi[f] + fj[f])
        sf = np.arange(len(f))
        at[q] = mid_f[sf, bf] + tq[:, None] * (mid_f[sf, bf + 1] - mid_f[sf, bf])
    return ClosestApproaches(pairs, h, when, at, exact)


# --------------------------------------------------------------------------- the report


def hold_circles(trajectories: Sequence[Trajectory], turn_radii_m: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's hold loiter before the synchronised start, as its mission flies it
    (:func:`.hold.hold_centre`): centres ``(n, 2)`` and radii ``(n,)``."""
    radii = [hold_radius(r) for r in turn_radii_m]
    centres = [hold_centre(tr.path.starts[0], float(tr.path.heading_at(0.0)), r)
               for tr, r in zip(trajectories, radii, strict=True)]
    return np.array(centres, dtype=float).reshape(-1, 2), np.array(radii, dtype=float)


def with_holds(ca: ClosestApproaches, centres: np.ndarray, radii: np.ndarray) -> ClosestApproaches:
    """``ca`` with each pair's closest approach in the holds where that is closer: the
    vehicles circle unsynchronised before the push, so a pair may be at the nearest points of
    its two circles (``max(0, d - r_a - r_b)``, or the gap inside when one holds within the
    other). Such a pair's time is NaN (before t = 0) and its place the midpoint of the centres."""
    if not len(ca.pairs):
        return ca
    a, b = ca.pairs[:, 0], ca.pairs[:, 1]
    d = np.hypot(*(centres[a] - centres[b]).T)
    ra, rb = radii[a], radii[b]
    gap = np.maximum(0.0, np.maximum(d - ra - rb, np.abs(ra - rb) - d))
    closer = gap < ca.horizontal_m
    if not np.count_nonzero(closer):  # (any(), without its overhead)
        return ca
    mid = 0.5 * (centres[a] + centres[b])
    return ClosestApproaches(ca.pairs, np.where(closer, gap, ca.horizontal_m), np.where(closer, np.nan, ca.t_s),
                             np.where(closer[:, None], mid, ca.at_en), ca.exact | closer)


def margin(horizontal_m: float | np.ndarray, vertical_m: float | np.ndarray,
           minimum: Separation) -> np.ndarray:
    """How well a pair is separated: ``max(h / horizontal_m, v / vertical_m)``; ≥ 1 is separated."""
    return np.maximum(np.asarray(horizontal_m) / minimum.horizontal_m,
                      np.asarray(vertical_m) / minimum.vertical_m)


@dataclass(frozen=True)
class PairSeparation:
    """A pair's closest approach: horizontal distance, vertical distance then, when and where."""

    vehicles: tuple[int, int]
    horizontal_m: float
    vertical_m: float
    t_s: float
    at_en: tuple[float, float]
    margin: float
    exact: bool = True  # False: never within EXACT_WITHIN_MINIMA minima, an upper bound

    @property
    def separated(self) -> bool:
        return self.margin >= 1.0 - 1e-9

    @property
    def in_hold(self) -> bool:
        """Closest while both circle their holds, before the synchronised start."""
        return math.isnan(self.t_s)

    def describe(self) -> str:
        a, b = self.vehicles
        when = "in their hold loiters, before the start" if self.in_hold else f"at t = {self.t_s:.1f} s"
        return (f"vehicles {a} and {b} come {self.horizontal_m:.0f} m apart horizontally and "
                f"{self.vertical_m:.0f} m vertically {when} near "
                f"({self.at_en[0]:.0f}, {self.at_en[1]:.0f}) m")

    def to_dict(self) -> dict:
        return {"vehicles": list(self.vehicles), "horizontal_m": round(self.horizontal_m, 1),
                "vertical_m": round(self.vertical_m, 1),
                "t_s": None if self.in_hold else round(self.t_s, 2),
                "at": [round(self.at_en[0], 1), round(self.at_en[1], 1)],
                "margin": round(self.margin, 3), "exact": self.exact}


@dataclass(frozen=True)
class Fan:
    """An approach fan: the members of a coalition entering its target on their own courses."""

    target_id: int
    courses_deg: dict[int, float]  # vehicle id -> compass course of the last leg
    extra_m: dict[int, float]  # vehicle id -> how much longer the fanned route is


@dataclass(frozen=True, eq=False)
class PairTable:
    """Every pair's closest approach as arrays, sorted worst first (margin, then distance)."""

    vehicles: np.ndarray  # (P, 2) vehicle ids
    horizontal_m: np.ndarray
    vertical_m: np.ndarray
    t_s: np.ndarray
    at_en: np.ndarray  # (P, 2)
    margin: np.ndarray
    exact: np.ndarray

    def __len__(self) -> int:
        return len(self.margin)

    def pair(self, k: int) -> PairSeparation:
        a, b = self.vehicles[k].tolist()
        return PairSeparation((a, b), float(self.horizontal_m[k]), float(self.vertical_m[k]),
                              float(self.t_s[k]), (float(self.at_en[k, 0]), float(self.at_en[k, 1])),
                              float(self.margin[k]), bool(self.exact[k]))


@dataclass(frozen=True)
class SeparationReport:
    """The plan's separation: the minimum asked for, every pair worst first, the means used."""

    minimum: Separation
    table: PairTable
    altitudes_m: dict[int, float]
    layers: int
    fans: tuple[Fan, ...] = ()
    conflicts_accepted: bool = False

    @cached_property
    def pairs(self) -> tuple[PairSeparation, ...]:
        """Every pair, worst first."""
        return tuple(self.table.pair(k) for k in range(len(self.table)))

    @property
    def worst(self) -> PairSeparation | None:
        return self.table.pair(0) if len(self.table) else None

    @property
    def conflicts(self) -> tuple[PairSeparation, ...]:
        return tuple(self.table.pair(k) for k in np.flatnonzero(self.table.margin < 1.0 - 1e-9))

    @property
    def separated(self) -> bool:
        return not self.conflicts

    def to_dict(self) -> dict:
        m = self.minimum
        return {
            "minimum": {"horizontal_m": m.horizontal_m, "vertical_m": m.vertical_m,
                        "layer_step_m": m.layer_step_m, "max_layers": m.max_layers},
            "separated": self.separated,
            "conflicts_accepted": self.conflicts_accepted,
            "layers": self.layers,
            "worst": self.worst.to_dict() if self.worst else None,
            "conflicts": [p.to_dict() for p in self.conflicts],
            "fans": [{"target": f.target_id,
                      "courses_deg": {str(k): round(v, 1) for k, v in f.courses_deg.items()},
                      "extra_m": {str(k): round(v, 1) for k, v in f.extra_m.items()}}
                     for f in self.fans],
            "pairs": [p.to_dict() for p in self.pairs],
        }


def report(trajectories: Sequence[Trajectory], minimum: Separation,
           approaches: ClosestApproaches | None = None, **kw) -> SeparationReport:
    """The separation report of trajectories at their altitudes (closest approaches computed
    here unless given)."""
    ca = closest_approaches(trajectories) if approaches is None else approaches
    z = np.array([tr.altitude_m for tr in trajectories])
    ids = [tr.vehicle_id for tr in trajectories]
    v = np.abs(z[ca.pairs[:, 0]] - z[ca.pairs[:, 1]]) if len(ca.pairs) else np.zeros(0)
    mg = margin(ca.horizontal_m, v, minimum)
    order = np.lexsort((ca.horizontal_m, mg))
    id_arr = np.array(ids, dtype=int)
    pairs = PairTable(id_arr[ca.pairs[order]].reshape(-1, 2), ca.horizontal_m[order], v[order],
                      ca.t_s[order], ca.at_en[order], mg[order], ca.exact[order])
    layers = len({round(a, 6) for a in z.tolist()})
    return SeparationReport(minimum, pairs, dict(zip(ids, z.tolist(), strict=True)), layers, **kw)


# --------------------------------------------------------------------------- altitude layers


def altitude_layers(n: int, conflicts: np.ndarray, closeness: np.ndarray, max_layers: int,
                    allow_conflicts: bool = False) -> tuple[np.ndarray, tuple[int, int] | None]:
    """A layer per vehicle such that no two conflicting vehicles share one (DSatur colouring).

    ``conflicts`` is ``(E, 2)`` vehicle indices that must differ, ``closeness`` their
    closest horizontal approach (the closer pair wins a contested choice). Returns the
    layers and, when ``max_layers`` are not enough, the first pair left on one layer (with
    ``allow_conflicts`` colouring goes on, putting such a vehicle on the layer it shares
    with the fewest, farthest conflicting neighbours; otherwise it stops there).
    """
    adj: list[dict[int, float]] = [{} for _ in range(n)]
    for (a, b), h in zip(conflicts.tolist(), np.asarray(closeness).tolist(), strict=True):
        adj[a][b] = min(h, adj[a].get(b, math.inf))
        adj[b][a] = adj[a][b]
    layer = [-1] * n
    seen: list[set[int]] = [set() for _ in range(n)]  # layers taken by coloured neighbours
    todo = set(range(n))
    first: tuple[int, int] | None = None
    while todo:
        # most distinct layers among coloured neighbours, then most neighbours, then lowest index
        v = max(todo, key=lambda q: (len(seen[q]), len(adj[q]), -q))
        todo.discard(v)
        free = [c for c in range(max_layers) if c not in seen[v]]
        if free:
            layer[v] = free[0]
        else:
            closest = min((u for u in adj[v] if layer[u] >= 0), key=lambda u: adj[v][u])
            if first is None:
                first = (min(v, closest), max(v, closest))
            if not allow_conflicts:
                return np.array(layer, dtype=int), first
            cost = [sum(1.0 / (1.0 + adj[v][u]) for u in adj[v] if layer[u] == c) for c in range(max_layers)]
            layer[v] = int(np.argmin(cost))
        for u in adj[v]:
            seen[u].add(layer[v])
    return np.array(layer, dtype=int), first


# --------------------------------------------------------------------------- approach fan


def fan_radius_m(minimum: Separation, turn_radius_m: float, last_leg_m: float = 0.0) -> float:
    """Distance of the approach fixes from the target: fixes of courses ``FAN_STEP_DEG``
    apart are then at least ``horizontal_m`` apart, there is room for the turn, and a
    shared last leg of ``last_leg_m`` is left at ``FAN_LEG_SHARE`` of its length."""
    half = math.radians(FAN_STEP_DEG) / 2.0
    return max(minimum.horizontal_m / (2.0 * math.sin(half)), FAN_RADIUS_TURNS * turn_radius_m,
               FAN_LEG_SHARE * last_leg_m)


def _course(u: Sequence[float]) -> float:
    """Compass course (deg) of an east/north direction."""
    return math.degrees(math.atan2(u[0], u[1])) % 360.0


def fan_courses(inbound_rad: np.ndarray) -> np.ndarray | None:
    """Courses (rad, mathematical angle) ``FAN_STEP_DEG`` apart for the members of one
    coalition, centred on their mean inbound course and kept in their order around it;
    ``None`` when the inbound courses already are that far apart."""
    th = np.asarray(inbound_rad, dtype=float)
    m = len(th)
    if m < 2:
        return None
    step = math.radians(FAN_STEP_DEG)
    ths = th.tolist()  # (a few members: the pairs' angles in scalar maths)
    if min(abs(math.remainder(a - b, 2.0 * math.pi)) for i, a in enumerate(ths) for b in ths[i + 1:]) >= step * (1 - 1e-9):
        return None
    z = np.exp(1j * th).sum()
    mean = float(np.arctan2(z.imag, z.real))  # (np.angle's, as the rest, without its overhead)
    off = [a - mean for a in ths]
    # each course about the mean, in (-π, π] (math's sin and cos are np.exp(1j x)'s parts)
    rel = np.arctan2([math.sin(d) for d in off], [math.cos(d) for d in off]).tolist()
    rank = [0] * m
    for r, k in enumerate(sorted(range(m), key=rel.__getitem__)):  # (a stable sort)
        rank[k] = r
    return np.array([mean + (r - (m - 1) / 2.0) * step for r in rank])


def fanned_waypoints(waypoints: np.ndarray, course_rad: float, radius_m: float) -> np.ndarray | None:
    """The route with its last leg entering the target on ``course_rad`` from a fix
    ``radius_m`` out; waypoints within ``2 radius_m`` of the target give way to the fix
    (``None`` if the start itself is that close)."""
    *route, (tx, ty) = np.asarray(waypoints, dtype=float).tolist()  # (a few: scalar maths)
    head = []
    for x, y in route:
        dx, dy = x - tx, y - ty
        if not math.sqrt(dx * dx + dy * dy) > 2.0 * radius_m:
            break
        head.append((x, y))
    if not head:
        return None
    return np.array([*head, (tx - radius_m * math.cos(course_rad), ty - radius_m * math.sin(course_rad)),
                     (tx, ty)])


def _longest_piece_on(path: Path, a: Sequence[float], u: Sequence[float], leg_m: float) -> int | None:
    """The longest straight piece of ``path`` (the first of those as long) that lies on the
    leg from ``a`` along the unit ``u`` for ``leg_m`` and runs its way; ``None`` if none
    does. (In scalar maths: a path has a few dozen segments, a few of them straight.)"""
    ux, uy = u
    ax, ay = a
    course = math.atan2(uy, ux)
    off_line = 1e-6 * max(1.0, leg_m)
    best, best_len = None, -1.0
    for i, ((x, y), h, length, c) in enumerate(zip(path.starts.tolist(), path.headings.tolist(),
                                                   path.lengths.tolist(), path.curvatures.tolist(), strict=True)):
        if c != 0.0 or not length > 0.0 or length <= best_len:
            continue
        rx, ry = x - ax, y - ay
        along = rx * ux + ry * uy
        if (abs(rx * uy - ry * ux) < off_line and abs(math.remainder(h - course, 2.0 * math.pi)) < 1e-9
                and along >= -1e-6 and along + length <= leg_m + 1e-6):
            best, best_len = i, length
    return best


def fanned_path(original: Path, waypoints: np.ndarray, fanned: np.ndarray, radius_m: float) -> tuple[Path, Path]:
    """The smoothed ``fanned`` route (``waypoints`` with a new tail), and the part of it
    whose clearance is to be checked.

    The fanned route keeps a head ``waypoints[:k+1]``: where ``original`` (the smoothed
    ``waypoints``) has a straight piece on the head's last leg, the path is that original
    up to the piece's middle, then the smoothing of the rest of the fanned route from
    there; so only the new tail is smoothed and to be checked (the head's length is checked
    first: it needs no smoothing). Otherwise the whole fanned route is smoothed and to be checked.
    """
    k = len(fanned) - 3  # index of the last head waypoint
    if k >= 1:  # (a few points: in scalar maths, numpy's arithmetic where it makes the path)
        a, b = fanned[k - 1], fanned[k]
        leg = b - a
        leg_m = math.sqrt(leg.dot(leg))  # (np.linalg.norm's, without its overhead)
        ux, uy = (leg / leg_m).tolist()
        i = _longest_piece_on(original, a.tolist(), (ux, uy), leg_m)
        if i is not None:
            half = 0.5 * float(original.lengths[i])
            sx, sy = original.starts[i].tolist()
            pivot = (sx + half * ux, sy + half * uy)
            # the head is the original only if it is as long as the route up to the pivot
            # (not so where the original made up a length mismatch before the pivot): known
            # before the tail is smoothed
            head = math.fsum(original.lengths[:i].tolist()) + half
            head_route = float(planar_norm(fanned[1:k] - fanned[:k - 1]).sum()) + math.dist(pivot, a.tolist())
            if abs(head - head_route) <= 1e-6 * max(head_route, radius_m):
                rest = fanned[k:].tolist()  # the head's last point, the fix, the target
                tail = smooth(np.array([pivot, *rest]), radius_m)
                expect = math.dist(rest[0], pivot) + math.dist(rest[0], rest[1]) + math.dist(rest[1], rest[2])
                (tx, ty), (px, py) = tail.starts[0].tolist(), pivot
                # (np.allclose's test)
                if (abs(tx - px) <= 1e-6 + 1e-5 * abs(px) and abs(ty - py) <= 1e-6 + 1e-5 * abs(py)
                        and abs(tail.length_m - expect) <= 1e-6 * expect
                        and abs(math.remainder(float(tail.headings[0]) - float(original.headings[i]), 2 * math.pi)) < 1e-9):
                    return Path(
                        starts=np.concatenate([original.starts[:i + 1], tail.starts]),
                        headings=np.concatenate([original.headings[:i + 1], tail.headings]),
                        lengths=np.concatenate([original.lengths[:i], [half], tail.lengths]),
                        curvatures=np.concatenate([original.curvatures[:i + 1], tail.curvatures]),
                    ), tail
    path = smooth(fanned, radius_m)
    return path, path


def _clear_each(groups: Sequence[Sequence[Path]], clear: Callable[[Path], bool]) -> list[list[bool]]:
    """``clear`` of each path of each group, checking many at once: all together first (one
    check instead of many when, as most often, all are clear), then each group of a set
    that is not, then each path of a group that is not."""
    def each(parts: Sequence[Path]) -> list[bool]:
        if len(parts) > 1 and clear(Path.joined(parts)):
            return [True] * len(parts)
        return [clear(p) for p in parts]

    full = [g for g in groups if g]
    if len(full) > 1 and clear(Path.joined([p for g in full for p in g])):
        return [[True] * len(g) for g in groups]
    return [each(g) for g in groups]


@dataclass(frozen=True, eq=False)
class _FanDraft:
    """A coalition's fan before its clearance check: the courses, each member's own path,
    and per member ``None`` (no fanned route) or ``(waypoints, path, part to check)``."""

    courses: np.ndarray
    owns: list[Path]
    fanned: list[tuple[np.ndarray, Path, Path] | None]

    @property
    def parts(self) -> list[Path]:
        return [f[2] for f in self.fanned if f is not None]


def _fan_draft(scenario: Scenario, members: list[VehiclePlan]) -> _FanDraft | None:
    """The coalition's fanned routes and paths, not yet checked; ``None`` if it needs no fan."""
    routes = [vp.route for vp in members]
    legs = [r.waypoints[-1] - r.waypoints[-2] for r in routes]
    courses = fan_courses(np.array([math.atan2(float(d[1]), float(d[0])) for d in legs]))
    if courses is None:
        return None
    last_leg = min(math.sqrt(d.dot(d)) for d in legs)  # (np.linalg.norm's, without its overhead)
    fanned, owns = [], []
    for vp, route, c in zip(members, routes, courses, strict=True):
        radius = vp.vehicle.turn_radius()
        w = fanned_waypoints(route.waypoints, float(c),
                             fan_radius_m(scenario.separation, radius, last_leg))
        own = vp.path if vp.elongation_m == 0 else smooth(route.waypoints, radius)
        owns.append(own)
        fanned.append(None if w is None else (w, *fanned_path(own, route.waypoints, w, radius)))
    return _FanDraft(courses, owns, fanned)


def _fan_coalition(
    scenario: Scenario, members: list[VehiclePlan], windows: Mapping[int, tuple[float, float]],
    draft: _FanDraft, clear: Sequence[bool], costs: Sequence[float] | None,
) -> tuple[list[VehiclePlan], float, Fan] | None:
    """The coalition with its approach fanned (``draft``, whose parts to check are
    ``clear`` or not) and re-timed, or ``None`` if none fits (keep-outs, area, elongation).
    ``costs`` are the fanned routes' Eq. 2 costs, as ``clear`` one per part (without them a
    route keeps its cost)."""
    routes = [vp.route for vp in members]
    courses, owns, fanned = draft.courses, draft.owns, draft.fanned
    base_paths, new_routes, extra = [], [], {}
    parts = iter(zip(clear, costs if costs is not None else [None] * len(clear), strict=True))
    for vp, route, own, f in zip(members, routes, owns, fanned, strict=True):
        ok, cost = next(parts) if f is not None else (False, None)
        if not ok:  # this member keeps its own last leg
            base_paths.append(own)
            new_routes.append(route)
            continue
        w, path = f[:2]
        length = float(planar_norm(w[1:] - w[:-1]).sum())
        cost = route.cost if cost is None else cost
        new_routes.append(replace(route, waypoints=w, length_m=length, cost=cost))
        base_paths.append(path)
        extra[vp.id] = length - route.length_m
    if not extra:
        return None
    lengths = np.array([p.length_m for p in base_paths])
    lo = np.array([windows[vp.id][0] for vp in members])
    hi = np.array([windows[vp.id][1] for vp in members])
    tot, elongation = elongated_tot(lengths, lo, hi)
    tot = float(tot)
    keepouts = None
    out = []
    for vp, route, path, e in zip(members, new_routes, base_paths, elongation.tolist(), strict=True):
        if e > 1e-6:
            if keepouts is None:
                keepouts = [(t.x, t.y, t.radius_m) for t in scenario.threats if t.radius_m > 0]
            try:
                path = elongate(path, e, vp.vehicle.turn_radius(), keepouts, scenario.area_m)
            except ValueError:
                return None
        out.append(replace(vp, route=route, path=path, speed_mps=path.length_m / tot,
                           arrival_s=tot, elongation_m=float(e) if e > 1e-6 else 0.0))
    fan = Fan(members[0].target_id, {vp.id: _course((math.cos(c), math.sin(c)))
                                     for vp, c in zip(out, courses, strict=True)
                                     if vp.id in extra}, extra)
    return out, tot, fan


# --------------------------------------------------------------------------- by design


def trajectories_of(vehicles: Sequence[VehiclePlan], altitudes: Mapping[int, float] | None = None,
                    default_altitude_m: float = 0.0) -> list[Trajectory]:
    """The assigned vehicles' planned trajectories (spares fly no mission)."""
    out = []
    for vp in vehicles:
        if vp.target_id is None or vp.path is None or not vp.speed_mps:
            continue
        alt = (altitudes or {}).get(vp.id, vp.altitude_m if vp.altitude_m is not None else default_altitude_m)
        out.append(Trajectory(vp.id, vp.path, float(vp.speed_mps), float(alt),
                              vp.vehicle.turn_radius() + LOITER_ROUNDING_M))
    return out


@dataclass(frozen=True)
class Separated:
    """A plan separated by design: its vehicles (with their layers; fanned ones re-routed
    and re-timed), coalitions (re-timed), the report, how much the objective changed (the
    fanned routes' cost and elongation), and the milliseconds it took."""

    vehicles: tuple[VehiclePlan, ...]
    coalitions: tuple[CoalitionPlan, ...]
    report: SeparationReport
    objective_change: float
    elapsed_ms: float


def separate(
    scenario: Scenario,
    vehicles: tuple[VehiclePlan, ...],
    coalitions: tuple[CoalitionPlan, ...],
    windows: Mapping[int, tuple[float, float]],
    clear: Callable[[Path], bool],
    *,
    route_costs: Callable[[list[np.ndarray]], Sequence[float]] | None = None,
    allow_conflicts: bool = False,
) -> Separated:
    """Separate a plan by design: approach fans, then altitude layers, then the 4D check.

    ``windows`` are the planning windows ``(lo, hi)`` per vehicle id (the re-timing of a
    fanned coalition uses them as the assignment did), ``clear`` tells whether a path stays
    out of the keep-outs and inside the area, ``route_costs`` gives the Eq. 2 costs of
    fanned routes' waypoints (all of a plan's in one call). Raises :class:`SeparationError` naming a pair that no layer
    separates, unless ``allow_conflicts``.
    """
    t0 = time.perf_counter()
    sep = scenario.separation
    by_id = {vp.id: vp for vp in vehicles}
    coalitions = tuple(coalitions)
    fans = []
    # every coalition's fanned routes first, so that their clearance is checked at once
    drafts = []
    for ci, c in enumerate(coalitions):
        members = [by_id[v] for v in c.vehicle_ids]
        draft = _fan_draft(scenario, members)
        if draft is not None:
            drafts.append((ci, c, members, draft))
    cleared = _clear_each([d[3].parts for d in drafts], clear)
    fanned_routes = [[f[0] for f in d[3].fanned if f is not None] for d in drafts]
    costs: list[Sequence[float] | None] = [None] * len(drafts)
    if route_costs is not None and any(fanned_routes):
        flat = iter(route_costs([w for ws in fanned_routes for w in ws]))
        costs = [[next(flat) for _ in ws] for ws in fanned_routes]
    for (ci, c, members, draft), ok, cost in zip(drafts, cleared, costs, strict=True):
        fanned = _fan_coalition(scenario, members, windows, draft, ok, cost)
        if fanned is None:
            continue
        new, tot, fan = fanned
        by_id.update({vp.id: vp for vp in new})
        coalitions = coalitions[:ci] + (replace(c, tot_s=tot),) + coalitions[ci + 1:]
        fans.append(fan)
    per_m = scenario.weights.length / 1000.0  # lambda_2 per metre, as the assignment prices elongation
    change = sum((by_id[vp.id].route.cost - vp.route.cost) + per_m * (by_id[vp.id].elongation_m - vp.elongation_m)
                 for vp in vehicles if vp.route is not None and by_id[vp.id] is not vp)
    vehicles = tuple(by_id[vp.id] for vp in vehicles)
    trajs = trajectories_of(vehicles, default_altitude_m=scenario.altitude_m)
    ca = closest_approaches(trajs, exact_below_m=EXACT_WITHIN_MINIMA * sep.horizontal_m)
    ca = with_holds(ca, *hold_circles(trajs, [by_id[tr.vehicle_id].vehicle.turn_radius() for tr in trajs]))
    close = ca.horizontal_m < sep.horizontal_m
    layer, failed = altitude_layers(len(trajs), ca.pairs[close], ca.horizontal_m[close],
                                    sep.max_layers, allow_conflicts)
    altitudes = {tr.vehicle_id: scenario.altitude_m + int(lay) * sep.layer_step_m
                 for tr, lay in zip(trajs, layer.tolist(), strict=True)}
    trajs = [Trajectory(tr.vehicle_id, tr.path, tr.speed_mps, altitudes[tr.vehicle_id], tr.loiter_radius_m)
             for tr in trajs]
    rep = report(trajs, sep, ca, fans=tuple(fans))
    if failed is not None and not allow_conflicts:
        a, b = trajs[failed[0]].vehicle_id, trajs[failed[1]].vehicle_id
        k = int(np.flatnonzero((rep.table.vehicles == sorted((a, b))).all(axis=1))[0])
        p = rep.table.pair(k)
        p = replace(p, vertical_m=0.0)  # they would have to share a layer
        raise SeparationError(
            p.vehicles,
            f"{p.describe()}, closer than the minimum {sep.horizontal_m:g} m / {sep.vertical_m:g} m, "
            f"and no altitude layer of the {sep.max_layers} allowed separates them within their "
            "speed windows (--allow-conflicts accepts the plan)")
    if rep.conflicts:
        rep = replace(rep, conflicts_accepted=True)
    vehicles = tuple(replace(vp, altitude_m=altitudes.get(vp.id, scenario.altitude_m)) for vp in vehicles)
    return Separated(vehicles, coalitions, rep, float(change), (time.perf_counter() - t0) * 1e3)


# --------------------------------------------------------------------------- in flight


@dataclass(frozen=True)
class Closest:
    """The closest pair at an instant, or over a flight: distances, margin, when and where."""

    vehicles: tuple[int, int]
    horizontal_m: float
    vertical_m: float
    margin: float
    t_s: float | None = None
    at_en: tuple[float, float] | None = None

    @property
    def separated(self) -> bool:
        return self.margin >= 1.0 - 1e-9

    def to_dict(self) -> dict:
        d = {"vehicles": list(self.vehicles), "horizontal_m": round(self.horizontal_m, 1),
             "vertical_m": round(self.vertical_m, 1), "margin": round(self.margin, 3)}
        if self.t_s is not None:
            d["t_s"] = round(self.t_s, 2)
        if self.at_en is not None:
            d["at"] = [round(self.at_en[0], 1), round(self.at_en[1], 1)]
        return d


def current(positions_enu: Mapping[int, Sequence[float]], minimum: Separation) -> Closest | None:
    """The pair with the smallest margin among vehicles at ``positions_enu`` (vehicle id ->
    east, north, up in metres, one instant); ``None`` for fewer than two vehicles."""
    ids = sorted(positions_enu)
    if len(ids) < 2:
        return None
    p = np.array([positions_enu[i] for i in ids], dtype=float).reshape(len(ids), 3)
    iu, ju = _upper_pairs(len(ids))
    h = np.linalg.norm(p[iu, :2] - p[ju, :2], axis=1)
    v = np.abs(p[iu, 2] - p[ju, 2])
    mg = margin(h, v, minimum)
    k = int(np.lexsort((h, mg))[0])
    mid = 0.5 * (p[iu[k], :2] + p[ju[k], :2])
    return Closest((ids[iu[k]], ids[ju[k]]), float(h[k]), float(v[k]), float(mg[k]),
                   at_en=(float(mid[0]), float(mid[1])))


def flown_minimum(tracks: Mapping[int, tuple[Sequence[float], Sequence[Sequence[float]]]],
                  minimum: Separation, dt: float = 0.2) -> Closest | None:
    """The smallest separation margin actually flown, from timestamped tracks (telemetry).

    ``tracks`` maps a vehicle id to ``(times_s, positions)``: increasing times in one
    clock, positions ``(n, 3)`` east, north, up in metres. Every track is interpolated
    linearly onto one grid of step ``dt`` and a pair is compared only while both are
    tracked. Returns the worst instant of the worst pair (``t_s`` in the tracks' clock), or
    ``None`` when no two tracks overlap in time.
    """
    ids = sorted(i for i, (t, _) in tracks.items() if len(t) >= 1)
    if len(ids) < 2:
        return None
    ts = [np.asarray(tracks[i][0], dtype=float) for i in ids]
    ps = [np.asarray(tracks[i][1], dtype=float).reshape(-1, 3) for i in ids]
    lo, hi = min(t[0] for t in ts), max(t[-1] for t in ts)
    grid = np.unique(np.concatenate([np.arange(lo, hi, dt), [hi], *ts]))
    xyz = np.full((len(ids), grid.size, 3), np.nan)
    for n, (t, p) in enumerate(zip(ts, ps, strict=True)):
        inside = (grid >= t[0]) & (grid <= t[-1])
        for c in range(3):
            xyz[n, inside, c] = np.interp(grid[inside], t, p[:, c])
    best: Closest | None = None
    for a, b in zip(*_upper_pairs(len(ids)), strict=True):
        both = ~(np.isnan(xyz[a, :, 0]) | np.isnan(xyz[b, :, 0]))
        if not both.any():
            continue
        h = np.linalg.norm(xyz[a, both, :2] - xyz[b, both, :2], axis=1)
        v = np.abs(xyz[a, both, 2] - xyz[b, both, 2])
        mg = margin(h, v, minimum)
        k = int(np.lexsort((h, mg))[0])
        if best is None or (mg[k], h[k]) < (best.margin, best.horizontal_m):
            g = grid[both][k]
            mid = 0.5 * (xyz[a, both][k, :2] + xyz[b, both][k, :2])
            best = Closest((ids[a], ids[b]), float(h[k]), float(v[k]), float(mg[k]), float(g),
                           (float(mid[0]), float(mid[1])))
    return best
