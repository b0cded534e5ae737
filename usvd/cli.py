"""The `usvd` command: one entry point, each sub-command owned by the module that does the job.

Each target module exposes `main(argv: list[str]) -> int` and parses its own flags, so adding
a sub-command never touches the others.
"""

from __future__ import annotations

import importlib
import sys

# sub-command -> module whose main(argv) runs it
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("usvd.pump_off_first", "run the daemon (the pump relay off first)"),
    "demo": ("sim.demo", "simulated boat + daemon + shore client on an example lake"),
    "sim": ("sim.autopilot.cli", "simulated boat and ArduPilot Rover autopilot over MAVLink"),
    "shore": ("usvd.shore", "shore-side client: add/cancel samples, watch, list samples"),
    "router": ("usvd.router", "shore-side Zenoh router for a fleet (TLS, access control)"),
    "fleet": ("usvd.fleet.cli", "the fleet service: one campaign over several boats"),
    "certs": ("usvd.certs", "fleet CA: `certs init DIR`, `certs issue`, `certs revoke`"),
    "config": ("usvd.config", "configuration tools: `config check FILE`"),
    "samples": ("usvd.samples", "sample records: `samples export`"),
    "data": ("usvd.water.cli", "water readings: `data export` (CSV, GeoJSON, GeoTIFF surface)"),
    "plan": ("usvd.plan", "plan a path on a chart file and print or draw it"),
    "chart": ("usvd.charts.cli", "chart files: `chart check FILE`, `chart show FILE --png OUT`"),
}

# `usvd bench NAME` -> sim.bench_NAME.main(argv)
BENCHES: dict[str, str] = {
    "paper": "Tables 7-9 of the paper: hybrid vs baselines on the 30x30 and 80x80 worlds",
    "astar": "A* on the Moving AI benchmark maps against pathfinding and tcod",
    "scale": "A* and the hybrid on random lakes from 30 to 1000 cells a side",
    "estimator": "GPS/IMU fusion accuracy on simulated tracks",
    "replay": "the pose filter on recorded ArduPilot streams (logs with truth) beside EKF3",
    "daemon": "control-loop period and shore latency of the running daemon",
    "dashboard": "shore dashboard in a browser: status latency, bridge CPU, chart load",
    "beams": "how early wide (45 deg) and narrow beams map a wall, and the mapper's cost per scan",
    "tls": "status round trip shore -> boat -> shore over plain TCP and mutual TLS",
    "chart": "a 5 km x 3 km GIS lake at 2 m: first load and cached load",
    "reads": "an operator's pause / resume while a viewer floods the boat with reads",
    "order": "campaign order over water: 30 and 100 stations, vs the 30 s best and arrival",
    "fleet": "the fleet allocation's makespan: 3 boats, 30 stations, vs one boat and the 30 s best",
    "nmea": "the loop's lateness while UDP and serial sondes send NMEA garbage; parse cost",
    "water": "the water store: bytes per hour and per day at 10 Hz x 4 quantities, insert rate",
    "chaos": "a fleet soaked with faults (kill -9, cuts, partitions, full disk): invariants",
}


def _usage() -> str:
    lines = ["usage: usvd COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<8} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines.append("  bench    benchmarks: " + ", ".join(BENCHES))
    lines += [f"    bench {name:<10} {help_}" for name, help_ in BENCHES.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch `usvd COMMAND ...` to the module that owns COMMAND."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    command, rest = args[0], args[1:]
    if command == "bench":
        if not rest or rest[0] not in BENCHES:
            print(_usage(), file=sys.stderr)
            return 2
        module_name = f"sim.bench_{rest[0]}"
        rest = rest[1:]
    elif command in COMMANDS:
        module_name = COMMANDS[command][0]
    else:
        print(f"usvd: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(module_name)
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
