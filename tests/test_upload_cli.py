"""`gcs-plan upload` input errors: one line on stderr, exit status 2, before any network."""

from __future__ import annotations

import pytest

from gcs_planner.link import ConnectionSpecError, check_url, sitl_url

from .cli_runs import gcs_plan  # in-process; `python -m gcs_planner` is smoke-tested elsewhere


@pytest.mark.parametrize(("args", "message"), [
    (["--vehicles", "3"], "--vehicles 3 but scenario 'paper-4v2t' has 4 vehicles"),
    (["--connect", "udp:nohost"], "bad connection string 'udp:nohost'"),
    (["--connect", "udpout:127.0.0.1:99999"], "port 99999 is not in 1-65535"),
    (["--connect", "udpout:192.168.1.300:14550"], "192.168.1.300 is not an IPv4 address"),
    (["--sitl", "--connect", "udpout:127.0.0.1:14541"], "--sitl and --connect exclude each other"),
    (["--vehicles", "4", "--connect", "udpout:127.0.0.1:14541"], "--vehicles 4 but 1 --connect URLs"),
    (["no-such-scenario.json"], "no such scenario file"),
    (["--log", "flight.jsonl"], "--log needs --fly"),
    (["--fly", "--log", "no/such/folder/flight.jsonl"], "folder no/such/folder does not exist"),
    (["--fly", "--log", "out.png", "--plot", "./out.png"], "--log and --plot are both out.png"),
    (["--fly", "--log", "f" * 300 + ".jsonl"], "file name longer than the"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    out = gcs_plan("upload", "--solver", "exact", *args)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and message in out.stderr
    assert out.stdout == ""


def test_no_vehicle_on_the_link_is_exit_1():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port nobody answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        urls = [a for k in range(4) for a in ("--connect", f"udpout:127.0.0.1:{port}")]
        out = gcs_plan("upload", "--solver", "exact", *urls)
    assert out.returncode == 1
    assert out.stderr.strip().endswith("no vehicle HEARTBEAT within 10 s") and out.stderr.count("\n") == 1


def test_sitl_ports():
    assert sitl_url(0) == "tcp:127.0.0.1:5760"
    assert sitl_url(3) == "tcp:127.0.0.1:5790"


@pytest.mark.parametrize("url", ["udpin:0.0.0.0:14550", "udpout:127.0.0.1:14541", "tcp:127.0.0.1:5760",
                                 "udp::14550"])
def test_good_urls(url):
    check_url(url)


@pytest.mark.parametrize("url", ["", "serial", "tcp::5760", "udpout:127.0.0.1", "http://x:1", "udpin:1.2.3.4:0",
                                 "udpout:999.1.1.1:14550", "tcp:127.0.0:5760"])
def test_bad_urls(url):
    with pytest.raises(ConnectionSpecError):
        check_url(url)
