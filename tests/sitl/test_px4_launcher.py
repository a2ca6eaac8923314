"""``gcs-plan sitl --autopilot px4``: PX4 instances started, their links printed, all stopped."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_planner.sitl import port_in_use, px4_ports, px4_running

from .test_px4_upload import px4_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_gcs_plan_sitl_px4_starts_prints_and_stops_its_instances(px4_start_script, tmp_path, stop):
    """(With Ctrl-C at a speedup: PX4_SIM_SPEED_FACTOR, said on every instance's line.)"""
    sc_path = px4_scenario(tmp_path, 2)
    speedup = ["--speedup", "2"] if stop == signal.SIGINT else []
    proc = subprocess.Popen([sys.executable, "-m", "gcs_planner", "sitl", str(sc_path), "--autopilot", "px4",
                             "--binary", px4_start_script, *speedup], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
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
        instances = [int(line.split("instance ")[1].split()[0]) for line in lines[:-1]]
        assert len(instances) == 2 and all(px4_running(i) for i in instances)
        for i, line in zip(instances, lines, strict=False):
            assert f"on udpin:127.0.0.1:{24550 + i}" in line
        assert "--connect udpin:127.0.0.1:" in lines[-1] and "--allow-no-landing" in lines[-1]
        if speedup:
            assert all("speedup 2" in line for line in lines[:-1]), lines
        proc.send_signal(stop)
        assert proc.wait(timeout=30) == 130
        assert not any(px4_running(i) for i in instances)
        assert not any(port_in_use(k, p) for i in instances for k, p in px4_ports(i)[:-1])
        assert not any(Path(f"/tmp/px4_lock-{i}").exists() for i in instances)
    finally:
        if proc.poll() is None:  # stop it the way that stops its PX4 instances too
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
