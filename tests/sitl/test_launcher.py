"""``gcs-plan sitl``: one ArduPlane per scenario vehicle, the links printed, all stopped on Ctrl-C."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_planner.sitl import arduplane_ports, free_instances, port_in_use

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]


def test_gcs_plan_sitl_starts_the_fleet_prints_its_links_and_stops_it_on_ctrl_c(arduplane_binary):
    first = free_instances(4, arduplane_ports, first=130)[0]
    instances = range(first, first + 2)
    if any(port_in_use(k, p) for i in instances for k, p in arduplane_ports(i)):
        pytest.skip("instance numbers taken meanwhile")
    proc = subprocess.Popen([sys.executable, "-m", "gcs_planner", "sitl", "sitl-4v2t", "--vehicles", "2",
                             "--speedup", "5", "--instance", str(first), "--binary", arduplane_binary],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("ready:"):
                break
        assert lines and lines[-1].startswith("ready:"), (lines, proc.stderr.read() if proc.poll() else "")
        urls = re.findall(r"tcp:127\.0\.0\.1:\d+", "".join(lines[:-1]))
        assert urls == [f"tcp:127.0.0.1:{5760 + 10 * i}" for i in instances]
        assert all(f"--connect {u}" in lines[-1] for u in urls)
        connect = [a for u in urls for a in ("--connect", u)]
        sc = ROOT / "tests" / "sitl" / "two.json"
        up = subprocess.run([sys.executable, "-m", "gcs_planner", "upload", str(sc), *connect, "--solver", "exact"],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert up.returncode == 0, up.stderr
        assert up.stdout.count("verified") >= 2
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130
        assert not any(port_in_use(k, p) for i in instances for k, p in arduplane_ports(i))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
