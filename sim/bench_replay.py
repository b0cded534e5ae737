"""`usvd bench replay LOG...`: the pose filter on recorded autopilot streams, against their truth.

A log is what a companion computer received from ArduPilot over MAVLink, one JSON object per
line (format: `../shared/data/ardupilot-sitl/README.md`), with the simulator's ground truth
(SIMSTATE) and the recording client's notes (CLIENT lines) beside it. Each log is replayed the
way the daemon feeds its filter: every message rebuilt as a pymavlink message, turned into
filter inputs by the daemon's own conversion (`AutopilotLink.measurement`, on its `LinkClock`),
held in the daemon's reorder window (`usvd.estimation.feed`) and fed in timestamp order; the
pose is the one the daemon would publish at that moment, `PoseFilter.estimate(now)`.

Scored over the drive window (the first CLIENT `target` to `drive_end`) at every SIMSTATE line,
whose time is its line's `tb`: the position error of usvd's estimate, of ArduPilot's EKF3
(the GLOBAL_POSITION_INT of the same burst) and of the newest raw GPS fix, all on the same
samples; the position NEES e' P^-1 e of usvd's 2-D position covariance (2 when honest) and the
share inside the 99% ellipse (NEES <= 9.21). A log with CLIENT `outage_start` / `outage_end`
lines also gets the error at the end of the outage (the last sample before `outage_end`), its
maximum over the outage and the NEES at its end. Prints a table; `--json FILE` writes
`{"logs": {FILE_NAME: {...}}}`.
"""

from __future__ import annotations

import argparse
import json
import lzma
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usvd.autopilot import AutopilotLink, mavlink
from usvd.estimation.feed import REORDER_S, Reorder
from usvd.estimation.filter import PoseFilter
from usvd.geo import LocalFrame

CHI2_2D_99 = 9.21  # 99% quantile of chi-square with 2 degrees of freedom
REPO_ROOT = Path(__file__).resolve().parent.parent
# the shared data beside the checkout (USVD_SHARED overrides, e.g. for a worktree elsewhere)
SHARED = Path(os.environ.get("USVD_SHARED", REPO_ROOT.parent / "shared"))
SHIPPED_LOG = SHARED / "data" / "ardupilot-sitl" / "d1_white2.5_acc2.5_calm_imu.jsonl.xz"
TRUTH_TYPES = ("SIMSTATE", "SIM_STATE")


@dataclass(frozen=True)
class Line:
    """One log line: autopilot boot ms of its burst, message type and fields."""

    tb: int
    type: str
    fields: dict


def read_log(path: str | os.PathLike) -> Iterator[Line]:
    """The lines of a log (`.jsonl` or xz-compressed `.jsonl.xz`), in recording order."""
    opener = lzma.open if str(path).endswith(".xz") else open
    with opener(path, "rt") as fh:
        for number, text in enumerate(fh, 1):
            if not text.strip():
                continue
            try:
                row = json.loads(text)
                yield Line(int(row["tb"]), str(row["t"]), dict(row["m"]))
            except (ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"{path}:{number}: not a log line ({exc})") from exc


def to_mavlink(line: Line):
    """The pymavlink message a log line recorded (None for CLIENT notes and unknown types)."""
    cls = getattr(mavlink, f"MAVLink_{line.type.lower()}_message", None)
    if cls is None:
        return None
    fields = {k: v for k, v in line.fields.items() if k in cls.fieldnames}
    try:
        return cls(**fields)
    except TypeError:  # a field missing from the record
        return None


