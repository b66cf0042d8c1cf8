"""Third-party solvers never print into our output: OSQP printed "Polishing not needed - no active set detected"
from C (ignoring ``verbose``) on every step whose zero correction already met the rows, in the middle of the
CLI's tables and JSON."""

import ctypes
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.backends.solvers import installed_solvers
from tests.test_qp import random_problem

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif("osqp" not in installed_solvers("qp"), reason="osqp not installed")


def met_by_the_nominal(rng, m=6, bounds=False):
    """A step on which rows bind (so the backend calls its solver) but the nominal command meets every bound."""
    prob = random_problem(rng, m=m)
    law = prob.law
    law.active[:] = True
    law.zhat[:] = prob.z_nom + rng.uniform(0.0, 2.0, m)
    np.minimum(prob.z_nom, law.zhat, out=law.z)
    law.binding[: max(1, m // 2)] = True  # flagged binding, yet zhat >= z_nom: du = 0 meets them
    law.any_binding = True
    return prob


def _libc_flush():
    ctypes.CDLL(None).fflush(None)  # C's stdout buffer: what OSQP printed, into file descriptor 1 now


@pytest.mark.parametrize("options", [{}, {"u_min": -40, "u_max": 40}, {"u_min": -40, "u_max": 40,
                                                                      "slack_penalty": 1e6}])
def test_osqp_prints_nothing_when_the_zero_correction_is_the_answer(capfd, options):
    rng = np.random.default_rng(7)
    bound = sf.QPBackend("osqp", **options).bind(6, 6)
    for _ in range(20):
        assert bound.solve(met_by_the_nominal(rng)) == sf.Status.CORRECTED
    _libc_flush()
    out, _ = capfd.readouterr()
    assert out == ""


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.booleans())
def test_osqp_returns_the_nominal_exactly_when_it_meets_every_row(seed, m, bounds):
    rng = np.random.default_rng(seed)
    options = {"u_min": -40, "u_max": 40} if bounds else {}
    prob = met_by_the_nominal(rng, m)
    bound = sf.QPBackend("osqp", **options).bind(m, 6)
    ref = sf.QPBackend("daqp", **options).bind(m, 6)
    assert bound.solve(prob) == ref.solve(prob)
    np.testing.assert_array_equal(bound.u, prob.u_nom)  # the optimum du = 0, not an eps-accurate ADMM iterate
    np.testing.assert_allclose(ref.u, prob.u_nom, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_run_with_osqp_prints_only_its_report():
    # the saturation scenario: 204 of its 600 steps printed OSQP's polishing message before the fix
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "safetyfilter", "run", "saturation", "--backend", "qp:osqp",
                           "--duration", "0.6", "--format", "json"], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Polishing" not in proc.stdout
    assert json.loads(proc.stdout)["backend"] == "qp:osqp"
