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
