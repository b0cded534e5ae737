"""`usvd bench chaos`: a fleet soaked with faults; exit 1 when an invariant fails.

    usvd bench chaos --boats 3 --stations 30 --faults 100 --seed S [--json F] [--baseline]

Runs `sim.chaos` (router, simulators, daemons, the fleet service on this machine; faults at
seeded random times; the invariants checked at the end from the stores and the simulators'
truth) and prints the faults injected by kind, each invariant held or the stations that broke
it, the campaign's time and, with `--baseline`, the same campaign (same seed) without faults
first, for the time it takes undisturbed. `--per-boat` puts one campaign to each boat instead
of the fleet (no fleet faults). The full-disk fault needs root (a tmpfs per boat); without
it the fault is left out and the report says so. Processes' logs stay in `--workdir`.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import signal
import tempfile
from pathlib import Path

from sim.chaos import KINDS, SoakConfig, fmt_clearance, soak

INVARIANTS = (
    "every station sampled exactly once",
    "no sample without a confirmed pump",
    "no station lost",
    "no collision",
    "bad puts change nothing",
    "no process crashes",
)


def report_lines(report: dict, baseline: dict | None) -> list[str]:
    lines = [
        f"chaos soak: {report['boats']} boats, {report['stations']} stations, seed "
        f"{report['seed']}, {'fleet service' if report['fleet'] else 'a campaign per boat'}",
        f"faults injected: {sum(report['faults'].values())} of {report['faults_requested']}",
    ]
    lines += [f"  {k:<13} {report['faults'].get(k, 0)}" for k in KINDS]
    lines += [f"  not injected: {n} ({why})" for why, n in report["skipped"].items()]
    broken: dict[str, list[dict]] = {}
    for v in report["violations"]:
        broken.setdefault(v["invariant"], []).append(v)
    lines.append("invariants:")
    for inv in INVARIANTS:
        got = broken.get(inv)
        if not got:
            lines.append(f"  held    {inv}")
            continue
        lines.append(f"  FAILED  {inv}:")
        lines += [f"          {v['station'] or '-'}: {v['detail']}" for v in got]
    lines.append(f"samples (ok records) per boat: {report['samples']}")
    for e in report.get("exits") or []:
        lines.append(f"restarted (as systemd would) after it exited by itself: {e['what']}")
    if report.get("open_in_fleet"):
        lines.append(f"still open in the fleet's store: {report['open_in_fleet']}")
    lines.append(f"min truth clearance: {fmt_clearance(report)}")
    t = f"campaign time: {report['campaign_s']:.1f} s ({report['ended']})"
    if baseline is not None:
        t += f"; fault-free, same seed: {baseline['campaign_s']:.1f} s ({baseline['ended']})"
        t += f", x{report['campaign_s'] / max(baseline['campaign_s'], 1e-9):.2f}"
    lines.append(t)
    return lines


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench chaos", description=__doc__.splitlines()[0])
    parser.add_argument("--boats", type=int, default=3)
    parser.add_argument("--stations", type=int, default=30)
    parser.add_argument("--faults", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--fault-gap-s", type=float, default=3.0, help="mean wall s between faults")
    parser.add_argument("--hold-s", type=float, default=20.0, help="simulated s at a station")
    parser.add_argument("--pump-s", type=float, default=10.0, help="simulated s of pumping")
    parser.add_argument("--lake", type=int, default=60, help="the lake's cells a side (2 m)")
    parser.add_argument("--timeout-s", type=float, default=1800.0)
    parser.add_argument("--per-boat", action="store_true", help="no fleet service")
    parser.add_argument(
        "--without",
        action="append",
        default=[],
        choices=KINDS,
        metavar="KIND",
        help="leave this fault kind out (repeatable)",
    )
    parser.add_argument("--baseline", action="store_true", help="a fault-free run first")
    parser.add_argument("--workdir", metavar="DIR", help="keep the processes' files here")
    parser.add_argument("--json", metavar="FILE", help="also write the report here")
    args = parser.parse_args(argv)
    faulthandler.register(signal.SIGUSR1)  # kill -USR1: where a stuck soak is
    if args.boats < 1 or args.stations < 1 or args.faults < 0:
        parser.error("--boats and --stations at least 1, --faults at least 0")
    if os.geteuid() != 0:
        print("not root: the full_disk fault is left out (it mounts a tmpfs per boat)")
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="usvd-chaos-"))

    def cfg(name: str) -> SoakConfig:
        return SoakConfig(
            boats=args.boats,
            stations=args.stations,
            faults=args.faults,
            seed=args.seed,
            fault_gap_s=args.fault_gap_s,
            hold_s=args.hold_s,
            pump_s=args.pump_s,
            lake=args.lake,
            fleet=not args.per_boat,
            timeout_s=args.timeout_s,
            without=tuple(args.without),
            workdir=work / name,
            log=lambda line: print(line, flush=True),
        )

    baseline = None
    if args.baseline:
        print("fault-free run (same seed) ...", flush=True)
        baseline = soak(cfg("baseline"), faults=False)
    print(f"soak with {args.faults} faults (files in {work}) ...", flush=True)
    report = soak(cfg("soak"))
    report["baseline_campaign_s"] = baseline["campaign_s"] if baseline else None
    lines = report_lines(report, baseline)
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"soak": report, "baseline": baseline}, indent=1))
    if report["violations"]:
        first = report["violations"][0]
        print(
            f"FAILED: {first['invariant']}"
            + (f", station {first['station']}" if first["station"] else "")
            + f": {first['detail']}"
        )
        return 1
    return 0
