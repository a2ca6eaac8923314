"""MAVLink 2 message signing for a keyed mock vehicle (pymavlink's signing, set up here).

A keyed vehicle signs everything it sends and accepts, unsigned, only the
messages a peer needs to find it (HEARTBEAT, RADIO_STATUS). Anything else that
arrives unsigned, wrongly signed or replayed (pymavlink checks the 48-bit
timestamp per stream) is dropped before the autopilot sees it; the rejected
message ids are collected so the vehicle can say so in a STATUSTEXT. The key is
never printed or logged.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: Unsigned messages a keyed vehicle still accepts: discovery only.
UNSIGNED_ALLOWED = frozenset(
    {mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS}
)
_EPOCH_2015 = 1420070400


def signing_timestamp(now: float | None = None) -> int:
    """MAVLink signing timestamp: 10-microsecond units since 2015-01-01 UTC."""
    t = time.time() if now is None else now
    return int(max(t - _EPOCH_2015, 0) * 100_000)


class SigningGate:
    """Signs outgoing frames and filters incoming ones for one vehicle's codec."""

    def __init__(
        self, encoder: mavlink.MAVLink, decoder: mavlink.MAVLink, key: bytes, link_id: int = 0
    ) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key is 32 bytes")
        stamp = signing_timestamp()
        encoder.signing.secret_key = key
        encoder.signing.sign_outgoing = True
        encoder.signing.link_id = link_id
        encoder.signing.timestamp = stamp
        decoder.signing.secret_key = key
        decoder.signing.timestamp = stamp
        decoder.signing.allow_unsigned_callback = self._allow_unsigned
        self.rejected: list[int] = []

    def _allow_unsigned(self, _mav: mavlink.MAVLink, msg_id: int) -> bool:
        if msg_id in UNSIGNED_ALLOWED:
            return True
        self.rejected.append(msg_id)
        return False

    def take_rejected(self) -> list[int]:
        out, self.rejected = self.rejected, []
        return out

    def __repr__(self) -> str:  # never show the key
        return "SigningGate(key=<hidden>)"
