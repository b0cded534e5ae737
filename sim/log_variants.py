"""Variants of a recorded ArduPilot log, for developing the estimator beyond the one shipped run.

`python -m sim.log_variants SOURCE OUTDIR [--seed N]` writes, next to each other, copies of a
log in the `usvd bench replay` format whose GPS_RAW_INT messages are changed the way other
receivers and failures change them, while the truth, the IMU and EKF3's solution stay as
recorded (so EKF3's column is EKF3 on the *original* GPS, a reference only):

- `acc0`: the receiver reports no accuracy (h_acc 0; HDOP is kept).
- `gm30`: a slowly correlated error added to every fix, Gauss-Markov with tau 30 s and
  2.5 m per axis, while the receiver still reports its white-noise accuracy.
- `gm30_acc0`: the same error from a receiver that reports no accuracy.
- `white5`: white noise 5 m per axis added on top (the receiver reports its new total).
- `outage`: a 30 s outage 120 s into the drive, as ArduPilot shows one: fix type 1 and a frozen
  time_usec while lat/lon still change, with CLIENT `outage_start` / `outage_end` lines.

A repeated GPS_RAW_INT (the 10 Hz stream of a 5 Hz receiver) keeps the error of its fix.
"""

from __future__ import annotations

import argparse
import json
import lzma
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from usvd.geo import LocalFrame

OUTAGE_AFTER_S = 120.0  # outage start, after the first target
OUTAGE_S = 30.0


def _rows(path: Path) -> Iterator[dict]:
    opener = lzma.open if path.suffix == ".xz" else open
    with opener(path, "rt") as fh:
        for text in fh:
            if text.strip():
                yield json.loads(text)


class _FixNoise:
    """Per-fix position offsets (east, north metres): white + Gauss-Markov, seeded."""

    def __init__(self, seed: int, white_m: float, gm_sigma_m: float, gm_tau_s: float) -> None:
        self.rng = np.random.default_rng(seed)
        self.white, self.sigma, self.tau = white_m, gm_sigma_m, gm_tau_s
        self.gm = self.rng.normal(0.0, gm_sigma_m, 2) if gm_sigma_m else np.zeros(2)
        self.last_usec: int | None = None
        self.offset = np.zeros(2)

    def offset_for(self, time_usec: int) -> np.ndarray:
        if time_usec != self.last_usec:
            if self.last_usec is not None and self.sigma:
                phi = math.exp(-max(time_usec - self.last_usec, 0) * 1e-6 / self.tau)
                self.gm = phi * self.gm + self.rng.normal(
                    0.0, self.sigma * math.sqrt(1.0 - phi * phi), 2
                )
            self.last_usec = time_usec
            self.offset = self.gm + self.rng.normal(0.0, self.white, 2) * (self.white > 0)
        return self.offset


def _noisy(frame: LocalFrame, noise: _FixNoise, h_acc_mm: int | None) -> Callable[[dict], None]:
    def change(m: dict) -> None:
        if m["fix_type"] < 2:
            return
        de, dn = noise.offset_for(m["time_usec"])
        x, y = frame.to_enu(m["lat"] * 1e-7, m["lon"] * 1e-7)
        lat, lon = frame.to_geodetic(x + de, y + dn)
        m["lat"], m["lon"] = int(round(lat * 1e7)), int(round(lon * 1e7))
        if h_acc_mm is not None:
            m["h_acc"] = h_acc_mm

    return change


def _acc0(m: dict) -> None:
    m["h_acc"] = 0


