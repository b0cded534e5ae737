"""sim.log_variants: Gauss-Markov variants of a log, each with a seed of its own if asked."""

import json
import lzma

import numpy as np
import pytest

from sim import log_variants
from sim.bench_replay import read_log
from usvd.geo import LocalFrame

LAT0, LON0 = 47.0, 8.0


@pytest.fixture
def source(tmp_path):
    """A short log: the survey's origin, a target, then 5 Hz fixes of a boat at rest."""
    rows = [{"w": 0.0, "tb": 0, "n": 0, "t": "CLIENT",
             "m": {"event": "pattern", "lat0": LAT0, "lon0": LON0}},
            {"w": 0.0, "tb": 0, "n": 1, "t": "CLIENT", "m": {"event": "target"}}]  # fmt: skip
    for k in range(300):
        fix = {"time_usec": 200_000 * (k + 1), "fix_type": 3, "lat": int(LAT0 * 1e7),
               "lon": int(LON0 * 1e7), "h_acc": 2500}  # fmt: skip
        rows.append({"w": 0.2 * k, "tb": 200 * k, "n": k + 2, "t": "GPS_RAW_INT", "m": fix})
    path = tmp_path / "rest.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def _errors(path) -> np.ndarray:
    frame = LocalFrame(LAT0, LON0)
    fixes = [ln.fields for ln in read_log(path) if ln.type == "GPS_RAW_INT"]
    return np.array([frame.to_enu(f["lat"] * 1e-7, f["lon"] * 1e-7) for f in fixes])


def test_each_gm_variant_may_have_its_own_seed(source, tmp_path):
    out = tmp_path / "out"
    specs = ["2:60:40", "2:60:41", "3:30"]  # the last with the run's seed
    assert log_variants.main([str(source), str(out), "--seed", "7", "--only", "none",
                              "--gm", *specs]) == 0  # fmt: skip
    a, b = (_errors(out / f"rest_gm2_tau60_seed{s}.jsonl.xz") for s in (40, 41))
    assert not np.allclose(a, b)  # independent errors, not the same normals
    assert np.abs(a).max() > 0.5  # an error of metres was added
    assert (out / "rest_gm3_tau30_seed7.jsonl.xz").exists()
    with lzma.open(out / "rest_gm2_tau60_seed40.jsonl.xz", "rt") as fh:
        assert sum(1 for _ in fh) == 302  # the whole log, no line lost


@pytest.mark.parametrize("spec", ["2", "2:60:x", "2:-1", "nan:60", "2:60:1:1"])
def test_a_bad_gm_spec_is_refused_before_anything_is_written(source, tmp_path, capsys, spec):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        log_variants.main([str(source), str(out), "--gm", spec])
    assert exc.value.code == 2
    assert f"--gm {spec}" in capsys.readouterr().err
    assert not list(out.glob("*"))
