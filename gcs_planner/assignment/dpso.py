"""Discrete particle swarm optimisation of coalitions and routes (Section 3.2, Eq. 14-16).

A particle is, per vehicle, a *label* (its target, or the spare label ``T``) and the index
of the route it flies. Every particle holds the same multiset of labels (``required[t]``
copies of each target, the rest spare), so the coalition sizes are right by construction:
positions are permutations of that multiset, and the operators are transpositions, which
keep it. That is the swap-sequence reading of Eq. 14-15 (Clerc's discrete PSO):

- ``p - x`` is a sequence of transpositions turning ``x`` into ``p``;
- ``r (x) v`` ("multiplication intercepting") keeps each transposition with probability r;
- ``(+)`` applies one sequence after another, and ``x + v`` applies it to the position.

The inertia term ``w (x) V`` is replaced by random transpositions with rate ``w`` (the
usual discrete reading: the previous velocity of a permutation carries no useful
direction, but fresh random swaps keep the swarm exploring). Route indices follow the
labels: a vehicle that takes its label from an attractor takes that attractor's route too,
and routes mutate at a small rate.

A particle can still put a vehicle on a target it has no route to. The paper values it
infinite; here it is repaired instead, by a vectorised pass of label swaps that give both
vehicles a target they reach, and a missing route index is replaced by the cheapest
existing one. Evaluation is ``evaluate_swarm`` over the whole swarm in one pass (Eq. 16).

Two memetic (Lamarckian) steps write their results back into the swarm:

- route polish: every particle's coalitions get their best route choice (all ``K**m``
  choices of each coalition, vectorised over the swarm), so the swarm searches the
  coalitions and the routes follow exactly;
- local search (:func:`local_search`: member swaps between coalitions, spare in/out,
  then 3-cycles) on each new global best and on the best few personal bests improved in
  an iteration.

On stagnation the swarm is scattered again (keeping the global best) a set number of
times, then the search stops; it also stops at an iteration cap. It stops early, by proof,
once the global best meets a lower bound (within :data:`PROOF_GAP`): first a Hungarian
one (:func:`lower_bound`), then, when the first polished best does not meet that, the LP
relaxation of the coalition formulation by column generation (:func:`lp_bound`), whose
vehicle prices give a Lagrangian bound valid for any prices. When the LP proves nothing,
the Hungarian assignments at the TOTs its prices and its fractional optimum choose join
the swarm as particles (:func:`assign_at_tots`): they change many coalitions' TOTs at once.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..timing import elongated_tot
from .table import (
    Assignment,
    CandidateTable,
    check_feasible,
    evaluate,
    evaluate_swarm,
    greedy_assignment,
    slot_assignment,
)

#: Relative gap within which a best that meets the lower bound counts as proven optimal
#: (the MILP's ``mip_rel_gap``).
PROOF_GAP = 1e-9


@dataclass(frozen=True)
class DPSOParams:
    """Swarm settings. ``w``, ``c1`` and ``c2`` are the weights of Eq. 14 read as rates."""

    n_particles: int = 30
    max_iter: int = 200
    stall_iter: int = 10  # stop after this many iterations without a better global best
    w: float = 0.5  # expected random transpositions per particle per iteration
    c1: float = 0.4  # keep-probability of each transposition towards the personal best
    c2: float = 0.4  # ... towards the global best
    route_mutation: float = 0.05  # per vehicle and iteration
    route_polish: bool = True  # best route choice per coalition for every particle
    local_search: bool = True  # swap local search on each new global best ...
    ls_per_iter: int = 4  # ... and on this many of the personal bests improved per iteration
    restarts: int = 5  # on stagnation, scatter the swarm again (keeping the global best)
    reassign: bool = True  # on a new best, re-solve the assignment at its TOTs (:func:`reassign`)
    proven_stall_iter: int = 0  # quiet iterations still run once the best reaches the lower bound (an optimum)
    lp_bound: bool = True  # after the first swarm, tighten the bound by the LP relaxation (:func:`lp_bound`)
    lp_rounds: int = 60  # column-generation rounds allowed for it
    lagrangian_starts: int = 16  # if it proves nothing, particles from the TOTs its prices choose


#: the default settings (frozen: shared by every call that gives none)
_DEFAULT_PARAMS = DPSOParams()


@lru_cache(maxsize=64)
def _combos(k: int, m: int) -> np.ndarray:
    """All ``k**m`` route choices of an m-member coalition, shape ``(k**m, m)``."""
    return np.array(list(itertools.product(range(k), repeat=m)), dtype=int).reshape(-1, m)


class TotTable:
    """Per target, every vehicle's best route value at each candidate TOT, looked up later.

    The optimal TOT of a coalition is one of its members' ``L / vmax`` (see
    :func:`coalition_best_routes`), so the candidate TOTs of target j are all the
    ``L / vmax`` of its routes (``times[j]``, sorted); ``value[j][q, v]`` is vehicle v's best
    ``cost + elongation`` at TOT ``times[j][q]`` (:func:`_member_values`, ``inf`` when no
    route arrives by then) and ``route[j][q, v]`` the route that gives it. A coalition's
    value is then ``min_q sum_v value[j][q, v]``: exact, and a table lookup.
    """

    def __init__(self, table: CandidateTable) -> None:
        self.times: list[np.ndarray] = []
        self.value: list[np.ndarray] = []
        self.route: list[np.ndarray] = []
        n_v, n_t, n_k = table.shape
        # per target, (K, V) arrays (route-major: numpy is slow over a short trailing axis)
        length_all = np.ascontiguousarray(table.length_m.transpose(1, 2, 0))  # (T, K, V), inf: no route
        cost_all = np.ascontiguousarray(table.cost.transpose(1, 2, 0))
        fast_all = length_all / table.v_max  # each route's earliest arrival
        # each target's distinct arrival times, sorted (np.unique for all targets at once)
        times = np.sort(fast_all.reshape(n_t, -1), axis=1)
        first = np.isfinite(times)
        first[:, 1:] &= times[:, 1:] != times[:, :-1]
        for j in range(n_t):
            t = times[j][first[j]]
            fast = fast_all[j]  # (K, V)
            elong = np.maximum(0.0, t[:, None] * table.v_min - length_all[j][:, None, :])  # (K, Q, V)
            f = cost_all[j][:, None, :] + table.elongation_cost_per_m * elong
            f = np.where(fast[:, None, :] > t[:, None], np.inf, f)  # no route, or it cannot arrive by then
            value = f.min(axis=0)
            best = np.full(value.shape, n_k - 1)  # the first route at the minimum (argmin, also slow here)
            for r in range(n_k - 2, -1, -1):
                best[f[r] == value] = r
            self.times.append(t)
            self.route.append(best)
            self.value.append(value)
        self._n_v = n_v

    @cached_property
    def stacked(self) -> np.ndarray:
        """``value`` of every target padded to one ``(T, Q, V)`` array (``inf`` past a target's TOTs)."""
        n_q = max((len(t) for t in self.times), default=0)
        stacked = np.full((len(self.value), n_q, self._n_v), np.inf)
        for j, val in enumerate(self.value):
            stacked[j, : len(val)] = val
        return stacked

    def coalitions(self, j: int, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values ``(N,)`` and routes ``(N, m)`` of the coalitions ``members`` ``(N, m)`` of target j."""
        val = self.value[j]
        if len(val) == 0:
            return np.full(len(members), np.inf), np.zeros(members.shape, int)
        total = val[:, members].sum(axis=2)  # (Q, N)
        q = total.argmin(axis=0)
        rows = np.arange(len(members))
        return total[q, rows], self.route[j][q[:, None], members]

    def replacements(self, j: int, members: np.ndarray) -> np.ndarray:
        """:func:`replacement_values` by lookup: ``[i, b]`` = members with member i replaced by b."""
        val = self.value[j]  # (Q, V)
        m = len(members)
        if len(val) == 0:
            return np.full((m, val.shape[1]), np.inf)
        mine = val[:, members]  # (Q, m)
        bad = ~np.isfinite(mine)
        finite_sum = np.where(bad, 0.0, mine).sum(axis=1)
        n_bad = bad.sum(axis=1)
        others = np.where(n_bad[:, None] - bad > 0, np.inf, finite_sum[:, None] - np.where(bad, 0.0, mine))
        out = (others[:, :, None] + val[:, None, :]).min(axis=0)  # (m, V)
        out[:, members] = np.inf
        return out


def coalition_best_routes(
    table: CandidateTable, j: int, members: np.ndarray, method: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Best route choice for many candidate coalitions of target ``j``.

    ``members`` has shape ``(N, m)``; vectorised over N. ``enumerate`` values every one
    of the ``K**m`` route choices with the elongated TOT (Eq. 9-13 plus elongation);
    ``scan`` uses that for a fixed TOT T each member picks its best route arriving by T
    on its own, and the optimal T is one of the members' ``L / vmax``, so it scans those
    ``m K`` candidates (``m**2 K**2`` terms instead of ``m K**m``); ``auto`` takes the
    cheaper. Returns the values ``(N,)`` (``inf`` where no choice exists) and the routes
    ``(N, m)``.
    """
    members = np.asarray(members, dtype=int)
    n, m = members.shape
    k = table.shape[2]
    if method == "scan" or (method == "auto" and m * k * k < k**m):
        length = table.length_m[members, j]  # (N, m, K)
        fast = length / table.v_max[members][..., None]
        tot = fast.reshape(n, 1, m * k).transpose(0, 2, 1)[..., None]  # (N, Q, 1, 1)
        ok = np.isfinite(length)[:, None] & (fast[:, None] <= tot) & np.isfinite(tot)
        with np.errstate(invalid="ignore"):
            elong = np.maximum(0.0, tot * table.v_min[members][:, None, :, None] - length[:, None])
            f = np.where(ok, table.cost[members, j][:, None] + table.elongation_cost_per_m * elong, np.inf)
        route = np.argmin(f, axis=3)  # (N, Q, m)
        value = np.take_along_axis(f, route[..., None], axis=3)[..., 0].sum(axis=2)  # (N, Q)
        best = np.argmin(value, axis=1)
        rows = np.arange(n)
        return value[rows, best], route[rows, best]
    combos = _combos(k, m)  # (C, m)
    mem = members[:, None, :]
    lengths = table.length_m[mem, j, combos[None]]  # (N, C, m)
    costs = table.cost[mem, j, combos[None]].sum(axis=2)
    with np.errstate(invalid="ignore"):
        _, elong = elongated_tot(lengths, table.v_min[mem], table.v_max[mem])
        value = costs + table.elongation_cost_per_m * elong.sum(axis=2)
    value = np.where(np.isfinite(value), value, np.inf)
    best = np.argmin(value, axis=1)
    return value[np.arange(n), best], combos[best]


def _member_values(table: CandidateTable, j: int, vehicles: np.ndarray, tot: np.ndarray) -> np.ndarray:
    """Each vehicle's best route value on target ``j`` for a given coalition TOT.

    ``tot`` has shape ``(A,)``; returns ``(A, len(vehicles))``: the cheapest
    ``cost + elongation_cost_per_m * max(0, T vmin - L)`` over the vehicle's routes that
    can arrive by T (``L / vmax <= T``), ``inf`` if none can.
    """
    length = table.length_m[vehicles, j]  # (n, K)
    fast = length / table.v_max[vehicles, None]
    ok = np.isfinite(length)[None] & (fast[None] <= tot[:, None, None]) & np.isfinite(tot)[:, None, None]
    with np.errstate(invalid="ignore"):
        elong = np.maximum(0.0, tot[:, None, None] * table.v_min[vehicles, None][None] - length[None])
        f = table.cost[vehicles, j][None] + table.elongation_cost_per_m * elong
    return np.where(ok, f, np.inf).min(axis=2)


def replacement_values(table: CandidateTable, j: int, members: np.ndarray) -> np.ndarray:
    """``[i, b]``: the best value of coalition ``members`` of target j with member i replaced by b.

    Exact like :func:`coalition_best_routes` but without enumerating ``K**m`` route
    choices: for a fixed TOT T every member picks its best route on its own, and the
    optimal T is one of the members' ``L / vmax``, so it suffices to scan those
    candidate times (the other members' and b's). ``inf`` where b is already a member or
    no route choice exists. Shape ``(m, V)``.
    """
    members = np.asarray(members, dtype=int)
    m = len(members)
    n_v = table.shape[0]
    everyone = np.arange(n_v)
    length = table.length_m[:, j]  # (V, K)
    fast_all = length / table.v_max[:, None]
    # b's own best value when b sets the TOT, T = one of b's L / vmax: (V, K)
    with np.errstate(invalid="ignore"):
        elong = np.maximum(0.0, fast_all[:, :, None] * table.v_min[:, None, None] - length[:, None, :])
        f = table.cost[:, j][:, None, :] + table.elongation_cost_per_m * elong  # [b, T, route]
    ok = np.isfinite(length)[:, None, :] & np.isfinite(fast_all)[:, :, None]
    ok &= fast_all[:, None, :] <= fast_all[:, :, None]
    own = np.where(ok, f, np.inf).min(axis=2)
    t_b = fast_all.ravel()  # (V * K,)
    out = np.empty((m, n_v))
    for i in range(m):
        others = np.delete(members, i)
        if len(others) == 0:
            out[i] = own.min(axis=1)
            continue
        # the TOT set by one of the others: G(T) + b's best at T
        t_o = fast_all[others].ravel()
        g_o = _member_values(table, j, others, t_o).sum(axis=1)
        via_o = (g_o[:, None] + _member_values(table, j, everyone, t_o)).min(axis=0)
        # the TOT set by b itself: b's best there + G(T)
        g_b = _member_values(table, j, others, t_b).sum(axis=1).reshape(n_v, -1)
        via_b = (g_b + own).min(axis=1)
        out[i] = np.minimum(via_o, via_b)
    out = np.where(np.isfinite(out), out, np.inf)
    out[:, members] = np.inf
    return out


def reassign(
    table: CandidateTable, tots: TotTable, target: np.ndarray, route: np.ndarray, span: int = 4
) -> tuple[np.ndarray, np.ndarray, float]:
    """Re-solve who serves which target with every TOT fixed, exactly, and move the TOTs.

    With target j's TOT fixed at T_j each vehicle's best value there is known
    (``tots.value``), so the best assignment for those TOTs is a linear assignment of
    vehicles to coalition slots (Hungarian method): it makes any chain of exchanges at
    once, which swaps and 3-cycles cannot. Starting from the TOTs of ``target``, each
    target's TOT is then moved to each of its ``span`` neighbouring candidate times
    either way, keeping a move when the assignment improves. Returns the best
    ``(target, route, value)`` found, its routes chosen per coalition afterwards.
    """
    n_v, n_t, _ = table.shape
    req = np.asarray(table.required, dtype=int)
    slots = np.repeat(np.arange(n_t), req)
    start = evaluate(table, target, route, "dpso")
    q = np.array([min(int(np.searchsorted(tots.times[j], start.tot_s[j] * (1 - 1e-12))),
                      max(len(tots.times[j]) - 1, 0)) for j in range(n_t)])
    big = 1e6 * (1.0 + float(np.nanmax(np.where(np.isfinite(table.cost), np.abs(table.cost), 0.0))))

    def rows(j: int, qj: int) -> np.ndarray:
        v = tots.value[j][qj] if len(tots.value[j]) else np.full(n_v, np.inf)
        return np.where(np.isfinite(v), v, big)

    blocks = [rows(j, q[j]) for j in range(n_t)]

    def solve(blocks: list[np.ndarray]) -> tuple[float, np.ndarray]:
        c = np.vstack([np.repeat(b[None], m, axis=0) for b, m in zip(blocks, req, strict=True)])
        r, col = linear_sum_assignment(c)
        t = np.full(n_v, -1)
        t[col] = slots[r]
        return float(c[r, col].sum()), t

    best_v, best_t = solve(blocks)
    for j in range(n_t):
        if req[j] == 0:
            continue
        for d in [*range(1, span + 1), *range(-1, -span - 1, -1)]:
            qj = q[j] + d
            if not 0 <= qj < len(tots.times[j]):
                continue
            trial = list(blocks)
            trial[j] = rows(j, qj)
            v, t = solve(trial)
            if v < best_v - 1e-12 * abs(best_v):
                best_v, best_t, blocks, q[j] = v, t, trial, qj
    out_r = np.full(n_v, -1)
    for j in range(n_t):
        members = np.flatnonzero(best_t == j)
        if len(members):
            _, rt = tots.coalitions(j, members[None])
            out_r[members] = rt[0]
    value = float(evaluate_swarm(table, best_t[None], out_r[None])[0])
    return best_t, out_r, value


def _best_cycle(d: np.ndarray) -> tuple[float, tuple[int, int, int]]:
    """The cheapest 3-cycle ``D[a, b] + D[b, c] + D[c, a]``.

    A cycle sums to less than 0 only if one of its steps does, and a cycle can start at
    any of its steps: so only the negative ``D[a, b]`` are tried as first steps, each with
    every ``c`` at once. Returns ``(inf, (0, 0, 0))`` when no step is negative.
    """
    a, b = np.nonzero(d < 0)
    if len(a) == 0:
        return np.inf, (0, 0, 0)
    with np.errstate(invalid="ignore"):  # inf + -inf: no move (an infeasible coalition)
        cyc = d[a, b][:, None] + d[b, :] + d[:, a].T
    cyc[np.isnan(cyc)] = np.inf
    i = int(np.argmin(cyc))
    p, c = np.unravel_index(i, cyc.shape)
    return float(cyc.flat[i]), (int(a[p]), int(b[p]), int(c))


def local_search(
    table: CandidateTable,
    target: np.ndarray,
    route: np.ndarray,
    max_moves: int = 200,
    cycles: bool = True,
    tots: TotTable | None = None,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Steepest descent over member swaps and 3-cycles, with the best routes of every coalition.

    A move replaces member ``a`` of one coalition by vehicle ``b``: a spare (spare-in/out)
    or a member of another coalition (a pairwise swap, both coalitions change). All moves
    are valued at once from the one-member replacement values
    (:func:`replacement_values`), each changed coalition at its best route choice, and the
    best improving one is applied until none is left. When no swap improves, cyclic
    exchanges of three vehicles in three different coalitions (or spares) are tried
    (``cycles``). ``tots`` (built from the table when not given) makes each valuation a
    lookup. Returns ``(target, route, moves applied, coalitions valued)``.
    """
    tots = tots or TotTable(table)
    target = np.array(target, dtype=int)
    route = np.array(route, dtype=int)
    n_v, n_t, _ = table.shape
    value_of = np.zeros(n_v)  # per vehicle: the value of its coalition (0 for spares)
    replaced = np.full((n_v, n_v), np.inf)  # [a, b]: a's coalition with a replaced by b
    valued = 0

    def refresh(j: int) -> None:
        """Best routes of coalition j and the values of all its one-member replacements."""
        nonlocal valued
        members = (target == j).nonzero()[0]
        m = len(members)
        if m == 0:
            return
        val, best = tots.coalitions(j, members[None])
        route[members] = best[0]
        value_of[members] = val[0]
        replaced[members] = tots.replacements(j, members)
        valued += 1 + m * n_v

    for j in range(n_t):
        refresh(j)
    moves = 0
    while moves < max_moves:
        tol = -1e-9 * max(1.0, float(value_of.sum()))
        # D[x, y]: change of x's coalition when y takes x's place (0 for a spare x)
        with np.errstate(invalid="ignore"):  # inf - inf, inf + -inf: no move (an infeasible coalition)
            d = np.where((target >= 0)[:, None], replaced - value_of[:, None], 0.0)
            d = np.where(np.isnan(d), np.inf, d)
            pair = d + d.T  # a and b trade places (b spare: spare in/out)
        pair[np.isnan(pair)] = np.inf
        a, b = np.unravel_index(int(pair.argmin()), pair.shape)
        if pair[a, b] < tol:
            moved = [a, b]
            target[a], target[b] = target[b], target[a]
        elif cycles:
            c3, (a, b, c) = _best_cycle(d)
            if not c3 < tol:
                break
            moved = [a, b, c]  # b takes a's place, c takes b's, a takes c's
            target[a], target[b], target[c] = target[c], target[a], target[b]
        else:
            break
        moves += 1
        changed = {int(target[v]) for v in moved} - {-1}
        value_of[moved] = 0.0
        replaced[moved] = np.inf
        for j in changed:
            refresh(j)
    route[target < 0] = -1
    return target, route, moves, valued


class _Swarm:
    """The vectorised operators over a swarm of label/route positions (Eq. 14-15)."""

    def __init__(self, table: CandidateTable, rng: np.random.Generator, tots: TotTable | None = None) -> None:
        n_v, n_t, n_k = table.shape
        self.table, self.rng = table, rng
        self.tots = tots or TotTable(table)
        self.n_v, self.spare = n_v, n_t
        exists = table.route_exists
        self.route_ok = np.ones((n_v, n_t + 1, n_k), bool)  # (V, T+1, K): the spare label has every route
        self.route_ok[:, :n_t] = exists
        self.reach = self.route_ok.any(axis=2)  # (V, T+1), spare always reachable
        #: every vehicle reaches every target: no label ever needs repair
        self.reach_all = np.count_nonzero(self.reach) == self.reach.size
        self.cheapest = np.zeros((n_v, n_t + 1), int)
        self.cheapest[:, :n_t] = np.where(exists, table.cost, np.inf).argmin(axis=2)
        self.vidx = np.arange(n_v)
        # the targets that need vehicles: (target, its first slot in the sorted label multiset, required)
        required = np.asarray(table.required, dtype=int).tolist()
        self.coalition_slots = [(j, sum(required[:j]), m) for j, m in enumerate(required) if m]

    def to_assignment(self, x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spare = x == self.spare
        return np.where(spare, -1, x), np.where(spare, -1, r)

    def from_assignment(self, target: np.ndarray, route: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spare = target < 0
        return np.where(spare, self.spare, target), np.where(spare, 0, route)

    def random_transpositions(self, x: np.ndarray, r: np.ndarray, rate: float) -> None:
        """``w (x) V``: each particle swaps the labels of two random vehicles, ``rate`` times on average."""
        p, n_v = x.shape
        rows = np.arange(p)
        rounds = int(rate) + 1
        for i in range(rounds):
            prob = min(1.0, rate - i)
            act = self.rng.random(p) < prob
            a = self.rng.integers(n_v, size=p)
            la = x[rows, a]
            keys = np.where(x != la[:, None], self.rng.random((p, n_v)), -1.0)
            b = keys.argmax(axis=1)
            act &= keys[rows, b] >= 0
            ra, rb = r[rows, a].copy(), r[rows, b].copy()
            x[rows[act], a[act]], x[rows[act], b[act]] = x[rows[act], b[act]], la[act]
            r[rows[act], a[act]], r[rows[act], b[act]] = rb[act], ra[act]

    def approach(self, x: np.ndarray, r: np.ndarray, px: np.ndarray, pr: np.ndarray, rate: float) -> None:
        """``x + rate (x) (p - x)`` in place: keep each transposition of ``p - x`` with prob. ``rate``.

        The transpositions are generated vehicle by vehicle in a random order per particle:
        vehicle ``i`` gets ``p``'s label from a vehicle ``j`` that holds it wrongly,
        preferring one that wants ``i``'s label (one swap then fixes both). All particles
        hold the same label multiset, so such a ``j`` always exists.
        """
        p, n_v = x.shape
        rows = np.arange(p)
        order = self.rng.random((p, n_v)).argsort(axis=1)
        take = self.rng.random((p, n_v)) < rate
        for s in range(n_v):
            i = order[:, s]
            xi, ti = x[rows, i], px[rows, i]
            act = take[:, s] & (xi != ti)
            if not np.count_nonzero(act):  # not act.any(), cheaper
                continue
            rs = rows[act]
            i, xi, ti = i[act], xi[act], ti[act]
            xs, ps = x[rs], px[rs]
            cand = (xs == ti[:, None]) & (xs != ps)
            score = cand * (2.0 + (ps == xi[:, None])) + 0.5 * self.rng.random(cand.shape)
            j = score.argmax(axis=1)
            x[rs, i], x[rs, j] = ti, xi
            r[rs, i] = pr[rs, i]
            fixed = x[rs, j] == px[rs, j]
            r[rs[fixed], j[fixed]] = pr[rs[fixed], j[fixed]]
        same = (x == px) & (r != pr) & (self.rng.random((p, n_v)) < rate)
        r[same] = pr[same]

    def mutate_routes(self, x: np.ndarray, r: np.ndarray, rate: float) -> None:
        """Give some vehicles a random one of the routes that exist to their target."""
        hit = self.rng.random(x.shape) < rate
        if np.count_nonzero(hit):  # hit.any(), cheaper
            ok = self.route_ok[self.vidx, x]  # (P, V, K)
            keys = np.where(ok, self.rng.random(ok.shape), -1.0)
            r[hit] = keys.argmax(axis=2)[hit]

    def best_routes(self, x: np.ndarray, r: np.ndarray) -> None:
        """Give every coalition of every particle its best route choice (a vectorised local step).

        Each particle holds exactly ``required[t]`` copies of label t, so the members of
        target t form a ``(P, required[t])`` array and are valued together: in the label
        order of each particle (one stable sort), they are the ``required[t]`` after those of
        the labels before t.
        """
        rows = np.arange(len(x))[:, None]
        by_label = x.argsort(axis=1, kind="stable")
        for j, start, m in self.coalition_slots:
            members = by_label[:, start : start + m]
            _, best = self.tots.coalitions(j, members)
            r[rows, members] = best

    def repair(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Swap labels away from vehicles with no route to their target; fix route indices.

        Each round, every particle with such a vehicle ``v`` swaps its label with a
        random vehicle ``u`` such that each reaches the other's target, which lowers the
        number of bad vehicles by at least one. Returns the particles that are still
        infeasible (no such ``u``).
        """
        p, n_v = x.shape
        stuck = np.zeros(p, bool)
        for _ in range(0 if self.reach_all else n_v):
            bad = ~self.reach[self.vidx, x]
            todo = bad.any(axis=1) & ~stuck
            if not todo.any():
                break
            rs = todo.nonzero()[0]
            xs = x[rs]
            keys = np.where(bad[rs], self.rng.random((len(rs), n_v)), -1.0)
            v = np.argmax(keys, axis=1)
            lv = xs[np.arange(len(rs)), v]
            v_takes_u = self.reach[v[:, None], xs]  # v reaches u's target
            u_takes_v = self.reach[:, lv].T  # u reaches v's target
            cand = v_takes_u & u_takes_v & (xs != lv[:, None])
            keys = np.where(cand, self.rng.random(cand.shape), -1.0)
            u = np.argmax(keys, axis=1)
            ok = keys[np.arange(len(rs)), u] >= 0
            stuck[rs[~ok]] = True
            rs, v, u, lv = rs[ok], v[ok], u[ok], lv[ok]
            x[rs, v] = x[rs, u]
            x[rs, u] = lv
        wrong = ~self.route_ok[self.vidx, x, r]
        if np.count_nonzero(wrong):  # wrong.any(), cheaper
            r[wrong] = self.cheapest[self.vidx, x][wrong]
        return stuck if self.reach_all else ~self.reach[self.vidx, x].all(axis=1)


def lower_bound(table: CandidateTable) -> float:
    """A lower bound of the objective: a linear assignment of vehicles to coalition slots.

    Target j's TOT is at least ``T_j``, the ``required[j]``-th earliest arrival any vehicle
    can make there (a coalition waits for its slowest member), so a member on route r
    pays at least ``cost + elongation_cost_per_m * max(0, T_j vmin - L)``; the cheapest
    such price per (vehicle, target), assigned to the slots with the Hungarian method,
    bounds every assignment from below. An assignment that reaches it is optimal.
    """
    n_v, n_t, _ = table.shape
    req = np.asarray(table.required, dtype=int)
    slots = np.arange(n_t).repeat(req)
    if len(slots) == 0:
        return 0.0
    exists = table.route_exists
    fastest = np.where(exists, table.length_m / table.v_max[:, None, None], np.inf).min(axis=2)  # (V, T)
    t_low = np.sort(fastest, axis=0)[np.maximum(req - 1, 0), np.arange(n_t)]  # the required[j]-th earliest
    t_low = np.where((req > 0) & np.isfinite(t_low), t_low, 0.0)
    elong = np.maximum(0.0, t_low[None, :, None] * table.v_min[:, None, None] - table.length_m)
    price = np.where(exists, table.cost + table.elongation_cost_per_m * elong, np.inf).min(axis=2)
    value = slot_assignment(price[:, slots].T)[2]
    return value if np.isfinite(value) else -np.inf


def _lagrangian(tots: TotTable, required: np.ndarray, price: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The Lagrangian bound for vehicle prices ``price`` (>= 0) on "at most one target each".

    With the one-target rows priced out, each target j takes, at each candidate TOT q, its
    ``required[j]`` vehicles of least ``value + price`` (a coalition's value is additive at
    a fixed TOT, see :class:`TotTable`); the bound is the sum over targets of the best such
    choice less ``sum(price)``, below the optimum for every ``price >= 0``. Returns the
    bound, ``best[j, q]`` (the chosen coalition's priced value, ``inf`` where none) and the
    priced values ``(T, Q, V)``.
    """
    priced = tots.stacked + price
    best = np.full(priced.shape[:2], np.inf)
    for m in np.unique(required[required > 0]):
        js = np.flatnonzero(required == m)
        best[js] = np.partition(priced[js], m - 1, axis=2)[..., :m].sum(axis=2)
    active = required > 0
    return float(best[active].min(axis=1).sum() - price.sum()), best, priced


def lp_bound(
    table: CandidateTable,
    tots: TotTable,
    labels: np.ndarray,
    upper: float = np.inf,
    max_rounds: int = 60,
    per_target: int = 32,
    rel_tol: float = 1e-9,
) -> tuple[float, dict]:
    """A lower bound from the LP relaxation of the coalition formulation, by column generation.

    Columns are coalitions (a target and its ``required`` members, valued at their best TOT
    and routes); the master LP picks a convex combination per target with every vehicle used
    at most once. Its vehicle duals are prices for :func:`_lagrangian`, whose bound is valid
    whatever the LP's accuracy; the pricing step also gives, per target and candidate TOT,
    the coalition of least reduced cost (and its one-member neighbours), and those with a
    negative one join the master. It
    starts from the coalitions of ``labels`` (``(P, V)`` positions, label ``T`` = spare) and
    stops once the bound reaches ``upper`` (within ``rel_tol``: the best is then optimal),
    when no column prices out (the bound is the LP optimum) or after ``max_rounds``.
    Returns the best bound and a dict: ``rounds``, ``columns``, ``stop`` (``proven``,
    ``lp_optimal``, ``rounds`` or ``lp_failed``), ``labels`` (an integral LP optimum as a
    position, else None), ``tots`` (per round, each target's candidate TOT of least priced
    value) and ``support`` (per target, the candidate TOTs the last LP's columns use).
    """
    from scipy.optimize import linprog
    from scipy.sparse import csc_matrix

    n_v, n_t, _ = table.shape
    req = np.asarray(table.required, dtype=int)
    active = np.flatnonzero(req > 0)
    col_t: list[np.ndarray] = []
    col_m: list[np.ndarray] = []
    col_c: list[np.ndarray] = []
    col_q: list[np.ndarray] = []  # the TOT (candidate index) each column is valued at
    seen: set[bytes] = set()

    def add(j: int, members: np.ndarray, price: np.ndarray | None = None, mu: float = 0.0, tol: float = 0.0) -> int:
        """Value the coalitions ``members`` ``(N, m)`` of target j; keep the new (and pricing-out) ones."""
        members = np.unique(np.sort(members, axis=1), axis=0)
        keys = [(j, row.tobytes()) for row in members]
        new = np.array([k not in seen for k in keys], bool)
        if not new.any():
            return 0
        members = members[new]
        total = tots.value[j][:, members].sum(axis=2)  # (Q, N): the coalitions at every candidate TOT
        col_q.append(np.argmin(total, axis=0))
        value = total[col_q[-1], np.arange(len(members))]
        keep = np.isfinite(value)
        if price is not None:
            keep &= value + price[members].sum(axis=1) - mu < -tol
        seen.update(k for k, ok in zip((k for k, n in zip(keys, new, strict=True) if n), keep, strict=True) if ok)
        col_q[-1] = col_q[-1][keep]
        col_t.append(np.full(int(keep.sum()), j))
        col_m.append(members[keep])
        col_c.append(value[keep])
        return int(keep.sum())

    for j in active:
        members = np.argsort(labels != j, axis=1, kind="stable")[:, : req[j]]
        add(int(j), members[(labels[np.arange(len(labels))[:, None], members] == j).all(axis=1)])
    # and, per target and candidate TOT, its cheapest coalition (each member as if alone)
    _, best_q, priced = _lagrangian(tots, req, np.zeros(n_v))
    for j in active:
        qs = np.flatnonzero(np.isfinite(best_q[j]))
        add(int(j), np.argpartition(priced[j, qs], req[j] - 1, axis=1)[:, : req[j]])
    best = -np.inf
    scale = max(1.0, abs(upper)) if np.isfinite(upper) else 1.0
    tot_choices: dict[bytes, np.ndarray] = {}  # per round: each target's best candidate TOT at the prices
    stop = "rounds"
    rounds = 0
    res = None
    while rounds < max_rounds:
        rounds += 1
        ct, cc = np.concatenate(col_t), np.concatenate(col_c)
        n = len(cc)
        veh_rows = np.concatenate([m.ravel() for m in col_m])
        veh_cols = np.concatenate([np.repeat(np.arange(len(m)), m.shape[1]) for m in col_m])
        offsets = np.cumsum([0, *(len(m) for m in col_m)])[:-1]
        veh_cols = veh_cols + np.repeat(offsets, [m.size for m in col_m])
        a_ub = csc_matrix((np.ones(len(veh_rows)), (veh_rows, veh_cols)), shape=(n_v, n))
        row_of = np.full(n_t, -1)
        row_of[active] = np.arange(len(active))
        a_eq = csc_matrix((np.ones(n), (row_of[ct], np.arange(n))), shape=(len(active), n))
        res = linprog(cc, A_ub=a_ub, b_ub=np.ones(n_v), A_eq=a_eq, b_eq=np.ones(len(active)),
                      bounds=(0, None), method="highs", options={"presolve": False})
        if res.status != 0:
            stop = "lp_failed"
            break
        price = np.maximum(0.0, -np.asarray(res.ineqlin.marginals))
        mu = np.zeros(n_t)
        mu[active] = res.eqlin.marginals
        bound, best_q, priced = _lagrangian(tots, req, price)
        best = max(best, bound)
        choice = np.where(req > 0, np.argmin(np.where(np.isfinite(best_q), best_q, np.inf), axis=1), 0)
        tot_choices.setdefault(choice.tobytes(), choice)
        if best >= upper - rel_tol * scale:
            stop = "proven"
            break
        reduced = best_q - mu[:, None]
        added = 0
        for j in active:
            qs = np.argsort(reduced[j])[:per_target]
            qs = qs[reduced[j, qs] < -rel_tol * scale]
            if len(qs):
                # the coalition of least priced value at each TOT, and its neighbours with one member
                # replaced by the next-cheapest vehicle (more columns per round, fewer rounds)
                m = int(req[j])
                order = np.argsort(priced[j, qs], axis=1)[:, : m + 1]
                members = [order[:, :m]]
                if m < order.shape[1]:
                    members += [np.concatenate([np.delete(order[:, :m], i, axis=1), order[:, m:]], axis=1)
                                for i in range(m)]
                added += add(int(j), np.concatenate(members), price, float(mu[j]), rel_tol * scale)
        if added == 0:
            stop = "lp_optimal"
            break
    support = None
    if res is not None and res.status == 0:
        # per target, the TOTs of the columns the last LP uses
        cq = np.concatenate(col_q)
        used = res.x > 1e-9
        support = [np.unique(cq[used & (ct == j)]) for j in range(n_t)]
    labels_lp = None
    if stop == "lp_optimal" and res is not None and np.abs(res.x - np.round(res.x)).max() <= 1e-9:
        labels_lp = np.full(n_v, n_t)  # an integral LP optimum: an assignment at the bound
        for k in np.flatnonzero(res.x > 0.5):
            labels_lp[_column(col_m, int(k))] = ct[k]
    return best, {"rounds": rounds, "columns": int(sum(len(c) for c in col_c)), "stop": stop, "labels": labels_lp,
                  "tots": list(tot_choices.values()), "support": support}


def assign_at_tots(table: CandidateTable, tots: TotTable, q: np.ndarray) -> tuple[float, np.ndarray]:
    """The best assignment when target j's TOT is its candidate time ``q[j]``: a linear assignment.

    Each vehicle's value at a fixed TOT is known (:class:`TotTable`), so who serves which
    target is a Hungarian assignment of vehicles to coalition slots. Returns its value (an
    upper bound of the assignment's objective: the coalitions may do better at other TOTs)
    and the targets ``(V,)`` (-1: spare).
    """
    n_v, n_t, _ = table.shape
    req = np.asarray(table.required, dtype=int)
    slots = np.repeat(np.arange(n_t), req)
    rows, cols, value = slot_assignment(tots.stacked[slots, np.asarray(q)[slots]])  # (S, V)
    target = np.full(n_v, -1)
    target[cols] = slots[rows]
    return value, target


def _column(blocks: list[np.ndarray], k: int) -> np.ndarray:
    """Row ``k`` of the concatenation of ``blocks`` (arrays of different widths)."""
    for b in blocks:
        if k < len(b):
            return b[k]
        k -= len(b)
    raise IndexError(k)


def solve_dpso(
    table: CandidateTable, seed: int | None = 0, params: DPSOParams | None = None, **overrides: object
) -> Assignment:
    """Assign coalitions and routes with the DPSO of Section 3.2 (Eq. 14-16); deterministic per ``seed``.

    ``overrides`` set single :class:`DPSOParams` fields (``solve_dpso(t, max_iter=50)``).
    Raises :class:`InfeasibleError` naming the target when too few vehicles have routes.
    ``stats`` gives ``iterations``, ``evaluations`` (assignments valued by
    ``evaluate_swarm``), ``ls_runs`` and ``ls_moves`` (local searches and the moves they
    applied), ``ls_coalitions`` (coalitions valued by them), ``restarts``, ``stop``
    (``proven``, ``stagnation`` or ``max_iter``), ``seed``, ``particles``, ``proven_optimal`` (the best
    reached the lower bound), ``bound`` (the best lower bound: :func:`lower_bound` or
    :func:`lp_bound`), ``lp_rounds`` and ``lp_stop`` (the column generation's rounds and why it
    stopped, ``not_run`` when the first bound sufficed or ``lp_bound`` is off), ``from_lp``
    (the best is the LP's integral optimum) and ``best_at`` (the iteration that found the
    returned best; 0: the initial swarm, its local searches and the LP's particles).
    """
    params = params or _DEFAULT_PARAMS
    if overrides:
        params = replace(params, **overrides)  # type: ignore[arg-type]
    check_feasible(table)
    rng = np.random.default_rng(seed)
    n_v, n_t, n_k = table.shape
    tots = TotTable(table)
    swarm = _Swarm(table, rng, tots)
    n_p = max(2, params.n_particles)

    labels = np.full(n_v, n_t)
    slots = np.arange(n_t).repeat(np.asarray(table.required, dtype=int))
    labels[: len(slots)] = slots
    greedy_t, greedy_rt = greedy_assignment(table)
    greedy_x, greedy_r = swarm.from_assignment(greedy_t, greedy_rt)
    bound = lower_bound(table)

    def proven(v: float) -> bool:
        """The value reaches the lower bound (within a relative 1e-9, the MILP's gap): nothing can beat it."""
        return v <= bound + PROOF_GAP * max(1.0, abs(bound))

    def scatter(first: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Random permutations of the label multiset, repaired, routes at random; particle 0 is ``first`` if given."""
        x = labels[rng.random((n_p, n_v)).argsort(axis=1)]
        r = np.zeros((n_p, n_v), dtype=int)
        swarm.mutate_routes(x, r, 1.0)
        stuck = swarm.repair(x, r)
        if np.count_nonzero(stuck):  # stuck.any(), cheaper
            x[stuck], r[stuck] = greedy_x, greedy_r
        if first is not None:
            x[0], r[0] = first
        if params.route_polish:
            swarm.best_routes(x, r)
        return x, r

    x, r = scatter((greedy_x, greedy_r))  # one particle starts from the elongation-blind optimum
    value = evaluate_swarm(table, *swarm.to_assignment(x, r))
    evaluations = n_p
    best_x, best_r, best_v = x.copy(), r.copy(), value.copy()
    ls_moves = ls_coalitions = 0

    polished: dict[bytes, tuple[np.ndarray, np.ndarray, float]] = {}  # labels -> local optimum
    deep = params.reassign  # reassign new bests (not yet for the first start when the LP bound follows)
    best_known = np.inf  # the best value any polish has reached

    def polish(px: np.ndarray, pr: np.ndarray, pv: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Local search from one position; the better of the two is returned.

        The search depends on the labels only (it re-chooses every route), so its results
        are memoised by labels: a swarm that keeps revisiting a basin pays for it once.
        """
        nonlocal ls_moves, ls_coalitions, evaluations, best_known
        key = px.tobytes()
        if key not in polished:
            t, rt, moves, valued = local_search(table, *swarm.to_assignment(px, pr), tots=tots)
            ls_moves += moves
            ls_coalitions += valued
            v = float(evaluate_swarm(table, t[None], rt[None])[0])
            evaluations += 1
            while deep and np.isfinite(v) and v < best_known and not proven(v):  # a new best: go deeper
                best_known = v
                t2, r2, _ = reassign(table, tots, t, rt)
                t2, r2, moves, valued = local_search(table, t2, r2, tots=tots)
                ls_moves += moves
                ls_coalitions += valued
                v2 = float(evaluate_swarm(table, t2[None], r2[None])[0])
                evaluations += 2
                if not v2 < v - 1e-12 * abs(v):
                    break
                t, rt, v = t2, r2, v2
            lx, lr = swarm.from_assignment(t, rt)
            polished[key] = polished[lx.tobytes()] = (lx, lr, v)
        lx, lr, v = polished[key]
        if v < pv:
            return lx.copy(), lr.copy(), v
        return px, pr, pv

    def memetic(chosen: np.ndarray) -> None:
        """Polish the chosen particles and write the results back (position and personal best)."""
        for p in chosen:
            px, pr, pv = polish(best_x[p], best_r[p], float(best_v[p]))
            x[p], r[p] = px, pr
            best_x[p], best_r[p], best_v[p] = px, pr, pv

    def join(labels: np.ndarray) -> np.ndarray:
        """Positions ``(N, V)`` (label T = spare) take the places of the worst particles (never the best)."""
        nonlocal evaluations
        jx = labels[: n_p - 1]
        jr = np.zeros_like(jx)
        swarm.best_routes(jx, jr)
        jv = evaluate_swarm(table, *swarm.to_assignment(jx, jr))
        evaluations += len(jv)
        worst = (-best_v).argsort(kind="stable")[: len(jv)]
        x[worst], r[worst], best_x[worst], best_r[worst], best_v[worst] = jx, jr, jx, jr, jv
        return worst

    # the best start is polished first; when the LP bound proves it optimal, the others need not be
    first = best_v.argsort(kind="stable")[: max(1, params.ls_per_iter)]
    if params.local_search and not proven(float(best_v.min())):
        deep = params.reassign and not params.lp_bound
        memetic(first[:1] if params.lp_bound else first)
        deep = params.reassign
    lp_stats: dict = {"rounds": 0, "columns": 0, "stop": "not_run"}
    from_lp = False
    if params.lp_bound and not proven(float(best_v.min())):
        lp, lp_stats = lp_bound(table, tots, best_x[first], float(best_v.min()), max_rounds=params.lp_rounds,
                                rel_tol=PROOF_GAP)
        bound = max(bound, lp)
        if lp_stats["labels"] is not None and not proven(float(best_v.min())):
            # the LP's own optimum is integral, an assignment at the bound: it joins the swarm
            join(lp_stats["labels"][None])
            from_lp = proven(float(best_v.min()))
        if params.local_search and not proven(float(best_v.min())):
            memetic(first[1:])
        if params.lagrangian_starts and not proven(float(best_v.min())):
            # the TOTs the LP's prices choose, and the mixes of those its fractional optimum uses,
            # move many coalitions at once: the best assignments at them join the swarm, polished
            tot_sets = list(lp_stats["tots"])
            if lp_stats["support"] is not None:
                combos = itertools.islice(itertools.product(*(list(q) or [0] for q in lp_stats["support"])), 64)
                tot_sets += [np.array(c) for c in combos]
            starts: dict[bytes, np.ndarray] = {}
            for value_q, t_q in sorted((assign_at_tots(table, tots, q) for q in tot_sets), key=lambda s: s[0]):
                if np.isfinite(value_q) and len(starts) < params.lagrangian_starts:
                    starts.setdefault(t_q.tobytes(), t_q)
            if starts:
                targets = np.array(list(starts.values()))
                joined = join(np.where(targets < 0, n_t, targets))
                if params.local_search:
                    memetic(joined)
    g = int(best_v.argmin())
    gx, gr, gv = best_x[g].copy(), best_r[g].copy(), float(best_v[g])
    stall = iterations = restarts = best_at = 0
    stop = "max_iter"
    while iterations < params.max_iter:
        if proven(gv) and stall >= min(params.stall_iter, params.proven_stall_iter):
            stop = "proven"  # at the lower bound: an optimum, proven; nothing can beat it
            break
        iterations += 1
        swarm.approach(x, r, best_x, best_r, params.c1)
        swarm.approach(x, r, np.broadcast_to(gx, x.shape), np.broadcast_to(gr, r.shape), params.c2)
        swarm.random_transpositions(x, r, params.w)
        swarm.mutate_routes(x, r, params.route_mutation)
        swarm.repair(x, r)
        if params.route_polish:
            swarm.best_routes(x, r)
        value = evaluate_swarm(table, *swarm.to_assignment(x, r))
        evaluations += n_p
        better = value < best_v
        best_x[better], best_r[better], best_v[better] = x[better], r[better], value[better]
        if params.local_search and not proven(gv):  # at the bound nothing can beat the best
            improved = better.nonzero()[0]
            top = improved[best_v[improved].argsort(kind="stable")[: params.ls_per_iter]]
            g = int(best_v.argmin())
            if best_v[g] < gv and g not in top:
                top = np.append(top, g)  # the new global best is always polished
            memetic(top)
        g = int(best_v.argmin())
        if best_v[g] < gv - 1e-12 * max(1.0, abs(gv)):
            gx, gr, gv = best_x[g].copy(), best_r[g].copy(), float(best_v[g])
            stall = 0
            best_at = iterations
        else:
            stall += 1
            if stall >= params.stall_iter and not proven(gv):
                if restarts == params.restarts:
                    stop = "stagnation"
                    break
                # scatter the swarm again, keeping only the global best (diversity)
                restarts += 1
                stall = 0
                x, r = scatter()
                x[0], r[0] = gx, gr
                value = evaluate_swarm(table, *swarm.to_assignment(x, r))
                evaluations += n_p
                best_x, best_r, best_v = x.copy(), r.copy(), value.copy()
                if params.local_search:
                    memetic(best_v.argsort(kind="stable")[1 : 1 + params.ls_per_iter])
    target, route = swarm.to_assignment(gx, gr)
    result = evaluate(table, target, route, "dpso")
    stats = {
        "iterations": iterations,
        "evaluations": evaluations,
        "ls_moves": ls_moves,
        "ls_coalitions": ls_coalitions,
        "stop": stop,
        "restarts": restarts,
        "ls_runs": len({id(v) for v in polished.values()}),
        "seed": seed,
        "particles": n_p,
        "proven_optimal": proven(gv),
        "best_at": best_at,
        "bound": bound,
        "lp_rounds": lp_stats["rounds"],
        "lp_stop": lp_stats["stop"],
        "from_lp": from_lp and best_at == 0,
    }
    return Assignment(result.target, result.route, result.objective, result.tot_s, result.elongation_m, "dpso", stats)