def write_variant(source: Path, out: Path, change: Callable[[dict], None] | None,
                  outage: tuple[int, int] | None = None) -> None:  # fmt: skip
    """Copy `source` to `out` (xz), passing each GPS_RAW_INT's fields through `change`.
    xz's fastest preset: a third larger than the default's file, written some 30 times faster
    (3 s rather than 100 s for the shipped log on a loaded machine)."""
    frozen = None
    marks = [] if outage is None else [(outage[0], "outage_start"), (outage[1], "outage_end")]
    with lzma.open(out, "wt", preset=0) as fh:
        for row in _rows(source):
            while marks and row["tb"] >= marks[0][0]:
                note = {"w": row["w"], "tb": row["tb"], "n": row["n"], "t": "CLIENT",
                        "m": {"event": marks.pop(0)[1]}}  # fmt: skip
                fh.write(json.dumps(note) + "\n")
            if row["t"] == "GPS_RAW_INT":
                m = row["m"]
                if outage is not None and outage[0] <= row["tb"] < outage[1]:
                    frozen = m["time_usec"] if frozen is None else frozen
                    m["time_usec"], m["fix_type"] = frozen, 1
                elif change is not None:
                    change(m)
            fh.write(json.dumps(row) + "\n")


def _drive_start(source: Path) -> tuple[int, tuple[float, float]]:
    for row in _rows(source):
        if row["t"] == "CLIENT" and row["m"].get("event") == "pattern":
            origin = (row["m"]["lat0"], row["m"]["lon0"])
        if row["t"] == "CLIENT" and row["m"].get("event") == "target":
            return row["tb"], origin
    raise ValueError(f"{source}: no CLIENT pattern and target lines")


def _gm_spec(spec: str, seed: int) -> tuple[float, float, int]:
    """(sigma m, tau s, seed) of a `--gm` SIGMA:TAU[:SEED] (the run's seed if none)."""
    parts = spec.split(":")
    if len(parts) not in (2, 3):
        raise ValueError(f"--gm {spec}: expected SIGMA:TAU or SIGMA:TAU:SEED")
    try:
        sigma, tau = float(parts[0]), float(parts[1])
        seed = int(parts[2]) if len(parts) == 3 else seed
    except ValueError:
        raise ValueError(f"--gm {spec}: SIGMA and TAU are numbers, SEED an integer") from None
    if not (sigma >= 0.0 and tau > 0.0 and math.isfinite(sigma + tau)):
        raise ValueError(f"--gm {spec}: SIGMA must be >= 0 and TAU > 0")
    return sigma, tau, seed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.log_variants", description=__doc__)
    parser.add_argument("source", type=Path)
    parser.add_argument("outdir", type=Path)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--only", nargs="+", metavar="NAME", help="write only these variants")
    parser.add_argument("--gm", nargs="+", default=[], metavar="SIGMA:TAU[:SEED]",
                        help="also Gauss-Markov variants with these per-axis sigma (m) and"
                        " tau (s), the receiver still reporting its white noise; each with"
                        " its own seed if given (one seed for all draws the same normals,"
                        " so its variants' errors are alike in shape)")  # fmt: skip
    args = parser.parse_args(argv)
    args.outdir.mkdir(parents=True, exist_ok=True)
    start, origin = _drive_start(args.source)
    frame = LocalFrame(*origin)
    stem = args.source.name.removesuffix(".xz").removesuffix(".jsonl")
    variants: dict[str, tuple] = {
        "acc0": (_acc0, None),
        "gm30": (_noisy(frame, _FixNoise(args.seed, 0.0, 2.5, 30.0), None), None),
        "gm30_acc0": (_noisy(frame, _FixNoise(args.seed, 0.0, 2.5, 30.0), 0), None),
        "white5": (_noisy(frame, _FixNoise(args.seed + 1, 5.0, 0.0, 1.0), 5590), None),
        "outage": (
            None,
            (start + int(OUTAGE_AFTER_S * 1000), start + int((OUTAGE_AFTER_S + OUTAGE_S) * 1000)),
        ),  # fmt: skip
    }
    if args.only:
        variants = {k: v for k, v in variants.items() if k in args.only}
    for spec in args.gm:
        try:
            sigma, tau, seed = _gm_spec(spec, args.seed)
        except ValueError as exc:
            parser.error(str(exc))
        noise = _FixNoise(seed, 0.0, sigma, tau)
        variants[f"gm{sigma:g}_tau{tau:g}_seed{seed}"] = (_noisy(frame, noise, None), None)
    for name, (change, outage) in variants.items():
        out = args.outdir / f"{stem}_{name}.jsonl.xz"
        write_variant(args.source, out, change, outage)
        print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
