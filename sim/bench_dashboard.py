"""`usvd bench dashboard`: the shore dashboard under three boats' traffic, in a real browser.

Three synthetic boats (`sim.fleet`: real ShoreBus sessions in one process, pose 10 Hz, status
2 Hz, a map delta a second, each with a SIZE x SIZE chart - not whole daemons), one
`usvd shore serve` connected to them, headless Chromium on its page. Reported:

- status publish -> visible in the browser: the frame after the page applied a status,
  minus the status's own `time` stamp (same clock, loopback); p50 / p99 / max - target p99
  <= 200 ms;
- bridge CPU: `usvd shore serve`'s user + system time over the measuring window, as % of one
  core - target <= 10 %;
- chart load: navigation start -> each boat's chart drawn, once the bridge holds the charts
  (a reload; the first load, when the bridge also fetches them from the boats, is shown too) -
  target <= 2 s for a 1000 x 1000 chart;
- water track: boat1 has a survey of `--water` readings (100,000; a real water store answering
  `rpc/water`); the page's layer switch is set to the track coloured by temperature, and
  reported are the render of every reading (segments into 64 colour paths, stroked and
  rasterised; the median of a few redraws at new zooms) and choice -> first drawn (the bridge
  paging rpc/water, the transfer, decoding, drawing) - target <= 1 s.

Timings on a shared 2-core machine are noisy; run it twice.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sim.browser import Browser, missing
from sim.demo import _wait_line, free_port, start_dashboard

BOATS = ("boat1", "boat2", "boat3")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _charts_drawn(driver, timeout_s: float) -> dict[str, float]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        drawn = driver.execute_script("return window.usvdDashboard.chartDrawnMs")
        if all(b in drawn for b in BOATS):
            return drawn
        time.sleep(0.1)
    raise SystemExit(f"charts not drawn within {timeout_s} s: {drawn}")


def _water_track(driver, readings: int, redraws: int = 5) -> dict:
    """Choose boat1's temperature track; wait until all its placed readings are drawn; redraw
    at new zooms. The figures of the page's renders (`usvdDashboard.waterDraws`)."""
    driver.execute_script(
        """const s = document.querySelector('#vessel-boat1 select.layer');
        s.value = 'track:temperature'; s.dispatchEvent(new Event('change'));"""
    )
    end = time.monotonic() + 120.0
    first = None
    while time.monotonic() < end:
        first = driver.execute_script("return window.usvdDashboard.waterDraws.boat1 || null")
        if first and first["readings"] >= readings:
            break
        time.sleep(0.1)
    else:
        raise SystemExit(f"the water track was not drawn within 120 s: {first}")
    renders = [first["renderMs"]]
    for i in range(redraws):
        driver.execute_script(
            "const v = window.usvdDashboard.vessels.get('boat1');"
            f"v.chart.view.s *= {1.0 + 0.01 * (i + 1)}; v.requestDraw();"
        )
        time.sleep(0.5)
        renders.append(
            driver.execute_script("return window.usvdDashboard.waterDraws.boat1")["renderMs"]
        )
    return {"readings": first["readings"], "segments": first["segments"],
            "first_render_ms": first["renderMs"], "render_ms_median": float(np.median(renders)),
            "render_ms_max": float(max(renders)), "ready_ms": first["readyMs"]}  # fmt: skip


