"""MAVLink 2 signing on the ground station (issue 7): the key forms, the frames it signs,
what it accepts, and `gcs-plan upload --signing-key` against a keyed mock fleet.

Every socket is on 127.0.0.1; every wait is bounded; links, fleets and processes are closed.
"""

from __future__ import annotations

import hashlib
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_planner.link import Link, LinkError, Loop, SigningKey, SigningKeyError, parse_signing_key
from gcs_planner.link.signing import EPOCH_2015, enable_signing, next_link_id, signing_timestamp

from . import cli_runs
from .cli_runs import Run
from .ports import free_base_port

pytestmark = pytest.mark.timeout(60)
KEY = bytes(range(32))
KEY_HEX = KEY.hex()
OTHER = hashlib.sha256(b"another fleet").digest()


# ------------------------------------------------------------------ the key forms


def test_the_three_key_forms(tmp_path):
    f = tmp_path / "fleet.key"
    f.write_text(KEY_HEX.upper() + "\n")
    assert parse_signing_key(KEY_HEX).secret == KEY
    assert parse_signing_key(f"@{f}").secret == KEY
    assert parse_signing_key("env:FLEET_KEY", {"FLEET_KEY": f" {KEY_HEX} "}).secret == KEY


@pytest.mark.parametrize(("spec", "env", "message"), [
    (KEY_HEX[:-2], {}, "has 62 hex digits: expected 64"),
    (KEY_HEX[:-1] + "g", {}, "is not hexadecimal"),
    (KEY_HEX + "00", {}, "has 66 hex digits"),
    ("@/nonexistent/fleet.key", {}, "no such file"),
    ("@", {}, "no file named"),
    ("env:NOPE_KEY", {}, "environment variable NOPE_KEY is not set"),
    ("env:BAD_KEY", {"BAD_KEY": KEY_HEX[:40]}, "environment variable BAD_KEY has 40 hex digits"),
    ("env:", {}, "no variable named"),
])
def test_bad_keys_are_refused_without_showing_them(spec, env, message):
    with pytest.raises(SigningKeyError, match=message) as err:
        parse_signing_key(spec, env)
    assert KEY_HEX[:16] not in str(err.value) and KEY_HEX[:16].upper() not in str(err.value)


def test_the_key_is_hidden_from_repr_and_str():
    k = parse_signing_key(KEY_HEX)
    for text in (repr(k), str(k), f"{k}", repr([k])):
        assert "<hidden>" in text and KEY_HEX[:8] not in text and str(KEY)[:20] not in text
    with pytest.raises(SigningKeyError):
        SigningKey(b"short")


def test_timestamps_follow_the_spec_and_never_repeat():
    now = time.time()
    a = signing_timestamp(now)
    assert abs(a - (now - EPOCH_2015) * 1e5) < 1e5  # 10 µs units since 2015-01-01 UTC
    b = signing_timestamp(now - 3600)  # a wall clock stepped back an hour
    assert b > a
    ids = {next_link_id() for _ in range(10)}
    assert len(ids) == 10 and all(1 <= i <= 255 for i in ids)


# ------------------------------------------------------------------ what a keyed codec accepts


def _codec(key: bytes | None, sysid: int = 1, link_id: int = 0, stamp: int | None = None):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp() if stamp is None else stamp
    return mav


def _hb(sender) -> bytes:
    return bytes(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(sender))


def _types(mav, data: bytes) -> list[str]:
    return [m.get_type() for m in (mav.parse_buffer(data) or [])]


def test_keyed_receiver_takes_only_frames_signed_with_its_key():
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    _, stats = enable_signing(rx, SigningKey(KEY))
    assert _types(rx, _hb(_codec(KEY))) == ["HEARTBEAT"]
    assert "HEARTBEAT" not in _types(rx, _hb(_codec(None)))  # unsigned
    assert "HEARTBEAT" not in _types(rx, _hb(_codec(OTHER, link_id=3)))  # another key
    assert (stats.good, stats.bad, stats.unsigned_refused) == (1, 1, 1)


