"""A UDP relay on 127.0.0.1 between one PX4 SITL and a ground station, that can silence it.

PX4 sends its stream to ``vehicle_port`` (its GCS port) and answers the first address that
talks to it: the relay's own socket there, so it stays the one address PX4 serves. What
arrives from PX4 goes on to the ground station listening on ``gcs_port`` (``udpin:``), from a
second socket whose replies go back to PX4. :meth:`silence_after_request` drops everything,
both ways, once PX4 has asked for a given mission item: the vehicle vanishes mid-upload.
"""

from __future__ import annotations

import select
import socket
import threading

from pymavlink.dialects.v20 import common as mavlink


class UdpRelay:
    def __init__(self, gcs_port: int) -> None:
        self.gcs_addr = ("127.0.0.1", gcs_port)
        self._vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle.bind(("127.0.0.1", 0))
        self.vehicle_port = self._vehicle.getsockname()[1]
        self._gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._gcs.bind(("127.0.0.1", 0))
        self._px4: tuple[str, int] | None = None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._silence_at: int | None = None
        self.silenced = threading.Event()
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="px4 relay", daemon=True)
        self._thread.start()

    def silence_after_request(self, seq: int) -> None:
        """Drop everything (both ways) from the moment PX4 asks for mission item ``seq``."""
        self._silence_at = seq

    def resume(self) -> None:
        self._silence_at = None
        self.silenced.clear()

    def _requests(self, data: bytes) -> list[int]:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            return []
        return [m.seq for m in msgs if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._vehicle, self._gcs], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self._vehicle:
                    self._px4 = addr
                    at = self._silence_at
                    if at is not None and any(s >= at for s in self._requests(data)):
                        self.silenced.set()
                if self.silenced.is_set():
                    self.dropped += 1
                    continue
                if sock is self._vehicle:
                    self._gcs.sendto(data, self.gcs_addr)
                elif self._px4 is not None:
                    self._vehicle.sendto(data, self._px4)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._vehicle.close()
        self._gcs.close()

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
