"""Seeded random scenarios of any size, in the bundled layout (for the planning benchmarks).

Vehicles in the west strip, targets in the east strip, threats between them; a share of
the threats carries a keep-out disc, placed apart from each other and from every start and
target so that a route always exists. The area is the paper's 30 km x 30 km unless given.

    from bench.scenarios import random_scenario
    sc = random_scenario(seed=1, threats=1000, vehicles=64, targets=16, per_target=4)
"""

from __future__ import annotations

import numpy as np

from gcs_planner.scenario import Scenario, parse_scenario


def scenario_dict(
    seed: int,
    threats: int,
    vehicles: int,
    targets: int,
    per_target: int = 2,
    *,
    side_m: float = 30000.0,
    keepout_share: float = 0.3,
) -> dict:
    """The scenario file (as a dict) of :func:`random_scenario`."""
    rng = np.random.default_rng(seed)
    margin = 0.05 * side_m
    vy = np.linspace(margin, side_m - margin, vehicles) + rng.uniform(-0.3, 0.3, vehicles) * (
        side_m - 2 * margin) / max(vehicles, 1)
    vy = np.clip(vy, 0.5 * margin, side_m - 0.5 * margin)
    vx = rng.uniform(0.03, 0.1, vehicles) * side_m
    ty = np.linspace(margin, side_m - margin, targets) + rng.uniform(-0.3, 0.3, targets) * (
        side_m - 2 * margin) / max(targets, 1)
    ty = np.clip(ty, 0.5 * margin, side_m - 0.5 * margin)
    tx = rng.uniform(0.9, 0.97, targets) * side_m
    xy = np.column_stack([rng.uniform(0.15, 0.85, threats), rng.uniform(0.02, 0.98, threats)]) * side_m
    power = np.round(rng.uniform(0.5, 3.0, threats), 2)
    spacing = side_m / np.sqrt(max(threats, 1))  # mean distance between neighbouring threats
    radius = np.zeros(threats)
    ends = np.column_stack([np.concatenate([vx, tx]), np.concatenate([vy, ty])])
    discs: list[np.ndarray] = []
    for i in np.flatnonzero(rng.random(threats) < keepout_share):
        r = float(np.clip(0.25 * spacing, 100.0, 1200.0))
        apart = all(np.hypot(*(xy[i] - d)) > 2.5 * spacing + 2 * r for d in discs)
        clear = (np.hypot(*(ends - xy[i]).T) > r + 2000.0).all()
        if apart and clear:
            radius[i] = round(r, 1)
            discs.append(xy[i])
    return {
        "name": f"random-{threats}t-{vehicles}v{targets}x{per_target}-s{seed}",
        "origin": {"lat": 34.25, "lon": 108.95, "alt_m": 400.0},
        "area_m": [0.0, 0.0, side_m, side_m],
        "altitude_m": 1000.0,
        "threats": [
            {"id": f"T{i + 1}", "x": round(float(x), 1), "y": round(float(y), 1), "power": float(p),
             **({"radius_m": float(r)} if r > 0 else {})}
            for i, ((x, y), p, r) in enumerate(zip(xy, power, radius, strict=True))
        ],
        "vehicles": [
            {"id": i + 1, "x": round(float(x), 1), "y": round(float(y), 1), "heading_deg": 90.0,
             "v_min": 30.0, "v_max": 50.0, "max_turn_rate_deg_s": 10.0}
            for i, (x, y) in enumerate(zip(vx, vy, strict=True))
        ],
        "targets": [
            {"id": j + 1, "x": round(float(x), 1), "y": round(float(y), 1), "uavs_required": per_target}
            for j, (x, y) in enumerate(zip(tx, ty, strict=True))
        ],
    }


def random_scenario(
    seed: int, threats: int, vehicles: int, targets: int, per_target: int = 2, **kw: float
) -> Scenario:
    """A valid random scenario fixed by ``seed`` (see the module docstring)."""
    return parse_scenario(scenario_dict(seed, threats, vehicles, targets, per_target, **kw))
