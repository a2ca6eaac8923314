"""Length-matched flyable paths (Eq. 6; Anderson, Beard & McLain's trajectory smoother).

PLACEHOLDER interface: ``smooth`` returns the waypoint polyline unchanged until the
smoothing work lands. The public surface (``Path``, ``smooth``, ``elongate``) is the
contract the rest of the planner uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Path:
    """A flyable path in local metres (east, north), start to end."""

    vertices: np.ndarray  # (N, 2) polyline (placeholder representation)

    @property
    def length_m(self) -> float:
        """Exact length of the path (the length used for timing)."""
        return float(np.linalg.norm(np.diff(self.vertices, axis=0), axis=1).sum())

    @property
    def start(self) -> np.ndarray:
        return self.vertices[0]

    @property
    def end(self) -> np.ndarray:
        return self.vertices[-1]

    def sample(self, spacing_m: float = 50.0) -> np.ndarray:
        """Points along the path at most ``spacing_m`` apart, first = start, last = end."""
        out = [self.vertices[:1]]
        for a, b in zip(self.vertices[:-1], self.vertices[1:], strict=True):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
            t = np.linspace(0.0, 1.0, n + 1)[1:, None]
            out.append(a + t * (b - a))
        return np.vstack(out)


def smooth(waypoints: np.ndarray, turn_radius_m: float) -> Path:
    """Smooth a waypoint route into a flyable path of the same length (placeholder)."""
    return Path(np.asarray(waypoints, dtype=float))


def elongate(
    path: Path,
    extra_m: float,
    turn_radius_m: float,
    keepouts: Sequence[tuple[float, float, float]] = (),
    area: tuple[float, float, float, float] | None = None,
) -> Path:
    """Lengthen ``path`` by exactly ``extra_m`` metres, flyably (placeholder)."""
    raise NotImplementedError
