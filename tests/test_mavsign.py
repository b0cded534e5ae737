"""MAVLink 2 signing on the autopilot link: real frames, the real simulator, the daemon's link."""

from __future__ import annotations

import asyncio
import hashlib
import subprocess
import sys

import pytest

from sim.scanner import COMPID as SCANNER
from tests.sim.test_autopilot import FAST, Sim
from usvd.autopilot import AutopilotLink, mavlink
from usvd.config import ConfigError, load_config
from usvd.config import main as config_main
from usvd.mavsign import (
    KeyFile,
    SigningState,
    enable,
    follow_utc,
    read_key,
    rejected,
    signing_key,
)

KEY = bytes(range(32))


def key_file(tmp_path, text: str, mode: int = 0o600):
    f = tmp_path / "mavlink.key"
    f.write_text(text)
    f.chmod(mode)
    return f


def test_a_key_file_holds_64_hex_digits_or_a_passphrase_with_a_warning(tmp_path):
    f = key_file(tmp_path, KEY.hex() + "\n")
    assert read_key(f) == KeyFile(KEY, None) and signing_key(f) == KEY
    f = key_file(tmp_path, "correct horse battery staple on a lake\n")
    k = read_key(f)
    assert k.key == hashlib.scrypt(
        b"correct horse battery staple on a lake", salt=b"usvd/mavlink2-signing/v1",
        n=2**15, r=8, p=1, maxmem=64 * 2**20, dklen=32,
    )  # fmt: skip
    assert "holds a passphrase, one, not a key of 64 hex digits" in k.warning
    f = key_file(tmp_path, "\n")
    with pytest.raises(ValueError, match="no signing key"):
        signing_key(f)
    with pytest.raises(ConfigError, match="no signing key"):
        load_config(None, {"mavlink.signing_key_file": str(f)})
    f = key_file(tmp_path, KEY.hex()[:40])  # a key cut short is not a passphrase
    with pytest.raises(ConfigError, match="a signing key is 64 hex digits, .* holds 40"):
        load_config(None, {"mavlink.signing_key_file": str(f)})


def test_a_key_file_readable_by_group_or_others_is_a_config_error(tmp_path, capsys):
    f = key_file(tmp_path, KEY.hex(), mode=0o644)
    with pytest.raises(ConfigError, match=r"readable by group or others \(mode 0644\)"):
        load_config(None, {"mavlink.signing_key_file": str(f)})
    cfg = tmp_path / "usvd.toml"
    cfg.write_text(f'[mavlink]\nsigning_key_file = "{f}"\n')
    assert config_main(["check", str(cfg)]) == 1
    assert "chmod 600" in capsys.readouterr().err
    run = subprocess.run(
        [sys.executable, "-m", "usvd.cli", "run", "--config", str(cfg)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2 and "readable by group or others" in run.stderr
    f.chmod(0o600)
    assert config_main(["check", str(cfg)]) == 0


def test_a_weak_passphrase_warns_in_config_check(tmp_path, capsys):
    f = key_file(tmp_path, "boat")
    cfg = tmp_path / "usvd.toml"
    cfg.write_text(f'[mavlink]\nsigning_key_file = "{f}"\n')
    assert config_main(["check", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "warning: mavlink.signing_key_file:" in err and "a weak one (4 characters)" in err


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


class FakeAutopilot:
    """A TCP server on loopback that sends the frames it is given to whoever connects, as an
    autopilot (or an attacker replaying what it captured) would; `drop()` cuts the link."""

    def __init__(self) -> None:
        self.conns: asyncio.Queue = asyncio.Queue()
        self.writer = None

    async def start(self) -> str:
        async def accept(reader, writer):
            await self.conns.put(writer)

        self.server = await asyncio.start_server(accept, "127.0.0.1", 0)
        return f"tcp:127.0.0.1:{self.server.sockets[0].getsockname()[1]}"

    async def connected(self) -> None:
        self.writer = await asyncio.wait_for(self.conns.get(), 10)

    async def send(self, *frames: bytes) -> None:
        self.writer.write(b"".join(frames))
        await self.writer.drain()

    def drop(self) -> None:
        self.writer.close()

    async def stop(self) -> None:
        self.server.close()


async def until(predicate, timeout_s: float = 5.0) -> bool:
    for _ in range(int(timeout_s / 0.05)):
        if predicate():
            return True
        await asyncio.sleep(0.05)
    return predicate()


def test_a_replayed_signed_frame_is_refused_after_a_reconnect_and_after_a_restart(tmp_path):
    """Signed heartbeats from the autopilot, captured: after the link drops and reconnects,
    and after the daemon restarts (its link's state read from the state directory while the
    old one never closed - a kill -9 syncs nothing), each captured frame is refused; fresh ones
    still get through."""
    ap = mavlink.MAVLink(None, 1, 1)
    enable(ap, KEY)

    def heartbeat() -> bytes:
        return ap.heartbeat_encode(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4
        ).pack(ap)

    captured = [heartbeat() for _ in range(3)]
    state_file = tmp_path / "mavlink-signing.state"

    async def main():
        server = FakeAutopilot()
        url = await server.start()
        heard: list = []

        def link_of():
            link = AutopilotLink(url, signing_key=KEY, signing_state=SigningState(state_file))
            link.subscribe(lambda m: heard.append(m) if m.get_type() == "HEARTBEAT" else None)
            return link

        first = link_of()
        await first.start()
        await server.connected()
        await server.send(captured[0], captured[1])
        assert await until(lambda: len(heard) == 2)
        server.drop()  # the link goes down; pymavlink opens a new connection
        await server.connected()
        await server.send(captured[1])
        assert await until(lambda: first.rejected_messages == 1) and len(heard) == 2
        await server.send(heartbeat())  # the autopilot's next frame
        assert await until(lambda: len(heard) == 3)

        second = link_of()  # the restarted daemon, before the first one stopped (no sync)
        await second.start()
        first_closed = asyncio.ensure_future(first.close())
        await server.connected()
        if server.conns.qsize():  # the first link's own reconnect, if it raced the close
            await server.connected()
        await first_closed
        await server.send(*captured)
        await asyncio.sleep(1.0)
        assert len(heard) == 3 and second.rejected_messages == 3
        await server.send(heartbeat())
        assert await until(lambda: len(heard) == 4)
        await second.close()
        await server.stop()

    asyncio.run(main())


def test_our_timestamp_never_goes_backwards_and_follows_the_autopilots_utc(tmp_path):
    """A restart takes our timestamp on from the file (not from the system clock); the
    autopilot's SYSTEM_TIME moves it up to its UTC, never down."""
    path = tmp_path / "mavlink-signing.state"
    state = SigningState(path)
    tx = mavlink.MAVLink(None, 1, 191)
    enable(tx, KEY, state=state)
    tx.signing.timestamp = 5_000_000_000_000  # 2016-08 in 10 us units since 2015
    tx.heartbeat_encode(1, 2, 3, 4, 5).pack(tx)
    state.sync(tx)
    state.close()
    again = mavlink.MAVLink(None, 1, 191)
    enable(again, KEY, state=SigningState(path))
    assert again.signing.timestamp > 5_000_000_000_001
    before = again.signing.timestamp
    follow_utc(again, int(1_450_000_000 * 1e6))  # 2015-12: behind us, ignored
    assert again.signing.timestamp == before
    follow_utc(again, int(1_800_000_000 * 1e6))
    assert again.signing.timestamp == (1_800_000_000 - 1_420_070_400) * 100_000
