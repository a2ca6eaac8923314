"""The flight log (``--log FILE``): the flight's snapshots as JSON Lines, as they come.

One line per :data:`LOG_EVERY_S` of ground time and one at each change of phase, each a
:class:`~.coordination.FlightSnapshot` as a JSON object (what the dashboard showed: per
vehicle its mode, commanded and flown airspeed, distance to go, ETA and its error against the
planned TOT, link age; per coalition its arrival estimate and spread). Each line is written
and flushed whole, so a flight that ends badly (a lost link, Ctrl-C) leaves every second it
flew: the record to read afterwards, e.g. why a coalition did not arrive together.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import IO

from .coordination import FlightSnapshot

#: Ground seconds between logged snapshots.
LOG_EVERY_S = 1.0


def _rounded(value: object) -> object:
    if isinstance(value, float):
        return round(value, 3)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    return value


def snapshot_record(snap: FlightSnapshot) -> dict:
    """One log line: the snapshot as plain JSON values (floats to the millisecond / mm; the
    closest pair as the arrival report gives it)."""
    d = dataclasses.asdict(snap)
    d["closest"] = None if snap.closest is None else snap.closest.to_dict()
    return _rounded(d)  # type: ignore[return-value]


class FlightLog:
    """Writes snapshots to an open text stream, at most one per :data:`LOG_EVERY_S` of ground
    time and one at each change of phase (every one with ``every_s=0``)."""

    def __init__(self, stream: IO[str], every_s: float = LOG_EVERY_S) -> None:
        self._stream = stream
        self._every_s = every_s
        self._due = -float("inf")
        self._phase: str | None = None

    @classmethod
    def open(cls, path: Path, every_s: float = LOG_EVERY_S) -> FlightLog:
        """A log written to ``path`` (replaced), line-buffered; raises ``OSError``."""
        return cls(path.open("w", encoding="utf-8", buffering=1), every_s)

    def write(self, snap: FlightSnapshot) -> None:
        if snap.elapsed_s < self._due and snap.phase == self._phase:
            return
        self._due, self._phase = snap.elapsed_s + self._every_s, snap.phase
        self._stream.write(json.dumps(snapshot_record(snap), separators=(",", ":")) + "\n")
        self._stream.flush()

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: Path) -> list[dict]:
    """The records of a flight log, in order (for reading one back: tests, analysis)."""
    with path.open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
