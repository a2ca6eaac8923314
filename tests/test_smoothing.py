"""Smoothing (Eq. 6, Fig. 3-4) and elongation: length matching, turn radius, G1, clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from gcs_planner.errors import ElongationError
from gcs_planner.smoothing import (
    Path,
    elongate,
    max_deviation,
    smooth,
    transition_footprint,
)
from gcs_planner.smoothing.path import planar_norm, segment_distance

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def polyline_distance(w: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from points ``q`` to the polyline ``w``."""
    if len(w) == 1:
        return np.linalg.norm(q - w[0], axis=1)
    a, b = w[:-1], w[1:]
    ab = b - a
    t = np.clip(((q[:, None] - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0, 1)
    return np.linalg.norm(q[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1)


def route_length(w: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(w, float), axis=0), axis=1).sum())


def uniform_points(path: Path, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres of arc length, start to end."""
    n = max(2, int(math.ceil(path.length_m / spacing)) + 1)
    return path.point_at(np.linspace(0.0, path.length_m, n))


def sampled_min_radius(path: Path, spacing: float) -> float:
    """Smallest circumradius of consecutive point triples (curvature from points only)."""
    p = uniform_points(path, spacing)
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca = (np.linalg.norm(x, axis=1) for x in (b - a, c - b, a - c))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    ok = (ab > 1e-6 * spacing) & (bc > 1e-6 * spacing)
    with np.errstate(divide="ignore"):
        r = np.where(cross > 1e-12 * spacing**2, ab * bc * ca / (2.0 * cross), np.inf)
    return float(r[ok].min()) if ok.any() else math.inf


def max_chord_turn(path: Path, spacing: float) -> float:
    """Largest heading change between consecutive chords of uniformly spaced points (rad)."""
    p = uniform_points(path, spacing)
    d = np.diff(p, axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-9 * spacing]
    if len(d) < 2:
        return 0.0
    h = np.arctan2(d[:, 1], d[:, 0])
    return float(np.abs(np.angle(np.exp(1j * np.diff(h)))).max())


def assert_flyable(path: Path, w: np.ndarray, radius: float) -> None:
    """Radius >= R (segments and samples), G1, start and end on the route's ends."""
    w = np.asarray(w, float)
    scale = max(1.0, float(np.abs(w).max()))
    assert path.min_turn_radius_m >= radius * (1 - 1e-9)
    spacing = radius / 20.0
    assert sampled_min_radius(path, spacing) >= 0.99 * radius
    # a G1 path of curvature <= 1/R turns at most spacing/R between consecutive chords
    assert max_chord_turn(path, spacing) <= 1.01 * spacing / radius + 1e-9
    gap, jump = path.continuity_error()
    assert gap <= 1e-7 * scale and jump <= 1e-9
    assert np.allclose(path.start, w[0], atol=1e-7 * scale, rtol=0)
    assert np.allclose(path.end, w[-1], atol=1e-7 * scale, rtol=0)
    pts = path.sample(50.0)
    assert np.allclose(pts[0], w[0], atol=1e-7 * scale, rtol=0)
    assert np.allclose(pts[-1], w[-1], atol=1e-7 * scale, rtol=0)
    assert (np.linalg.norm(np.diff(pts, axis=0), axis=1) <= 50.0 * (1 + 1e-9)).all()
    # length_m is the path's own length: the dense polyline converges to it from below
    dense = route_length(path.sample(radius / 200.0))
    assert dense <= path.length_m * (1 + 1e-12) + 1e-9
    assert dense >= path.length_m * (1 - 1e-4)


@st.composite
def routes(draw, long_legs: bool = True, max_corners: int = 6):
    """Random routes; with ``long_legs`` every leg fits the transitions at its two ends."""
    radius = draw(st.floats(50.0, 500.0))
    n = draw(st.integers(0, max_corners))
    special = st.sampled_from([0.0, 1e-9, -1e-7, math.pi, -math.pi, math.pi - 1e-6, 1e-3])
    turns = draw(st.lists(st.one_of(st.floats(-math.pi, math.pi), special), min_size=n, max_size=n))
    th = draw(st.floats(-math.pi, math.pi)) + np.concatenate([[0.0], np.cumsum(turns)])
    feet = [0.0] + [transition_footprint(b, radius) for b in turns] + [0.0]
    legs = []
    for j in range(n + 1):
        need = feet[j] + feet[j + 1]
        if long_legs:
            legs.append(need + draw(st.floats(0.05, 20.0)) * radius)
        else:
            legs.append(draw(st.floats(0.01, 4.0)) * radius)
    steps = np.array(legs)[:, None] * np.column_stack([np.cos(th), np.sin(th)])
    origin = np.array(draw(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))))
    w = np.vstack([origin, origin + np.cumsum(steps, axis=0)])
    return w, radius


