"""`usvd bench nmea`: the asyncio loop's lateness while sondes flood it with NMEA garbage.

A 10 ms ticker on the loop measures how late each tick wakes (the control loop's beat), first
with no instrument, then while two instruments are fed at `--rate` lines/s each: one over UDP
on loopback, one over a pseudo-terminal serial port, both read by `usvd.instruments.readers`
into `NmeaInstrument`. The lines are mostly bad (bad checksums, garbage, binary noise, 10 kB
lines, NaN), a tenth good. Target: p99 lateness with the flood within 10 ms of without.
Also reported: the parse cost per line, lines taken and dropped by reason (a `--rate` above the
instruments' `max_rate` shows `too_fast`). Timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pynmea2

from usvd.instruments.config import InstrumentConfig
from usvd.instruments.nmea import NmeaInstrument
from usvd.instruments.readers import open_reader

TICK_S = 0.01


def _nmea(body: str) -> str:
    return f"${body}*{pynmea2.NMEASentence.checksum(body):02X}"


def flood_lines(seed: int = 7) -> list[bytes]:
    """Ten lines, one good: what a sonde with a bad cable sends."""
    rng = np.random.default_rng(seed)
    good = _nmea("YXXDR,P,7.5,,PH,G,8.9,M,DO,C,6400,U,COND")
    return [
        good.encode(),
        good[:-2].encode() + b"00",  # bad checksum
        b"hello world, not NMEA",
        rng.integers(0, 256, 200, dtype=np.uint8).tobytes().replace(b"\n", b""),  # noise
        _nmea("YXXDR," + ",".join(["P,7.0,,PH"] * 1000)).encode(),  # about 10 kB
        _nmea("SDDPT,NaN,0").encode(),
        _nmea("SDDPT,-4.0,0").encode(),
        _nmea("ZZMTW,12.0,C").encode(),  # unknown talker
        _nmea("YXMTW,99.0,C").encode(),  # out of range
        b"$SDDPT,12.4,0.5",  # no checksum
    ]


def _lateness(ticks: list[float]) -> dict:
    ms = np.array(ticks) * 1000
    return {
        "ticks": len(ms),
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "max_ms": round(float(ms.max()), 2),
    }


async def _ticker(seconds: float) -> list[float]:
    late = []
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        await asyncio.sleep(TICK_S)
        late.append(time.monotonic() - now - TICK_S)
    return late


def _send(stop: threading.Event, rate: float, write) -> None:
    lines = flood_lines()
    i, start = 0, time.monotonic()
    while not stop.is_set():
        write(lines[i % len(lines)] + b"\r\n")
        i += 1
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)


XDR = {
    name: {"quantity": quantity, "unit": unit, "min": 0, "max": 1e5}
    for name, quantity, unit in (("PH", "ph", "pH"), ("DO", "do", "mg/L"), ("COND", "c", "uS/cm"))
}


async def _instruments(max_rate: float, tty: str) -> tuple[list, list, int]:
    """A UDP and a serial instrument, reading: their parsers, their readers, the UDP port."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    configs = [
        InstrumentConfig(name="udp", url=f"udp:127.0.0.1:{port}", max_rate=max_rate, xdr=XDR),
        InstrumentConfig(name="serial", url=f"serial:{tty}:115200", max_rate=max_rate, xdr=XDR),
    ]
    instruments = [NmeaInstrument(c) for c in configs]
    readers = [
        open_reader(c, lambda line, t, inst=inst: inst.line(line, t), inst.drops)
        for c, inst in zip(configs, instruments, strict=True)
    ]
    for r in readers:
        await r.start()
    return instruments, readers, port


async def _run(args, tty: str, master: int) -> dict:
    quiet = _lateness(await _ticker(args.seconds))
    instruments, readers, port = await _instruments(args.max_rate, tty)
    await asyncio.sleep(0.5)  # the serial thread opens its port
    stop = threading.Event()
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    senders = [
        threading.Thread(
            target=_send, args=(stop, args.rate, lambda b: udp.sendto(b, ("127.0.0.1", port)))
        ),
        threading.Thread(target=_send, args=(stop, args.rate, lambda b: os.write(master, b))),
    ]
    for t in senders:
        t.start()
    flooded = _lateness(await _ticker(args.seconds))
    stop.set()
    for t in senders:
        t.join()
    await asyncio.sleep(0.3)
    for r in readers:
        await r.close()
    udp.close()
    return {
        "quiet": quiet,
        "flooded": flooded,
        "instruments": [i.health() for i in instruments],
        "ports": [r.health() for r in readers],
    }


def _parse_cost(n: int = 20_000) -> float:
    inst = NmeaInstrument(InstrumentConfig(name="cost", url="udp:127.0.0.1:1"))
    lines = flood_lines()
    start = time.perf_counter()
    for i in range(n):
        inst.line(lines[i % len(lines)], 0.0)
    return (time.perf_counter() - start) / n * 1e6


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench nmea", description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=100.0, help="lines/s sent to each port")
    parser.add_argument("--max-rate", type=float, default=200.0, help="instruments' max_rate")
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each phase")
    args = parser.parse_args(argv)
    print(f"parse cost: {_parse_cost():.1f} us/line (mix of {len(flood_lines())}, one good)")
    master, slave = os.openpty()
    with tempfile.TemporaryDirectory(prefix="usvd-bench-") as tmp:
        tty = str(Path(tmp) / "ttyUSB0")
        os.symlink(os.ttyname(slave), tty)
        try:
            figures = asyncio.run(_run(args, tty, master))
        finally:
            os.close(master)
            os.close(slave)
    for phase in ("quiet", "flooded"):
        f = figures[phase]
        print(
            f"loop lateness {phase:>7}: p50 {f['p50_ms']} ms, p99 {f['p99_ms']} ms, "
            f"max {f['max_ms']} ms over {f['ticks']} ticks of {TICK_S * 1000:g} ms"
        )
    delta = figures["flooded"]["p99_ms"] - figures["quiet"]["p99_ms"]
    print(f"p99 change under {args.rate:g} lines/s per port: {delta:+.2f} ms (target <= 10 ms)")
    for inst in figures["instruments"]:
        dropped = ", ".join(f"{k} {v}" for k, v in sorted(inst["dropped"].items()))
        print(f"{inst['name']}: readings {inst['readings']}; dropped: {dropped}")
    return 0
