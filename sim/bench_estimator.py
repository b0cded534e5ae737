"""`usvd bench estimator`: the pose filter against ground truth on simulated tracks.

Each track (sim/tracks.py) is the 3-DOF boat of sim/boat.py in current, wind and waves, driven
by the simulated Rover's controllers; the sensors are derived from that truth with
sim/sensors.py: IMU at 50 Hz (gyro and accelerometer, the hull's roll and pitch in the
specific force), the autopilot's attitude at 10 Hz (heading, and roll/pitch with an AHRS's
slow levelling error), GPS at 5 Hz stamped when it reaches the autopilot, `GPS_LAG_S` after
the receiver measured, the motors' state (HOLD or driving) at 1 Hz and the throttle (VFR_HUD's
integer percent) at 2 Hz. They are fed to
`PoseFilter` in timestamp order. Measured: position / heading / speed RMSE of raw GPS and of
the filter (after a 20 s warm-up, at 10 Hz); the same with 5% multipath outliers and how many
were rejected; the error at the end of a 30 s GPS outage in which the autopilot stops the boat
(HOLD from 8 s in, as ArduPilot's EKF failsafe does), whether it lies inside the reported
3-sigma ellipse, and how long the filter takes to accept GPS again (worst of the runs); the
same error and distance when the boat drives on through the outage (its autopilot's EKF kept
its GPS, or another receiver did); the
mean NEES over the physical states (not the throttle's gain and smoothed speed, which have no
truth) and the share of 2-D position NEES inside the 99% ellipse; CPU microseconds per input.
Prints a table; `--json FILE` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.bench_replay import cpu_us_per_input
from sim.sensors import GRAVITY, GpsModel, HeadingModel, ImuModel
from sim.tracks import RATE_HZ, TRACKS, Track
from usvd.estimation import GpsFix, Propulsion, Throttle
from usvd.estimation.filter import PoseFilter
from usvd.estimation.motion import PHYSICAL
from usvd.geo import LocalFrame

FRAME = LocalFrame(46.2044, 6.1432)  # Lake Geneva
WARMUP_S = 20.0
OUTAGE_START_S = 150.0
OUTAGE_S = 30.0
HOLD_AFTER_S = 8.0  # into the outage, the autopilot's EKF failsafe switches to HOLD
GPS_LAG_S = 0.1  # the receiver's latency (ArduPilot SITL's SIM_GPS1_LAG_MS)
EVAL_EVERY = 5  # errors at 10 Hz
THROTTLE_HZ = 2.0  # VFR_HUD, as the daemon asks for it
CHI2_2D_99 = 9.21


@dataclass
class Run:
    """What one simulated run measured."""

    pos_err: list[float] = field(default_factory=list)
    heading_err: list[float] = field(default_factory=list)
    speed_err: list[float] = field(default_factory=list)
    gps_err: list[float] = field(default_factory=list)
    gps_speed_err: list[float] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    pos_nees: list[float] = field(default_factory=list)
    outliers_total: int = 0
    outliers_rejected: int = 0
    outage_error_m: float = math.nan
    outage_mahalanobis: float = math.nan
    reaccept_s: float = math.nan
    reanchors: int = 0  # re-anchor events (a gate that rejected reanchor_after in a row)
    update_us: dict[str, list[float]] = field(default_factory=dict)  # wall time per kind
    cpu_us: list[float] = field(default_factory=list)  # mean CPU time per input, each run

    def merge(self, other: Run) -> None:
        """Pool another run's samples; keep the worst outage figures."""
        for name in ("pos_err", "heading_err", "speed_err", "gps_err", "gps_speed_err", "nees",
                     "pos_nees", "cpu_us"):  # fmt: skip
            getattr(self, name).extend(getattr(other, name))
        for kind, v in other.update_us.items():
            self.update_us.setdefault(kind, []).extend(v)
        self.outliers_total += other.outliers_total
        self.outliers_rejected += other.outliers_rejected
        self.reanchors += other.reanchors
        for name in ("outage_error_m", "outage_mahalanobis", "reaccept_s"):
            setattr(self, name, float(np.fmax(getattr(self, name), getattr(other, name))))


