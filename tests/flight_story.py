"""A flight log (``--log``) told in a few lines, for a flight test's failure message."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from gcs_planner.flightlog import read_log


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _window(w: list[float] | None) -> str:
    return "-" if w is None else f"{w[0]:.2f}-{w[1]:.2f}"


def flight_story(log: Path, vehicles: Iterable[int], rows: int = 24) -> str:
    """About ``rows`` evenly spaced en-route records of ``vehicles`` (and the last one): per
    vehicle its distance to go, commanded / flown airspeed, ETA error and link age."""
    if not log.exists():
        return f"(no flight log at {log})"
    ids = set(vehicles)
    records = [r for r in read_log(log) if r["phase"] in ("enroute", "done", "failed")]
    if not records:
        return "(the flight log has no en-route record)"
    step = max(len(records) // rows, 1)
    lines = ["t_s  " + "  ".join(f"uav {v}: to_go cmd/air eta_err link reach bias" for v in sorted(ids))]
    for r in records[::step] + ([records[-1]] if (len(records) - 1) % step else []):
        cells = [f"{_f(v['to_go_m'], '.0f')} {_f(v['commanded_mps'], '.2f')}/{_f(v['airspeed_mps'], '.2f')} "
                 f"{_f(v['eta_error_s'], '+.2f')} {_f(v['link_age_s'], '.1f')} "
                 f"{_window(v.get('reach_mps'))} "
                 f"{_f(v.get('bias_mps'), '+.2f')}"
                 for v in sorted(r["vehicles"], key=lambda v: v["id"]) if v["id"] in ids]
        lines.append(f"{r['t_s']:.1f} {r['phase'][:2]}  " + "  ".join(cells))
    return "\n".join(lines)
