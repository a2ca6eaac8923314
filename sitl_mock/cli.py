"""``sitl-mock``: run a fleet of mock fixed-wing autopilots on UDP until Ctrl-C or SIGTERM.

Parses, builds a :class:`~sitl_mock.fleet.Fleet`, prints one status line per
vehicle, waits. Bad arguments, a bad scenario file or a port in use give one
line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections.abc import Sequence

from sitl_mock.fleet import DEFAULT_HOME, Fleet
from sitl_mock.link import FaultModel, PortInUseError
from sitl_mock.mission_server import UploadMode
from sitl_mock.modes import VehicleIdentity


class UsageError(Exception):
    """A command-line mistake, reported as one line with exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{what} must be {n} comma-separated numbers, got {text!r}"
        ) from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"{what} must be {n} comma-separated finite numbers, got {text!r}"
        )
    return values


def _home(text: str) -> tuple[float, float, float]:
    lat, lon, alt = _floats(text, 3, "--home LAT,LON,ALT")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home latitude/longitude out of range: {text!r}")
    return lat, lon, alt


def _wind(text: str) -> tuple[float, float]:
    return _floats(text, 2, "--wind-mps E,N")  # type: ignore[return-value]


def _number(kind: type, lo: float, hi: float, what: str):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(
                f"{what} must be between {lo:g} and {hi:g}, got {text}"
            )
        return v

    return parse


def _key(text: str) -> bytes:
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            "--signing-key must be hexadecimal (64 digits for 32 bytes)"
        ) from None
    if len(key) != 32:
        raise argparse.ArgumentTypeError(
            f"--signing-key must be 32 bytes (64 hex digits), got {len(key)} bytes"
        )
    return key


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="sitl-mock",
        description="A fleet of mock fixed-wing MAVLink autopilots on UDP 127.0.0.1.",
    )
    p.add_argument(
        "--vehicles",
        type=_number(int, 1, 254, "--vehicles"),
        default=4,
        help="number of vehicles, system ids 1..N (default 4; ignored with --scenario)",
    )
    p.add_argument(
        "--base-port",
        type=_number(int, 1, 65534, "--base-port"),
        default=14540,
        help="vehicle k listens on UDP 127.0.0.1:(base-port + k) (default 14540)",
    )
    p.add_argument(
        "--speedup",
        type=_number(float, 1e-3, 1e4, "--speedup"),
        default=1.0,
        help="simulated seconds per wall-clock second (default 1)",
    )
    p.add_argument(
        "--loss",
        type=_number(float, 0, 1, "--loss"),
        default=0.0,
        help="probability that a datagram is lost, each direction (default 0)",
    )
    p.add_argument(
        "--latency-ms",
        type=_number(float, 0, 60000, "--latency-ms"),
        default=0.0,
        help="one-way link latency in wall-clock milliseconds (default 0)",
    )
    p.add_argument(
        "--duplicate",
        type=_number(float, 0, 1, "--duplicate"),
        default=0.0,
        help="probability that a datagram is sent twice (default 0)",
    )
    p.add_argument(
        "--reorder",
        type=_number(float, 0, 1, "--reorder"),
        default=0.0,
        help="probability that a datagram is held back so later ones overtake it (default 0)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="seed for the link faults (default: random)"
    )
    p.add_argument(
        "--wind-mps",
        type=_wind,
        default=(0.0, 0.0),
        metavar="E,N",
        help="wind velocity east,north in m/s (default 0,0)",
    )
    p.add_argument(
        "--home",
        type=_home,
        default=DEFAULT_HOME,
        metavar="LAT,LON,ALT",
        help="where vehicles stand without --scenario (default ArduPilot SITL's CMAC)",
    )
    p.add_argument(
        "--scenario",
        default=None,
        metavar="FILE",
        help="place the scenario's vehicles at their starts (ids = system ids)",
    )
    p.add_argument(
        "--airborne",
        action="store_true",
        help="start flying at the start heading and the scenario altitude",
    )
    p.add_argument(
        "--upload",
        choices=[m.value for m in UploadMode],
        default=None,
        help="mission upload behaviour (default: in-place for ardupilot, atomic for px4)",
    )
    p.add_argument(
        "--autopilot",
        choices=[i.value for i in VehicleIdentity],
        default="ardupilot",
        help="identity reported in HEARTBEAT and its conventions (default ardupilot)",
    )
    p.add_argument(
        "--legacy-requests",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="request uploaded items with MISSION_REQUEST (default: as the identity's autopilot "
        "does: ArduPlane 4.x always, PX4 never)",
    )
    p.add_argument(
        "--boot-s",
        type=_number(float, 0, 600, "--boot-s"),
        default=3.0,
        help="simulated seconds of boot phase (INITIALISING; default 3)",
    )
    p.add_argument(
        "--signing-key",
        type=_key,
        default=None,
        metavar="HEX",
        help="MAVLink 2 signing key (32 bytes as hex); unsigned commands are ignored",
    )
    return p  # fmt: skip


def _describe(fleet: Fleet) -> list[str]:
    lines = []
    for k in fleet.ids:
        ap = fleet.autopilots[k]
        s = ap.snapshot()
        where = (
            f"flying at {s.alt:.0f} m, heading {s.heading_deg:.0f} deg"
            if s.airborne
            else "on the ground"
        )
        lines.append(
            f"vehicle {k}: udp 127.0.0.1:{fleet.port(k)}  {ap.cfg.identity.value} ({ap.server.upload_mode.value} upload)"
            f"  at {s.lat:.6f},{s.lon:.6f}  {where}  airspeed {ap.airframe.v_min:g}-{ap.airframe.v_max:g} m/s"
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-mock``; returns (and exits with) the status."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as err:
        print(f"sitl-mock: error: {err}", file=sys.stderr)
        sys.exit(2)
    faults = FaultModel(loss=args.loss, latency_s=args.latency_ms / 1000.0, duplicate=args.duplicate,
                        reorder=args.reorder, seed=args.seed)  # fmt: skip
    try:
        fleet = Fleet(vehicles=args.vehicles, base_port=args.base_port, speedup=args.speedup,
                      scenario=args.scenario, home=args.home, airborne=args.airborne, wind=args.wind_mps,
                      faults=faults, upload=args.upload, identity=args.autopilot,
                      legacy_requests=args.legacy_requests, boot_s=args.boot_s,
                      signing_key=args.signing_key)  # fmt: skip
        fleet.start()
    except PortInUseError as err:
        print(
            f"sitl-mock: error: {err} (is another sitl-mock running? try --base-port)",
            file=sys.stderr,
        )
        sys.exit(2)
    except (ValueError, OSError) as err:  # ScenarioError is a ValueError
        print(f"sitl-mock: error: {err}", file=sys.stderr)
        sys.exit(2)
    done = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        for line in _describe(fleet):
            print(line)
        extra = []
        if args.speedup != 1.0:
            extra.append(f"speedup {args.speedup:g}x")
        if faults.active:
            extra.append(f"link faults loss={args.loss:g} latency={args.latency_ms:g}ms "
                         f"duplicate={args.duplicate:g} reorder={args.reorder:g}")  # fmt: skip
        if args.signing_key is not None:
            extra.append("MAVLink 2 signing required")
        print(
            "sitl-mock: running" + (f" ({', '.join(extra)})" if extra else "") + "; Ctrl-C to stop",
            flush=True,
        )
        while not done.wait(0.5):
            pass
    finally:
        fleet.stop()
    print("sitl-mock: stopped", flush=True)
    return 0