# --------------------------------------------------------------------------- smooth


@SETTINGS
@given(routes())
def test_smoothed_length_equals_route_length(case):
    w, radius = case
    path = smooth(w, radius)
    length = route_length(w)
    assert abs(path.length_m - length) <= 1e-9 * length + 1e-9


@SETTINGS
@given(routes())
def test_smoothed_path_is_flyable_and_within_r_of_route(case):
    w, radius = case
    path = smooth(w, radius)
    assert_flyable(path, w, radius)
    assert max_deviation(path, w, spacing_m=radius / 50.0) <= radius * (1 + 1e-6)


@SETTINGS
@given(routes(long_legs=False, max_corners=5))
def test_short_legs_and_sharp_corners_still_flyable(case):
    """Legs shorter than the transitions need: still flyable, exact length_m."""
    w, radius = case
    path = smooth(w, radius)
    assert_flyable(path, w, radius)
    assert math.isclose(path.length_m, math.fsum(path.lengths.tolist()), rel_tol=1e-15)


@SETTINGS
@given(
    routes(max_corners=5),
    st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 5)), max_size=30),
)
def test_route_kept_r_clear_gives_path_outside_keepouts_and_inside_area(case, discs):
    """The planner's clearance rule: a route R clear of discs and edges gives a clear path."""
    w, radius = case
    lo, hi = w.min(axis=0), w.max(axis=0)
    centre, span = 0.5 * (lo + hi), 0.6 * (hi - lo) + radius
    keepouts = []
    for fx, fy, fr in discs:
        x, y, r = centre[0] + fx * span[0], centre[1] + fy * span[1], fr * radius
        if polyline_distance(w, np.array([[x, y]]))[0] >= radius + r:
            keepouts.append((x, y, r))
    area = (lo[0] - radius, lo[1] - radius, hi[0] + radius, hi[1] + radius)
    path = smooth(w, radius)
    pts = uniform_points(path, radius / 50.0)
    for x, y, r in keepouts:
        assert np.hypot(pts[:, 0] - x, pts[:, 1] - y).min() >= r - 1e-6 * radius
    tol = 1e-6 * radius
    assert (pts >= np.array(area[:2]) - tol).all() and (pts <= np.array(area[2:]) + tol).all()


def test_short_middle_leg_made_up_by_doglegs_on_long_legs():
    """A leg shorter than two root transitions: capped corners, the rest made up elsewhere."""
    radius = 300.0
    w = np.array([[0.0, 0.0], [5000.0, 0.0], [5000.0, 700.0], [10000.0, 700.0]])
    assert 2 * transition_footprint(math.pi / 2, radius) > 700.0
    path = smooth(w, radius)
    assert path.length_m == pytest.approx(route_length(w), rel=1e-9)
    assert_flyable(path, w, radius)
    assert max_deviation(path, w) <= radius * (1 + 1e-6)


