"""Free loopback UDP ports for the network tests."""

from __future__ import annotations

import random
import socket


def free_base_port(count: int = 4) -> int:
    """A base port such that 127.0.0.1:(base+1 .. base+count) are free UDP ports right now."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 60000 - count)
        socks = []
        try:
            for k in range(1, count + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return base
    raise RuntimeError("no free block of UDP ports on 127.0.0.1")
