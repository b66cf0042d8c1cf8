"""The step-latency benchmark script runs, and its state samplers produce what it claims (not a timed test)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import safetyfilter as sf

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "step_latency.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("step_latency", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["step_latency"] = mod  # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("step_latency", None)


def test_sampled_paper_exp_states_have_a_realistic_share_of_binding_rows(bench):
    filt = sf.SafetyFilter(bench.paper_exp(), law=sf.make_law("reduced", dt=bench.DT))
    binding = [filt.step(s.state, s.u_nom).binding.any() for s in bench.sample_states(400)]
    assert 0.4 <= np.mean(binding) <= 0.8


def test_scaling_set_has_at_most_20_active_rows_and_many_active_steps(bench):
    cs, samples = bench.halfspace_scaling_set(1000)
    assert cs.size == 1000
    filt = sf.SafetyFilter(cs, law=sf.make_law("reduced", dt=bench.DT), backend=sf.QPBackend())
    counts = [int(filt.step(s.state, s.u_nom).active.sum()) for s in samples[:300]]
    assert max(counts) <= 20 and max(counts) >= 10 and np.mean(np.array(counts) > 0) > 0.3


def test_script_prints_the_table_from_sampled_and_from_recorded_states(bench, tmp_path, capsys):
    args = ["--n", "40", "--n-slow", "20", "--warmup", "5", "--backend", "analytic", "--backend", "qp:daqp",
            "--no-scaling", "--engine-n", "60", "--engine-n-numpy", "30"]
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    for text in ("machine:", "daqp", "solver settings:", "share of steps with an active row", "targets", "p99.9"):
        assert text in out
    engines = [line.split()[:3] for line in out.splitlines() if line.startswith(("numpy ", "compiled "))]
    expected = [["numpy", "on", "30"], ["numpy", "off", "30"], ["compiled", "on", "60"], ["compiled", "off", "60"]]
    one = expected if sf.engine.available() else expected[:2]
    assert engines == one * 2  # part 1b: analytic, then qp:daqp
    assert "paper-exp rows, reduced, analytic" in out and "paper-exp rows, reduced, qp:daqp" in out
    assert out.count("qp:daqp ") >= 1 and "analytic " in out
    path = tmp_path / "states.npz"
    bench.save_states(path, bench.sample_states(30, seed=3))
    assert bench.main([*args, "--states", str(path)]) == 0
    assert f"recorded states from {path}" in capsys.readouterr().out


@pytest.mark.slow
def test_the_panda_benchmark_runs_with_both_kinds_of_backend():
    # the analytic backend takes no input bounds (refused as an unknown option), the QP ones do
    import subprocess

    pytest.importorskip("pinocchio")
    script = SCRIPT.parent / "panda_step.py"
    proc = subprocess.run([sys.executable, str(script), "--law", "reduced", "--backend", "analytic", "--backend",
                           "qp:daqp", "--steps", "50", "--engine-n", "60", "--engine-n-numpy", "30"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "reduced, analytic" in proc.stdout and "reduced, qp:daqp" in proc.stdout
    assert "the engines: reduced, analytic" in proc.stdout and "p99.9" in proc.stdout


class FakeClock:
    """A virtual ``time`` for the paced loop: ``perf_counter_ns`` advances ``tick`` ns per read, ``sleep`` by the
    time asked plus ``oversleep`` ns, a call of ``cost`` ns (``advance``)."""

    def __init__(self, tick: int = 50, oversleep: int = 0):
        self.now, self.tick, self.oversleep, self.sleeps = 0, tick, oversleep, []

    def perf_counter_ns(self) -> int:
        self.now += self.tick
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.sleeps.append(seconds)
        self.now += round(seconds * 1e9) + self.oversleep

    def advance(self, ns: int) -> None:
        self.now += ns


def test_paced_loop_waits_for_each_deadline_and_times_one_call(bench, monkeypatch):
    clock = FakeClock(tick=50)
    monkeypatch.setattr(bench, "time", clock)
    costs = iter([3_000] * 5 + [1_500_000] + [3_000] * 10)  # 5 warm-up calls, then the first timed one overruns

    def call(state, u, out=None):
        clock.advance(next(costs))

    late, times = bench.paced_loop(call, None, [(0, 0)], 11, 1000.0, 200_000, "off", warmup=5)
    # each duration: the call's cost and one clock read
    assert times.tolist() == [1_500_050] + [3_050] * 10
    # the period after the overrun starts at once, late; the deadlines stay on the grid, so the next is on time
    assert late[1] >= 500_000 and all(50 <= x <= 100 for i, x in enumerate(late) if i != 1)
    assert int((late >= 1_000_000).sum()) == 0
    # it slept in every period but the one after the overrun, never past the spin's start
    assert len(clock.sleeps) == 10 and max(clock.sleeps) <= 0.8e-3


def test_paced_loop_counts_a_period_woken_past_the_next_deadline_as_missed(bench, monkeypatch):
    clock = FakeClock(tick=50, oversleep=1_300_000)  # every sleep wakes 1.3 ms late
    monkeypatch.setattr(bench, "time", clock)
    late, times = bench.paced_loop(lambda s, u, out=None: None, None, [(0, 0)], 6, 1000.0, 200_000, "off", 0)
    assert (late > 1_000_000).any()
    row = bench.paced_row("1000 Hz", "empty call", "off", times, late, 1_000_000)
    assert int(row.split()[-1]) == int((late >= 1_000_000).sum()) >= 1


def test_slow_calls_find_a_periodic_event(bench):
    rng = np.random.default_rng(0)
    starts = np.arange(20_000, dtype=np.int64) * 1_000  # a call every us for 20 ms
    times = rng.integers(900, 1_100, starts.size)
    times[::1000] += 13_000  # an event every 1.000 ms
    d = bench.slow_calls(starts, times, np.median(times) + 8_000)
    assert d["count"] == 20 and abs(d["gap_median_ms"] - 1.0) < 1e-9 and d["gap_whole_ms"] == 1.0
    times[::1000] -= 13_000
    times[rng.choice(starts.size, 20, replace=False)] += 13_000  # the same number at random times
    d = bench.slow_calls(starts, times, np.median(times) + 8_000)
    assert d["count"] == 20 and d["gap_whole_ms"] < 0.5


def test_script_paced_part_prints_both_calls_both_loops_and_the_slow_calls(bench, capsys):
    args = ["--paced", "2000", "--paced-n", "30", "--engine-n", "300", "--warmup", "5", "--engine-backend", "analytic"]
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    rows = [line.split("|")[0].split() for line in out.splitlines() if line.startswith(("tight ", "2000 Hz "))]
    names = [" ".join(r[:-2]) for r in rows]
    expected = ["tight empty call", "tight empty call", "2000 Hz empty call", "2000 Hz empty call"]
    if sf.engine.available():
        expected += ["tight step, analytic"] * 2 + ["2000 Hz step, analytic"] * 2
    assert names == expected
    assert [r[-2] for r in rows] == ["off", "on"] * (len(rows) // 2)
    assert "p99.9/md" in out and "slow calls of the tight loops" in out and "## paper-exp" not in out


@pytest.mark.parametrize("bad", [["--paced", "0"], ["--paced", "nan"], ["--paced", "1000", "--paced-n", "0"],
                                 ["--fifo", "10"], ["--paced", "1000", "--fifo", "0"]])
def test_script_refuses_a_bad_pace(bench, bad, capsys):
    with pytest.raises(SystemExit):
        bench.main(bad)
    err = capsys.readouterr().err
    assert "--paced" in err or "--fifo" in err
