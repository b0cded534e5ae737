"""`usvd bench station`'s judgement of a run: p50 / p95 of each figure, and the target met only
when both the true distance and the true drift are within it (the holding and the receiver's
parts are said, not judged)."""

from sim.bench_station import FIGURES, RECEIVERS, summary


def rows(true_m, drift_m, hold_m=0.1, receiver_m=0.5):
    return [{"task_id": f"st{i}", "true_m": t, "drift_m": d, "hold_m": hold_m,
             "receiver_m": receiver_m, "record_err_m": 0.2, "stray_m": 0.3, "marked": i == 0}
            for i, (t, d) in enumerate(zip(true_m, drift_m, strict=True))]  # fmt: skip


def test_a_run_meets_its_target_only_with_both_p95s_within_it():
    ok = summary(rows([0.2] * 9 + [0.9], [0.3] * 9 + [0.95]), 1.0)
    assert ok["met"] and ok["samples"] == 10 and ok["strayed"] == 1  # said, not judged
    assert ok["true_m"] == {"p50": 0.2, "p95": 0.585}  # numpy's linear p95 of ten
    assert set(FIGURES) <= set(ok)
    drifted = summary(rows([0.2] * 10, [0.3] * 8 + [1.5, 1.5]), 1.0)
    assert not drifted["met"] and drifted["drift_m"]["p95"] == 1.5
    assert not summary([], 1.0)["met"]


def test_the_receiver_is_said_not_judged():
    """A standalone receiver's slow error may leave a run short of its target whatever the
    holding: the figure says so, it is not excused."""
    run = summary(rows([0.9] * 10, [0.95] * 10, hold_m=0.05, receiver_m=0.9), 0.5)
    assert not run["met"] and run["hold_m"]["p95"] == 0.05 and run["receiver_m"]["p95"] == 0.9
    assert RECEIVERS["standalone"] is None  # the simulator's default receiver, unchanged
    assert RECEIVERS["rtk"] == "0.02:0.02"
