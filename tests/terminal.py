"""A real terminal for the tests: tmux runs a command in a detached session of a given size,
and the tests read its screen (waiting on what they expect, within a bound)."""

from __future__ import annotations

import shutil
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
needs_tmux = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")


def screen(session: str) -> str:
    return subprocess.run(["tmux", "capture-pane", "-p", "-t", session], capture_output=True,
                          text=True, timeout=10).stdout


def wait_screen(session: str, cond: Callable[[str], bool], timeout_s: float, what: str) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = screen(session)
        if cond(text):
            return text
        time.sleep(0.3)
    raise AssertionError(f"{what} not on screen within {timeout_s} s:\n{screen(session)}")


@contextmanager
def terminal(cmd: str, width: int, height: int) -> Iterator[str]:
    """A tmux session of ``width`` x ``height`` running the shell command ``cmd`` in the
    repository's root; yields its name, and kills it on the way out."""
    session = f"gcs-{uuid.uuid4().hex[:8]}"
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", str(width), "-y", str(height),
                    "-c", str(ROOT), cmd], check=True, timeout=10)
    try:
        # a detached session can come up at the server's default size: make it the one asked for
        subprocess.run(["tmux", "set-option", "-t", session, "window-size", "manual"],
                       capture_output=True, timeout=10)
        subprocess.run(["tmux", "resize-window", "-t", session, "-x", str(width), "-y", str(height)],
                       capture_output=True, timeout=10)
        yield session
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True, timeout=10)
