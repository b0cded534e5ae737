"""`usvd bench nmea`: the asyncio loop's lateness while sondes flood it with NMEA garbage.

A 10 ms ticker on the loop measures how late each tick wakes (the control loop's beat), first
with the instruments idle, then while two instruments are fed at `--rate` lines/s each: one over
UDP on loopback, one over a pseudo-terminal serial port. Both are the daemon's water service
(`usvd.services.water`: its readers, parsers, pose history, and the water store written once a
second in an executor, in a temporary state directory), ticked on every beat as the control loop
ticks it, with a boat moving at 1.5 m/s on the mission clock. The lines are mostly bad (bad
checksums, garbage, binary noise, 10 kB lines, NaN), a tenth good. Target: p99 lateness with the
flood within 10 ms of without. Also reported: the parse cost per line, lines taken and dropped
by reason (a `--rate` above the instruments' `max_rate` shows `too_fast`). Timings on a shared
machine are noisy.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pynmea2

from usvd.clocks import Clocks
from usvd.config import load_config
from usvd.estimation import Estimate
from usvd.instruments.config import InstrumentConfig
from usvd.instruments.nmea import NmeaInstrument
from usvd.services.water import WaterService
from usvd.water.store import WaterStore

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


def _estimate(t: float) -> Estimate:
    """The boat at mission time `t`, heading east at 1.5 m/s, 0.5 m sigma."""
    x = 1.5 * t
    return Estimate(
        t=t, lat=47.0, lon=8.0 + x * 1.3e-5, x=x, y=0.0, heading=math.pi / 2, speed=1.5,
        course=math.pi / 2, vel_e=1.5, vel_n=0.0, yaw_rate=0.0, gyro_bias=0.0,
        current=(0.0, 0.0), state=np.zeros(10), covariance=np.eye(10) * 0.25, sigma_pos_m=0.5,
        health="ok", health_reasons=(),
    )  # fmt: skip


async def _ticker(seconds: float, service: WaterService, clocks: Clocks) -> list[float]:
    """Lateness of each 10 ms beat; each beat the mission clock moves and the service ticks."""
    late = []
    start = time.monotonic()
    end = start + seconds
    while (now := time.monotonic()) < end:
        await asyncio.sleep(TICK_S)
        t = time.monotonic()
        late.append(t - now - TICK_S)
        mission = clocks.autopilot.ms(int((t - start + 1.0) * 1000))
        service.tick(t, _estimate(mission), mission)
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


def _service(max_rate: float, tty: str, state_dir: str) -> tuple[WaterService, Clocks, int]:
    """The water service with a UDP and a serial instrument; its clocks; the UDP port."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    instruments = [
        {"name": "udp", "url": f"udp:127.0.0.1:{port}", "max_rate": max_rate, "xdr": XDR},
        {"name": "serial", "url": f"serial:{tty}:115200", "max_rate": max_rate, "xdr": XDR},
    ]
    cfg = load_config(overrides={"instruments": instruments})
    clocks = Clocks()
    return WaterService(cfg, clocks, WaterStore.open(state_dir)), clocks, port


async def _run(args, tty: str, master: int, state_dir: str) -> dict:
    service, clocks, port = _service(args.max_rate, tty, state_dir)
    await service.start()
    await asyncio.sleep(0.5)  # the serial thread opens its port
    quiet = _lateness(await _ticker(args.seconds, service, clocks))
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
    flooded = _lateness(await _ticker(args.seconds, service, clocks))
    stop.set()
    for t in senders:
        t.join()
    await asyncio.sleep(0.3)
    figures = {
        "quiet": quiet,
        "flooded": flooded,
        "instruments": [i.health() for i in service.nmea],
        "ports": [r.health() for r in service.readers],
    }
    await service.close()
    figures["stored"], figures["store_errors"] = service.stored, service.store_errors
    return figures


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
            figures = asyncio.run(_run(args, tty, master, tmp))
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
    print(f"water store: {figures['stored']} readings written, {figures['store_errors']} errors")
    return 0
