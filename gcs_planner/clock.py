"""Each vehicle's clock (``time_boot_ms``) mapped to the ground station's, in one place.

The ground station has one time base: the ``now`` its I/O loop passes to every machine
(``time.monotonic()`` on a real link, a simulated clock in tests). A vehicle stamps its
telemetry with its own boot time, which runs at another rate when it is a simulator at
``--speedup``. Each stamp arrives some delay after it was made, and that delay varies: a
busy ground station reads a burst of messages late. So :class:`VehicleClock` trusts the
*least delayed* stamps (the lower envelope, as clock synchronisation does): per bin of
:data:`BIN_S` ground seconds it keeps the stamp that implies the latest vehicle time; the
rate (vehicle seconds per ground second) is the slope between the least delayed stamps of
the older and the newer half of the last :data:`RATE_WINDOW_S`, and times are extrapolated
from the least delayed stamp of the last :data:`ANCHOR_S`. Pure: fed, never reads a clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

#: Ground seconds per bin of stamps (one kept per bin: the least delayed).
BIN_S = 0.05
#: The rate is fitted over this many ground seconds of bins, once they span RATE_MIN_S.
RATE_WINDOW_S = 10.0
RATE_MIN_S = 0.5
#: The rate is refitted every this many bins.
FIT_EVERY = 10
#: Times are extrapolated from the least delayed stamp of this recent span.
ANCHOR_S = 1.0


@dataclass
class VehicleClock:
    """One vehicle's boot clock against the ground station's clock."""

    vehicle_s: float | None = None  # latest vehicle time seen (s since its boot)
    ground_s: float = 0.0  # ground time at which it arrived
    rate: float = 1.0  # vehicle seconds per ground second
    _bins: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=int(RATE_WINDOW_S / BIN_S)))
    _bin: tuple[float, float] | None = None  # (ground, vehicle): the least delayed of the open bin
    _bin_start: float = 0.0
    _anchor: tuple[float, float] | None = None
    _closed: int = 0

    def _delay(self, stamp: tuple[float, float]) -> float:
        """Ground time of a stamp less its vehicle time on the ground time scale (the
        stamp's delay, up to a constant): the smaller, the fresher."""
        return stamp[0] - stamp[1] / self.rate

    def update(self, time_boot_ms: int, now: float) -> None:
        """A stamped message (``time_boot_ms``) arrived at ground time ``now``."""
        tb = time_boot_ms / 1000.0
        if self.vehicle_s is not None and tb < self.vehicle_s - 1.0:  # the vehicle rebooted
            self._bins.clear()
            self._bin, self._anchor = None, None
        stamp = (now, tb)
        self.vehicle_s, self.ground_s = tb, now
        if self._bin is None or now - self._bin_start >= BIN_S:
            if self._bin is not None:
                self._bins.append(self._bin)
                self._closed += 1
                if self._closed % FIT_EVERY == 0:
                    self._fit()
            self._bin, self._bin_start = stamp, now
        elif self._delay(stamp) < self._delay(self._bin):
            self._bin = stamp
        anchor = self._anchor
        if anchor is None or now - anchor[0] > ANCHOR_S:
            recent = [b for b in self._bins if now - b[0] <= ANCHOR_S] + [self._bin]
            self._anchor = min(recent, key=self._delay)
        elif self._delay(stamp) <= self._delay(anchor):
            self._anchor = stamp

    def _fit(self) -> None:
        bins = self._bins
        if len(bins) < 4 or bins[-1][0] - bins[0][0] < RATE_MIN_S:
            return
        mid = 0.5 * (bins[0][0] + bins[-1][0])
        old = min((b for b in bins if b[0] <= mid), key=self._delay)
        new = min((b for b in bins if b[0] > mid), key=self._delay)
        if new[0] - old[0] > 0.5 * RATE_MIN_S and new[1] > old[1]:
            self.rate = (new[1] - old[1]) / (new[0] - old[0])

    @property
    def known(self) -> bool:
        return self.vehicle_s is not None

    def vehicle_at(self, now: float) -> float | None:
        """The vehicle's clock at ground time ``now`` (extrapolated from the freshest stamp)."""
        if self.vehicle_s is None or self._anchor is None:
            return None
        g, tb = self._anchor
        return max(tb + (now - g) * self.rate, self.vehicle_s)

    def ground_at(self, vehicle_s: float) -> float | None:
        """The ground time at which the vehicle's clock reads ``vehicle_s``."""
        if self._anchor is None:
            return None
        g, tb = self._anchor
        return g + (vehicle_s - tb) / max(self.rate, 1e-6)

    def ground_span(self, vehicle_seconds: float) -> float:
        """Ground seconds that ``vehicle_seconds`` of this vehicle's time take."""
        return vehicle_seconds / max(self.rate, 1e-6)