def test_short_legs_without_room_are_short_but_exact_about_it():
    """Pathological: no room to make the length up; length_m is still the path's length."""
    radius = 300.0
    w = np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 700.0], [2000.0, 700.0]])
    path = smooth(w, radius)
    assert_flyable(path, w, radius)
    assert path.length_m < route_length(w)
    assert max_deviation(path, w) <= radius * (1 + 1e-6)


def test_length_matching_is_at_numerical_precision():
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(50):
        w = np.cumsum(rng.uniform(-8000, 8000, (12, 2)), axis=0)
        path = smooth(w, 300.0)
        legs = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if legs.min() < 8 * 300.0:
            continue
        worst = max(worst, abs(path.length_m / route_length(w) - 1))
    assert worst < 1e-12


def test_two_point_route_is_the_straight_leg():
    w = np.array([[100.0, 200.0], [5100.0, 200.0]])
    path = smooth(w, 300.0)
    assert path.length_m == pytest.approx(5000.0, rel=1e-15)
    assert np.all(path.curvatures == 0)
    assert_flyable(path, w, 300.0)


def test_single_point_and_repeated_waypoints():
    one = smooth(np.array([[3.0, 4.0]]), 100.0)
    assert one.length_m == 0.0
    assert np.allclose(one.sample(50.0), [[3.0, 4.0]])
    w = np.array([[0.0, 0.0], [0.0, 0.0], [4000.0, 0.0], [4000.0, 0.0], [4000.0, 4000.0]])
    path = smooth(w, 300.0)
    assert path.length_m == pytest.approx(8000.0, rel=1e-12)
    assert_flyable(path, w, 300.0)


def test_collinear_waypoints_give_a_straight_path():
    w = np.array([[0.0, 0.0], [1000.0, 1000.0], [2500.0, 2500.0], [4000.0, 4000.0]])
    path = smooth(w, 250.0)
    assert path.length_m == pytest.approx(route_length(w), rel=1e-12)
    assert max_deviation(path, w) < 1e-6
    assert_flyable(path, w, 250.0)


@pytest.mark.parametrize("turn_deg", [1e-7, 0.01, 45.0, 90.0, 135.0, 179.0, 179.999999, 180.0])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_single_corner_any_angle(turn_deg, side):
    radius = 300.0
    th = side * math.radians(turn_deg)
    w = np.array(
        [[0.0, 0.0], [5000.0, 0.0], [5000.0 + 5000.0 * math.cos(th), 5000.0 * math.sin(th)]]
    )
    path = smooth(w, radius)
    assert path.length_m == pytest.approx(10000.0, rel=1e-12)
    assert_flyable(path, w, radius)
    assert max_deviation(path, w, spacing_m=2.0) <= radius * (1 + 1e-6)
    # the turn goes the corner's way: net heading change equals the turn angle
    net = float(path.heading_at(path.length_m) - path.heading_at(0.0))
    assert math.isclose(net, th, abs_tol=1e-9) or math.isclose(abs(net), math.pi, abs_tol=1e-9)


def test_reversal_swing_is_exactly_r():
    """A 180° corner is the tightest case of the deviation bound: the swing is exactly R."""
    w = np.array([[0.0, 0.0], [6000.0, 0.0], [0.0, 0.0]])
    path = smooth(w, 400.0)
    dev = max_deviation(path, w, spacing_m=1.0)
    assert 0.99 * 400.0 <= dev <= 400.0 * (1 + 1e-6)


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(1e-12, math.pi / 3 - math.sin(math.pi / 3)), st.just(0.007627725588349631)))
@example(y=0.0009966142505879998)  # its residual stalled while 4-ulp steps walked on (a deeper run found it)
def test_dogleg_swing_solves_its_equation_to_rounding_in_few_steps(y):
    """The dogleg's swing (``γ - sin γ = y``, Newton's method) to the rounding of
    ``γ - sin γ``, in a handful of steps: where rounding makes the last steps wander
    (y = 0.00763 did for all 100), the search ends at the first that no longer descends,
    or whose residual no longer shrinks."""
    from gcs_planner.smoothing import elongation as el

    steps = 0
    sin = math.sin

    class CountingMath:  # math, counting the residual's evaluations
        def __getattr__(self, name):
            return getattr(math, name)

        @staticmethod
        def sin(x):
            nonlocal steps
            steps += 1
            return sin(x)

    old, el.math = el.math, CountingMath()
    try:
        g = el._swing(y, math.pi / 3)
    finally:
        el.math = old
    assert 0.0 < g <= math.pi / 3
    assert abs(g - math.sin(g) - y) <= 4e-16 * g
    assert steps <= 2 * 12  # two sines a step