@dataclass
class Scores:
    """The per-sample errors of one replay."""

    usvd: list[float] = field(default_factory=list)
    ekf3: list[float] = field(default_factory=list)
    gps: list[float] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    tb: list[int] = field(default_factory=list)
    inputs: list = field(default_factory=list)  # what the filter was fed, in order
    reanchors: int = 0  # re-anchor events over the whole log
    outage: tuple[int, int] | None = None
    frame: LocalFrame | None = None

    def figures(self) -> dict:
        """The JSON figures of this log."""
        usvd, ekf3, gps = (np.asarray(a) for a in (self.usvd, self.ekf3, self.gps))
        nees = np.asarray(self.nees)
        rms = _rms(usvd)
        out = {
            "rmse_m": rms,
            "ekf3_rmse_m": _rms(ekf3),
            "gps_rmse_m": _rms(gps),
            "usvd_over_ekf3": rms / _rms(ekf3) if len(ekf3) else math.nan,
            "pos_nees_mean": float(np.mean(nees)) if len(nees) else math.nan,
            "inside_99pct": float(np.mean(nees <= CHI2_2D_99)) if len(nees) else math.nan,
            "reanchors": self.reanchors,
        }
        if self.outage is not None:
            tb = np.asarray(self.tb)
            inside = (tb >= self.outage[0]) & (tb <= self.outage[1])
            if inside.any():
                last = int(np.flatnonzero(inside)[-1])
                out["outage"] = {
                    "end_error_m": float(usvd[last]),
                    "max_error_m": float(usvd[inside].max()),
                    "end_nees": float(nees[last]),
                }
            else:
                out["outage"] = {"end_error_m": math.nan, "max_error_m": math.nan,
                                 "end_nees": math.nan}  # fmt: skip
        return out


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def _window(lines: list[Line]) -> tuple[int, int, tuple[int, int] | None, tuple[float, float]]:
    """(first target tb, drive_end tb, outage (start, end) tb or None, frame origin)."""
    start = end = None
    outage_start = outage_end = None
    origin = None
    for ln in lines:
        if ln.type != "CLIENT":
            if origin is None and ln.type == "GPS_RAW_INT" and ln.fields.get("fix_type", 0) >= 3:
                origin = (ln.fields["lat"] * 1e-7, ln.fields["lon"] * 1e-7)
            continue
        event = ln.fields.get("event")
        if event == "pattern":
            origin = (float(ln.fields["lat0"]), float(ln.fields["lon0"]))
        elif event == "target" and start is None:
            start = ln.tb
        elif event == "drive_end":
            end = ln.tb
        elif event == "outage_start":
            outage_start = ln.tb
        elif event == "outage_end":
            outage_end = ln.tb
    if start is None or end is None or origin is None:
        raise ValueError("log has no drive window (CLIENT target ... drive_end) or no origin")
    outage = None
    if outage_start is not None and outage_end is not None:
        outage = (outage_start, outage_end)
    return start, end, outage, origin


def replay(path: str | os.PathLike, filter_factory=PoseFilter) -> Scores:
    """Replay one log through the daemon's conversion and reorder window into a filter."""
    lines = list(read_log(path))
    start, end, outage, origin = _window(lines)
    frame = LocalFrame(*origin)
    filt = filter_factory(frame)
    link = AutopilotLink("replay:")  # never started: its clock and message conversion only
    # the log holds the autopilot's messages only; rebuilt here with no header, they come
    # from (0, 0): that is the autopilot component for the link's per-source clocks
    link.clocks.set_autopilot(0, 0)
    queue = Reorder()
    scores = Scores(outage=outage, frame=frame)
    ekf3 = gps = None
    for ln in lines:
        if ln.type in TRUTH_TYPES or ln.type == "CLIENT":
            if ln.type == "SIMSTATE" and start <= ln.tb <= end:
                _score(scores, filt, link, frame, ln, ekf3, gps)
            continue
        msg = to_mavlink(ln)
        if msg is None:
            continue
        mtype = ln.type
        link.latest[mtype] = msg
        if mtype == "SYSTEM_TIME":
            link.clock.system_time(msg.time_unix_usec, msg.time_boot_ms)
        elif mtype == "GLOBAL_POSITION_INT" and msg.lat != 0:
            ekf3 = frame.to_enu(msg.lat * 1e-7, msg.lon * 1e-7)
        elif mtype == "GPS_RAW_INT" and msg.fix_type >= 2:
            gps = frame.to_enu(msg.lat * 1e-7, msg.lon * 1e-7)
        m = link.measurement(msg)
        if m is not None:
            queue.push(m.t, m)
        for _, item in queue.pop_until(link.clock.now() - REORDER_S):
            scores.reanchors += filt.update(item).event == "reanchor"
            scores.inputs.append(item)
    return scores


