"""Shared helpers for the mock's tests: free ports, fleets that always stop, a pymavlink peer."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.fleet import Fleet

from ..ports import free_base_port  # noqa: E402,F401 (re-exported for the mock's tests)

GCS_SYSID, GCS_COMPID = 255, 190




@pytest.fixture
def make_fleet() -> Iterator[Callable[..., Fleet]]:
    """Build and start fleets on free ports; every one is stopped at the end of the test."""
    fleets: list[Fleet] = []

    def make(vehicles: int = 1, **kw) -> Fleet:
        kw.setdefault("boot_s", 0.0)
        n = vehicles if kw.get("scenario") is None else 255
        fleet = Fleet(vehicles=vehicles, base_port=free_base_port(min(n, 8)), **kw)
        fleets.append(fleet)
        return fleet.start()

    yield make
    for f in fleets:
        f.stop()


class Peer:
    """A ground station made of pymavlink's mavutil, talking to one mock vehicle."""

    def __init__(self, port: int, target: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID, source_component=GCS_COMPID
        )
        self.conn.target_system, self.conn.target_component = target, 1
        self.mav = self.conn.mav
        self.target = target

    def hello(self, timeout: float = 5.0) -> mavlink.MAVLink_message:
        """Send heartbeats until the vehicle's heartbeat comes back."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
            if hb is not None and hb.get_srcSystem() == self.target:
                return hb
        raise AssertionError("no HEARTBEAT from the vehicle")

    def expect(self, types: str | list[str], timeout: float = 3.0,
               where: Callable[[mavlink.MAVLink_message], bool] | None = None):  # fmt: skip
        """The next message of the given type(s) (and condition), or None after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if m is not None and m.get_srcSystem() == self.target and (where is None or where(m)):
                return m

    def command(self, cmd: int, *params: float, timeout: float = 3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target, 1, cmd, 0, *p)
        return self.expect("COMMAND_ACK", timeout, where=lambda m: m.command == cmd)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def make_peer() -> Iterator[Callable[..., Peer]]:
    peers: list[Peer] = []

    def make(port: int, target: int = 1) -> Peer:
        p = Peer(port, target)
        peers.append(p)
        return p

    yield make
    for p in peers:
        p.close()