def test_transition_footprint_known_values():
    # inscribed arc tangent length R tan(β/2) at κ = 1 is a lower bound for small β
    assert transition_footprint(math.radians(90), 1.0) == pytest.approx(1.6577, abs=1e-3)
    assert transition_footprint(math.pi, 1.0) == pytest.approx(3.6652, abs=1e-3)
    assert transition_footprint(0.0, 1.0) == pytest.approx(0.0, abs=1e-12)
    assert transition_footprint(math.radians(60), 2.0) == pytest.approx(
        2.0 * transition_footprint(math.radians(60), 1.0), rel=1e-12
    )


def test_sharp_corner_on_short_legs_turns_inside_the_bound():
    """150° with legs of 2 R: too short for the root (2.9 R) and for κ = 0 (2.5 R); the
    d < R turn (√3 R) fits, longer than the corner, within R of the legs."""
    radius = 300.0
    th = math.radians(150.0)
    w = np.array([[0.0, 0.0], [600.0, 0.0], [600.0 + 600.0 * math.cos(th), 600.0 * math.sin(th)]])
    path = smooth(w, radius)
    assert_flyable(path, w, radius)
    assert max_deviation(path, w, spacing_m=1.0) <= radius * (1 + 1e-6)
    assert path.length_m > route_length(w)


def test_short_middle_leg_s_bend_collapses_within_bound():
    """Legs shorter than the smallest transition: the leg shrinks to its midpoint."""
    w = np.array([[0.0, 0.0], [3000.0, 0.0], [3000.0, 300.0], [6000.0, 300.0]])
    path = smooth(w, 300.0)
    assert_flyable(path, w, 300.0)
    assert path.length_m == pytest.approx(route_length(w), rel=1e-9)
    assert max_deviation(path, w) <= 300.0 + 150.0


def test_point_heading_and_curvature_accessors():
    w = np.array([[0.0, 0.0], [4000.0, 0.0], [4000.0, 4000.0]])
    path = smooth(w, 500.0)
    s = np.linspace(0.0, path.length_m, 1001)
    p = path.point_at(s)
    assert p.shape == (1001, 2)
    assert np.allclose(p[0], w[0]) and np.allclose(p[-1], w[-1], atol=1e-6)
    h = path.heading_at(s)
    assert h[0] == pytest.approx(0.0) and h[-1] == pytest.approx(math.pi / 2)
    assert np.abs(path.curvature_at(s)).max() == pytest.approx(1 / 500.0)


def test_sample_adaptive_is_sparse_and_close():
    radius = 300.0
    w = np.array([[0.0, 0.0], [6000.0, 0.0], [6000.0, 6000.0], [0.0, 6000.0]])
    path = smooth(w, radius)
    pts = path.sample_adaptive(1.0)
    assert np.allclose(pts[0], w[0]) and np.allclose(pts[-1], w[-1], atol=1e-6)
    assert len(pts) < len(path.sample(50.0)) / 4
    dense = uniform_points(path, 1.0)
    assert polyline_distance(pts, dense).max() <= 1.0 + 1e-6
    assert polyline_distance(pts, uniform_points(path, 0.25)).max() > 0.2  # not trivially dense