def cpu_us_per_input(filt: PoseFilter, inputs: list) -> float:
    """Mean CPU microseconds `filt` takes per input (predict to its time and update), timed
    over the whole sequence: the thread's CPU clock is read twice, not around each input
    (on a loaded virtual machine one read of it can cost more than an update)."""
    if not inputs:
        return math.nan
    c0 = time.thread_time_ns()
    for m in inputs:
        filt.update(m)
    return (time.thread_time_ns() - c0) / 1e3 / len(inputs)


def _score(scores: Scores, filt, link, frame, ln: Line, ekf3, gps) -> None:
    if filt.time is None or not filt.anchored or ekf3 is None or gps is None:
        return
    e = filt.estimate(max(link.clock.now(), filt.time))
    tx, ty = frame.to_enu(ln.fields["lat"] * 1e-7, ln.fields["lng"] * 1e-7)
    err = np.array([e.x - tx, e.y - ty])
    p = e.covariance[:2, :2]
    scores.usvd.append(float(np.hypot(*err)))
    scores.ekf3.append(math.hypot(ekf3[0] - tx, ekf3[1] - ty))
    scores.gps.append(math.hypot(gps[0] - tx, gps[1] - ty))
    scores.nees.append(float(err @ np.linalg.solve(p, err)))
    scores.tb.append(ln.tb)


def _table(results: dict[str, dict], cpu: dict[str, float]) -> str:
    names = list(results)
    width = max(14, *(len(n) + 2 for n in names))

    def row(label: str, cells: list) -> str:
        text = ("-" if c is None else f"{c:.3f}" if isinstance(c, float) else str(c) for c in cells)
        return f"{label:<26}" + "".join(f"{c:>{width}}" for c in text)

    lines = [f"{'':<26}" + "".join(f"{n:>{width}}" for n in names)]
    for label, key in (
        ("usvd position RMSE m", "rmse_m"),
        ("EKF3 position RMSE m", "ekf3_rmse_m"),
        ("raw GPS RMSE m", "gps_rmse_m"),
        ("usvd / EKF3", "usvd_over_ekf3"),
        ("position NEES mean (2)", "pos_nees_mean"),
        ("inside 99% ellipse", "inside_99pct"),
        ("re-anchors", "reanchors"),
    ):
        lines.append(row(label, [results[n][key] for n in names]))
    if any("outage" in results[n] for n in names):
        for label, key in (
            ("outage: end error m", "end_error_m"),
            ("outage: max error m", "max_error_m"),
            ("outage: end NEES", "end_nees"),
        ):
            lines.append(row(label, [results[n].get("outage", {}).get(key) for n in names]))
    lines.append(row("us CPU per input (mean)", [round(cpu[n]) for n in names]))
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="usvd bench replay", description=__doc__.split("\n")[0])
    parser.add_argument("logs", nargs="+", metavar="LOG", help="log files (.jsonl or .jsonl.xz)")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = parser.parse_args(argv)
    results: dict[str, dict] = {}
    cpu: dict[str, float] = {}
    for path in args.logs:
        try:
            scores = replay(path)
        except (OSError, ValueError, lzma.LZMAError) as exc:
            parser.exit(1, f"usvd bench replay: {path}: {exc}\n")
        name = Path(path).name
        results[name] = scores.figures()
        cpu[name] = cpu_us_per_input(PoseFilter(scores.frame), scores.inputs)
    print(
        f"replay of {len(results)} log(s), reorder window {REORDER_S} s; errors at every SIMSTATE"
    )
    print(_table(results, cpu))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"logs": results}, fh, indent=2)
        print(f"wrote {args.json}")
    return 0
