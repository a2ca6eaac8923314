"""Arrival spread on real ArduPlane SITL, beside the mock flying the same missions.

    python bench/flight.py --autopilot arduplane [--seeds 3] [--wind 0,8] [--speedup 10] [--home origin]
                                              [--plan-wind] [--open-loop] [--no-mock] [--out DIR]

For each seed a scenario that fits ArduPlane's plane model is drawn (seed 0 is the bundled
``sitl-4v2t``; the others are random: vehicles west, targets east, threats and keep-out discs
between, 16-24 m/s windows), and for each wind speed it is flown once, through the real
command line (`gcs-plan sitl`'s launcher, then `gcs-plan upload --connect ... --fly --json`):

- on four fresh ArduPlane SITL instances (homes at the scenario origin by default, so each
  vehicle takes off and flies to its start first), in SIM_WIND from the direction the seed
  picks (W, S, E, N in turn);
- on the embedded mock fleet in the same wind (`--mock-wind`), at speedup 50.

The plan is not told of the wind unless ``--plan-wind``: the correction has to find it.
``--open-loop`` adds a flight without in-flight correction on each. Prints one line per
flight and a median / max table per autopilot, wind and correction.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_planner.scenario import load_scenario  # noqa: E402
from gcs_planner.sitl import sim_wind_params, start_arduplane  # noqa: E402

#: where the wind comes from for seed s (compass degrees): W, S, E, N, ...
WIND_FROM = (270.0, 180.0, 90.0, 0.0)


def random_scenario(seed: int) -> dict:
    """A seeded scenario of the bundled format that ArduPlane's plane model can fly."""
    doc = json.loads((ROOT / "missions" / "sitl-4v2t.json").read_text())
    if seed == 0:
        return doc
    rng = np.random.default_rng(seed)
    doc["name"] = f"sitl-random-{seed}"
    doc.pop("description", None)
    ys = np.sort(rng.uniform(300, 5300, 4))
    doc["vehicles"] = [{"id": i + 1, "x": float(rng.uniform(100, 600)), "y": float(y), "heading_deg": 90.0,
                        "v_min": 16.0, "v_max": 24.0, "max_turn_rate_deg_s": float(rng.uniform(6.0, 10.0))}
                       for i, y in enumerate(ys)]
    doc["targets"] = [{"id": j + 1, "x": float(rng.uniform(5800, 6600)), "y": float(y), "uavs_required": 2}
                      for j, y in enumerate(sorted(rng.uniform(500, 5200, 2)))]
    threats = []
    while len(threats) < int(rng.integers(8, 13)):
        x, y = rng.uniform(1500, 5300), rng.uniform(0, 5800)
        r = float(rng.uniform(200, 400)) if len(threats) < 2 else 0.0
        if any(math.hypot(x - t["x"], y - t["y"]) < 600 for t in threats):
            continue
        threats.append({"id": f"S{len(threats) + 1}", "x": float(x), "y": float(y),
                        "power": float(rng.uniform(0.01, 0.03)), "radius_m": r})
    doc["threats"] = threats
    return doc


def wind_en(speed: float, from_deg: float) -> tuple[float, float]:
    """The air's velocity (east, north) for a wind of ``speed`` from ``from_deg``."""
    a = math.radians(from_deg)
    return (-speed * math.sin(a), -speed * math.cos(a))


def fly(args: list[str], timeout_s: float, keep: Path) -> dict:
    """One ``gcs-plan`` flight; its report, dashboard and Fig. 6 kept as ``keep``.{json,log,png}."""
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "gcs_planner", *args, "--plot", str(keep.with_suffix(".png"))],
                         cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    keep.with_suffix(".log").write_text(out.stderr)
    if out.returncode != 0:
        raise RuntimeError(f"gcs-plan {' '.join(args)}: exit {out.returncode}: {out.stderr.strip()[-500:]}")
    keep.with_suffix(".json").write_text(out.stdout)
    doc = json.loads(out.stdout)
    doc["wall_s"] = time.monotonic() - t0
    return doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--wind", default="0,8", help="wind speeds, m/s, comma-separated")
    ap.add_argument("--speedup", type=float, default=10.0, help="ArduPlane SITL speedup")
    ap.add_argument("--home", choices=["origin", "start"], default="origin")
    ap.add_argument("--plan-wind", action="store_true", help="tell the plan of the wind (--wind)")
    ap.add_argument("--open-loop", action="store_true", help="also fly without correction")
    ap.add_argument("--no-mock", action="store_true", help="skip the mock flights")
    ap.add_argument("--first-instance", type=int, default=40)
    ap.add_argument("--out", type=Path, default=None, help="folder for each flight's report, log and plot")
    args = ap.parse_args()
    rows: dict[tuple[str, float, bool], list[float]] = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-flight-sitl-"))
    out_dir = args.out or tmp
    out_dir.mkdir(parents=True, exist_ok=True)
    for seed in range(args.seeds):
        path = tmp / f"seed{seed}.json"
        path.write_text(json.dumps(random_scenario(seed)))
        sc = load_scenario(path)
        for speed in (float(w) for w in args.wind.split(",")):
            frm = WIND_FROM[seed % len(WIND_FROM)]
            w = wind_en(speed, frm)
            plan_wind = ["--wind", f"{w[0]:.3f},{w[1]:.3f}" if args.plan_wind else "0,0"]
            for correct in (True, False) if args.open_loop else (True,):
                extra = ([] if correct else ["--no-correct"]) + plan_wind
                runs = [("arduplane", None)] + ([] if args.no_mock else [("mock", None)])
                for autopilot, _ in runs:
                    keep = out_dir / f"{autopilot}-seed{seed}-wind{speed:g}-{'closed' if correct else 'open'}"
                    if autopilot == "arduplane":
                        fleet = start_arduplane(sc, speedup=args.speedup, home=args.home,
                                                instances=range(args.first_instance, args.first_instance + 4),
                                                params=sim_wind_params(w) if speed else None)
                        with fleet:
                            fleet.wait_ready(30)
                            connect = [a for u in fleet.urls for a in ("--connect", u)]
                            doc = fly(["upload", str(path), *connect, "--fly", "--json", "--solver", "exact",
                                       "--speedup", f"{args.speedup:g}", *extra], 3600, keep)
                    else:
                        doc = fly(["upload", str(path), "--fly", "--json", "--solver", "exact", "--speedup", "50",
                                   "--mock-wind", f"{w[0]:.3f},{w[1]:.3f}", *extra], 1200, keep)
                    spreads = [t["spread_s"] for t in doc["targets"]]
                    rows.setdefault((autopilot, speed, correct), []).extend(spreads)
                    print(f"{autopilot:9s} seed {seed} wind {speed:g} m/s from {frm:03.0f} correction "
                          f"{'on ' if correct else 'off'}: spreads "
                          + ", ".join(f"{s:.2f}" for s in spreads) + f" s  ({doc['wall_s']:.0f} s wall)",
                          flush=True)
    print(f"\nArduPlane speedup {args.speedup:g}, homes at the scenario {args.home}; "
          f"plan told of the wind: {args.plan_wind}; mock at speedup 50")
    print("\n| autopilot | wind (m/s) | correction | coalitions | median spread (s) | max spread (s) |")
    print("|---|---|---|---|---|---|")
    for (autopilot, speed, correct), spreads in sorted(rows.items()):
        print(f"| {autopilot} | {speed:g} | {'on' if correct else 'off'} | {len(spreads)} | "
              f"{statistics.median(spreads):.2f} | {max(spreads):.2f} |")


if __name__ == "__main__":
    main()