def test_bad_arguments():
    with pytest.raises(ValueError):
        smooth(np.array([[0.0, 0.0], [1.0, 1.0]]), 0.0)
    with pytest.raises(ValueError):
        smooth(np.array([[0.0, 0.0], [np.nan, 1.0]]), 100.0)
    with pytest.raises(ValueError):
        smooth(np.array([[0.0, 0.0], [1.0, 1.0]]), 100.0).sample(0.0)


# --------------------------------------------------------------------------- elongate


def sampled_outside(path: Path, keepouts, area) -> bool:
    pts = path.sample(5.0)
    for x, y, r in keepouts:
        if (np.hypot(pts[:, 0] - x, pts[:, 1] - y) < r).any():
            return False
    xmin, ymin, xmax, ymax = area
    return bool(
        (pts[:, 0] >= xmin).all()
        and (pts[:, 0] <= xmax).all()
        and (pts[:, 1] >= ymin).all()
        and (pts[:, 1] <= ymax).all()
    )


@SETTINGS
@given(
    routes(max_corners=4),
    st.one_of(st.floats(0.0, 1.0), st.floats(1.0, 100.0), st.floats(0.0, 60.0)),
)
def test_elongate_adds_exactly_extra(case, extra_r):
    w, radius = case
    path = smooth(w, radius)
    extra = extra_r * radius
    # a dogleg (extra < 2πR) needs a straight piece of 4R; orbits need none
    longest = path.lengths[path.curvatures == 0].max(initial=0.0)
    assume(extra >= 2 * math.pi * radius or longest >= 4.01 * radius)
    lo, hi = w.min(axis=0) - 20 * radius, w.max(axis=0) + 20 * radius
    area = (lo[0], lo[1], hi[0], hi[1])
    longer = elongate(path, extra, radius, [], area)
    assert abs(longer.length_m - path.length_m - extra) <= 1e-9 * (path.length_m + extra)
    assert_flyable(longer, w, radius)
    assert sampled_outside(longer, [], area)


def test_elongate_avoids_keepouts_and_stays_in_area():
    radius = 300.0
    w = np.array([[1000.0, 5000.0], [9000.0, 5000.0], [9000.0, 9000.0]])
    path = smooth(w, radius)
    # discs hug the first leg on both sides except a gap; the second leg is blocked on one side
    keepouts = [(x, 5000.0 + s * 700.0, 350.0) for x in range(1500, 8600, 500) for s in (1, -1)]
    keepouts = [k for k in keepouts if not (4000 <= k[0] <= 5500 and k[1] < 5000)]
    keepouts += [(9000.0 - 700.0, y, 350.0) for y in range(5500, 9000, 500)]
    area = (0.0, 0.0, 12000.0, 10000.0)
    assert sampled_outside(path, keepouts, area)
    for extra in [0.5, 50.0, 700.0, 2 * math.pi * radius, 5000.0, 20000.0]:
        longer = elongate(path, extra, radius, keepouts, area)
        assert longer.length_m - path.length_m == pytest.approx(extra, rel=1e-9)
        assert_flyable(longer, w, radius)
        assert sampled_outside(longer, keepouts, area)


def test_elongate_splits_over_short_straights():
    """Straights too short for one dogleg of the amount: it is split over several."""
    radius = 286.0
    th = np.radians([0.0, 60.0, 0.0, 60.0, 0.0, 60.0, 0.0])
    feet = transition_footprint(math.radians(60.0), radius)
    legs = np.array([1, 2, 2, 2, 2, 2, 1])[:, None] * feet + 2.9 * radius
    w = np.vstack([[0.0, 0.0], np.cumsum(legs * np.column_stack([np.cos(th), np.sin(th)]), axis=0)])
    path = smooth(w, radius)
    assert path.lengths[path.curvatures == 0].max() < 3.0 * radius
    for extra in [100.0, 300.0]:
        longer = elongate(path, extra, radius)
        assert longer.length_m - path.length_m == pytest.approx(extra, rel=1e-9)
        assert_flyable(longer, w, radius)


