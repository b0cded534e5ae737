"""A viewer that floods a boat with reads, and an operator timing her verbs meanwhile.

For the read-path tests and `usvd bench reads`: the flood sends `rpc/samples`, `rpc/tasks` and
`map` queries as fast as Zenoh takes them (no source id, as a hostile or careless client would)
with at most `inflight` unanswered, and counts the answers and refusals. `FloodProcess` runs it
in a process of its own with its own session, as a viewer elsewhere would (and so that its
callbacks do not take the operator's interpreter lock where her verbs are timed).
"""

from __future__ import annotations

import json
import multiprocessing
import threading
import time
from dataclasses import dataclass, field

import zenoh

from usvd.bus import rpc_call
from usvd.messages import keys


@dataclass
class Flood:
    """Counts of one flood: queries sent, answered ok, refused (error replies), unanswered."""

    sent: int = 0
    ok: int = 0
    refused: int = 0
    errors: dict[str, int] = field(default_factory=dict)


def flood_reads(
    session: zenoh.Session,
    vessel_id: str,
    stop: threading.Event,
    inflight: int = 64,
    timeout_s: float = 5.0,
) -> Flood:
    """Query the boat's reads round-robin until `stop` is set; the counts (blocking)."""
    k = keys(vessel_id)
    targets = [k.rpc("samples"), k.rpc("tasks"), k.map]
    out = Flood()
    slots = threading.Semaphore(inflight)
    lock = threading.Lock()

    def on_reply(reply: zenoh.Reply) -> None:
        # a refusal is an RpcReply with ok false (on the error leg only for a wildcard key)
        body = (reply.ok or reply.err).payload.to_bytes()
        refused = reply.ok is None or body.startswith(b'{"schema":1,"ok":false')
        with lock:
            if not refused:
                out.ok += 1
                return
            out.refused += 1
            try:
                text = str(json.loads(body).get("error", ""))[:80]
            except (ValueError, AttributeError):  # Zenoh's own error, e.g. a timeout
                text = body.decode(errors="replace")[:80] or "no answer"
            out.errors[text] = out.errors.get(text, 0) + 1

    def done() -> None:
        slots.release()

    i = 0
    while not stop.is_set():
        if not slots.acquire(timeout=0.1):
            continue
        session.get(
            targets[i % len(targets)],
            zenoh.handlers.Callback(on_reply, done),
            timeout=timeout_s,
        )
        out.sent += 1
        i += 1
    for _ in range(inflight):  # the last answers (or their timeouts)
        slots.acquire(timeout=timeout_s + 1.0)
    return out


def _flood_main(endpoint: str, vessel_id: str, inflight: int, stop, results) -> None:
    from usvd.config import ZenohConfig
    from usvd.shore import open_session

    session = open_session(ZenohConfig(connect=[endpoint]))
    try:
        f = flood_reads(session, vessel_id, stop, inflight)
        results.put((f.sent, f.ok, f.refused, f.errors))
    finally:
        session.close()


class FloodProcess:
    """`flood_reads` in a child process on `endpoint`, from construction until `stop()`, which
    returns the counts."""

    def __init__(self, endpoint: str, vessel_id: str, inflight: int = 64) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._stop, self._results = ctx.Event(), ctx.Queue()
        self._proc = ctx.Process(
            target=_flood_main,
            args=(endpoint, vessel_id, inflight, self._stop, self._results),
            daemon=True,
        )
        self._proc.start()

    def stop(self, timeout_s: float = 60.0) -> Flood:
        self._stop.set()
        try:
            sent, ok, refused, errors = self._results.get(timeout=timeout_s)
        finally:
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.kill()
        return Flood(sent, ok, refused, errors)


def timed_verbs(
    session: zenoh.Session, vessel_id: str, verbs: list[str], gap_s: float = 0.3
) -> list[tuple[str, float, dict]]:
    """Send each verb in turn (rpc), `gap_s` apart; (verb, seconds to the reply, reply)."""
    out = []
    for verb in verbs:
        t0 = time.monotonic()
        reply = rpc_call(session, vessel_id, verb, {"reason": "timed"}, timeout_s=10.0)
        out.append((verb, time.monotonic() - t0, reply))
        time.sleep(gap_s)
    return out
