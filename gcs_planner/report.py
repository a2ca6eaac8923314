"""Readable renderings of a plan for the terminal (rich tables built from data)."""

from __future__ import annotations

from rich.console import Group
from rich.table import Table

from .plan import Plan


def plan_table(plan: Plan) -> Group:
    """Per coalition: target, vehicles, TOT; per vehicle: route, length, cost, speed, arrival."""
    sc = plan.scenario
    wind = f"; wind {plan.wind_en[0]:g},{plan.wind_en[1]:g} m/s E,N" if any(plan.wind_en) else ""
    head = Table(title=f"{sc.name}: {len(sc.vehicles)} vehicles, {len(sc.targets)} targets, "
               f"{len(sc.threats)} threats; solver {plan.solver}, objective {plan.objective:.3f}{wind}",
               title_justify="left")
    for col in ("target", "vehicles", "TOT (s)"):
        head.add_column(col, justify="right")
    for c in plan.coalitions:
        head.add_row(str(c.target.id), ", ".join(map(str, c.vehicle_ids)), f"{c.tot_s:.1f}")
    rows = Table()
    speed = "ground speed (m/s)" if any(plan.wind_en) else "speed (m/s)"
    for col in ("vehicle", "target", "route", "length (m)", "elongation (m)", "cost", speed,
                "window (m/s)", "arrival (s)"):
        rows.add_column(col, justify="right")
    for vp in plan.vehicles:
        v = vp.vehicle
        if vp.target_id is None:
            rows.add_row(str(v.id), "spare", "-", "-", "-", "-", "-", f"{v.v_min:g}-{v.v_max:g}", "-")
            continue
        assert vp.route is not None and vp.path is not None
        rows.add_row(str(v.id), str(vp.target_id), str(vp.route_index), f"{vp.path.length_m:.1f}",
                     f"{vp.elongation_m:.1f}", f"{vp.route.cost:.3f}", f"{vp.speed_mps:.2f}",
                     f"{v.v_min:g}-{v.v_max:g}", f"{vp.arrival_s:.1f}")
    return Group(head, rows)
