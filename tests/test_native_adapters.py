"""The native persistent adapters (osqp, clarabel, piqp, highs; daqp and proxqp too): set up once, updated every
step. Their persistent state (warm starts, factorizations, scaling, which rows a solver thinks are active) is
where bugs hide, so every test here runs one bound backend along a sequence of different problems, rows
switching between having a bound and not, A changing every step, and compares each step with a fresh daqp."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter.backends.solvers import SOLVERS, installed_solvers
from tests.test_qp import FRAGILE_SLACK, random_problem

QP_SOLVERS = installed_solvers("qp")
NATIVE = [s for s in QP_SOLVERS if SOLVERS["qp"][s].adapter != "qpsolvers"]
PERSISTENT = [s for s in NATIVE if s != "daqp"]


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def reference(prob, **options):
    bound = sf.QPBackend("daqp", **options).bind(*prob.A.shape)
    return bound.solve(prob), bound


def agrees_with_daqp(bound, prob, **options):
    """Solve ``prob`` with ``bound`` and with daqp: the same status and the same command. Returns the status."""
    status = bound.solve(prob)
    ref_status, ref = reference(prob, **options)
    assert status == ref_status, (bound.backend.spec.name, bound.detail)
    np.testing.assert_allclose(bound.u, ref.u, rtol=0, atol=1e-6)
    return status


def sequence(rng, n, m, feasible=True, equality=False):
    for i in range(n):
        prob = random_problem(rng, m=m, feasible=feasible if feasible is not None else bool(i % 3))
        if equality:
            # equality mode reads z (= min(z_nom, zhat)) on the active rows: keep them few enough to be met
            keep = np.flatnonzero(prob.law.active)[3:]
            prob.law.active[keep] = False
            prob.law.zhat[keep] = np.inf
            np.minimum(prob.z_nom, prob.law.zhat, out=prob.law.z)
            prob.law.binding[:] = prob.law.zhat < prob.z_nom
            prob.law.any_binding = bool(prob.law.binding.any())
        yield prob


@pytest.mark.parametrize("solver", PERSISTENT)
@pytest.mark.parametrize("bounds", [True, False], ids=["bounds", "no-bounds"])
def test_warm_started_solves_agree_with_daqp_along_a_sequence(solver, bounds, rng):
    options = {"u_min": -30, "u_max": 30} if bounds else {}
    bound = sf.QPBackend(solver, **options).bind(7, 6)
    corrected = 0
    for prob in sequence(rng, 200, 7):
        status = agrees_with_daqp(bound, prob, **options)
        corrected += status == sf.Status.CORRECTED
    assert corrected > 100


@pytest.mark.slow
@pytest.mark.parametrize("solver", PERSISTENT)
def test_infeasible_steps_in_a_sequence_do_not_spoil_the_next_ones(solver, rng):
    # every third step infeasible (no slack: fallback); the feasible ones in between must stay exact
    options = {"u_min": -2, "u_max": 2}
    bound = sf.QPBackend(solver, **options).bind(5, 6)
    fallbacks = 0
    for prob in sequence(rng, 150, 5, feasible=None):
        status = agrees_with_daqp(bound, prob, **options)
        fallbacks += status == sf.Status.FALLBACK
    assert fallbacks > 10


@pytest.mark.parametrize("solver", PERSISTENT)
def test_equality_mode_along_a_sequence(solver, rng):
    bound = sf.QPBackend(solver, mode="equality", u_min=-40, u_max=40).bind(6, 6)
    corrected = 0
    for prob in sequence(rng, 150, 6, equality=True):
        status = agrees_with_daqp(bound, prob, mode="equality", u_min=-40, u_max=40)
        corrected += status == sf.Status.CORRECTED
    assert corrected > 50


# the slack problem's multipliers are slack_penalty * slack: ADMM (osqp) and proxqp's augmented Lagrangian do
# not always converge on it and may end in the fallback instead (test_qp.FRAGILE_SLACK); when they return, they
# must agree
@pytest.mark.slow
@pytest.mark.parametrize("solver", PERSISTENT)
def test_relaxed_steps_along_a_sequence(solver, rng):
    options = {"u_min": -2, "u_max": 2, "slack_penalty": 1e6}
    bound = sf.QPBackend(solver, **options).bind(5, 6)
    relaxed = 0
    # 60 steps for the fragile ones: each of their failures is a slack problem run to max_iter (~50 ms for osqp)
    for prob in sequence(rng, 60 if solver in FRAGILE_SLACK else 120, 5, feasible=None):
        status = bound.solve(prob)
        ref_status, ref = reference(prob, **options)
        if solver in FRAGILE_SLACK and ref_status == sf.Status.RELAXED and status == sf.Status.FALLBACK:
            continue
        assert status == ref_status, (solver, bound.detail)
        np.testing.assert_allclose(bound.u, ref.u, rtol=0, atol=1e-5)
        np.testing.assert_allclose(bound.slack, ref.slack, rtol=0, atol=1e-5)
        relaxed += status == sf.Status.RELAXED
    assert relaxed > (3 if solver in FRAGILE_SLACK else 20)


@pytest.mark.parametrize("solver", PERSISTENT)
def test_large_sets_with_compaction_along_a_sequence(solver, rng):
    # 60 rows: the QP gets the rows with a bound in a block of 32 slots, grown when more have one
    bound = sf.QPBackend(solver, u_min=-40, u_max=40).bind(60, 6)
    assert bound.compact
    for _ in range(25):
        prob = random_problem(rng, m=60)
        agrees_with_daqp(bound, prob, u_min=-40, u_max=40)


@pytest.mark.parametrize("solver", [s for s in PERSISTENT if s not in FRAGILE_SLACK])
def test_large_sets_relaxed_with_compaction(solver, rng):
    # 200 rows, ~120 with a bound: the compact block grows (the adapters are rebuilt) and the slack lands on the
    # right rows
    options = {"u_min": -2, "u_max": 2, "slack_penalty": 1e6}
    bound = sf.QPBackend(solver, **options).bind(200, 6)
    for _ in range(4):
        prob = random_problem(rng, m=200, feasible=False)
        status = bound.solve(prob)
        ref_status, ref = reference(prob, **options)
        assert status == ref_status == sf.Status.RELAXED, (solver, bound.detail)
        np.testing.assert_allclose(bound.u, ref.u, rtol=0, atol=1e-5)
        np.testing.assert_allclose(bound.slack, ref.slack, rtol=0, atol=1e-5)
    assert bound.rows > 32


@pytest.mark.parametrize("solver", PERSISTENT)
def test_rows_with_exact_zeros_keep_the_sparsity_pattern(solver, rng):
    # box rows are unit vectors: a sparse pattern built from the first A would have lost the zeros
    bound = sf.QPBackend(solver, u_min=-40, u_max=40).bind(4, 6)
    for i in range(40):
        prob = random_problem(rng, m=4)
        if i % 2:
            prob.A[:] = 0.0
            prob.A[np.arange(4), rng.integers(0, 6, 4)] = rng.choice([-1.0, 1.0], 4)
            prob.z_nom[:] = prob.A @ prob.u_nom + prob.b
            np.minimum(prob.z_nom, prob.law.zhat, out=prob.law.z)
            prob.law.binding[:] = prob.law.zhat < prob.z_nom
            prob.law.any_binding = bool(prob.law.binding.any())
        agrees_with_daqp(bound, prob, u_min=-40, u_max=40)



def test_the_solver_table_routes_to_the_native_adapters():
    table = SOLVERS["qp"]
    assert {name: table[name].adapter for name in ("osqp", "clarabel", "piqp", "highs")} == {
        "osqp": "osqp", "clarabel": "clarabel", "piqp": "piqp", "highs": "highs"}
    for name in ("osqp", "clarabel", "piqp", "highs"):
        assert "qpsolvers" not in table[name].modules  # qpsolvers is not needed for them


@pytest.mark.slow
def test_native_solvers_print_nothing_to_stdout():
    # C-level output (HiGHS's banner, PIQP's warnings about infinite rows) would bypass sys.stdout: run in a
    # subprocess and look at what reaches its file descriptor 1
    script = """
