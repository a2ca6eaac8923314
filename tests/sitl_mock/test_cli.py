"""The ``sitl-mock`` command line: its bad arguments in-process (tests/cli_runs.py), its
status lines, signals and a port clash as a subprocess from the repository root."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .. import cli_runs
from .conftest import free_base_port

ROOT = Path(__file__).resolve().parents[2]


def sitl_mock(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sitl_mock", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


@pytest.mark.parametrize(
    "args",
    [
        ["--loss", "1.5"],
        ["--vehicles", "0"],
        ["--speedup", "-2"],
        ["--wind-mps", "3"],
        ["--home", "95,0,0"],
        ["--scenario", "no/such/file.json"],
        ["--upload", "sideways"],
        ["--signing-key", "xyz"],
        ["--bogus"],
        ["--base-port", "65530", "--vehicles", "10"],
    ],  # fmt: skip
)
def test_bad_arguments_give_one_line_and_status_2(args):
    r = cli_runs.sitl_mock(*args)  # in-process: the real process is started just below
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sitl-mock: error:"), r.stderr
    assert "Traceback" not in r.stderr


def start(*args: str) -> tuple[subprocess.Popen, list[str]]:
    """Start sitl-mock and read its status lines up to 'running'."""
    p = subprocess.Popen([sys.executable, "-m", "sitl_mock", *args], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines = []
    try:
        while True:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip())
            if line.startswith("sitl-mock: running"):
                break
    except Exception:
        p.kill()
        raise
    return p, lines


def test_status_lines_then_clean_exit_on_sigterm_and_port_in_use():
    base = free_base_port(3)
    p, lines = start("--vehicles", "3", "--base-port", str(base), "--speedup", "5")
    try:
        assert [ln.split(":")[0] for ln in lines[:3]] == ["vehicle 1", "vehicle 2", "vehicle 3"]
        assert f"127.0.0.1:{base + 2}" in lines[1] and lines[-1].startswith("sitl-mock: running")
        clash = sitl_mock("--vehicles", "1", "--base-port", str(base))
        assert clash.returncode == 2 and "already in use" in clash.stderr
        assert len(clash.stderr.strip().splitlines()) == 1
        _heartbeat_from(base + 1)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert "sitl-mock: stopped" in out and "Traceback" not in err


def test_ctrl_c_stops_cleanly_with_a_scenario():
    base = free_base_port(8)
    p, lines = start(
        "--scenario", "missions/paper-4v2t.json", "--airborne", "--base-port", str(base)
    )
    try:
        assert len([ln for ln in lines if ln.startswith("vehicle ")]) == 4
        assert "flying at 1000 m, heading 90 deg" in lines[0] and "airspeed 30-50 m/s" in lines[0]
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0 and "Traceback" not in err


def _heartbeat_from(port: int) -> None:
    """Talk to the running process over UDP and get its vehicle's HEARTBEAT."""
    import socket

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mavlink.MAVLink(None)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.5)
        for _ in range(20):
            s.sendto(
                mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav), ("127.0.0.1", port)
            )
            try:
                data, _ = s.recvfrom(4096)
            except TimeoutError:
                continue
            msgs = parser.parse_buffer(data) or []
            if any(m.get_type() == "HEARTBEAT" for m in msgs):
                return
        raise AssertionError("no heartbeat from the sitl-mock process")
    finally:
        s.close()
