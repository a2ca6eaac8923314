"""The Link driver: the ground station's heartbeat, its ids, MAVLink 2, telemetry, identity."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_planner.link import Link, LinkError, SetCurrent
from gcs_planner.link.transfer import Upload
from gcs_planner.mission import Autopilot

from .memory import MemoryVehicle, items
from .udp_vehicle import UdpVehicle

pytestmark = pytest.mark.timeout(30)


@pytest.fixture
def vehicle():
    uv = UdpVehicle(MemoryVehicle(sysid=7), autopilot=mavlink.MAV_AUTOPILOT_PX4)
    yield uv
    uv.close()


def test_gcs_heartbeat_at_1_hz_as_system_255_in_mavlink_2(vehicle):
    with Link(vehicle.url) as link:
        ident = link.wait_vehicle(5)
        # the link's loop sends while someone drives it (here: this wait, bounded)
        link.loop.run_until(lambda: sum(1 for _, _, m in vehicle.heard if m.get_type() == "HEARTBEAT") >= 3, 5)
    hbs = [(t, b, m) for t, b, m in vehicle.heard if m.get_type() == "HEARTBEAT"]
    assert len(hbs) >= 3
    assert all(m.get_srcSystem() == 255 and m.get_srcComponent() == 190 for _, _, m in hbs)
    assert all(m.type == mavlink.MAV_TYPE_GCS and m.autopilot == mavlink.MAV_AUTOPILOT_INVALID for _, _, m in hbs)
    assert all(b == 0xFD for _, b, _ in hbs)  # MAVLink 2 frames
    gaps = [b[0] - a[0] for a, b in zip(hbs, hbs[1:], strict=False)]
    assert all(0.5 <= g <= 2.0 for g in gaps), gaps  # 1 Hz (loose: a loaded CI machine)
    assert (ident.system_id, ident.component_id, ident.autopilot) == (7, 1, Autopilot.PX4)


def test_operations_are_addressed_to_the_vehicle_and_telemetry_is_kept(vehicle):
    with Link(vehicle.url) as link:
        link.wait_vehicle(5)
        assert link.run(Upload(items(4), 7, 1)).ok
        assert link.run(SetCurrent(2, 7, 1)).ok
        hb = link.latest("HEARTBEAT")
        assert hb is not None and hb[0].autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert link.heartbeat_age_s is not None and link.heartbeat_age_s < 1.0
        assert link.on_ground and not link.booting
    sent = [m for _, _, m in vehicle.heard if m.get_type().startswith("MISSION")]
    assert sent and all((m.target_system, m.target_component) == (7, 1) for m in sent)
    assert vehicle.vehicle.current == 2


def test_a_second_operation_at_once_is_refused(vehicle):
    with Link(vehicle.url) as link:
        link.wait_vehicle(5)
        vehicle.vehicle.alive = False
        import threading

        t = threading.Thread(target=link.run, args=(Upload(items(3), 7, 1),), daemon=True)
        t.start()
        deadline = time.monotonic() + 5  # the first operation is under way once its COUNT arrives
        while time.monotonic() < deadline and not any(m.get_type() == "MISSION_COUNT" for _, _, m in vehicle.heard):
            time.sleep(0.01)
        with pytest.raises(RuntimeError, match="already running"):
            link.run(Upload(items(3), 7, 1))
        link.close()
        t.join(5)


def test_no_heartbeat_is_a_link_error():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with Link(f"udpout:127.0.0.1:{port}") as link, pytest.raises(LinkError, match="no vehicle HEARTBEAT within 0.3 s"):
            link.wait_vehicle(0.3)


def test_statustext_chunks_are_joined_into_the_whole_text():
    from gcs_planner.link.connection import StatusTextJoiner

    joiner = StatusTextJoiner()
    text = "Arming denied: Resolve system health failures first\t"  # PX4's, 53 characters
    assert joiner.add(text[:50], 7) is None
    assert joiner.add(text[50:], 7) == "Arming denied: Resolve system health failures first"
    assert joiner.add("Takeoff detected\t") == "Takeoff detected"  # id 0: a text of its own
    assert joiner.add("x" * 50, 3) is None and joiner.add("", 3) == "x" * 50  # empty last chunk
    for _ in range(StatusTextJoiner.MAX_CHUNKS - 1):
        assert joiner.add("y" * 50, 9) is None
    assert joiner.add("y" * 50, 9) == "y" * 50 * StatusTextJoiner.MAX_CHUNKS  # never ended: bounded


def test_a_datagram_is_read_whole_and_alone():
    """Each UDP datagram is parsed on its own: two frames in one are both taken, a truncated
    frame's remnant does not swallow the next datagram's frame, a frame whose checksum is wrong
    is dropped and counted."""
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5)
    port = sock.getsockname()[1]

    class Out:
        def write(self, b):
            pass

    mav = mavlink.MAVLink(Out(), srcSystem=7, srcComponent=1)

    def frame(msg) -> bytes:
        return bytes(msg.pack(mav))

    def hb() -> bytes:
        return frame(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4,
                                                       0, 0, mavlink.MAV_STATE_STANDBY, 3))

    def text(t: str) -> bytes:
        return frame(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, t.encode()))

    try:
        with Link(f"udpout:127.0.0.1:{port}") as link:
            link.loop.step()  # the GCS heartbeat tells the vehicle where we are
            _, gcs = sock.recvfrom(4096)
            sock.sendto(hb() + text("one") + text("two"), gcs)
            link.wait_vehicle(5)
            assert link.loop.run_until(lambda: len(link.statustext) >= 2, 5)
            assert [t for _, _, t in link.statustext] == ["one", "two"]
            sock.sendto(text("cut")[:-5], gcs)  # a truncated frame...
            sock.sendto(text("whole"), gcs)  # ...and the next datagram's frame is still read
            assert link.loop.run_until(lambda: len(link.statustext) >= 3, 5)
            assert [t for _, _, t in link.statustext][2:] == ["whole"]
            bad = bytearray(text("bad crc"))
            bad[-1] ^= 0xFF
            dropped = link.dropped
            sock.sendto(bytes(bad), gcs)
            sock.sendto(text("after"), gcs)
            assert link.loop.run_until(lambda: len(link.statustext) >= 4, 5)
            assert [t for _, _, t in link.statustext][3:] == ["after"] and link.dropped == dropped + 1
    finally:
        sock.close()


@pytest.mark.parametrize("how", ["end", "reset"])
def test_a_tcp_vehicle_that_goes_away_closes_the_link_with_the_reason(how, capsys):
    """A SITL that exits ends its TCP stream (or resets it): the link closes saying so, a
    running upload ends with that reason, and nothing is printed (pymavlink's ``mavtcp`` would
    print "EOF on TCP socket" on every read and leave the loop spinning on the socket)."""
    import socket
    import struct

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(5)
    port = server.getsockname()[1]
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           0, 0, mavlink.MAV_STATE_STANDBY, 3).pack(mav)
    try:
        with Link(f"tcp:127.0.0.1:{port}") as link:
            peer, _ = server.accept()
            with peer:
                peer.sendall(hb)
                link.wait_vehicle(5)
                op = Upload(items(3), 7, 1)
                link.begin(op, link.loop.now())
                peer.settimeout(5)
                assert peer.recv(4096)  # our MISSION_COUNT (and heartbeat)
                if how == "reset":  # close with an RST, as a killed process with unread input
                    peer.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                else:
                    peer.shutdown(socket.SHUT_WR)
                steps = 0

                def closed() -> bool:
                    nonlocal steps
                    steps += 1
                    return link.closed

                if how == "reset":
                    peer.close()
                assert link.loop.run_until(closed, 5)
                assert steps < 50  # closed at once, not after a spin or a timeout
                outcome = link.end(op)
            expected = "closed the TCP connection" if how == "end" else "receive failed"
            assert expected in (link.error or "")
            assert not outcome.ok and expected in outcome.message
    finally:
        server.close()
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
