"""MAVLink 2 message signing on the ground station's links: the key and its wiring.

The key is 32 bytes (mavlink.io, "Message Signing"). A user hands it in one of three forms
(:func:`parse_signing_key`), never echoed back: errors name the form and what is wrong,
not the characters; :class:`SigningKey` hides the bytes from ``repr`` and ``str``.

On a keyed link (:func:`enable_signing`) the ground station signs every frame it sends
with the link's own link id and a 48-bit timestamp in 10 µs units since 2015-01-01 UTC,
monotonic across every link of the process (:func:`signing_timestamp`); pymavlink adds 1
per frame and catches up with the newest timestamp it accepts. Incoming frames are
accepted only when signed with the key (unsigned ones only with ``accept_unsigned``).

pymavlink's own check records a stream's timestamp *before* it compares the signature,
so a single forged frame with a timestamp near 2^48 would make every later genuine frame
of that stream look like a replay. :func:`enable_signing` installs a check that compares
the signature first and only then moves the stream's timestamp (the spec's order).
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import re
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

KEY_BYTES = 32
EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z in Unix seconds
_HEX = re.compile(r"^[0-9a-fA-F]*$")
#: How far behind our clock a new stream's first timestamp may be (pymavlink's rule: 1 min).
NEW_STREAM_SLACK = 6000 * 1000


class SigningKeyError(ValueError):
    """A ``--signing-key`` that cannot be used (bad input): the message never holds the key."""


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink 2 signing key and where it came from (``source``, key-free)."""

    secret: bytes = field(repr=False)
    source: str = "hex"

    def __post_init__(self) -> None:
        if len(self.secret) != KEY_BYTES:
            raise SigningKeyError(f"a MAVLink 2 signing key is {KEY_BYTES} bytes, not {len(self.secret)}")

    def __repr__(self) -> str:
        return f"SigningKey(<hidden>, source={self.source!r})"

    __str__ = __repr__


def _from_hex(text: str, where: str) -> bytes:
    text = text.strip()
    if not _HEX.match(text):
        raise SigningKeyError(f"{where} is not hexadecimal: expected {2 * KEY_BYTES} hex digits (32 bytes)")
    if len(text) != 2 * KEY_BYTES:
        raise SigningKeyError(f"{where} has {len(text)} hex digits: expected {2 * KEY_BYTES} (32 bytes)")
    return bytes.fromhex(text)


def parse_signing_key(spec: str, environ: Mapping[str, str] | None = None) -> SigningKey:
    """The key from ``HEX`` (64 hex digits), ``@FILE`` (a file holding them) or ``env:NAME``.

    Raises :class:`SigningKeyError` with a message that names the form, the file or the
    variable, never the key or any part of it.
    """
    env = os.environ if environ is None else environ
    if spec.startswith("@"):
        path = Path(spec[1:])
        if not spec[1:]:
            raise SigningKeyError("--signing-key @FILE: no file named")
        try:
            text = path.read_text(encoding="ascii", errors="strict")
        except FileNotFoundError:
            raise SigningKeyError(f"--signing-key file {path}: no such file") from None
        except UnicodeDecodeError:
            raise SigningKeyError(f"--signing-key file {path}: is not text holding hex digits") from None
        except OSError as err:
            raise SigningKeyError(f"--signing-key file {path}: {err.strerror}") from None
        return SigningKey(_from_hex(text, f"the key in {path}"), source=f"file {path}")
    if spec.startswith("env:"):
        name = spec[4:]
        if not name:
            raise SigningKeyError("--signing-key env:NAME: no variable named")
        if name not in env:
            raise SigningKeyError(f"--signing-key env:{name}: environment variable {name} is not set")
        return SigningKey(_from_hex(env[name], f"environment variable {name}"), source=f"env {name}")
    return SigningKey(_from_hex(spec, "--signing-key"), source="hex")


# ------------------------------------------------------------------ timestamps and link ids

_stamp_lock = threading.Lock()
_last_stamp = 0
_link_ids = itertools.count(1)


def signing_timestamp(now: float | None = None) -> int:
    """A signing timestamp (10 µs units since 2015-01-01 UTC), strictly increasing per process.

    Each link starts from a fresh one; a wall clock that steps back never repeats a value.
    """
    global _last_stamp
    t = time.time() if now is None else now
    stamp = int(max(t - EPOCH_2015, 0.0) * 100_000)
    with _stamp_lock:
        # leave room: each link adds 1 per frame it signs from its starting value
        stamp = max(stamp, _last_stamp + 1)
        _last_stamp = stamp
    return stamp


def next_link_id() -> int:
    """A link id (1-255, cycling) for the next keyed link of this process."""
    return (next(_link_ids) - 1) % 255 + 1


# ------------------------------------------------------------------ wiring into pymavlink


@dataclass
class SigningStats:
    """What the signature checks of one link saw (for diagnosing a key mismatch)."""

    good: int = 0
    bad: int = 0  # signed, but not with our key (or a replay): always refused
    unsigned_refused: int = 0
    unsigned_accepted: int = 0


def _check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """The spec's check, signature first: a forged frame never moves a stream's timestamp."""
    signing = mav.signing
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False  # a replay, or an older frame overtaken by a newer one
    elif timestamp + NEW_STREAM_SLACK < signing.timestamp:
        return False  # a new stream far in the past: a recorded session played back
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def enable_signing(mav: Any, key: SigningKey, *, link_id: int | None = None,
                   accept_unsigned: bool = False) -> tuple[int, SigningStats]:
    """Sign everything ``mav`` (a pymavlink ``MAVLink``) sends; accept only frames signed with
    ``key`` (and unsigned ones if ``accept_unsigned``). Returns (link id, stats)."""
    lid = next_link_id() if link_id is None else link_id
    if not 0 <= lid <= 255:
        raise ValueError(f"a signing link id is 0-255, not {lid}")
    stats = SigningStats()
    signing = mav.signing
    signing.secret_key = key.secret
    signing.sign_outgoing = True
    signing.link_id = lid
    signing.timestamp = signing_timestamp()

    failed_signature = [False]  # the frame pymavlink asks about next was signed, wrongly

    def allow_unsigned(_mav: Any, _msg_id: int) -> bool:
        # pymavlink asks about unsigned frames and about frames whose signature failed:
        # the latter are refused even with accept_unsigned (a forgery is not "unsigned")
        if failed_signature[0]:
            failed_signature[0] = False
            return False
        if accept_unsigned:
            stats.unsigned_accepted += 1
        else:
            stats.unsigned_refused += 1
        return accept_unsigned

    def check(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        ok = _check_signature(mav, msgbuf, src_system, src_component)
        if ok:
            stats.good += 1
        else:
            stats.bad += 1
            failed_signature[0] = True
        return ok

    signing.allow_unsigned_callback = allow_unsigned
    mav.check_signature = check  # instance attribute: this link only
    return lid, stats