@SETTINGS
@given(
    routes(max_corners=4),
    st.floats(0.0, 40.0),
    st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 4)), max_size=25),
)
def test_elongate_clear_of_random_keepouts(case, extra_r, discs):
    """Whenever elongate succeeds, the new path is out of every disc and inside the area."""
    w, radius = case
    path = smooth(w, radius)
    lo, hi = w.min(axis=0) - 6 * radius, w.max(axis=0) + 6 * radius
    area = (lo[0], lo[1], hi[0], hi[1])
    centre, span = 0.5 * (lo + hi), 0.5 * (hi - lo)
    pts = uniform_points(path, radius / 20.0)
    keepouts = []
    for fx, fy, fr in discs:
        x, y, r = centre[0] + fx * span[0], centre[1] + fy * span[1], fr * radius
        if np.hypot(pts[:, 0] - x, pts[:, 1] - y).min() > r:
            keepouts.append((x, y, r))
    extra = extra_r * radius
    try:
        longer = elongate(path, extra, radius, keepouts, area)
    except ValueError as e:
        assert "cannot elongate" in str(e)
        return
    assert longer.length_m - path.length_m == pytest.approx(extra, rel=1e-9, abs=1e-9)
    assert sampled_outside(longer, keepouts, area)
    assert longer.min_turn_radius_m >= radius * (1 - 1e-9)
    gap, jump = longer.continuity_error()
    assert gap < 1e-6 and jump < 1e-9


def test_elongate_continuous_across_orbit_multiples():
    radius = 250.0
    w = np.array([[0.0, 0.0], [20000.0, 0.0]])
    path = smooth(w, radius)
    orbit = 2 * math.pi * radius
    for extra in [orbit - 1e-7, orbit, orbit + 1e-7, 3 * orbit - 1e-3, 3 * orbit + 1e-3]:
        longer = elongate(path, extra, radius)
        assert longer.length_m - path.length_m == pytest.approx(extra, rel=1e-12, abs=1e-9)
        assert_flyable(longer, w, radius)


def test_elongate_zero_is_identity_and_bad_values_raise():
    path = smooth(np.array([[0.0, 0.0], [5000.0, 0.0]]), 200.0)
    assert elongate(path, 0.0, 200.0) is path
    with pytest.raises(ValueError):
        elongate(path, -1.0, 200.0)
    with pytest.raises(ValueError):
        elongate(path, float("nan"), 200.0)


def test_elongate_raises_when_nothing_fits():
    radius = 300.0
    path = smooth(np.array([[0.0, 0.0], [10000.0, 0.0]]), radius)
    with pytest.raises(ElongationError, match="cannot elongate"):  # a PlanningError: exit 2 at the CLI
        elongate(path, 1000.0, radius, [], area=(-1.0, -100.0, 10001.0, 100.0))


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, math.pi), st.floats(10.0, 2000.0))
@example(0.0, 987.9354307710064)
def test_a_corners_scalar_root_is_the_brentq_root(beta, radius):
    """Each corner's length-matched d, found in scalar maths from the table's narrow bracket
    (or the whole one), is brentq's root on the whole bracket (``_root_d``) to 1e-9 R, and
    its footprint the vectorised transition's (to rounding)."""
    from gcs_planner.smoothing.corners import _corners, _root_d, _transition, _transition1

    u = np.array([[1.0, 0.0], [math.cos(beta), math.sin(beta)]])
    c = _corners(u, radius)
    assert c.d_root[0] == pytest.approx(_root_d(float(c.beta[0]), radius), abs=1e-9 * radius)
    foot, excess, phi = _transition(c.beta, radius, c.d_root)
    # near a straight corner the outer arcs' reach is the root of a difference of squares
    # that vanishes: scalar and vectorised rounding of 4 R^2 then differ by up to sqrt(8 eps) R
    # (hypothesis found beta = 0, R = 987.9354307710064: 6e-14 against 2.2e-5 m)
    tol = 1e-7 * radius
    assert _transition1(float(c.beta[0]), radius, float(c.d_root[0])) == pytest.approx(
        (foot[0], excess[0], phi[0]), abs=tol)
    assert c.foot_root[0] == pytest.approx(foot[0], abs=tol)


