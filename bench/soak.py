"""Soak the verified upload: many uploads to a lossy mock fleet whose vehicles drop out.

Each vehicle's worker uploads one mission after another (3-8 items by default, each different
from the one before it), through the same code path as ``gcs-plan upload`` (``verified_upload``
on a :class:`~gcs_planner.link.Link`). The fleet (in-process ``sitl_mock``, on 127.0.0.1)
loses ``--loss`` of the datagrams each way; before a share ``--dropout`` of the uploads
the vehicle is silenced (``fleet.silence``) after a random delay for a random time, half
of the time shorter than the 9 s give-up and half longer, then resumed. With ``--fuzz``
a hostile peer also sprays random bytes, broken frames and absurd messages at every link
(from other system ids, and with ``--spoof`` from the vehicle's own id); with ``--signing``
the fleet and the ground station share a random key (the hostile peer does not have it).

Every upload ends as one of:

- verified: ``verified_upload`` returned, and the mock's own storage holds exactly the plan;
- failed with a clear error: a ``LinkError`` naming the vehicle and the reason;
- corrupted: reported verified while the vehicle holds something else (must be 0);
- silently mixed: failed, the vehicle holds neither the old nor the new mission nor
  nothing, and the error does not say its mission is invalid (must be 0);
- crashed: any other exception (must be 0).

By default (``--clock sim``) the fleet and the ground station run in this process on one
simulated clock (tests/harness: the ground station's I/O loop, the mock fleet stepped by
it, seeded lossy in-memory pipes; hostile datagrams are injected into the pipes), so the
run is deterministic for a seed and 10,000 uploads take minutes; ``--clock real`` runs the
same over UDP in real time at speedup 20 (threads, one link per worker).

Run from the repository root:

    python bench/soak.py [--uploads 200] [--vehicles 4] [--loss 0.2] [--dropout 0.1]
                         [--fuzz] [--spoof] [--signing] [--identity ardupilot|px4]
                         [--items 3,8] [--seed 1] [--clock sim|real] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_planner.link import (  # noqa: E402
    Link,
    LinkError,
    SigningKey,
    WaitFor,
    open_links,
)
from gcs_planner.mission import Autopilot, MissionItem  # noqa: E402
from gcs_planner.scenario import load_scenario  # noqa: E402
from gcs_planner.upload import (  # noqa: E402
    MissionInvalidError,
    verified_upload,
    verified_upload_task,
)
from sitl_mock.fleet import Fleet  # noqa: E402
from sitl_mock.link import FaultModel  # noqa: E402
from tests.fleet_items import synthetic_items  # noqa: E402
from tests.harness import SimWorld  # noqa: E402
from tests.link.hostile import HostilePeer, random_datagram  # noqa: E402
from tests.ports import free_base_port  # noqa: E402

OUTCOMES = ("verified", "failed", "corrupted", "silently mixed", "crashed")


def _key(items, autopilot: Autopilot) -> list[tuple]:
    skip = 1 if autopilot.home_item else 0
    return [(i.command, i.frame, i.x, i.y, i.z, i.param1, i.param2, i.param3, i.param4) for i in items[skip:]]


def _holds(stored, items, autopilot: Autopilot) -> bool:
    """The vehicle stores ``items`` (as this autopilot stores them: ArduPilot's INT frames
    come back as their twins)."""
    return (len(stored) == len(items)
            and _key(stored, autopilot) == _key([autopilot.stored(i) for i in items], autopilot))


class Soak:
    """The run: a fleet, one link and one worker per vehicle, and the tally."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.autopilot = Autopilot(args.identity)
        self.origin = load_scenario(None).origin
        self.tally: Counter[str] = Counter()
        self.reasons: Counter[str] = Counter()
        self.dropouts = 0
        self.long_dropouts = 0  # past the 9 s give-up: these uploads must fail, clearly
        self.lock = threading.Lock()
        self.next_upload = 0
        self.seconds: list[float] = []

    def _claim(self) -> int | None:
        with self.lock:
            if self.next_upload >= self.args.uploads:
                return None
            self.next_upload += 1
            return self.next_upload

    def _record(self, outcome: str, reason: str | None, seconds: float) -> None:
        with self.lock:
            self.tally[outcome] += 1
            self.seconds.append(seconds)
            if reason:
                # the reason's first clause, numbers kept: a short catalogue of what failed
                self.reasons[reason.split(";")[0][:90]] += 1

    def worker(self, fleet: Fleet, link: Link, vid: int) -> None:
        rng = random.Random(self.args.seed * 1000 + vid)
        old: list[MissionItem] = []
        salt = 0
        while self._claim() is not None:
            salt = (salt + 1 + rng.randrange(5)) % 50
            items = synthetic_items(rng.randint(*self.args.items), self.origin, self.autopilot,
                                    salt=10 * salt + vid)
            timer = None
            if rng.random() < self.args.dropout:
                delay = rng.uniform(0.0, 2.0)
                gone = rng.uniform(0.5, 6.0) if rng.random() < 0.5 else rng.uniform(9.5, 12.0)
                with self.lock:
                    self.dropouts += 1
                    self.long_dropouts += gone > 9.0

                def drop(vid=vid, gone=gone):
                    fleet.silence(vid)
                    threading.Timer(gone, fleet.resume, (vid,)).start()

                timer = threading.Timer(delay, drop)
                timer.start()
            t0 = time.monotonic()
            try:
                verified_upload(link, items)
                result: Exception | None = None
            except Exception as err:  # noqa: BLE001 - classified below
                result = err
            took = time.monotonic() - t0
            if timer is not None:
                timer.cancel()
                # wait (bounded) for the vehicle to be back before judging and going on
                deadline = time.monotonic() + 15.0
                while vid in fleet._silenced and time.monotonic() < deadline:
                    time.sleep(0.05)
            stored = fleet.vehicle(vid).mission
            if result is None:
                outcome = "verified" if _holds(stored, items, self.autopilot) else "corrupted"
                self._record(outcome, None if outcome == "verified" else "verified but differs", took)
                old = items
                continue
            if not isinstance(result, LinkError):
                self._record("crashed", f"{type(result).__name__}: {result}", took)
                continue
            intact = _holds(stored, old, self.autopilot) or _holds(stored, items, self.autopilot) or not stored
            if not intact and not isinstance(result, MissionInvalidError):
                self._record("silently mixed", result.reason, took)
            else:
                self._record("failed", result.reason, took)
            if _holds(stored, items, self.autopilot):
                old = items
            elif not intact or not stored:
                old = list(stored)

    # ------------------------------------------------------------- on the simulated clock

    def sim_worker(self, world: SimWorld, link: Link, vid: int):
        """One vehicle's uploads as a task of the loop (the same verified upload)."""
        fleet = world.fleet
        rng = random.Random(self.args.seed * 1000 + vid)
        old: list[MissionItem] = []
        salt = 0
        while self._claim() is not None:
            salt = (salt + 1 + rng.randrange(5)) % 50
            items = synthetic_items(rng.randint(*self.args.items), self.origin, self.autopilot,
                                    salt=10 * salt + vid)
            dropout = rng.random() < self.args.dropout
            if dropout:
                delay = rng.uniform(0.0, 2.0)
                gone = rng.uniform(0.5, 6.0) if rng.random() < 0.5 else rng.uniform(9.5, 12.0)
                self.dropouts += 1
                self.long_dropouts += gone > 9.0
                start = world.t + delay

                def drop(vid=vid, gone=gone):
                    fleet.silence(vid)
                    world.at(world.t + gone, lambda: fleet.resume(vid))

                world.at(start, drop)
            t0 = world.t
            try:
                yield from verified_upload_task(link, items)
                result: Exception | None = None
            except Exception as err:  # noqa: BLE001 - classified below
                result = err
            took = world.t - t0
            if dropout:  # the vehicle back (and its dropout over) before judging and going on
                yield WaitFor(lambda start=start, vid=vid: world.t > start and vid not in fleet._silenced, 30.0)
            self._judge(fleet, vid, items, old, result, took)
            stored = fleet.vehicle(vid).mission
            if result is None or _holds(stored, items, self.autopilot):
                old = items
            elif stored and not _holds(stored, old, self.autopilot):
                old = list(stored)
            elif not stored:
                old = []

    def _judge(self, fleet: Fleet, vid: int, items, old, result, took: float) -> None:
        stored = fleet.vehicle(vid).mission
        if result is None:
            outcome = "verified" if _holds(stored, items, self.autopilot) else "corrupted"
            self._record(outcome, None if outcome == "verified" else "verified but differs", took)
            return
        if not isinstance(result, LinkError):
            self._record("crashed", f"{type(result).__name__}: {result}", took)
            return
        intact = _holds(stored, old, self.autopilot) or _holds(stored, items, self.autopilot) or not stored
        if not intact and not isinstance(result, MissionInvalidError):
            self._record("silently mixed", result.reason, took)
        else:
            self._record("failed", result.reason, took)

    def run_sim(self) -> dict:
        a = self.args
        wall0 = time.monotonic()
        key = SigningKey(random.Random(a.seed).randbytes(32)) if a.signing else None
        fleet = Fleet(vehicles=a.vehicles, realtime=False, boot_s=0, identity=a.identity,
                      signing_key=key.secret if key is not None else None)
        world = SimWorld(fleet, faults=FaultModel(loss=a.loss, seed=a.seed), step_s=0.05)
        links = world.open_links(signing_key=key, timeout_s=30)
        hostile = 0
        if a.fuzz:
            rng = random.Random(a.seed)
            per_step = a.fuzz_rate * world.step_s

            def spray() -> None:  # hostile datagrams into every link's pipe, every step
                nonlocal hostile
                for lk in links:
                    sysids = (lk.vehicle_id, 250, 200) if a.spoof else (250, 200, 255)
                    n = int(per_step) + (rng.random() < per_step % 1)
                    for _ in range(n):
                        world.pipes[lk.vehicle_id].deliver(random_datagram(rng, sysids))
                    hostile += n
                world.at(world.t + world.step_s, spray)

            world.at(world.step_s, spray)
        crashed_loop = None
        try:
            links[0].loop.run_tasks([self.sim_worker(world, lk, lk.vehicle_id) for lk in links])
        except Exception as err:  # noqa: BLE001 - the loop itself failed: count it, say why
            crashed_loop = f"{type(err).__name__}: {err}"
            self._record("crashed", crashed_loop, 0.0)
        return self._summary(links, hostile, time.monotonic() - wall0, sim_s=world.t)

    def _summary(self, links, hostile: int, wall: float, sim_s: float | None = None) -> dict:
        a = self.args
        attempted = sum(self.tally.values())
        return {
            "uploads_attempted": attempted,
            **{k.replace(" ", "_"): self.tally.get(k, 0) for k in OUTCOMES},
            "vehicles": a.vehicles, "loss": a.loss, "dropouts": self.dropouts,
            "long_dropouts": self.long_dropouts, "identity": a.identity, "clock": a.clock,
            "fuzz": a.fuzz, "spoof": a.spoof, "signing": a.signing, "hostile_datagrams": hostile,
            "link_drops": sum(lk.dropped for lk in links),
            "readers_alive": all(not lk.closed for lk in links), "seconds": round(wall, 1),
            "simulated_s": None if sim_s is None else round(sim_s, 1),
            "median_upload_s": round(sorted(self.seconds)[len(self.seconds) // 2], 2) if self.seconds else None,
            "failure_reasons": dict(self.reasons.most_common(8)),
        }

    # ------------------------------------------------------------- over UDP, in real time

    def run(self) -> dict:
        a = self.args
        if a.clock == "sim":
            return self.run_sim()
        faults = FaultModel(loss=a.loss, seed=a.seed)
        ids = list(range(1, a.vehicles + 1))
        t0 = time.monotonic()
        key = SigningKey(os.urandom(32)) if a.signing else None
        with Fleet(vehicles=a.vehicles, base_port=free_base_port(a.vehicles), speedup=20, boot_s=0,
                   faults=faults, identity=a.identity,
                   signing_key=key.secret if key is not None else None) as fleet:
            links = open_links([f"udpout:127.0.0.1:{fleet.port(k)}" for k in ids], timeout_s=30,
                               signing_key=key)
            peers: list[HostilePeer] = []
            try:
                if a.fuzz:
                    for lk in links:
                        sysids = (lk.vehicle_id, 250, 200) if a.spoof else (250, 200, 255)  # 200+: no vehicle
                        addr = ("127.0.0.1", lk._conn.port.getsockname()[1])
                        peers.append(HostilePeer(addr, seed=a.seed + lk.vehicle_id, count=10**9,
                                                 sysids=sysids, rate_hz=a.fuzz_rate).start())
                with ThreadPoolExecutor(len(links)) as pool:
                    futures = [pool.submit(self.worker, fleet, lk, lk.vehicle_id) for lk in links]
                    for f in futures:
                        f.result()
                alive = all(not lk.closed for lk in links)
                dropped = sum(lk.dropped for lk in links)
                hostile = sum(p.sent for p in peers)
            finally:
                for p in peers:
                    p.close()
                for lk in links:
                    lk.close()
        wall = time.monotonic() - t0
        attempted = sum(self.tally.values())
        return {
            "uploads_attempted": attempted,
            **{k.replace(" ", "_"): self.tally.get(k, 0) for k in OUTCOMES},
            "vehicles": a.vehicles, "loss": a.loss, "dropouts": self.dropouts,
            "long_dropouts": self.long_dropouts, "identity": a.identity,
            "fuzz": a.fuzz, "spoof": a.spoof, "signing": a.signing, "hostile_datagrams": hostile, "link_drops": dropped,
            "readers_alive": alive, "seconds": round(wall, 1),
            "median_upload_s": round(sorted(self.seconds)[len(self.seconds) // 2], 2) if self.seconds else None,
            "failure_reasons": dict(self.reasons.most_common(8)),
        }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uploads", type=int, default=200)
    p.add_argument("--vehicles", type=int, default=4)
    p.add_argument("--loss", type=float, default=0.2)
    p.add_argument("--items", type=lambda t: tuple(int(x) for x in t.split(",")), default=(3, 8),
                   metavar="MIN,MAX", help="mission length range (items, home included)")
    p.add_argument("--dropout", type=float, default=0.1, help="share of uploads with a dropout")
    p.add_argument("--identity", choices=["ardupilot", "px4"], default="ardupilot",
                   help="ardupilot: in-place upload; px4: atomic")
    p.add_argument("--fuzz", action="store_true", help="a hostile peer sprays every link meanwhile")
    p.add_argument("--spoof", action="store_true", help="with --fuzz: also from the vehicle's own id")
    p.add_argument("--signing", action="store_true",
                   help="fleet and ground station share a random MAVLink 2 signing key")
    p.add_argument("--fuzz-rate", type=float, default=100.0, help="hostile datagrams per second per link")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--clock", choices=["sim", "real"], default="sim",
                   help="sim: one process on a simulated clock (default); real: UDP in real time")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if not (1 <= args.vehicles <= 16 and args.uploads >= 1 and 0 <= args.loss < 1 and 0 <= args.dropout <= 1
            and len(args.items) == 2 and 2 <= args.items[0] <= args.items[1]):
        p.error("need 1-16 vehicles, at least one upload, 0 <= loss < 1, 0 <= dropout <= 1, 2 <= MIN <= MAX")
    r = Soak(args).run()
    if args.json:
        print(json.dumps(r, indent=1))
    else:
        extra = f", fuzz{' + spoof' if args.spoof else ''} ({r['hostile_datagrams']} hostile datagrams)" \
            if args.fuzz else ""
        extra += ", signed" if args.signing else ""
        print(f"soak: {r['uploads_attempted']} uploads across {args.vehicles} vehicles ({args.identity}), "
              f"{args.loss:.0%} loss, {r['dropouts']} dropouts ({r['long_dropouts']} past the 9 s give-up)"
              f"{extra}, {r['seconds']} s wall"
              + (f" ({r['simulated_s']} s simulated)" if r.get("simulated_s") is not None else ""))
        print(f"  attempted {r['uploads_attempted']}  verified {r['verified']}  "
              f"failed with a clear error {r['failed']}  corrupted {r['corrupted']}  "
              f"silently mixed {r['silently_mixed']}  crashed {r['crashed']}  "
              f"(median upload {r['median_upload_s']} s, links alive: {r['readers_alive']})")
        for reason, n in r["failure_reasons"].items():
            print(f"  {n:4d} x {reason}")
    bad = r["corrupted"] + r["silently_mixed"] + r["crashed"] + (0 if r["readers_alive"] else 1)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
