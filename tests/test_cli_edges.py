"""Bad input at the edges of `gcs-plan upload` and `monitor` not covered in test_upload_cli.py:
one clear line on stderr and exit 2 (bad input) or 1 (the link), before anything is sent.

Nothing here sends a datagram: the errors come before any network, and the only connection
tried is a TCP connect to a closed 127.0.0.1 port. The commands run in this process through
click's CliRunner (tests/cli_runs.py); `python -m gcs_planner` itself is smoke-tested elsewhere.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from . import cli_runs
from .cli_runs import Run

pytestmark = pytest.mark.timeout(60)


def gcs_plan(*args: str) -> Run:
    """In-process (tests/cli_runs.py): the real entry point is smoke-tested elsewhere."""
    return cli_runs.gcs_plan(*args, "--solver", "exact")


def one_line(out: Run, status: int, message: str) -> None:
    assert out.returncode == status, out.stderr
    assert out.stderr.count("\n") == 1 and out.stderr.startswith("gcs-plan: error: "), out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr and out.stdout == ""


@pytest.mark.parametrize(("args", "message"), [
    (["upload", "--mock-wind", "1,2,3"], "--mock-wind takes two numbers E,N, not '1,2,3'"),
    (["upload", "--mock-wind", "east,north"], "--mock-wind takes two numbers"),
    (["upload", "--mock-wind", "nan,0"], "--mock-wind takes two finite numbers"),
    (["upload", "--mock-wind", "inf,1"], "--mock-wind takes two finite numbers"),
    (["upload", "--vehicles", "0"], "Invalid value for '--vehicles'"),
    (["upload", "--vehicles", "5"], "--vehicles 5 but scenario 'paper-4v2t' has 4 vehicles"),
    (["upload", "--speedup", "0"], "Invalid value for '--speedup'"),
    (["upload", "--gcs-sysid", "256"], "Invalid value for '--gcs-sysid'"),
    (["upload", "--connect", "udpout:127.0.0.1:1", "--connect", "udpout:127.0.0.1:2", "--vehicles", "4"],
     "--vehicles 4 but 2 --connect URLs"),
    (["upload", "--connect", "serial:/dev/ttyS0"], "bad connection string 'serial:/dev/ttyS0'"),
    (["upload", "--connect", "udpin:203.0.113.7:14550"], "cannot listen on udpin:203.0.113.7:14550"),
    (["monitor"], "monitor needs the vehicles' links"),
    (["monitor", "--connect", "udpout:127.0.0.1"], "bad connection string"),
    (["monitor", "--sitl", "--connect", "udpout:127.0.0.1:14541"], "--sitl and --connect exclude each other"),
    (["monitor", "--px4-sitl", "--sitl"], "--sitl and --px4-sitl exclude each other"),
    (["upload", "--px4-sitl", "--connect", "udpout:127.0.0.1:14541"],
     "--px4-sitl and --connect exclude each other"),
    (["monitor", "--connect", "udpin:203.0.113.7:14550"], "cannot listen on udpin:203.0.113.7:14550"),
    (["plan", "--plot", "plan.txt"], "plan.txt: a figure cannot be written as .txt: name it .png, or one of"),
    (["upload", "--plot", "arrivals.doc"], "arrivals.doc: a figure cannot be written as .doc"),
    (["plan", "--seed", "-1"], "Invalid value for '--seed': -1 is not in the range x>=0"),
    (["upload", "--seed", "-1"], "Invalid value for '--seed': -1 is not in the range x>=0"),
    (["monitor", "--sitl", "--seed", "-1"], "Invalid value for '--seed'"),
])
def test_bad_arguments_are_one_line_and_exit_2(args, message):
    one_line(gcs_plan(*args), 2, message)


@pytest.mark.parametrize("command", ["upload", "monitor"])
def test_a_port_already_in_use_is_one_line_and_exit_2(command):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = gcs_plan(command, "--connect", f"udpin:127.0.0.1:{port}")
    one_line(out, 2, f"cannot listen on udpin:127.0.0.1:{port}: port {port} is already in use")


@pytest.mark.parametrize("command", ["upload", "monitor"])
def test_a_refused_tcp_connection_is_a_link_failure_exit_1(command):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = gcs_plan(command, "--connect", f"tcp:127.0.0.1:{port}")
    one_line(out, 1, "Connection refused")


LONG = "n" * 300  # one path component past the 255 bytes of the common file systems


@pytest.mark.parametrize(("args", "message"), [
    (["plan", "--plot", "{tmp}/" + LONG + ".png"], "file name longer than the"),
    (["plan", "--plot", "{tmp}/" + LONG + "/plan.png"], f"folder {{tmp}}/{LONG} does not exist"),
    (["export", "--format", "plan", "--out", "{tmp}/" + LONG], "cannot create the directory: File name too long"),
    (["export", "--format", "plan", "--out", "{tmp}/" + LONG + "/missions"], "cannot create the directory"),
], ids=["plot-name", "plot-folder", "export-folder", "export-parent"])
def test_a_name_too_long_for_the_file_system_is_one_line_and_exit_2(args, message, tmp_path):
    """``Path.exists`` and ``is_dir`` raise on such a name (ENAMETOOLONG) where they would
    answer False: each output path's check must say what is wrong, not crash."""
    one_line(gcs_plan(*(a.format(tmp=tmp_path) for a in args)), 2, message.format(tmp=tmp_path))
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("existing", [False, True], ids=["new-file", "existing-file"])
def test_an_output_that_may_not_be_written_is_refused_before_any_work(existing, tmp_path, monkeypatch):
    """A read-only folder or file, as ``os.access`` tells it (faked here: CI runs as root, whom
    the permission bits do not stop): refused with one line before the plan is made."""
    out = tmp_path / "plan.png"
    if existing:
        out.write_bytes(b"an earlier figure")
    denied = (out if existing else tmp_path).resolve()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, *a, **kw:
                        False if mode & os.W_OK and Path(p).resolve() == denied else real(p, mode, *a, **kw))
    said = f"{out}: file is not writable" if existing else f"{out}: folder {tmp_path} is not writable"
    one_line(gcs_plan("plan", "--plot", str(out)), 2, said)
    assert list(tmp_path.iterdir()) == ([out] if existing else [])
    assert not existing or out.read_bytes() == b"an earlier figure"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="makes a named pipe")
def test_a_figure_over_something_not_a_regular_file_is_refused(tmp_path):
    """A figure is written beside its path and renamed over it: over ``/dev/null`` (as root)
    that would put a PNG in the device's place. A named pipe stands in for the device here,
    so that a regression replaces only a file of this test's."""
    fifo = tmp_path / "plan.png"
    os.mkfifo(fifo)
    one_line(gcs_plan("plan", "--plot", str(fifo)), 2, f"{fifo}: exists and is not a regular file")
    assert fifo.is_fifo() and list(tmp_path.iterdir()) == [fifo]
    from gcs_planner.cli import check_output_file

    check_output_file(fifo, replaced=False)  # a flight log is written in place: a pipe will do
