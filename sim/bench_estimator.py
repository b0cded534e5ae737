"""`usvd bench estimator`: the pose filter against ground truth on simulated tracks.

For each track (sim/tracks.py) and seed it simulates GPS (5 Hz), gyro (50 Hz) and heading
(10 Hz) with sim/sensors.py, feeds them in timestamp order to `PoseFilter`, and measures:
position / heading / speed RMSE of raw GPS and of the filter (after a 20 s warm-up, at every
10 Hz); the same with 5% multipath outliers and how many were rejected; the error at the
end of a 30 s GPS outage, whether it lies inside the reported 3-sigma ellipse, and how long the
filter takes to accept GPS again (worst of the runs); the mean NEES over the full state;
CPU microseconds per predict and per update. Prints a table; `--json FILE` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.sensors import GpsModel, HeadingModel, ImuModel
from sim.tracks import RATE_HZ, TRACKS, Track
from usvd.estimation import GpsFix
from usvd.estimation.filter import PoseFilter
from usvd.estimation.motion import DIM
from usvd.geo import LocalFrame

FRAME = LocalFrame(46.2044, 6.1432)  # Lake Geneva
WARMUP_S = 20.0
OUTAGE_START_S = 150.0
OUTAGE_S = 30.0
EVAL_EVERY = 5  # errors at 10 Hz


@dataclass
class Run:
    """What one simulated run measured."""

    pos_err: list[float] = field(default_factory=list)
    heading_err: list[float] = field(default_factory=list)
    speed_err: list[float] = field(default_factory=list)
    gps_err: list[float] = field(default_factory=list)
    gps_speed_err: list[float] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    outliers_total: int = 0
    outliers_rejected: int = 0
    outage_error_m: float = math.nan
    outage_mahalanobis: float = math.nan
    reaccept_s: float = math.nan
    predict_us: list[float] = field(default_factory=list)  # CPU time of each predict_to
    update_us: dict[str, list[float]] = field(default_factory=dict)  # CPU time per kind
    step_wall_us: list[float] = field(default_factory=list)  # wall time predict + update

    def merge(self, other: Run) -> None:
        """Pool another run's samples; keep the worst outage figures."""
        for name in ("pos_err", "heading_err", "speed_err", "gps_err", "gps_speed_err", "nees"):
            getattr(self, name).extend(getattr(other, name))
        self.predict_us.extend(other.predict_us)
        self.step_wall_us.extend(other.step_wall_us)
        for kind, v in other.update_us.items():
            self.update_us.setdefault(kind, []).extend(v)
        self.outliers_total += other.outliers_total
        self.outliers_rejected += other.outliers_rejected
        for name in ("outage_error_m", "outage_mahalanobis", "reaccept_s"):
            setattr(self, name, float(np.fmax(getattr(self, name), getattr(other, name))))


