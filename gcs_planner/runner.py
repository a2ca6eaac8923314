"""Fly a plan over links: the flight machine (:mod:`.flight`) driven by the links' I/O loop.

:func:`fly` is the whole of the I/O around a flight: it puts the :class:`~.flight.Flight`
on the loop of the links (:mod:`.link.loop`), hands an immutable snapshot to
``on_snapshot`` (the dashboard) every ``snapshot_every_s`` of loop time and at each change
of phase, and turns the operator's Ctrl-C into LOITER for every vehicle and
:class:`~.flight.FlightInterrupted`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping

from .coordination import FlightSnapshot
from .flight import ArrivalReport, Flight, FlightError, FlightInterrupted
from .link import Link, shared_loop
from .mission import VehicleMission
from .plan import Plan

#: Loop seconds between snapshots for the dashboard.
SNAPSHOT_EVERY_S = 0.1
#: After Ctrl-C, how long to wait (loop seconds) for every vehicle to acknowledge LOITER.
LOITER_CONFIRM_S = 5.0


def fly(
    plan: Plan,
    links: Mapping[int, Link],
    missions: Mapping[int, VehicleMission],
    *,
    on_snapshot: Callable[[FlightSnapshot], None] | None = None,
    snapshot_every_s: float = SNAPSHOT_EVERY_S,
    **flight_options: object,
) -> ArrivalReport:
    """Fly ``missions`` (verified) on ``links`` to arrival; raises :class:`FlightError`.

    ``flight_options`` are :class:`~.flight.Flight`'s (``correct``, ``attach``,
    ``start_delay_s``, ``align``, ``flight_timeout_s``).
    """
    by_id = {vid: links[vid] for vid in missions}
    idents = {vid: link.wait_vehicle() for vid, link in by_id.items()}
    loop = shared_loop(list(by_id.values()))
    gcs_ids = {link.system_id for link in by_id.values()}
    flight = Flight(plan, idents, missions, gcs_system_id=min(gcs_ids), **flight_options)  # type: ignore[arg-type]

    def emit(now: float) -> None:  # the snapshot is built only for someone who looks
        if on_snapshot is not None:
            on_snapshot(flight.snapshot(now))
    due = [-float("inf")]
    shown = [flight.phase]

    def on_step(now: float) -> None:
        for vid, link in by_id.items():
            if link.closed and not flight.done:
                raise FlightError(vid, f"link lost: {link.error or 'closed'}")
        if now >= due[0] or flight.phase is not shown[0]:
            due[0], shown[0] = now + snapshot_every_s, flight.phase
            emit(now)

    try:
        loop.drive(flight, lambda: flight.done, on_step=on_step)
    except KeyboardInterrupt:
        now = loop.now()
        loop.send(flight.interrupt(now))
        emit(now)
        with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C: out at once
            # bounded: until every vehicle acknowledges
            loop.drive(flight, lambda: len(flight.loitering) == len(flight.trackers), LOITER_CONFIRM_S)
        late = sorted(set(flight.trackers) - set(flight.loitering))
        note = f" (not confirmed by vehicle {', '.join(map(str, late))})" if late else ""
        raise FlightInterrupted(f"interrupted: every vehicle was told to LOITER{note}") from None
    if flight.error is not None:
        emit(loop.now())  # the failed phase, for the dashboard and the flight log
        raise flight.error
    emit(loop.now())
    return flight.report()


__all__ = ["FlightError", "FlightInterrupted", "fly"]
