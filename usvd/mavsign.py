"""MAVLink 2 message signing for an autopilot link that crosses a network.

The key is 32 bytes, shared by the daemon and the autopilot (ArduPilot keeps it in its
parameters' storage, set with SETUP_SIGNING). A key file holds it as 64 hex digits (make one:
`python3 -c 'import secrets; print(secrets.token_hex(32))'`). A passphrase is accepted with a
warning: the key is then scrypt(passphrase, salt=KDF_SALT, n=2**15, r=8, p=1) - a real KDF, but
a passphrase is only as strong as it is long and random, and a captured signed frame lets
anyone try passphrases offline. A key file readable by group or others is a config error
(`key_file_problem`, checked by `usvd config check` and `usvd run`).

With signing on, every frame we send is signed (link id, 48-bit timestamp in 10 us units since
2015, SHA-256 signature) and every frame we receive must carry a valid signature from a fresh
timestamp: pymavlink checks it while parsing; a frame without one (unsigned, MAVLink 1, another
key, a replay) is dropped and counted in `rejected()`.

Replays: a stream (link id, system, component) is accepted only with a timestamp beyond its
last one. Those last timestamps are kept in `SigningState`, as the MAVLink signing spec asks:
across reconnects (every new pymavlink connection gets them) and across restarts (a 1 KiB
memory-mapped file in the state directory, written on every accepted frame - the kernel keeps
it through a `kill -9` - and synced to disk once a second). Our own timestamp never goes
backwards either: it starts from the saved one (plus a margin for frames sent since the last
sync), moves to the autopilot's UTC once SYSTEM_TIME gives one (`follow_utc`), and pymavlink
moves it on to any newer timestamp received. It starts from the system clock only on a first
run with a clock the kernel says is synchronised: a clock more than a minute ahead of the
autopilot's would make pymavlink refuse each new autopilot stream.

Works on any `pymavlink` MAVLink object (`conn.mav`, or a raw parser/encoder as the simulator
uses), so the daemon and `usvd sim` share it.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import mmap
import os
import re
import stat
import struct
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from usvd.timebase import _kernel_says_synced

log = logging.getLogger(__name__)

_HEX_KEY = re.compile(r"^[0-9a-fA-F]{64}$")
_HEXISH = re.compile(r"^(0x)?[0-9a-fA-F]+$")
_EPOCH_2015 = 1420070400
KDF_SALT = b"usvd/mavlink2-signing/v1"  # scrypt's salt for a passphrase (fixed: both ends agree)
STRONG_PASSPHRASE = 20  # characters below which a passphrase is called weak
STATE_FILE = "mavlink-signing.state"
OWN_MARGIN = 10_000  # 0.1 s of timestamp: more than we send between two syncs of the file


@dataclass(frozen=True)
class KeyFile:
    """A key file's key, and the warning to give about it (a passphrase), if any."""

    key: bytes
    warning: str | None = None


