"""Ground station and mock fleet in one process on one simulated clock (no sockets).

:class:`~tests.harness.world.SimWorld` is a :class:`gcs_planner.link.loop.World`: the
ground station's I/O loop asks it for the time and waits on it, and each wait moves the
mock fleet one fixed step forward and carries the datagrams both ways through seeded
fault lines (loss, latency, duplication, reordering). The same run gives the same
result every time, and a flight of many simulated minutes takes a second or two.
"""

from .world import MemoryConnection, SimWorld

__all__ = ["MemoryConnection", "SimWorld"]
