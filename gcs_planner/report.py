"""Readable renderings of a plan and of an upload for the terminal (rich tables built from data).

Numbers are never cut short: every number column is as wide as its widest cell
(``no_wrap``, ``min_width``); text columns (a status, a reason) fold instead, never ending
in an ellipsis. In a terminal narrower than the boxed tables, :func:`print_plan` and
:func:`print_missions` draw them compact (no vertical rules, one space between columns: 64
vehicles' rows fit 80 columns); where even that is too wide, and for a file or pipe
(rich's default of 80 columns), they widen the console to what the tables need.
Columns that say nothing for a plan are left out (elongation when nobody is elongated,
the speed window when every vehicle has the same one: it goes in the title), so a large
team still fits; vehicles are listed by id, one row each.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import IO, Any

from rich import box
from rich.console import Console, Group, RenderableType
from rich.measure import Measurement
from rich.table import Table
from rich.text import Text

from .plan import Plan
from .separation import SeparationReport


def _table(headers: list[str], rows: list[list[str]], title: str | None = None, compact: bool = False,
           text: Collection[str] = ()) -> Table:
    """Right-aligned columns as wide as their widest cell, but the ``text`` ones: those are
    left-aligned and fold where the table needs the room (a word too long breaks, it never
    ends in an ellipsis). ``compact``: no vertical rules, one space between columns (what a
    narrow terminal can take without wrapping a row)."""
    if compact:
        t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False,
                  padding=0)  # the box's blank rule is the one space between columns
    else:
        t = Table(title=title, title_justify="left")
    for i, h in enumerate(headers):
        if h in text:
            t.add_column(h, justify="left", overflow="fold")
        else:
            widest = max([len(h)] + [len(r[i]) for r in rows])
            t.add_column(h, justify="right", no_wrap=True, min_width=widest)
    for r in rows:
        t.add_row(*r)
    return t


def plan_table(plan: Plan, compact: bool = False) -> Group:
    """Per coalition: target, vehicles, TOT; per vehicle: route, length, cost, speed, arrival
    (``compact``: see :func:`_table`)."""
    sc = plan.scenario
    wind = f"; wind {plan.wind_en[0]:g},{plan.wind_en[1]:g} m/s E,N" if any(plan.wind_en) else ""
    windows = {f"{v.v_min:g}-{v.v_max:g}" for v in sc.vehicles}
    same_window = len(windows) == 1
    title = Text(f"{sc.name}: {len(sc.vehicles)} vehicles, {len(sc.targets)} targets, "
                 f"{len(sc.threats)} threats; solver {plan.solver}, objective {plan.objective:.3f}{wind}"
                 + (f"; speed window {next(iter(windows))} m/s" if same_window else ""))
    head = _table(["target", "vehicles", "TOT (s)"],
                  [[str(c.target.id), ", ".join(map(str, c.vehicle_ids)), f"{c.tot_s:.1f}"]
                   for c in plan.coalitions], compact=compact)
    elongated = any(vp.elongation_m > 0 for vp in plan.vehicles)
    speed = "ground speed (m/s)" if any(plan.wind_en) else "speed (m/s)"
    headers = ["vehicle", "target", "route", "length (m)"] + (["elongation (m)"] if elongated else [])
    headers += ["cost", speed] + ([] if same_window else ["window (m/s)"]) + ["arrival (s)", "altitude (m)"]
    rows = []
    for vp in plan.vehicles:
        v = vp.vehicle
        window = [] if same_window else [f"{v.v_min:g}-{v.v_max:g}"]
        if vp.target_id is None:
            rows.append([str(v.id), "spare", "-", "-"] + (["-"] if elongated else []) + ["-", "-"]
                        + window + ["-", "-"])
            continue
        assert vp.route is not None and vp.path is not None
        alt = vp.altitude_m if vp.altitude_m is not None else sc.altitude_m
        rows.append([str(v.id), str(vp.target_id), str(vp.route_index), f"{vp.path.length_m:.1f}"]
                    + ([f"{vp.elongation_m:.1f}"] if elongated else [])
                    + [f"{vp.route.cost:.3f}", f"{vp.speed_mps:.2f}"] + window
                    + [f"{vp.arrival_s:.1f}", f"{alt:.0f}"])
    table = _table(headers, rows, compact=compact)
    if plan.separation is None:
        return Group(title, head, table)
    return Group(title, head, table, separation_text(plan.separation))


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
        when = "in their holds" if w.in_hold else f"at t = {w.t_s:.1f} s"
        out.append(f"\nclosest pair {a}-{b}: {w.horizontal_m:.0f} m horizontally, "
                   f"{w.vertical_m:.0f} m vertically {when} "
                   f"({'separated' if w.separated else 'CONFLICT'})")
    if rep.conflicts:
        out.append(f"\n{len(rep.conflicts)} CONFLICT{'S' if len(rep.conflicts) > 1 else ''} "
                   "accepted (--allow-conflicts): ", style="bold red")
        out.append("; ".join(p.describe() for p in rep.conflicts[:5]), style="red")
    return out


def mission_table(name: str, reports: Sequence[Any], keepouts: Mapping[int, Any] | None = None,
                  compact: bool = False) -> Table:
    """The upload's report, a row per vehicle: target, items, speed, TOT, whether its mission
    verified (or why not) and, with ``keepouts`` (``upload.UploadReport`` s and
    ``keepouts.KeepoutReport`` s by vehicle id), its fence and rally and what a breach does."""
    headers = ["vehicle", "target", "items", "speed m/s", "TOT s", "status"]
    if keepouts is not None:
        headers += ["fence / rally", "on breach"]
    rows = []
    for r in reports:
        row = [str(r.vehicle_id), str(r.target_id if r.target_id is not None else "-"), str(r.items),
               f"{r.speed_mps:.2f}" if r.speed_mps is not None else "-",
               f"{r.tot_s:.1f}" if r.tot_s is not None else "-",
               "verified" if r.verified else f"FAILED: {r.error}"]
        if keepouts is not None:
            k = keepouts.get(r.vehicle_id)
            row += [k.status(), k.on_breach()] if k is not None else ["not sent (mission not verified)", "-"]
        rows.append(row)
    return _table(headers, rows, title=f"{name}: missions", compact=compact,
                  text=("status", "fence / rally", "on breach"))


def _print(build: Callable[[bool], RenderableType], file: IO[str] | None) -> None:
    """Print ``build(compact)`` without cutting a number short, however narrow the output: in a
    terminal too narrow for the boxed tables, compact; where even that is too narrow (and in
    a file or pipe whenever rich's default 80 columns are), on a console as wide as they need."""
    out = file or sys.stdout
    console = Console(file=out)
    wide = console.options.update(max_width=1 << 16)  # a measurement is capped at the width it is given

    def need(r: RenderableType) -> Measurement:
        parts = r.renderables[1:] if isinstance(r, Group) else [r]  # (a plan's title is text: it wraps)
        sizes = [Measurement.get(console, wide, p) for p in parts]
        return Measurement(max(m.minimum for m in sizes), max(m.maximum for m in sizes))

    tables = build(False)
    size = need(tables)
    if console.is_terminal and size.minimum > console.width:
        tables = build(True)
        size = need(tables)
    width = size.minimum if console.is_terminal else size.maximum
    if width > console.width:
        console = Console(file=out, width=width)
    console.print(tables)


def print_plan(plan: Plan, file: IO[str] | None = None) -> None:
    """Print :func:`plan_table` without cutting a number short, however narrow the output."""
    _print(lambda compact: plan_table(plan, compact), file)


def print_missions(name: str, reports: Sequence[Any], keepouts: Mapping[int, Any] | None = None,
                   file: IO[str] | None = None) -> None:
    """Print :func:`mission_table` without cutting a number short, however narrow the output."""
    _print(lambda compact: mission_table(name, reports, keepouts, compact), file)
