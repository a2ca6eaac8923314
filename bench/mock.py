"""How many vehicles one sitl-mock process simulates while keeping telemetry at its rates.

For each speedup and fleet size, a fleet runs in this process and a separate
receiver process (one UDP socket on 127.0.0.1) asks every vehicle for its
telemetry and counts what arrives for a few wall seconds. A size "keeps up"
when the median over repeated runs of

    received messages / (stream rates x simulated seconds run x vehicles)

and of simulated seconds run / (speedup x wall seconds) is at least --threshold
(default 0.95): the simulation runs at its speedup and every stream (HEARTBEAT 1 Hz, SYS_STATUS 1 Hz, GLOBAL_POSITION_INT, VFR_HUD,
ATTITUDE 4 Hz, MISSION_CURRENT 1 Hz of simulated time) reaches the peer.
Sizes grow by doubling, then bisect between the last good and first bad one.

    python bench/mock.py --speedups 1,50 --repeats 3 --seconds 3
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import socket
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sitl_mock.fleet import Fleet  # noqa: E402
from sitl_mock.telemetry import DEFAULT_INTERVALS  # noqa: E402

MSGS_PER_SIM_S = sum(1.0 / iv for iv in DEFAULT_INTERVALS.values())
MAX_VEHICLES = 254  # MAVLink system ids 1..254 (255 is the ground station's)


def _receiver(ports: list[int], seconds: float, ready, done, result) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3).pack(mav)
    for p in ports:
        sock.sendto(hb, ("127.0.0.1", p))
    # let every vehicle learn our address, then count for exactly `seconds`
    t_warm = time.monotonic() + 0.5
    while time.monotonic() < t_warm:
        with contextlib.suppress(TimeoutError):
            sock.recvfrom(65535)
    ready.set()
    count = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            sock.recvfrom(65535)
            count += 1
        except TimeoutError:
            pass
    done.set()
    sock.close()
    result.put(count)


def measure(n: int, speedup: float, seconds: float, base_port: int) -> float:
    """For one run: the smaller of (simulated seconds run / speedup x wall seconds) and
    (telemetry received / telemetry those simulated seconds should produce)."""
    fleet = Fleet(vehicles=n, base_port=base_port, speedup=speedup, boot_s=0.0, airborne=True)
    ctx = mp.get_context("spawn")
    ready, done, result = ctx.Event(), ctx.Event(), ctx.Queue()
    with fleet:
        ports = [fleet.port(k) for k in fleet.ids]
        proc = ctx.Process(target=_receiver, args=(ports, seconds, ready, done, result))
        proc.start()
        ready.wait(60)
        sim0, wall0 = fleet.stats().sim_time_s, time.monotonic()
        done.wait(seconds + 60)
        sim1, wall1 = fleet.stats().sim_time_s, time.monotonic()
        got = result.get(timeout=60)
        proc.join(10)
    sim_rate = (sim1 - sim0) / (speedup * (wall1 - wall0))
    delivered = got / (MSGS_PER_SIM_S * (sim1 - sim0) * n)
    return min(sim_rate, delivered)


def keeps_up(n: int, speedup: float, args) -> tuple[bool, float]:
    ratios = [measure(n, speedup, args.seconds, args.base_port) for _ in range(args.repeats)]
    med = statistics.median(ratios)
    print(f"  speedup {speedup:g}: {n:4d} vehicles -> median {med:.3f} (worse of sim rate and telemetry delivered) "
          f"(runs: {', '.join(f'{r:.3f}' for r in ratios)})", flush=True)  # fmt: skip
    return med >= args.threshold, med


def capacity(speedup: float, args) -> int:
    good, n = 0, 1
    bad = None
    while n <= args.max_vehicles:
        ok, _ = keeps_up(n, speedup, args)
        if not ok:
            bad = n
            break
        good = n
        if n == args.max_vehicles:
            break
        n = min(2 * n, args.max_vehicles)
    while bad is not None and bad - good > max(1, good // 8):
        mid = (good + bad) // 2
        ok, _ = keeps_up(mid, speedup, args)
        good, bad = (mid, bad) if ok else (good, mid)
    return good


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--speedups", default="1,50")
    p.add_argument("--seconds", type=float, default=3.0, help="wall seconds counted per run")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threshold", type=float, default=0.95)
    p.add_argument("--max-vehicles", type=int, default=MAX_VEHICLES)
    p.add_argument("--base-port", type=int, default=40000)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    results = {}
    for sp in (float(s) for s in args.speedups.split(",")):
        results[sp] = capacity(sp, args)
        print(
            f"speedup {sp:g}: {results[sp]} vehicles keep >= {args.threshold:.0%} of their telemetry",
            flush=True,
        )
    if args.json:
        print(json.dumps({f"{k:g}": v for k, v in results.items()}))


if __name__ == "__main__":
    main()