def _rms(a: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a else math.nan


def _truth_state(track: Track, k: int, errors: np.ndarray) -> np.ndarray:
    return np.array([track.x[k], track.y[k], track.heading[k], track.surge_over_ground[k],
                     track.yaw_rate[k], errors[k, 0], track.current_e[k], track.current_n[k],
                     errors[k, 1], errors[k, 2], errors[k, 3], track.sideways[k],
                     errors[k, 4]])  # fmt: skip


def _nees(est, truth: np.ndarray) -> float:
    """NEES over the physical states (all but the throttle gain, a model parameter with no
    truth)."""
    e = est.state[:PHYSICAL] - truth
    e[2] = math.remainder(e[2], 2 * math.pi)
    return float(e @ np.linalg.solve(est.covariance[:PHYSICAL, :PHYSICAL], e))


def _messages(track: Track, gps: GpsModel, imu: ImuModel, compass: HeadingModel):
    """Every sensor's messages over the track, in timestamp order, as (t, k, message,
    outlier) where k is the truth sample the message was measured at; and the sensors' slowly
    varying errors at each sample: gyro bias, GPS error east and north, and the forward
    accelerometer bias the filter sees (the sensor's, and gravity leaking in through the
    AHRS's pitch error when it levels the reading)."""
    out = []
    errors = np.zeros((len(track.t), 5))
    gps_every = round(RATE_HZ / gps.rate_hz)
    heading_every = round(RATE_HZ / compass.rate_hz)
    every_s = round(RATE_HZ)
    throttle_every = round(RATE_HZ / THROTTLE_HZ)
    for k in range(len(track.t)):
        t = float(track.t[k])
        accel = (float(track.accel_fwd[k]), float(track.accel_stb[k]))
        roll, pitch = float(track.roll[k]), float(track.pitch[k])
        out.append((t, k, imu.measure(t, float(track.yaw_rate[k]), accel, roll, pitch), False))
        if k % heading_every == 0:
            out.append((t, k, compass.measure(t, float(track.heading[k]), roll, pitch), False))
        if k % every_s == 0:
            out.append((t, k, Propulsion(t, bool(track.driving[k])), False))
        if k % throttle_every == 0:  # in integer percent, as VFR_HUD has it
            out.append((t, k, Throttle(t, round(float(track.throttle[k]) * 100) / 100.0), False))
        if k % gps_every == 0:
            fix = gps.measure(t, float(track.x[k]), float(track.y[k]), float(track.vel_e[k]),
                              float(track.vel_n[k]))  # fmt: skip
            stamped = GpsFix(**{**fix.__dict__, "t": t + GPS_LAG_S})
            out.append((t + GPS_LAG_S, k, stamped, gps.last_outlier))
        errors[k] = (imu.bias, *gps.bias, imu.accel_bias[0] - GRAVITY * compass.tilt_error[1],
                     imu.accel_bias[1] + GRAVITY * compass.tilt_error[0])  # fmt: skip
    out.sort(key=lambda m: m[0])
    return out, errors


def simulate(track: Track, seed: int, outlier_rate: float = 0.0, outage: bool = False,
             cpu: bool = False) -> Run:  # fmt: skip
    """Run the filter over one track with freshly seeded sensors; collect the metrics (and,
    if `cpu`, time a fresh filter over the same inputs)."""
    outages = ((OUTAGE_START_S, OUTAGE_START_S + OUTAGE_S),) if outage else ()
    gps = GpsModel(FRAME, seed=seed, outlier_rate=outlier_rate, outages=outages)
    imu = ImuModel(seed=seed + 1)
    compass = HeadingModel(seed=seed + 2)
    filt = PoseFilter(FRAME)
    run = Run()
    outage_end = OUTAGE_START_S + OUTAGE_S
    messages, errors = _messages(track, gps, imu, compass)
    for t, k, m, outlier in messages:
        if (
            outage
            and isinstance(m, GpsFix)
            and m.fix_type >= 2
            and t >= outage_end
            and (math.isnan(run.outage_error_m))
        ):
            # the last moment of dead reckoning: before the first fix after the outage
            est = filt.estimate()
            kk = min(int(round(est.t * RATE_HZ)) - 1, len(track.t) - 1)
            e = np.array([est.x - track.x[kk], est.y - track.y[kk]])
            run.outage_error_m = float(np.hypot(*e))
            p = est.covariance[:2, :2]
            run.outage_mahalanobis = float(math.sqrt(e @ np.linalg.solve(p, e)))
        w0 = time.perf_counter_ns()
        verdict = filt.update(m)
        w1 = time.perf_counter_ns()
        run.update_us.setdefault(verdict.kind, []).append((w1 - w0) / 1e3)
        run.reanchors += verdict.event == "reanchor"
        if isinstance(m, GpsFix):
            if outlier:
                run.outliers_total += 1
                run.outliers_rejected += not verdict.accepted
            if outage and t >= outage_end and math.isnan(run.reaccept_s) and verdict.accepted:
                run.reaccept_s = t - outage_end
            if t >= WARMUP_S and m.fix_type >= 2 and not outlier:
                gx, gy = FRAME.to_enu(m.lat, m.lon)
                run.gps_err.append(math.hypot(gx - track.x[k], gy - track.y[k]))
                run.gps_speed_err.append(
                    math.hypot(m.vel_e, m.vel_n) - math.hypot(track.vel_e[k], track.vel_n[k])
                )
        if hasattr(m, "rate_rad_s"):  # an IMU sample: the filter is at truth sample k
            if t < WARMUP_S or k % EVAL_EVERY:
                continue
            est = filt.estimate()
            run.pos_err.append(math.hypot(est.x - track.x[k], est.y - track.y[k]))
            run.heading_err.append(math.remainder(est.heading - track.heading[k], 2 * math.pi))
            run.speed_err.append(est.speed - math.hypot(track.vel_e[k], track.vel_n[k]))
            run.nees.append(_nees(est, _truth_state(track, k, errors)))
            e = np.array([est.x - track.x[k], est.y - track.y[k]])
            run.pos_nees.append(float(e @ np.linalg.solve(est.covariance[:2, :2], e)))
    if cpu:
        run.cpu_us.append(cpu_us_per_input(PoseFilter(FRAME), [m for _, _, m, _ in messages]))
    return run


def bench_track(name: str, seed: int, runs: int, duration_s: float | None = None) -> dict:
    """All figures of one track, pooled over `runs` seeds: clean, 5% outliers, 30 s outage.

    The clean and outlier runs of a seed share the track and the sensor noise (outliers draw
    from their own random stream), so they differ only by what is being tested; the outage
    run drives the same pattern but stops in HOLD during the outage.
    """
    clean, dirty, dark, driven = Run(), Run(), Run(), Run()
    hold = (OUTAGE_START_S + HOLD_AFTER_S, OUTAGE_START_S + OUTAGE_S)
    length = {} if duration_s is None else {"duration_s": duration_s}
    for i in range(runs):
        s = seed * 1000 + 100 * list(TRACKS).index(name) + i
        track = TRACKS[name](s, **length)
        clean.merge(simulate(track, s + 10, cpu=True))
        dirty.merge(simulate(track, s + 10, outlier_rate=0.05))
        dark.merge(simulate(TRACKS[name](s, hold=hold, **length), s + 10, outage=True))
        driven.merge(simulate(track, s + 10, outage=True))
    updates = [u for kind in clean.update_us.values() for u in kind]
    return {
        "gps_rmse_m": _rms(clean.gps_err),
        "filter_rmse_m": _rms(clean.pos_err),
        "heading_rmse_deg": math.degrees(_rms(clean.heading_err)),
        "gps_speed_rmse_m_s": _rms(clean.gps_speed_err),
        "speed_rmse_m_s": _rms(clean.speed_err),
        "outlier_filter_rmse_m": _rms(dirty.pos_err),
        "outliers_rejected": dirty.outliers_rejected,
        "outliers_total": dirty.outliers_total,
        "outage_error_m": dark.outage_error_m,
        "outage_mahalanobis": dark.outage_mahalanobis,
        "outage_within_3sigma": bool(dark.outage_mahalanobis <= 3.0),
        "reaccept_s": dark.reaccept_s,
        "driving_outage_error_m": driven.outage_error_m,
        "driving_outage_mahalanobis": driven.outage_mahalanobis,
        "reanchors": clean.reanchors,
        "nees_mean": float(np.mean(clean.nees)),
        "state_dim": PHYSICAL,
        "pos_nees_mean": float(np.mean(clean.pos_nees + dark.pos_nees)),
        "inside_99pct": float(np.mean(np.array(clean.pos_nees + dark.pos_nees) <= CHI2_2D_99)),
        # mean CPU microseconds per input: predict to its time + update (all kinds)
        "us_per_step": float(np.mean(clean.cpu_us)),
        "us_per_step_wall_median": float(np.median(updates)),
        "us_update": {kind: float(np.median(v)) for kind, v in sorted(clean.update_us.items())},
        "speed_m_s": float(np.mean(np.hypot(track.vel_e, track.vel_n))),
    }


JSON_KEYS = (
    "gps_rmse_m",
    "filter_rmse_m",
    "heading_rmse_deg",
    "outlier_filter_rmse_m",
    "outliers_rejected",
    "outliers_total",
    "outage_error_m",
    "outage_within_3sigma",
    "driving_outage_error_m",
    "driving_outage_mahalanobis",
    "reanchors",
    "nees_mean",
    "state_dim",
    "pos_nees_mean",
    "inside_99pct",
    "us_per_step",
)


def targets(r: dict) -> dict[str, bool]:
    """The issue's targets, each met or not."""
    return {
        "rmse<=0.6xGPS": r["filter_rmse_m"] <= 0.6 * r["gps_rmse_m"],
        "heading<=3deg": r["heading_rmse_deg"] <= 3.0,
        "outliers:+<=10%": r["outlier_filter_rmse_m"] <= 1.1 * r["filter_rmse_m"],
        "all jumps rejected": r["outliers_rejected"] == r["outliers_total"],
        "outage<=5m": r["outage_error_m"] <= 5.0,  # stopped by the EKF failsafe (issue 17)
        "outage in 3sigma": r["outage_within_3sigma"],
        "driving outage<=5m, 3sigma": r["driving_outage_error_m"] <= 5.0
        and r["driving_outage_mahalanobis"] <= 3.0,
        "GPS back<=2s": r["reaccept_s"] <= 2.0,
        "NEES in [0.5,2]xdim": 0.5 * r["state_dim"] <= r["nees_mean"] <= 2.0 * r["state_dim"],
        ">=95% in 99% ellipse": r["inside_99pct"] >= 0.95,
        "<=100us/step": r["us_per_step"] <= 100.0,
    }


def _table(results: dict[str, dict]) -> str:
    rows = [
        ("speed over ground m/s", "speed_m_s", "{:.2f}"),
        ("GPS position RMSE m", "gps_rmse_m", "{:.2f}"),
        ("filter position RMSE m", "filter_rmse_m", "{:.2f}"),
        ("filter heading RMSE deg", "heading_rmse_deg", "{:.2f}"),
        ("GPS speed RMSE m/s", "gps_speed_rmse_m_s", "{:.3f}"),
        ("filter speed RMSE m/s", "speed_rmse_m_s", "{:.3f}"),
        ("5% outliers: RMSE m", "outlier_filter_rmse_m", "{:.2f}"),
        ("outliers rejected", "outliers_rejected", "{}"),
        ("outliers total", "outliers_total", "{}"),
        ("30 s outage: error m", "outage_error_m", "{:.2f}"),
        ("  Mahalanobis (<=3)", "outage_mahalanobis", "{:.2f}"),
        ("  GPS accepted after s", "reaccept_s", "{:.1f}"),
        ("30 s outage driving: m", "driving_outage_error_m", "{:.2f}"),
        ("  Mahalanobis (<=3)", "driving_outage_mahalanobis", "{:.2f}"),
        ("re-anchors (clean runs)", "reanchors", "{}"),
        ("NEES mean", "nees_mean", "{:.2f}"),
        ("state dim", "state_dim", "{}"),
        ("position NEES mean (2)", "pos_nees_mean", "{:.2f}"),
        ("inside 99% ellipse", "inside_99pct", "{:.3f}"),
        ("us per input (CPU)", "us_per_step", "{:.0f}"),
        ("  wall median", "us_per_step_wall_median", "{:.0f}"),
    ]
    names = list(results)
    lines = [f"{'':<27}" + "".join(f"{n:>14}" for n in names)]
    for label, key, fmt in rows:
        lines.append(f"{label:<27}" + "".join(f"{fmt.format(results[n][key]):>14}" for n in names))
    kinds = sorted({k for n in names for k in results[n]["us_update"]})
    for kind in kinds:
        cells = "".join(f"{results[n]['us_update'].get(kind, math.nan):>14.0f}" for n in names)
        lines.append(f"{'  ' + kind + ', wall median':<27}" + cells)
    lines.append("")
    lines.append("targets:")
    for name in names:
        met = targets(results[name])
        missed = [k for k, ok in met.items() if not ok]
        status = "all met" if not missed else "MISSED: " + ", ".join(missed)
        lines.append(f"  {name:<13} {status}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="usvd bench estimator", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    parser.add_argument("--seed", type=int, default=0, help="seed of tracks and sensors")
    parser.add_argument("--runs", type=int, default=3, help="seeds pooled per track")
    parser.add_argument("--tracks", nargs="+", choices=sorted(TRACKS), default=list(TRACKS))
    parser.add_argument("--duration", type=float, metavar="S",
                        help="seconds of each track (default: the track's own)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.duration is not None and args.duration < OUTAGE_START_S + OUTAGE_S + 10.0:
        parser.error(f"--duration must cover the outage: >= {OUTAGE_START_S + OUTAGE_S + 10:g} s")
    results = {name: bench_track(name, args.seed, args.runs, args.duration) for name in args.tracks}
    print(
        f"estimator benchmark, seed {args.seed}, {args.runs} runs per track (outage figures:"
        " the worst run); CPU time per input: the mean over each run's inputs fed again in one"
        " timed batch; per kind: the median wall time; on a shared machine"
    )
    print(_table(results))
    if args.json:
        doc = {"tracks": {n: {k: r[k] for k in JSON_KEYS} for n, r in results.items()}}
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
        print(f"wrote {args.json}")
    return 0