def read_key(path: str | Path) -> KeyFile:
    """The key in `path`: 64 hex digits, or a passphrase on its first line (scrypt, with a
    warning). ValueError when the file is empty or holds hex digits of another length."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    text = lines[0].strip() if lines else ""
    if not text:
        raise ValueError(f"no signing key in {path} (64 hex digits)")
    if _HEX_KEY.match(text):
        return KeyFile(bytes.fromhex(text))
    if _HEXISH.match(text) and len(text) >= 16:
        raise ValueError(f"a signing key is 64 hex digits, {path} holds {len(text)}")
    key = hashlib.scrypt(
        text.encode(), salt=KDF_SALT, n=2**15, r=8, p=1, maxmem=64 * 2**20, dklen=32
    )
    weak = f"a weak one ({len(text)} characters)" if len(text) < STRONG_PASSPHRASE else "one"
    return KeyFile(
        key,
        f"{path} holds a passphrase, {weak}, not a key of 64 hex digits: it is stretched with "
        "scrypt, but anyone who captures one signed frame can try passphrases offline; use "
        "64 random hex digits (python3 -c 'import secrets; print(secrets.token_hex(32))')",
    )


def signing_key(path: str | Path) -> bytes:
    """The 32-byte key in `path` (see `read_key`)."""
    return read_key(path).key


def key_file_problem(path: str | Path) -> str | None:
    """Why `path` may not hold a signing key (readable by group or others), else None."""
    mode = os.stat(path).st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        return (
            f"{path} is readable by group or others (mode {stat.S_IMODE(mode):04o}): "
            f"a signing key must be the owner's only (chmod 600 {path})"
        )
    return None


class SigningState:
    """Signing timestamps that survive reconnects and restarts, in `path` (None: in memory).

    The file: 8 bytes of magic, our timestamp (u64), then SLOTS slots of (link id, system,
    component, used, 4 pad bytes, timestamp u64), little-endian, memory-mapped. Written from
    the thread that parses (pymavlink checks signatures while parsing).
    """

    MAGIC = b"USVDSIG1"
    SLOTS = 64
    _SLOT = struct.Struct("<BBBB4xQ")
    _HEAD = struct.Struct("<8sQ")
    SIZE = _HEAD.size + SLOTS * _SLOT.size

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.timestamp = 0  # ours, as last synced
        self.streams: dict[tuple[int, int, int], int] = {}
        self._slot: dict[tuple[int, int, int], int] = {}
        self._map: mmap.mmap | bytearray = bytearray(self.SIZE)
        self._full_said = False
        if self.path is not None:
            self._open(self.path)

    def _open(self, path: Path) -> None:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            size = os.fstat(fd).st_size
            if size != self.SIZE:
                if size:
                    log.warning("%s is not a signing state file: starting a new one", path)
                os.ftruncate(fd, 0)
                os.ftruncate(fd, self.SIZE)
            self._map = mmap.mmap(fd, self.SIZE)
        finally:
            os.close(fd)
        magic, own = self._HEAD.unpack_from(self._map, 0)
        if magic != self.MAGIC:
            self._map[:] = bytes(self.SIZE)
            self._HEAD.pack_into(self._map, 0, self.MAGIC, 0)
            return
        self.timestamp = own
        for i in range(self.SLOTS):
            link, system, comp, used, ts = self._SLOT.unpack_from(self._map, self._at(i))
            if used:
                self.streams[(link, system, comp)] = ts
                self._slot[(link, system, comp)] = i

    def _at(self, slot: int) -> int:
        return self._HEAD.size + slot * self._SLOT.size

    @property
    def known(self) -> bool:
        """Anything was kept (a previous run, or an earlier connection)."""
        return bool(self.timestamp or self.streams)

    def attach(self, mav: Any) -> None:
        """Give a new connection the kept stream timestamps and a timestamp of ours that does
        not go backwards."""
        s = mav.signing
        for stream, ts in self.streams.items():
            s.stream_timestamps[stream] = max(s.stream_timestamps.get(stream, 0), ts)
        if self.known:
            newest = max([self.timestamp, *self.streams.values()])
            s.timestamp = max(s.timestamp, newest + OWN_MARGIN)
        elif _kernel_says_synced():
            s.timestamp = max(s.timestamp, _from_unix(time.time()))

    def accepted(self, stream: tuple[int, int, int], ts: int) -> None:
        """A frame of `stream` with timestamp `ts` was accepted: keep it (in the mapped file)."""
        self.streams[stream] = ts
        slot = self._slot.get(stream)
        if slot is None:
            if len(self._slot) >= self.SLOTS:
                if not self._full_said:
                    log.warning("more than %d signed streams: the rest are not kept", self.SLOTS)
                    self._full_said = True
                return
            slot = self._slot[stream] = len(self._slot)
        self._SLOT.pack_into(self._map, self._at(slot), *stream, 1, ts)

    def sync(self, mav: Any) -> None:
        """Keep our timestamp, and put the file on disk (about once a second, and at close)."""
        self.timestamp = max(self.timestamp, int(mav.signing.timestamp))
        self._HEAD.pack_into(self._map, 0, self.MAGIC, self.timestamp)
        if isinstance(self._map, mmap.mmap) and not self._map.closed:
            self._map.flush()

    def close(self) -> None:
        if isinstance(self._map, mmap.mmap):
            self._map.close()


def _from_unix(unix_s: float) -> int:
    return int((unix_s - _EPOCH_2015) * 100_000)


def _refuse(mav: Any, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: accept nothing unsigned (so it is counted)."""
    return False


def _check_signature(
    mav: Any, msgbuf: bytearray, src_system: int, src_component: int, state: SigningState
) -> bool:
    """pymavlink's check, except that a stream's last timestamp moves on only for a valid
    signature: pymavlink records it before comparing signatures, so one forged frame with a
    timestamp in the future would make every genuine frame of that stream look like a replay.
    An accepted frame's timestamp is kept in `state`."""
    stream = (msgbuf[-13], src_system, src_component)
    known = mav.signing.stream_timestamps
    before = known.get(stream)
    ok = type(mav).check_signature(mav, msgbuf, src_system, src_component)
    if not ok:
        if before is None:
            known.pop(stream, None)
        else:
            known[stream] = before
    else:
        state.accepted(stream, known[stream])
    return ok


def enable(mav: Any, key: bytes, link_id: int = 0, state: SigningState | None = None) -> None:
    """Sign what `mav` sends with `key` and drop what it receives without a valid signature.

    `state` carries the timestamps across connections (and, with a file, restarts); without
    one (the simulator, its scanner) our timestamp starts from the system clock, as before."""
    if len(key) != 32:
        raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(key)}")
    s = mav.signing
    if state is None:
        state = SigningState()
        s.timestamp = max(s.timestamp, _from_unix(time.time()))
    mav.check_signature = types.MethodType(functools.partial(_check_signature, state=state), mav)
    s.secret_key = key
    s.sign_outgoing = True
    s.allow_unsigned_callback = _refuse
    s.link_id = link_id
    state.attach(mav)


def follow_utc(mav: Any, unix_usec: int) -> None:
    """The autopilot's UTC (SYSTEM_TIME): our timestamp moves up to it, never back."""
    if unix_usec > 0 and mav.signing.secret_key is not None:
        mav.signing.timestamp = max(mav.signing.timestamp, _from_unix(unix_usec * 1e-6))


def rejected(mav: Any) -> int:
    """Frames `mav` dropped for a missing or invalid signature (0 when signing is off)."""
    return int(mav.signing.reject_count) if mav.signing.secret_key is not None else 0