import numpy as np, warnings
import safetyfilter as sf
from tests.test_qp import random_problem
warnings.simplefilter("ignore")
rng = np.random.default_rng(0)
for solver in {solvers!r}:
    for options in ({{}}, {{"u_min": -2, "u_max": 2, "slack_penalty": 1e6}}, {{"mode": "equality"}}):
        bound = sf.QPBackend(solver, **options).bind(6, 6)
        for _ in range(20):
            bound.solve(random_problem(rng, m=6, feasible=bool(rng.random() < 0.5)))
"""
    solvers = [s for s in ("osqp", "clarabel", "piqp", "highs") if s in QP_SOLVERS]
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-c", script.format(solvers=solvers)], capture_output=True, text=True,
                          env=env, cwd=root, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""


OSQP_CASES = ({"u_min": -30, "u_max": 30}, {"mode": "equality", "u_min": -40, "u_max": 40})


@pytest.mark.skipif("osqp" not in QP_SOLVERS, reason="osqp not installed")
def test_osqp_calls_the_compiled_solver_not_the_public_wrappers(rng, monkeypatch):
    # osqp's public update/solve cost more than the solve itself (module docstring of the adapter): with this
    # osqp the adapter goes around them, and agrees with daqp
    import osqp

    calls = []

    def spy(name):
        public = getattr(osqp.OSQP, name)

        def method(self, *args, **kwargs):
            calls.append(name)
            return public(self, *args, **kwargs)

        return method

    for name in ("update", "solve"):
        monkeypatch.setattr(osqp.OSQP, name, spy(name))
    for options in OSQP_CASES:
        bound = sf.QPBackend("osqp", **options).bind(6, 6)
        for prob in sequence(rng, 30, 6, equality=options.get("mode") == "equality"):
            agrees_with_daqp(bound, prob, **options)
    assert calls == []


@pytest.mark.skipif("osqp" not in QP_SOLVERS, reason="osqp not installed")
def test_osqp_public_api_path_agrees_too(rng, monkeypatch):
    # without the compiled solver object (another osqp version) the adapter calls the public update/solve,
    # which must give the same answers: an osqp.OSQP that has only its public methods
    import osqp

    calls = []

    class PublicOnly:
        def __init__(self):
            self.osqp = real()

        def setup(self, *args, **kwargs):
            return self.osqp.setup(*args, **kwargs)

        def update(self, **kwargs):
            calls.append("update")
            return self.osqp.update(**kwargs)

        def solve(self, **kwargs):
            calls.append("solve")
            return self.osqp.solve(**kwargs)

        def warm_start(self, **kwargs):
            return self.osqp.warm_start(**kwargs)

    real = osqp.OSQP
    monkeypatch.setattr(osqp, "OSQP", PublicOnly)
    for options in OSQP_CASES:
        bound = sf.QPBackend("osqp", **options).bind(6, 6)
        n = len(calls)
        for prob in sequence(rng, 60, 6, equality=options.get("mode") == "equality"):
            agrees_with_daqp(bound, prob, **options)
        assert "update" in calls[n:] and "solve" in calls[n:]  # the path taken: the public API


@pytest.mark.parametrize("name, module, hint", [
    ("qp:osqp", "osqp", "pip install osqp"), ("qp:piqp", "piqp", r"pip install 'safetyfilter\[solvers\]'"),
    ("qp:highs", "highspy", r"pip install 'safetyfilter\[solvers\]'"),
    ("qp:clarabel", "clarabel", r"pip install 'safetyfilter\[solvers\]'"),
])
def test_a_missing_native_solver_names_what_installs_it(monkeypatch, name, module, hint):
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match=hint):
        sf.backend(name)