def _rms(a: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a else math.nan


def _truth_state(track: Track, k: int, gyro_bias: float, gps_error: np.ndarray) -> np.ndarray:
    return np.array(
        [
            track.x[k],
            track.y[k],
            track.heading[k],
            track.speed[k],
            track.yaw_rate[k],
            gyro_bias,
            track.current_e[k],
            track.current_n[k],
            gps_error[0],
            gps_error[1],
            0.0,  # no accelerometer: its bias state stays at its prior
        ]
    )


def simulate(track: Track, seed: int, outlier_rate: float = 0.0, outage: bool = False) -> Run:
    """Run the filter over one track with freshly seeded sensors; collect the metrics."""
    outages = ((OUTAGE_START_S, OUTAGE_START_S + OUTAGE_S),) if outage else ()
    gps = GpsModel(FRAME, seed=seed, outlier_rate=outlier_rate, outages=outages)
    imu = ImuModel(seed=seed + 1)
    compass = HeadingModel(seed=seed + 2)
    filt = PoseFilter(FRAME)
    run = Run()
    gps_every = round(RATE_HZ / gps.rate_hz)
    heading_every = round(RATE_HZ / compass.rate_hz)
    outage_end = OUTAGE_START_S + OUTAGE_S
    for k in range(len(track.t)):
        t = float(track.t[k])
        messages = [imu.measure(t, float(track.yaw_rate[k]))]
        if k % heading_every == 0:
            messages.append(compass.measure(t, float(track.heading[k])))
        if k % gps_every == 0:
            messages.append(
                gps.measure(t, float(track.x[k]), float(track.y[k]), track.vel_e[k], track.vel_n[k])
            )
        for m in messages:
            if (
                outage
                and isinstance(m, GpsFix)
                and t >= outage_end
                and math.isnan(run.outage_error_m)
            ):
                # the last moment of dead reckoning: before the first fix after the outage
                est = filt.estimate()
                e = np.array([est.x - track.x[k], est.y - track.y[k]])
                run.outage_error_m = float(np.hypot(*e))
                run.outage_mahalanobis = float(
                    math.sqrt(e @ np.linalg.solve(est.covariance[:2, :2], e))
                )
            w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            filt.predict_to(m.t)
            c1 = time.thread_time_ns()
            verdict = filt.update(m)
            c2, w2 = time.thread_time_ns(), time.perf_counter_ns()
            run.predict_us.append((c1 - c0) / 1e3)
            run.update_us.setdefault(verdict.kind, []).append((c2 - c1) / 1e3)
            run.step_wall_us.append((w2 - w0) / 1e3)
            if isinstance(m, GpsFix):
                if gps.last_outlier:
                    run.outliers_total += 1
                    run.outliers_rejected += not verdict.accepted
                if outage and t >= outage_end and math.isnan(run.reaccept_s) and verdict.accepted:
                    run.reaccept_s = t - outage_end
                if t >= WARMUP_S and m.fix_type >= 2 and not gps.last_outlier:
                    gx, gy = FRAME.to_enu(m.lat, m.lon)
                    run.gps_err.append(math.hypot(gx - track.x[k], gy - track.y[k]))
                    run.gps_speed_err.append(
                        math.hypot(m.vel_e, m.vel_n) - math.hypot(track.vel_e[k], track.vel_n[k])
                    )
        if t < WARMUP_S or k % EVAL_EVERY:
            continue
        est = filt.estimate()
        run.pos_err.append(math.hypot(est.x - track.x[k], est.y - track.y[k]))
        run.heading_err.append(math.remainder(est.heading - track.heading[k], 2 * math.pi))
        run.speed_err.append(est.speed - math.hypot(track.vel_e[k], track.vel_n[k]))
        if k % gps_every == 0:  # NEES at 5 Hz
            e = est.state - _truth_state(track, k, imu.bias, gps.bias)
            e[2] = math.remainder(e[2], 2 * math.pi)
            run.nees.append(float(e @ np.linalg.solve(est.covariance, e)))
    return run


def bench_track(name: str, seed: int, runs: int) -> dict:
    """All figures of one track, pooled over `runs` seeds: clean, 5% outliers, 30 s outage.

    The three runs of a seed share the track and the sensor noise (outliers and outages draw
    from their own random streams), so they differ only by what is being tested.
    """
    clean, dirty, dark = Run(), Run(), Run()
    for i in range(runs):
        s = seed * 1000 + 100 * list(TRACKS).index(name) + i
        track = TRACKS[name](s)
        clean.merge(simulate(track, s + 10))
        dirty.merge(simulate(track, s + 10, outlier_rate=0.05))
        dark.merge(simulate(track, s + 10, outage=True))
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
        "nees_mean": float(np.mean(clean.nees)),
        "state_dim": DIM,
        # mean CPU microseconds per message: predict_to its time + update (all kinds)
        "us_per_step": float(np.mean(clean.predict_us) + np.mean(updates)),
        "us_per_step_wall_median": float(np.median(clean.step_wall_us)),
        "us_predict": float(np.mean(clean.predict_us)),
        "us_update": {kind: float(np.mean(v)) for kind, v in sorted(clean.update_us.items())},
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
    "nees_mean",
    "state_dim",
    "us_per_step",
)


def targets(r: dict) -> dict[str, bool]:
    """The issue's targets, each met or not."""
    return {
        "rmse<=0.6xGPS": r["filter_rmse_m"] <= 0.6 * r["gps_rmse_m"],
        "heading<=3deg": r["heading_rmse_deg"] <= 3.0,
        "outliers:+<=10%": r["outlier_filter_rmse_m"] <= 1.1 * r["filter_rmse_m"],
        "all jumps rejected": r["outliers_rejected"] == r["outliers_total"],
        "outage<=10m": r["outage_error_m"] <= 10.0,
        "outage in 3sigma": r["outage_within_3sigma"],
        "GPS back<=2s": r["reaccept_s"] <= 2.0,
        "NEES in [0.5,2]xdim": 0.5 * r["state_dim"] <= r["nees_mean"] <= 2.0 * r["state_dim"],
        "<=200us/step": r["us_per_step"] <= 200.0,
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
        ("NEES mean", "nees_mean", "{:.2f}"),
        ("state dim", "state_dim", "{}"),
        ("us predict (CPU)", "us_predict", "{:.0f}"),
        ("us predict+update (CPU)", "us_per_step", "{:.0f}"),
        ("  wall clock, median", "us_per_step_wall_median", "{:.0f}"),
    ]
    names = list(results)
    lines = [f"{'':<27}" + "".join(f"{n:>14}" for n in names)]
    for label, key, fmt in rows:
        lines.append(f"{label:<27}" + "".join(f"{fmt.format(results[n][key]):>14}" for n in names))
    kinds = sorted({k for n in names for k in results[n]["us_update"]})
    for kind in kinds:
        cells = "".join(f"{results[n]['us_update'].get(kind, math.nan):>14.0f}" for n in names)
        lines.append(f"{'us update ' + kind + ' (CPU)':<27}" + cells)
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
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    results = {name: bench_track(name, args.seed, args.runs) for name in args.tracks}
    print(
        f"estimator benchmark, seed {args.seed}, {args.runs} runs per track (outage figures:"
        " the worst run); timings are mean CPU time per message"
        " (thread_time), on a shared machine"
    )
    print(_table(results))
    if args.json:
        doc = {"tracks": {n: {k: r[k] for k in JSON_KEYS} for n, r in results.items()}}
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
        print(f"wrote {args.json}")
    return 0
