"""Readable renderings of a plan for the terminal (rich tables built from data)."""

from __future__ import annotations

from rich.console import Group
from rich.table import Table
from rich.text import Text

from .plan import Plan
from .separation import SeparationReport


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
                "window (m/s)", "arrival (s)", "altitude (m)"):
        rows.add_column(col, justify="right")
    for vp in plan.vehicles:
        v = vp.vehicle
        if vp.target_id is None:
            rows.add_row(str(v.id), "spare", "-", "-", "-", "-", "-", f"{v.v_min:g}-{v.v_max:g}", "-", "-")
            continue
        assert vp.route is not None and vp.path is not None
        alt = vp.altitude_m if vp.altitude_m is not None else sc.altitude_m
        rows.add_row(str(v.id), str(vp.target_id), str(vp.route_index), f"{vp.path.length_m:.1f}",
                     f"{vp.elongation_m:.1f}", f"{vp.route.cost:.3f}", f"{vp.speed_mps:.2f}",
                     f"{v.v_min:g}-{v.v_max:g}", f"{vp.arrival_s:.1f}", f"{alt:.0f}")
    if plan.separation is None:
        return Group(head, rows)
    return Group(head, rows, separation_text(plan.separation))


def separation_text(rep: SeparationReport) -> Text:
    """The 4D check in a few lines: the minimum, the worst pair, the means used, any conflict."""
    m = rep.minimum
    out = Text(f"separation: minimum {m.horizontal_m:g} m horizontally or {m.vertical_m:g} m "
               f"vertically; {rep.layers} altitude layer{'s' if rep.layers != 1 else ''} "
               f"{m.layer_step_m:g} m apart")
    for f in rep.fans:
        courses = ", ".join(f"{vid}: {c:.0f}°" for vid, c in f.courses_deg.items())
        out.append(f"\napproach fan at target {f.target_id}: final courses {courses}")
    if rep.worst is not None:
        w = rep.worst
        a, b = w.vehicles
        out.append(f"\nclosest pair {a}-{b}: {w.horizontal_m:.0f} m horizontally, "
                   f"{w.vertical_m:.0f} m vertically at t = {w.t_s:.1f} s "
                   f"({'separated' if w.separated else 'CONFLICT'})")
    if rep.conflicts:
        out.append(f"\n{len(rep.conflicts)} CONFLICT{'S' if len(rep.conflicts) > 1 else ''} "
                   "accepted (--allow-conflicts): ", style="bold red")
        out.append("; ".join(p.describe() for p in rep.conflicts[:5]), style="red")
    return out