@SETTINGS
@given(routes())
def test_few_corners_build_in_scalar_maths_as_the_vectorised_builder(case):
    """Up to ``_SCALAR_CORNERS`` corners the path and its root transitions are computed in
    scalar maths: bit for bit what the vectorised code gives."""
    from gcs_planner.smoothing import corners as cm

    w, radius = case
    legs = np.diff(w, axis=0)
    lens = np.linalg.norm(legs, axis=1)
    assume((lens > 1e-6 * radius).all())
    c, caps, short = cm._plan(w, radius, (legs, lens))
    assume(short is None and 0 < len(c) <= cm._SCALAR_CORNERS)
    for a, b in zip(c.root_shape, cm._transition(c.beta, radius, c.d_root), strict=True):
        assert np.array_equal(a, b)
    d, _ = cm._choose(c, caps, radius)
    shape = cm._transition(c.beta, radius, d)
    one = cm._build(w, c, d, radius, (legs, lens), shape)
    old, cm._SCALAR_CORNERS = cm._SCALAR_CORNERS, -1
    try:
        many = cm._build(w, c, d, radius, (legs, lens), shape)
    finally:
        cm._SCALAR_CORNERS = old
    for a, b in ((one.starts, many.starts), (one.headings, many.headings),
                 (one.lengths, many.lengths), (one.curvatures, many.curvatures)):
        assert np.array_equal(a, b)


@SETTINGS
@given(routes())
def test_few_corners_found_in_scalar_maths_as_the_vectorised_corners(case):
    """Up to ``_SCALAR_CORNERS`` corners, their turn angles, sides, largest ``d`` and roots
    are found in scalar maths: bit for bit what the vectorised code gives."""
    from gcs_planner.smoothing import corners as cm

    w, radius = case
    legs = np.diff(w, axis=0)
    lens = np.linalg.norm(legs, axis=1)
    assume((lens > 1e-6 * radius).all())
    u = legs / lens[:, None]
    assume(0 < len(u) - 1 <= cm._SCALAR_CORNERS)
    one = cm._corners(u, radius)
    old, cm._SCALAR_CORNERS = cm._SCALAR_CORNERS, -1
    try:
        many = cm._corners(u, radius)
    finally:
        cm._SCALAR_CORNERS = old
    for name in ("beta", "sign", "d_max", "d_root", "foot_root"):
        assert np.array_equal(getattr(one, name), getattr(many, name)), name


@SETTINGS
@given(st.one_of(routes(), routes(long_legs=False, max_corners=5)))
def test_few_corners_at_their_roots_smoothed_in_scalar_maths_as_the_general_path(case):
    """A route of a few corners whose legs fit their root transitions is smoothed in scalar
    maths from start to end (``_smooth_at_roots``): bit for bit the path of the general
    one (``_plan``, ``_choose``, ``_build``); any other route is left to the general one,
    with its corners (bit for bit ``_corners``') where they were found."""
    from gcs_planner.smoothing import corners as cm

    w, radius = case
    fast = cm._smooth_at_roots(w.tolist(), radius)
    old, cm._smooth_at_roots = cm._smooth_at_roots, lambda wl, r: None
    try:
        general = smooth(w, radius)
    finally:
        cm._smooth_at_roots = old
    if isinstance(fast, cm._Corners):
        legs = w[1:] - w[:-1]
        want = cm._corners(legs / planar_norm(legs)[:, None], radius)  # as smooth finds them
        for name in ("beta", "sign", "d_max", "d_root", "foot_root"):
            assert np.array_equal(getattr(fast, name), getattr(want, name)), name
    if not isinstance(fast, Path):
        return
    for a, b in ((fast.starts, general.starts), (fast.headings, general.headings),
                 (fast.lengths, general.lengths), (fast.curvatures, general.curvatures)):
        assert np.array_equal(a, b)


