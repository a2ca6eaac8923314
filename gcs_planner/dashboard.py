"""The terminal view of a flight: rich renderables (and plain lines) built from a snapshot.

Rendering is a pure function of :class:`~gcs_planner.coordination.FlightSnapshot`, so it is
tested by rendering a snapshot; the flight loop owns the terminal through :class:`Dashboard`.
"""

from __future__ import annotations

import sys
from typing import TextIO

from rich import box
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from .coordination import FlightSnapshot, VehicleStatus


def _f(value: float | None, fmt: str, scale: float = 1.0) -> str:
    return "-" if value is None else format(value * scale, fmt)


def _age(v: VehicleStatus) -> Text:
    if v.link_age_s is None:
        return Text("no link", style="bold red")
    text = f"{v.link_age_s:.1f}s"
    return Text(f"STALE {text}", style="bold red") if v.stale else Text(text)


def render(snap: FlightSnapshot) -> Group:
    """The dashboard: a row per vehicle, a row per coalition, and the phase line."""
    head = Text.assemble(
        ("gcs-planner ", "bold"), f"t = {snap.t_s:7.1f} s   phase: ", (snap.phase, "bold cyan"),
        "   speed correction: ", ("on" if snap.correcting else "off", "green" if snap.correcting else "yellow"),
    )
    # compact enough for an 80-column terminal: no vertical rules, two-line headers
    vt = Table(expand=False, header_style="bold", box=box.SIMPLE_HEAD, padding=0,
               show_edge=False)
    for col in ("UAV", "tgt", "mode", "arm", "cmd\nm/s", "air\nm/s", "gnd\nm/s", "flown\nkm",
                "to go\nkm", "ETA\ns", "err\ns", "xtrk\nm", "link"):
        vt.add_column(col, justify="right", no_wrap=True)
    for v in snap.vehicles:
        style = "dim" if v.stale else None
        err = _f(v.eta_error_s, "+.1f")
        vt.add_row(
            str(v.id), "-" if v.target_id is None else str(v.target_id), v.mode,
            "yes" if v.armed else "no", _f(v.commanded_mps, ".1f"), _f(v.airspeed_mps, ".1f"),
            _f(v.groundspeed_mps, ".1f"), _f(v.flown_m, ".2f", 1e-3), _f(v.to_go_m, ".2f", 1e-3),
            _f(v.eta_s, ".1f") if v.arrival_s is None else Text(f"{v.arrival_s:.2f} ✓", style="green"),
            err, _f(v.cross_track_m, ".0f"), _age(v), style=style,
        )
    ct = Table(header_style="bold", box=box.SIMPLE_HEAD, padding=(0, 1))
    for col in ("target", "coalition", "TOT s", "arrival s", "predicted\nspread s", "measured\nspread s"):
        ct.add_column(col, justify="right")
    for c in snap.coalitions:
        ct.add_row(str(c.target_id), ", ".join(map(str, c.vehicle_ids)), f"{c.tot_s:.1f}",
                   _f(c.arrival_s, ".1f"), _f(c.predicted_spread_s, ".2f"), _f(c.measured_spread_s, ".2f"))
    parts: list = [head, vt, ct]
    if snap.closest is not None:
        parts.append(Text(closest_line(snap.closest), style="green" if snap.closest.separated else "bold red"))
    if snap.message:
        parts.append(Text(snap.message, style="yellow"))
    notes = [f"UAV{v.id}: {v.status_text}" for v in snap.vehicles if v.status_text]
    if notes:
        parts.append(Text("\n".join(notes[-4:]), style="dim"))
    return Group(*parts)


def plain_lines(snap: FlightSnapshot) -> list[str]:
    """The same content as periodic plain lines, for output that is not a terminal."""
    out = [f"t={snap.t_s:.1f}s phase={snap.phase} (flight {snap.elapsed_s:.0f}s)"]
    if snap.message:
        out.append(f"  {snap.message}")
    for v in snap.vehicles:
        stale = " STALE" if v.stale else ""
        out.append(
            f"  uav {v.id} tgt {v.target_id} {v.mode} cmd {_f(v.commanded_mps, '.1f')} "
            f"gnd {_f(v.groundspeed_mps, '.1f')} to-go {_f(v.to_go_m, '.0f')} m "
            f"eta {_f(v.eta_s, '.1f')} err {_f(v.eta_error_s, '+.1f')} s "
            f"link {_f(v.link_age_s, '.1f')} s{stale}"
        )
    for c in snap.coalitions:
        out.append(f"  target {c.target_id} tot {c.tot_s:.1f} s predicted spread "
                   f"{_f(c.predicted_spread_s, '.2f')} s")
    if snap.closest is not None:
        out.append(f"  {closest_line(snap.closest)}")
    return out


def closest_line(c) -> str:
    """The closest pair now, against the scenario's minimum separation."""
    a, b = c.vehicles
    return (f"closest pair UAV{a}-UAV{b}: {c.horizontal_m:.0f} m apart, {c.vertical_m:.0f} m above each "
            f"other (margin {c.margin:.2f}{'' if c.separated else ', BELOW THE MINIMUM'})")


class Dashboard:
    """Shows snapshots live on a terminal, or otherwise as plain lines every ``plain_every_s``
    of the flight's clock (``elapsed_s``: it runs in every phase, where ``t_s`` starts only
    at the push) and at every change of phase."""

    def __init__(self, stream: TextIO | None = None, plain_every_s: float = 10.0,
                 force_terminal: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.console = Console(file=self.stream, force_terminal=force_terminal)
        self.live: Live | None = None
        self.plain_every_s = plain_every_s
        self._last_plain = -float("inf")
        self._last_phase: str | None = None

    def __enter__(self) -> Dashboard:
        if self.console.is_terminal:
            self.live = Live(console=self.console, refresh_per_second=4, transient=False)
            self.live.__enter__()
        return self

    def show(self, snap: FlightSnapshot) -> None:
        if self.live is not None:
            self.live.update(render(snap))
        elif (snap.elapsed_s - self._last_plain >= self.plain_every_s or snap.phase != self._last_phase):
            self._last_plain, self._last_phase = snap.elapsed_s, snap.phase
            print("\n".join(plain_lines(snap)), file=self.stream, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self.live is not None:
            self.live.__exit__(None, None, None)
            self.live = None