def test_accept_unsigned_never_accepts_a_forgery():
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    _, stats = enable_signing(rx, SigningKey(KEY), accept_unsigned=True)
    assert _types(rx, _hb(_codec(None))) == ["HEARTBEAT"]
    assert "HEARTBEAT" not in _types(rx, _hb(_codec(OTHER)))
    assert (stats.unsigned_accepted, stats.bad) == (1, 1)


def test_a_forged_frame_from_the_far_future_does_not_lock_out_the_vehicle():
    """pymavlink's own check stores a stream's timestamp before checking the signature: one
    forged frame at 2^48 - 2 on the vehicle's stream would make all its genuine frames
    look like replays. Ours checks the signature first."""
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    enable_signing(rx, SigningKey(KEY))
    vehicle = _codec(KEY, link_id=0)
    assert _types(rx, _hb(vehicle)) == ["HEARTBEAT"]
    forged = _codec(OTHER, link_id=0, stamp=2**48 - 2)  # same (link, system, component)
    assert "HEARTBEAT" not in _types(rx, _hb(forged))
    assert _types(rx, _hb(vehicle)) == ["HEARTBEAT"]
    replay = _hb(vehicle)
    assert _types(rx, replay) == ["HEARTBEAT"]
    assert "HEARTBEAT" not in _types(rx, replay)  # the same frame again: a replay


def test_the_link_signs_every_frame_with_its_own_link_id_and_a_current_timestamp():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(5.0)
        url = f"udpout:127.0.0.1:{s.getsockname()[1]}"
        loop = Loop()
        with (Link(url, signing_key=SigningKey(KEY), loop=loop) as a,
              Link(url, signing_key=SigningKey(KEY), loop=loop) as b):
            loop.run_until(lambda: False, 1.5)  # each link sends its heartbeat at 0 and 1 s
            frames = [s.recvfrom(512)[0] for _ in range(4)]
            ids = {a.signing_link_id, b.signing_link_id}
            assert repr(KEY_HEX) not in repr(a.__dict__) and KEY_HEX not in str(a.__dict__)
    rx = mavlink.MAVLink(None)
    enable_signing(rx, SigningKey(KEY))
    seen_ids = set()
    for f in frames:
        assert f[0] == 0xFD and f[2] & mavlink.MAVLINK_IFLAG_SIGNED  # MAVLink 2, signed
        seen_ids.add(f[-13])
        stamp = int.from_bytes(f[-12:-6], "little")
        assert abs(stamp / 1e5 + EPOCH_2015 - time.time()) < 30
        assert [m.get_type() for m in rx.parse_buffer(f)] == ["HEARTBEAT"]
    assert len(ids) == 2 and seen_ids == ids


# ------------------------------------------------------------------ against a keyed mock fleet

Fleet = pytest.importorskip("sitl_mock.fleet").Fleet


def gcs_plan(*args: str, env: dict | None = None) -> Run:
    """In-process (tests/cli_runs.py): no 1.5 s of imports per run; the real entry point is
    smoke-tested in test_cli_plan.py and test_upload_fleet.py."""
    return cli_runs.gcs_plan(*args, env=env)


def _connect(fleet) -> list[str]:
    return [a for k in (1, 2, 3, 4) for a in ("--connect", f"udpout:127.0.0.1:{fleet.port(k)}")]


def _no_key_in(out: Run, key: bytes = KEY) -> None:
    for text in (out.stdout, out.stderr):
        low = text.lower()
        assert key.hex() not in low and key.hex()[:16] not in low


@pytest.fixture
def keyed_fleet():
    from gcs_planner.scenario import load_scenario

    with Fleet(scenario=load_scenario(None), base_port=free_base_port(), speedup=20, signing_key=KEY) as fleet:
        yield fleet


@pytest.mark.slow
def test_upload_with_the_right_key_verifies(keyed_fleet, tmp_path):
    keyfile = tmp_path / "fleet.key"
    keyfile.write_text(KEY_HEX)
    out = gcs_plan("upload", "--solver", "exact", "--json", "--signing-key", f"@{keyfile}",
                   "--mock-wind", "0,0", *_connect(keyed_fleet))
    assert out.returncode == 0, out.stderr
    assert '"verified": true' in out.stdout
    _no_key_in(out)
    for k in (1, 2, 3, 4):
        assert len(keyed_fleet.vehicle(k).mission) >= 7
    assert all(ap.signing_rejections == 0 for ap in keyed_fleet.autopilots.values())