def _pct(values, q) -> float:
    return float(np.percentile(values, q))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="usvd bench dashboard", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--size", type=int, default=1000, help="chart cells a side")
    parser.add_argument("--duration", type=float, default=60.0, help="measuring window, s")
    parser.add_argument("--json", help="also write the figures here")
    parser.add_argument("--water", type=int, default=100_000, help="readings of boat1's survey")
    args = parser.parse_args(argv)
    why = missing()
    if why:
        print(f"usvd bench dashboard: {why}", file=sys.stderr)
        return 1

    port = free_port()
    with tempfile.TemporaryDirectory(prefix="usvd-bench-dash-") as tmp:
        log = open(Path(tmp) / "fleet.log", "wb")  # noqa: SIM115 - closed below
        fleet = subprocess.Popen(
            [sys.executable, "-m", "sim.fleet", "--boats", str(len(BOATS)),
             "--size", str(args.size), "--listen", f"tcp/127.0.0.1:{port}",
             "--water", str(args.water), "--water-dir", str(Path(tmp) / "water")],
            stdout=subprocess.PIPE, stderr=log,
        )  # fmt: skip
        serve = browser = None
        try:
            _wait_line(fleet, rb"(READY)", 180.0, "the synthetic fleet")
            serve, url = start_dashboard(f"tcp/127.0.0.1:{port}", "127.0.0.1:0", log)
            browser = Browser()
            d = browser.driver
            d.get(url)
            cold = _charts_drawn(d, 60.0)
            d.refresh()
            warm = _charts_drawn(d, 60.0)
            d.execute_script("window.usvdDashboard.statusLatency.length = 0")
            cpu0, t0 = cpu_seconds(serve.pid), time.monotonic()
            time.sleep(args.duration)
            cpu1, t1 = cpu_seconds(serve.pid), time.monotonic()
            lat_ms = 1000.0 * np.array(
                d.execute_script("return window.usvdDashboard.statusLatency")
            )
            water = _water_track(d, args.water) if args.water else None
        finally:
            if browser is not None:
                browser.quit()
            for proc in (serve, fleet):
                if proc is not None:
                    proc.terminate()
                    proc.wait(20)
                    proc.stdout.close()
            log.close()

    if not len(lat_ms):
        print("usvd bench dashboard: no status reached the page", file=sys.stderr)
        return 1
    expected = 2.0 * len(BOATS) * args.duration
    figures = {
        "boats": len(BOATS),
        "chart_cells": f"{args.size}x{args.size}",
        "duration_s": args.duration,
        "statuses_seen": int(len(lat_ms)),
        "statuses_published_approx": int(expected),
        "status_to_browser_ms": {
            "p50": _pct(lat_ms, 50),
            "p99": _pct(lat_ms, 99),
            "max": float(lat_ms.max()),
        },  # fmt: skip
        "bridge_cpu_pct_of_one_core": 100.0 * (cpu1 - cpu0) / (t1 - t0),
        "chart_load_ms_warm": {b: round(warm[b], 1) for b in BOATS},
        "chart_load_ms_cold": {b: round(cold[b], 1) for b in BOATS},
        "water_track": water,
    }
    s = figures["status_to_browser_ms"]
    rows = [
        ("status publish -> visible, p50 / p99 / max",
         f"{s['p50']:.1f} / {s['p99']:.1f} / {s['max']:.1f} ms", "p99 <= 200 ms"),
        ("statuses seen in the page",
         f"{figures['statuses_seen']} (~{figures['statuses_published_approx']} published)", ""),
        ("bridge CPU (usvd shore serve)",
         f"{figures['bridge_cpu_pct_of_one_core']:.1f} % of one core", "<= 10 %"),
        (f"chart load {args.size}x{args.size}, bridge warm (max of 3)",
         f"{max(warm[b] for b in BOATS):.0f} ms", "<= 2000 ms"),
        ("chart load, first (bridge fetching from the boats)",
         f"{max(cold[b] for b in BOATS):.0f} ms", ""),
    ]  # fmt: skip
    if water:
        rows += [
            (f"water track: {water['readings']:,} readings drawn (median of redraws)",
             f"{water['render_ms_median']:.0f} ms (max {water['render_ms_max']:.0f})",
             "<= 1000 ms"),
            ("water track: chosen -> first drawn (fetch, decode, draw)",
             f"{water['ready_ms']:.0f} ms", ""),
        ]  # fmt: skip
    print(f"usvd bench dashboard: {len(BOATS)} synthetic boats, {args.duration:g} s window")
    for name, value, target in rows:
        print(f"  {name:<52} {value:<28} {target}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0
