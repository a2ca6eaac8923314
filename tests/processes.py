"""A separately started ``sitl-mock`` process for the CLI tests, always stopped afterwards."""

from __future__ import annotations

import subprocess
import sys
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
