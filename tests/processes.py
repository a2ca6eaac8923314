"""Processes of the CLI tests: a separately started ``sitl-mock`` (always stopped afterwards),
and reading a launcher's output up to its ready line."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def sitl_mock_process(base_port: int, *args: str) -> Iterator[subprocess.Popen]:
    """``python -m sitl_mock --base-port BASE ARGS`` on 127.0.0.1; terminated (then killed,
    if it does not stop within 10 s) when the block ends."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--base-port", str(base_port), *args],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def lines_until_ready(proc: subprocess.Popen, timeout_s: float = 60.0) -> list[str]:
    """``proc``'s stdout lines up to and including the first starting ``ready:`` (``gcs-plan
    sitl``), or all it printed before it closed its output or ``timeout_s`` passed."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("ready:"):
            break
    return lines
