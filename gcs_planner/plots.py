"""Figures: the plan over the threat field (the paper's Fig. 5).

matplotlib with the Agg backend, so figures are written without a display. The file is
written to a temporary name and renamed, so a failed plot leaves nothing half-written.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path as FilePath

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from .fence import Geofence  # noqa: E402
from .plan import Plan  # noqa: E402


def _draw_fence(ax, fence: Geofence, km: float) -> None:
    """The inclusion fence (dashed outline), the exclusion circles (outlined over the
    keep-out discs) and the rally points."""
    ax.add_patch(Polygon(fence.inclusion * km, closed=True, fill=False, ec="tab:green", ls="--", lw=1.2,
                         label=f"inclusion fence ({fence.inset_m:.0f} m inside the area)"))
    for i, c in enumerate(fence.exclusions):
        ax.add_patch(Circle((c.x * km, c.y * km), c.radius_m * km, fill=False, ec="tab:red", lw=1.2,
                            label="exclusion fence" if i == 0 else None))
    if len(fence.rally):
        ax.plot(fence.rally[:, 0] * km, fence.rally[:, 1] * km, "s", mfc="none", mec="tab:green", ms=11,
                label="rally points", zorder=4)


def plan_figure(plan: Plan, fence: Geofence | None = None) -> Figure:
    """Area, threats and keep-out discs, Voronoi edges, waypoint routes, smoothed paths,
    starts and targets, labelled, with a legend; and the geofence and rally points when
    ``fence`` is given."""
    sc = plan.scenario
    xmin, ymin, xmax, ymax = sc.area_m
    fig, ax = plt.subplots(figsize=(12.5, 9), dpi=110)
    km = 1e-3
    ax.add_collection(LineCollection(plan.graph.ridges * km, colors="0.7", linewidths=0.8,
                                     label="Voronoi edges"))
    if sc.threats:
        tx = [t.x * km for t in sc.threats]
        ty = [t.y * km for t in sc.threats]
        ax.scatter(tx, ty, marker="^", c="tab:red", s=[20 + 25 * t.power for t in sc.threats],
                   label="threats (size ~ power)", zorder=3)
    first = True
    for t in sc.threats:
        if t.radius_m > 0:
            ax.add_patch(Circle((t.x * km, t.y * km), t.radius_m * km, color="tab:red", alpha=0.18,
                                label="keep-out" if first else None))
            first = False
    if fence is not None:
        _draw_fence(ax, fence, km)
    colours = plt.get_cmap("tab10")
    for i, vp in enumerate(plan.vehicles):
        v = vp.vehicle
        c = colours(i % 10)
        ax.plot(v.x * km, v.y * km, "o", color=c, ms=7, zorder=4)
        ax.annotate(f"UAV{v.id}", (v.x * km, v.y * km), textcoords="offset points", xytext=(-10, 8),
                    fontsize=9, color=c)
        if vp.path is None or vp.route is None:
            continue
        w = vp.route.waypoints * km
        ax.plot(w[:, 0], w[:, 1], "--", color=c, lw=0.9, alpha=0.8)
        p = vp.path.sample(50.0) * km
        ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.8,
                label=f"UAV{v.id} -> target {vp.target_id}: {vp.path.length_m / 1e3:.1f} km "
                      f"at {vp.speed_mps:.1f} m/s")
    for t in sc.targets:
        ax.plot(t.x * km, t.y * km, "*", color="black", ms=16, zorder=5)
        tot = next((c.tot_s for c in plan.coalitions if c.target.id == t.id), None)
        label = f"target {t.id}" + (f"\nTOT {tot:.0f} s" if tot is not None else "")
        ax.annotate(label, (t.x * km, t.y * km), textcoords="offset points", xytext=(8, -18), fontsize=9)
    _mark_closest(ax, plan, km)
    ax.plot([], [], "k--", lw=0.9, label="waypoint routes")
    ax.plot([], [], "k*", ms=10, label="targets")
    ax.set_xlim(xmin * km, xmax * km)
    ax.set_ylim(ymin * km, ymax * km)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(f"{sc.name}: solver {plan.solver}, objective {plan.objective:.2f}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0)
    ax.grid(alpha=0.2)
    fig.tight_layout()
    return fig


#: How many of the closest pairs Fig. 5 marks.
MARKED_PAIRS = 3


def _mark_closest(ax, plan: Plan, km: float) -> None:
    """Mark where pairs meet: every conflict, else the closest pairs that only their
    altitude layers separate (closer than the horizontal minimum)."""
    rep = plan.separation
    if rep is None:
        return
    closest = [rep.table.pair(k) for k in range(min(MARKED_PAIRS, len(rep.table)))]
    marked = list(rep.conflicts) or [p for p in closest if p.horizontal_m < rep.minimum.horizontal_m]
    for n, p in enumerate(marked):
        colour = "tab:orange" if p.separated else "tab:red"
        label = ("conflicts" if not p.separated else "closest pairs (separated by altitude)")
        ax.plot(p.at_en[0] * km, p.at_en[1] * km, "x" if p.separated else "X", color=colour, ms=11,
                mew=2, zorder=6, label=label if n == 0 else None)
        a, b = p.vehicles
        when = "in the holds" if p.in_hold else f"t {p.t_s:.0f} s"
        ax.annotate(f"{a}-{b}: {p.horizontal_m:.0f} m h, {p.vertical_m:.0f} m v, {when}",
                    (p.at_en[0] * km, p.at_en[1] * km), textcoords="offset points",
                    xytext=(-60, 10 + 11 * (n % 3)), fontsize=7, color=colour)


def figure_format(out: str | os.PathLike) -> str:
    """The format a figure at ``out`` is written in: its suffix, PNG without one. Raises
    ``ValueError`` naming the formats matplotlib writes when the suffix is none of them."""
    fmt = FilePath(out).suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(f"a figure cannot be written as .{fmt}: name it .png, or one of "
                         f"{', '.join(sorted(supported))}")
    return fmt


def save_figure(fig: Figure, out: str | os.PathLike) -> None:
    """Write ``fig`` to ``out`` atomically (temporary file in the same folder, then rename)."""
    fmt = figure_format(out)
    out = FilePath(out)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix or ".png",
                               dir=out.parent if str(out.parent) else ".")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        fig.savefig(tmp, format=fmt)
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise
    finally:
        plt.close(fig)


def plot_plan(plan: Plan, out: str | os.PathLike, fence: Geofence | None = None) -> None:
    """Draw the plan (Fig. 5), with its geofence when given, into a PNG file."""
    save_figure(plan_figure(plan, fence), out)


def arrival_figure(plan: Plan, distance_log: dict[int, list[tuple[float, float]]],
                   arrival_s: dict[int, float | None]) -> Figure:
    """The paper's Fig. 6: distance to the assigned target against time, a panel per coalition."""
    n = max(1, len(plan.coalitions))
    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 4.8), dpi=110, squeeze=False)
    for ax, c in zip(axes[0], plan.coalitions, strict=False):
        for vid in c.vehicle_ids:
            log = distance_log.get(vid) or []
            if not log:
                continue
            t, d = zip(*log, strict=True)
            line, = ax.plot(t, [x / 1000 for x in d], lw=1.6, label=f"UAV{vid}")
            a = arrival_s.get(vid)
            if a is not None:
                ax.axvline(a, color=line.get_color(), ls=":", lw=1)
        ax.axvline(c.tot_s, color="black", ls="--", lw=1, label=f"planned TOT {c.tot_s:.1f} s")
        times = [arrival_s.get(v) for v in c.vehicle_ids]
        spread = (max(times) - min(times)) if times and all(x is not None for x in times) else None
        title = f"target {c.target.id}: coalition {', '.join(map(str, c.vehicle_ids))}"
        if spread is not None:
            title += f" (spread {spread:.2f} s)"
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("time since synchronised start (s)")
        ax.set_ylabel("distance to target (km)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_arrivals(plan: Plan, distance_log: dict[int, list[tuple[float, float]]],
                  arrival_s: dict[int, float | None], out: str | os.PathLike) -> None:
    """Draw Fig. 6 of a flown plan into a PNG file."""
    save_figure(arrival_figure(plan, distance_log, arrival_s), out)
