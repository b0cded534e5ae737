"""MAVLink 2 message signing for an autopilot link that crosses a network.

The key is 32 bytes, shared by the daemon and the autopilot (ArduPilot keeps it in its
parameters' storage; MAVProxy's `signing setup PASSPHRASE` sets SHA-256(PASSPHRASE)). A key
file holds it as 64 hex digits, or holds a passphrase. With signing on, every frame we send is
signed (link id, 48-bit timestamp in 10 us units since 2015, SHA-256 signature) and every frame
we receive must carry a valid signature from a fresh timestamp: pymavlink checks it while
parsing; a frame without one (unsigned, MAVLink 1, another key, a replay) is dropped and
counted in `rejected()`. Works on any `pymavlink` MAVLink object (`conn.mav`, or a raw
parser/encoder as the simulator uses), so the daemon and `usvd sim` share it.
"""

from __future__ import annotations

import hashlib
import re
import time
import types
from pathlib import Path
from typing import Any

_HEX_KEY = re.compile(r"^[0-9a-fA-F]{64}$")
_EPOCH_2015 = 1420070400


def signing_key(path: str | Path) -> bytes:
    """The 32-byte key in `path`: 64 hex digits, or SHA-256 of the passphrase on its first line.
    ValueError when the file is empty."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    text = lines[0].strip() if lines else ""
    if not text:
        raise ValueError(f"no signing key in {path} (64 hex digits or a passphrase)")
    if _HEX_KEY.match(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def _refuse(mav: Any, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: accept nothing unsigned (so it is counted)."""
    return False


def _check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's check, except that a stream's last timestamp moves on only for a valid
    signature: pymavlink records it before comparing signatures, so one forged frame with a
    timestamp in the future would make every genuine frame of that stream look like a replay."""
    stream = (msgbuf[-13], src_system, src_component)
    known = mav.signing.stream_timestamps
    before = known.get(stream)
    ok = type(mav).check_signature(mav, msgbuf, src_system, src_component)
    if not ok:
        if before is None:
            known.pop(stream, None)
        else:
            known[stream] = before
    return ok


def enable(mav: Any, key: bytes, link_id: int = 0) -> None:
    """Sign what `mav` sends with `key` and drop what it receives without a valid signature."""
    if len(key) != 32:
        raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(key)}")
    mav.check_signature = types.MethodType(_check_signature, mav)
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = True
    s.allow_unsigned_callback = _refuse
    s.link_id = link_id
    s.timestamp = max(s.timestamp, int((time.time() - _EPOCH_2015) * 100_000))


def rejected(mav: Any) -> int:
    """Frames `mav` dropped for a missing or invalid signature (0 when signing is off)."""
    return int(mav.signing.reject_count) if mav.signing.secret_key is not None else 0
