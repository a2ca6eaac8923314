"""Fault injection on the link: the delay line with a fake clock, and the UDP endpoint."""

from __future__ import annotations

import select
import socket

import pytest

from sitl_mock.link import DelayLine, FaultModel, PortInUseError, UdpEndpoint

from .conftest import free_base_port


def run(line: DelayLine, n: int, until: float = 10.0) -> list[int]:
    for k in range(n):
        line.push(k, k * 0.001)
    return line.due(until)  # type: ignore[return-value]


def test_no_faults_is_a_straight_pipe():
    line = DelayLine(FaultModel())
    assert run(line, 100) == list(range(100))


def test_loss_rate_and_seeded_determinism():
    a = run(DelayLine(FaultModel(loss=0.3, seed=4)), 2000)
    b = run(DelayLine(FaultModel(loss=0.3, seed=4)), 2000)
    assert a == b
    assert 0.25 < 1 - len(a) / 2000 < 0.35
    assert a == sorted(a)


def test_latency_holds_packets_back():
    line = DelayLine(FaultModel(latency_s=0.2))
    line.push("x", 1.0)
    assert line.due(1.19) == [] and line.next_due() == pytest.approx(1.2)
    assert line.due(1.2) == ["x"]


def test_duplication_and_reordering():
    out = run(DelayLine(FaultModel(duplicate=0.2, reorder=0.3, reorder_delay_s=0.05, seed=1)), 500)
    assert len(out) > 550  # duplicates
    assert out != sorted(out)  # some overtaken
    assert set(out) == set(range(500))


def test_endpoint_answers_the_sender_and_refuses_a_taken_port():
    port = free_base_port(1) + 1
    ep = UdpEndpoint(port)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        peer.bind(("127.0.0.1", 0))
        peer.settimeout(2.0)
        with pytest.raises(PortInUseError):
            UdpEndpoint(port)
        peer.sendto(b"hello", ("127.0.0.1", port))
        got: list[bytes] = []
        for _ in range(200):  # bounded: wait for the socket to become readable
            select.select([ep.fileno()], [], [], 0.01)
            got += ep.read(0.0)
            if got:
                break
        assert got == [b"hello"]
        ep.write([b"reply"], 0.0)
        data, addr = peer.recvfrom(100)
        assert data == b"reply" and addr == ("127.0.0.1", port)
    finally:
        peer.close()
        ep.close()
