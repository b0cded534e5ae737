"""MAVLink 2 signing on the autopilot link: real frames, the real simulator, the daemon's link."""

from __future__ import annotations

import asyncio
import hashlib

import pytest

from sim.scanner import COMPID as SCANNER
from tests.sim.test_autopilot import FAST, Sim
from usvd.autopilot import AutopilotLink, mavlink
from usvd.config import ConfigError, load_config
from usvd.mavsign import enable, rejected, signing_key

KEY = bytes(range(32))


def test_a_key_file_holds_hex_or_a_passphrase(tmp_path):
    f = tmp_path / "k"
    f.write_text(KEY.hex() + "\n")
    assert signing_key(f) == KEY
    f.write_text("correct horse battery staple\n")
    assert signing_key(f) == hashlib.sha256(b"correct horse battery staple").digest()
    f.write_text("\n")
    with pytest.raises(ValueError, match="no signing key"):
        signing_key(f)
    with pytest.raises(ConfigError, match="no signing key"):
        load_config(None, {"mavlink.signing_key_file": str(f)})


def parse(rx, frame: bytes) -> list[str]:
    return [m.get_type() for m in rx.parse_buffer(frame) or []]


def test_only_frames_signed_with_the_key_and_fresh_get_through():
    tx, rx = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None)
    rx.robust_parsing = True
    enable(tx, KEY)
    enable(rx, KEY)
    good = tx.heartbeat_encode(1, 2, 3, 4, 5).pack(tx)
    assert parse(rx, good) == ["HEARTBEAT"] and rejected(rx) == 0
    assert parse(rx, good) == ["BAD_DATA"]  # the same frame again: a replay
    unsigned = mavlink.MAVLink(None, 1, 1)
    assert parse(rx, unsigned.heartbeat_encode(1, 2, 3, 4, 5).pack(unsigned)) == ["BAD_DATA"]
    forger = mavlink.MAVLink(None, 1, 1)  # another key, a timestamp an hour ahead
    enable(forger, bytes(32))
    forger.signing.timestamp += 3600 * 100_000
    assert parse(rx, forger.heartbeat_encode(1, 2, 3, 4, 5).pack(forger)) == ["BAD_DATA"]
    assert rejected(rx) == 3
    # the forged timestamp did not move the stream on: genuine frames still pass
    assert parse(rx, tx.heartbeat_encode(1, 2, 3, 4, 5).pack(tx)) == ["HEARTBEAT"]


@pytest.fixture
def signed_sim(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY.hex())
    sim = Sim(*FAST, "--signing-key-file", str(key_file))
    try:
        yield sim
    finally:
        sim.stop()


async def _drive(port: int, key: bytes | None) -> tuple[bool, int, str | None, int]:
    """Connect a daemon-side link; (connected within 5 s, frames it dropped, HOLD result,
    frames received from the simulated scanner, a component of its own behind the autopilot)."""
    link = AutopilotLink(f"tcp:127.0.0.1:{port}", signing_key=key, command_retries=1)
    scans: list = []
    link.subscribe(lambda m: scans.append(m) if m.get_srcComponent() == SCANNER else None)
    await link.start()
    try:
        try:
            await link.wait_connected(5.0)
        except asyncio.TimeoutError:
            return False, link.rejected_messages, None, len(scans)
        try:
            await link.set_mode("HOLD")
            result = "accepted"
        except Exception as exc:  # noqa: BLE001 - the refusal is what we look at
            result = type(exc).__name__
        await asyncio.sleep(1.0)
        return True, link.rejected_messages, result, len(scans)
    finally:
        await link.close()


def test_the_daemon_link_with_the_key_drives_a_signing_autopilot(signed_sim):
    connected, dropped, hold, scans = asyncio.run(_drive(signed_sim.port, KEY))
    assert connected and hold == "accepted" and dropped == 0 and scans > 0


def test_a_wrong_key_sees_nothing_and_counts_the_drops(signed_sim):
    connected, dropped, _, scans = asyncio.run(_drive(signed_sim.port, bytes(32)))
    assert not connected and dropped > 5 and scans == 0  # heartbeats, telemetry: refused


def test_unsigned_commands_are_ignored_by_a_signing_autopilot(signed_sim):
    c = signed_sim.client()  # no key: it still parses the signed telemetry
    try:
        c.wait("HEARTBEAT", lambda m: m.custom_mode == 0, timeout=15)  # booted: MANUAL
        c.m.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4,
            0, 0, 0, 0, 0,
        )  # fmt: skip
        with pytest.raises(AssertionError, match="no COMMAND_ACK"):
            c.wait("COMMAND_ACK", timeout=3.0)
        assert c.mode() == 0  # still MANUAL
    finally:
        c.close()
    signed_sim.proc.terminate()
    out = signed_sim.proc.stdout.read()
    assert "dropped" in out and int(out.split("dropped ")[1].split()[0]) > 0
