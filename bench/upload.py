"""Mission upload throughput: gcs-planner's uploader next to MAVSDK's MissionRaw, same mock.

For 1 and 4 vehicles x 50 and 300 items, lossless and at 10 % loss, a separately started
``sitl_mock`` fleet (one process per loss level, on 127.0.0.1) receives the same items from

- ``gcs-planner upload``: :class:`gcs_planner.link.Upload` only (comparable with MAVSDK);
- ``gcs-planner verified``: upload + download + item-by-item comparison (what the CLI does);
- ``MAVSDK upload``: ``MissionRaw.upload_mission`` (MAVSDK 4's C++ core), one ``Mavsdk``
  ground-station instance per vehicle, the vehicles' uploads run concurrently in threads;
- ``MAVSDK verified``: ``upload_mission`` then ``download_mission`` and the same item-by-item
  comparison (:func:`gcs_planner.mission.mission_differences`): like with like.

Items per second = items x vehicles / wall time of the concurrent batch, failed vehicles
included; the median of ``--repeats`` runs, and how many vehicle uploads completed. After a
failed upload the bench waits 9 s: the mock, like ArduPilot, refuses other uploads until
its 8 s upload timeout drops the abandoned one. Run from the repository root:

    python bench/upload.py [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "tests"))

from fleet_items import synthetic_items  # noqa: E402

from gcs_planner.link import LinkError, Result, Run, Upload, open_links, shared_loop  # noqa: E402
from gcs_planner.mission import Autopilot, mission_differences  # noqa: E402
from gcs_planner.mission import MissionItem as GcsItem  # noqa: E402
from gcs_planner.scenario import Origin  # noqa: E402
from gcs_planner.upload import UploadOptions, verified_upload_task  # noqa: E402

#: After a failed upload the vehicle denies others until its own upload timeout (8 s) passes.
SETTLE_S = 9.0
HOME = Origin(-35.363262, 149.165237, 584.0)  # the mock's default home (no --scenario)


def free_base_port(count: int) -> int:
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        try:
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
            for k, t in enumerate(socks, start=1):
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free port block")


def start_mock(vehicles: int, loss: float) -> tuple[subprocess.Popen, int]:
    base = free_base_port(vehicles)
    args = [sys.executable, "-m", "sitl_mock", "--vehicles", str(vehicles), "--base-port", str(base),
            "--speedup", "10"]
    if loss:
        args += ["--loss", str(loss)]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return proc, base


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def ours(urls: list[str], items, verify: bool) -> tuple[float, int]:
    """Seconds for the concurrent batch, and how many vehicles failed."""
    links = open_links(urls, timeout_s=20)
    try:
        for lk in links:
            lk.wait_ready(30)

        def one(link):  # a task of the links' one loop: every vehicle at once, one thread
            if verify:
                try:
                    yield from verified_upload_task(link, items, options=UploadOptions())
                except LinkError:
                    return 1
                return 0
            ident = link.identity
            out = yield Run(link, Upload(items, ident.system_id, ident.component_id))
            return 0 if out.ok or out.result is Result.UNACKNOWLEDGED else 1

        t0 = time.perf_counter()
        failed = sum(shared_loop(links).run_tasks([one(lk) for lk in links]))
        return time.perf_counter() - t0, failed
    finally:
        for lk in links:
            lk.close()


def mavsdk_upload(urls: list[str], items, verify: bool = False) -> tuple[float, int]:
    """Seconds for the concurrent batch, and how many vehicles' uploads MAVSDK gave up (or,
    ``verify``: whose download back did not fail and did not differ from what was sent)."""
    from mavsdk import ComponentType, Configuration, Mavsdk, MavsdkError
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    sdks, raws = [], []
    try:
        for u in urls:
            port = u.rsplit(":", 1)[1]
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            sdks.append(sdk)
            sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
            system = sdk.first_autopilot(20.0)
            if system is None:
                raise RuntimeError(f"MAVSDK found no autopilot on {u}")
            raws.append(MissionRaw(system))
        mitems = [MissionItem(i.seq, i.frame, i.command, i.current, i.autocontinue, i.param1, i.param2,
                              i.param3, i.param4, i.x, i.y, i.z, i.mission_type) for i in items]
        def one(raw) -> int:
            try:
                raw.upload_mission(mitems)
                if verify:
                    got = [GcsItem(seq=i.seq, command=i.command, frame=i.frame, current=i.current,
                                   autocontinue=i.autocontinue, param1=i.param1, param2=i.param2,
                                   param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z,
                                   mission_type=i.mission_type) for i in raw.download_mission()]
                    if mission_differences(items, got, Autopilot.ARDUPILOT):
                        return 1
            except MavsdkError:
                return 1
            return 0

        t0 = time.perf_counter()
        with ThreadPoolExecutor(len(raws)) as pool:
            failed = sum(pool.map(one, raws))
        return time.perf_counter() - t0, failed
    finally:
        for sdk in sdks:
            sdk.destroy()


KINDS = ("upload", "mavsdk", "verified", "mavsdk verified")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="50 items only")
    ap.add_argument("--loss", default="0,0.1", help="loss levels, comma separated (default 0,0.1)")
    ap.add_argument("--vehicles", default="1,4", help="fleet sizes, comma separated (default 1,4)")
    args = ap.parse_args()
    sizes = (50,) if args.quick else (50, 300)
    losses = [float(v) for v in args.loss.split(",")]
    fleets = [int(v) for v in args.vehicles.split(",")]
    rows = []
    for loss in losses:
        proc, base = start_mock(max(fleets), loss)
        try:
            for n_vehicles in fleets:
                urls = [f"udpout:127.0.0.1:{base + k}" for k in range(1, n_vehicles + 1)]
                for n_items in sizes:
                    items = synthetic_items(n_items, HOME, Autopilot.ARDUPILOT)
                    runs_of = {"upload": lambda u=urls, i=items: ours(u, i, verify=False),
                               "mavsdk": lambda u=urls, i=items: mavsdk_upload(u, i),
                               "verified": lambda u=urls, i=items: ours(u, i, verify=True),
                               "mavsdk verified": lambda u=urls, i=items: mavsdk_upload(u, i, verify=True)}
                    t: dict[str, list[float]] = {k: [] for k in KINDS}
                    fails = {k: 0 for k in KINDS}
                    for _ in range(args.repeats):
                        for key in KINDS:
                            seconds, failed = runs_of[key]()
                            t[key].append(seconds)
                            fails[key] += failed
                            if failed:  # the vehicle still holds the abandoned upload: let it time out
                                time.sleep(SETTLE_S)
                    runs = args.repeats * n_vehicles
                    total = n_items * n_vehicles
                    rate = {k: total / statistics.median(v) for k, v in t.items()}
                    done = {k: runs - fails[k] for k in KINDS}
                    rows.append((n_vehicles, n_items, loss, rate, done, runs))
                    print(f"  {n_vehicles} x {n_items:3d} items, loss {loss:.0%}: "
                          + ", ".join(f"{k} {rate[k]:.1f} it/s ({done[k]}/{runs})" for k in KINDS),
                          file=sys.stderr, flush=True)
        finally:
            stop(proc)
    print(f"median of {args.repeats} runs; completed = vehicle transfers that succeeded / attempted")
    print("| vehicles | items | loss | upload: gcs-planner (items/s) | upload: MAVSDK (items/s) | ours / MAVSDK "
          "| verified: gcs-planner (items/s) | verified: MAVSDK (items/s) | ours / MAVSDK "
          "| completed: upload ours, MAVSDK; verified ours, MAVSDK |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")

    def cell(rate: dict[str, float], done: dict[str, int], runs: int, key: str) -> str:
        if done[key] != runs:
            return f"failed ({done[key]}/{runs})"
        return f"{rate[key]:.0f}" if rate[key] >= 100 else f"{rate[key]:.1f}"

    def ratio(rate: dict[str, float], done: dict[str, int], runs: int, ours_k: str, theirs: str) -> str:
        ok = done[ours_k] == runs and done[theirs] == runs
        return f"{rate[ours_k] / rate[theirs]:.2f}" if ok else "-"

    for v, n, loss, rate, done, runs in rows:
        print(f"| {v} | {n} | {loss:.0%} | {cell(rate, done, runs, 'upload')} | {cell(rate, done, runs, 'mavsdk')} "
              f"| {ratio(rate, done, runs, 'upload', 'mavsdk')} | {cell(rate, done, runs, 'verified')} "
              f"| {cell(rate, done, runs, 'mavsdk verified')} "
              f"| {ratio(rate, done, runs, 'verified', 'mavsdk verified')} | "
              + "; ".join(f"{done[a]}/{runs}, {done[b]}/{runs}" for a, b in (("upload", "mavsdk"),
                                                                              ("verified", "mavsdk verified")))
              + " |")


if __name__ == "__main__":
    main()