@SETTINGS
@given(st.one_of(routes(), routes(long_legs=False, max_corners=5)))
def test_few_corners_smoothed_in_scalar_maths_as_all_vectorised(case):
    """Up to ``_SCALAR_CORNERS`` corners, whatever the legs (roots, shared legs moved off
    their roots together, collapsed legs, doglegs), the path is bit for bit the one of
    the vectorised code throughout."""
    from gcs_planner.smoothing import corners as cm

    w, radius = case
    one = smooth(w, radius)
    old, cm._SCALAR_CORNERS = cm._SCALAR_CORNERS, -1
    try:
        many = smooth(w, radius)
    finally:
        cm._SCALAR_CORNERS = old
    for a, b in ((one.starts, many.starts), (one.headings, many.headings),
                 (one.lengths, many.lengths), (one.curvatures, many.curvatures)):
        assert np.array_equal(a, b)


def test_path_accessors_arc_lengths_turned_locate_and_without_empty():
    p = Path(starts=np.array([[0.0, 0.0], [0.0, 0.0], [100.0, 0.0], [100.0, 0.0]]),
             headings=np.array([0.0, 0.0, 0.0, 0.0]), lengths=np.array([0.0, 100.0, 50.0, 0.0]),
             curvatures=np.array([0.0, 0.0, 0.01, -0.02]))
    assert np.array_equal(p.arc_lengths, [0.0, 0.0, 100.0, 150.0, 150.0])
    assert np.allclose(p.turned, [0.0, 0.0, 0.0, 0.5, 0.5])  # ∫|κ| ds
    i, t = p.locate(np.array([-5.0, 0.0, 40.0, 120.0, 150.0, 999.0]))
    assert i.tolist() == [1, 1, 1, 2, 3, 3] and np.allclose(t, [0.0, 0.0, 40.0, 20.0, 0.0, 0.0])
    q = p.without_empty()
    r = Path.from_segments(p.segments())
    assert q.lengths.tolist() == [100.0, 50.0]
    for a, b in ((q.starts, r.starts), (q.headings, r.headings), (q.lengths, r.lengths), (q.curvatures, r.curvatures)):
        assert np.array_equal(a, b)
    full = Path(np.zeros((1, 2)), np.zeros(1), np.ones(1), np.zeros(1))
    assert full.without_empty() is full
    empty = Path(np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros(2)).without_empty()
    assert len(empty.lengths) == 1


@SETTINGS
@given(st.lists(st.floats(-1e4, 1e4), min_size=6, max_size=6), st.booleans())
def test_segment_distance_is_shapely_distance_to_the_segment(xy: list[float], degenerate: bool) -> None:
    """The keep-out checks' point-to-segment distance (clamped to the segment; a segment of
    no length is its point), against shapely's."""
    import shapely

    a, b, c = np.array(xy[:2]), np.array(xy[2:4]), np.array(xy[4:])
    if degenerate:
        b = a.copy()
    want = shapely.Point(c).distance(shapely.LineString([a, b]) if not degenerate else shapely.Point(a))
    assume(math.isfinite(want))  # shapely's is inf for a segment shorter than ~1e-154 (its square underflows)
    assert segment_distance(a, b - a, c) == pytest.approx(want, rel=1e-9, abs=1e-9)
    # broadcast: every segment against every point at once
    got = segment_distance(np.array([a, b])[:, None, :], np.array([b - a, a - b])[:, None, :], np.array([c, a]))
    assert got.shape == (2, 2) and got[0, 0] == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert got[0, 1] == pytest.approx(0.0, abs=1e-9)
