"""A MemoryVehicle served on a real 127.0.0.1 UDP socket, with HEARTBEATs and a drop hook:
the verified upload (Link, threads, sockets) against a vehicle whose faults are exact."""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from .memory import MemoryVehicle

#: ArduPlane hands a stored item back in the float twin of its integer frame, and a command
#: without a position in frame 0 (shared/ardupilot/README.md).
_ARDUPILOT_FRAME = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
                    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}


def _as_ardupilot_stores(m):
    if m.get_type() == "MISSION_ITEM_INT":
        m.frame = _ARDUPILOT_FRAME.get(m.frame, mavlink.MAV_FRAME_GLOBAL)
    return m


class UdpVehicle:
    def __init__(self, vehicle: MemoryVehicle, autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                 drop_out: Callable[[object], bool] | None = None,
                 corrupt: Callable[[object], object] | None = None):
        self.vehicle = vehicle
        self.autopilot = autopilot
        self.drop_out = drop_out
        self.corrupt = corrupt  # applied to each stored item message on download
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=vehicle.sysid, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.peer = None
        self.heard: list[tuple[float, int, object]] = []  # (time, first byte, message) from the GCS
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="udp-vehicle", daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _send(self, msgs) -> None:
        if self.peer is None:
            return
        for m in msgs:
            if self.drop_out is not None and self.drop_out(m):
                continue
            self.sock.sendto(m.pack(self.mav), self.peer)

    def _run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                self._send([mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_FIXED_WING, self.autopilot, 0, 0, mavlink.MAV_STATE_STANDBY, 3)])
            r, _, _ = select.select([self.sock], [], [], 0.01)
            if r:
                data, self.peer = self.sock.recvfrom(4096)
                for msg in self.parser.parse_buffer(data) or []:
                    self.heard.append((now, data[0], msg))
                    out = self.vehicle.receive(msg, now)
                    if self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
                        out = [_as_ardupilot_stores(m) for m in out]
                    if self.corrupt is not None:
                        out = [self.corrupt(m) if m.get_type() == "MISSION_ITEM_INT" else m for m in out]
                    self._send(out)
            self._send(self.vehicle.poll(time.monotonic()))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()