# The two failures below wait out protocol timeouts (10 s for a HEARTBEAT; 2 x 3 s
# parameters, 9 s upload, 3 s clearing): on the simulated clock (tests/harness) they take no wall time
# and the documented bounds are exact. The command line's part (exit 1, one line per failed
# vehicle, "verified": false) is tested in test_upload_cli.py and test_upload_fleet.py.


def _sim_keyed_fleet(key: bytes = KEY):
    from gcs_planner.scenario import load_scenario

    from .harness import SimWorld

    fleet = Fleet(scenario=load_scenario(None), realtime=False, boot_s=0.0, signing_key=key)
    return fleet, SimWorld(fleet)


def test_upload_with_a_wrong_key_fails_clearly_within_the_heartbeat_timeout():
    fleet, world = _sim_keyed_fleet()
    with pytest.raises(LinkError) as err:
        world.open_links(signing_key=SigningKey(OTHER), timeout_s=10.0)  # the CLI's 10 s
    text = str(err.value)
    assert "no vehicle HEARTBEAT within 10 s" in text and "signed with a different key" in text
    assert "\n" not in text
    assert world.now() == pytest.approx(10.0, abs=0.2)  # the documented 10 s, not more
    for key in (KEY, OTHER):
        assert key.hex() not in text.lower() and key.hex()[:16] not in text.lower()
    assert all(len(fleet.vehicle(k).mission) == 0 for k in (1, 2, 3, 4))


def test_upload_without_a_key_to_a_keyed_fleet_fails_clearly():
    """The keyed mock ignores unsigned mission messages: the upload times out (the airspeed
    parameters 3 s for each of ArduPilot's two name pairs, upload 9 s, clearing 3 s at most)
    and says the vehicle wants signing."""
    from gcs_planner.plan import plan_mission
    from gcs_planner.scenario import load_scenario
    from gcs_planner.upload import upload_plan

    fleet, world = _sim_keyed_fleet()
    links = world.open_links()  # an unkeyed ground station still hears the signed HEARTBEATs
    t0 = world.now()
    reports = upload_plan(plan_mission(load_scenario(None), solver="exact"), links)
    took = world.now() - t0
    assert len(reports) == 4 and not any(r.verified for r in reports)
    assert all("give its signing key (--signing-key)" in r.error for r in reports), [r.error for r in reports]
    assert took <= 2 * 3 + 9 + 3 + 0.5  # the documented bounds, on the simulated clock
    assert all(len(fleet.vehicle(k).mission) == 0 for k in (1, 2, 3, 4))
    assert all(ap.signing_rejections > 0 for ap in fleet.autopilots.values())


@pytest.mark.slow
def test_link_without_a_key_is_refused_by_a_keyed_gcs():
    """A keyed ground station does not identify a vehicle that does not sign."""
    with Fleet(vehicles=1, base_port=free_base_port(1), speedup=20) as fleet:
        link = Link(f"udpout:127.0.0.1:{fleet.port(1)}", signing_key=SigningKey(KEY))
        try:
            with pytest.raises(LinkError, match="unsigned frames refused") as err:
                link.wait_vehicle(3)
            assert KEY_HEX[:16] not in str(err.value)
        finally:
            link.close()


@pytest.mark.parametrize("command", ["upload", "monitor"])
@pytest.mark.parametrize(("spec", "message"), [
    (KEY_HEX[:-2], "--signing-key has 62 hex digits"),
    ("zz" * 32, "--signing-key is not hexadecimal"),
    ("@/nonexistent/fleet.key", "no such file"),
    ("env:GCS_TEST_UNSET_KEY", "GCS_TEST_UNSET_KEY is not set"),
])
def test_bad_signing_key_is_one_line_and_exit_2(command, spec, message):
    # refused before any network: nothing is ever sent to this port
    out = gcs_plan(command, "--solver", "exact", "--signing-key", spec, "--connect", "udpout:127.0.0.1:9")
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and message in out.stderr and out.stdout == ""
    assert KEY_HEX[:-2] not in out.stderr
