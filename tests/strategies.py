"""Hypothesis strategies shared by the planner tests: random but valid scenarios."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from gcs_planner.scenario import Scenario, parse_scenario

SIZE = 20000.0


@st.composite
def scenarios(draw, max_threats: int = 25, max_vehicles: int = 4, max_targets: int = 2,
              keepouts: bool = True) -> Scenario:
    """A valid scenario: vehicles in the west strip, targets in the east, threats between."""
    n_t = draw(st.integers(1, max_targets))
    required = [draw(st.integers(1, 2)) for _ in range(n_t)]
    n_v = draw(st.integers(max(sum(required), 1), max(sum(required), max_vehicles)))
    coord = st.floats(0.0, 1.0)
    vehicles = []
    for i in range(n_v):
        v_min = draw(st.floats(18.0, 32.0))
        vehicles.append({
            "id": i + 1, "x": 600 + 1400 * draw(coord), "y": 600 + (SIZE - 1200) * draw(coord),
            "heading_deg": draw(st.floats(0, 359)), "v_min": v_min,
            "v_max": v_min + draw(st.floats(8.0, 25.0)),
            "max_turn_rate_deg_s": draw(st.floats(6.0, 20.0)),
        })
    targets = [{"id": j + 1, "x": SIZE - 600 - 1400 * draw(coord),
                "y": 600 + (SIZE - 1200) * draw(coord), "uavs_required": required[j]}
               for j in range(n_t)]
    threats = []
    for k in range(draw(st.integers(0, max_threats))):
        x, y = 3500 + (SIZE - 7000) * draw(coord), 500 + (SIZE - 1000) * draw(coord)
        radius = draw(st.sampled_from([0.0, 0.0, 0.0, 400.0, 900.0])) if keepouts else 0.0
        if radius and any(math.hypot(x - t["x"], y - t["y"]) < 4000 for t in threats):
            radius = 0.0  # keep-out discs apart, so that some route always exists
        threats.append({"id": f"T{k}", "x": x, "y": y, "power": draw(st.floats(0.2, 3.0)),
                        "radius_m": radius})
    return parse_scenario({
        "name": "random", "origin": {"lat": 47.4, "lon": 8.5, "alt_m": 500.0},
        "area_m": [0, 0, SIZE, SIZE], "altitude_m": 600.0,
        "threats": threats, "vehicles": vehicles, "targets": targets,
    })
