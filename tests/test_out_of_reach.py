"""Rows out of reach of the input bounds: the QP adapters' certificate of infeasibility (``QPSolver.out_of_reach``)
and the strict priority's first-order path. A linear program (scipy's HiGHS) is the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import safetyfilter as sf
from safetyfilter.backends.adapter import QPSolver
from safetyfilter.backends.solvers import SOLVERS, installed_solvers

MARGIN = 1e-6


def adapter(A, up, lo, hi, equality=False, lower_rows=None):
    """A bare QPSolver holding the problem's bounds in the backend's layout (box first, then the rows)."""
    m, n = A.shape
    upper = np.concatenate([hi, up])
    lower = np.concatenate([lo, np.full(m, -np.inf) if lower_rows is None else lower_rows])
    s = QPSolver(SOLVERS["qp"]["osqp"], np.eye(n), m, n, n, equality, None, {}, upper, lower)
    s.margin = MARGIN
    return s


def feasible(A, up, lo, hi, slack):
    """Whether some x within [lo - slack, hi + slack] meets A x <= up + slack (the LP oracle)."""
    res = linprog(np.zeros(A.shape[1]), A_ub=A, b_ub=up + slack, bounds=list(zip(lo - slack, hi + slack, strict=True)),
                  method="highs")
    return res.status == 0


@st.composite
def boxed_problems(draw):
    m, n = draw(st.integers(1, 6)), draw(st.integers(1, 5))
    A = np.array([[draw(st.sampled_from([0.0, 1.0, -1.0, 0.5])) if draw(st.booleans()) else draw(st.floats(-3, 3))
                   for _ in range(n)] for _ in range(m)])
    lo = np.array([draw(st.floats(-5, 0)) for _ in range(n)])
    hi = lo + np.array([draw(st.floats(0, 5)) for _ in range(n)])
    up = np.array([draw(st.floats(-20, 20)) for _ in range(m)])
    return A, up, lo, hi


@settings(max_examples=300, deadline=None)
@given(boxed_problems())
def test_a_row_out_of_reach_is_a_certificate_and_every_single_such_row_is_found(problem):
    A, up, lo, hi = problem
    s = adapter(A, up, lo, hi)
    out = s.out_of_reach(A)
    if out:  # a certificate: nothing within the box and the check's tolerance meets the rows
        assert not feasible(A, up, lo, hi, MARGIN) and "out of reach" in s.reason
    # complete for single rows: a row that misses its bound by a clear amount over the whole box is found
    low = np.minimum(A * lo, A * hi).sum(axis=1)
    if ((low - up) > 2 * MARGIN * (1 + np.abs(A).sum(axis=1))).any():
        assert out


def test_unbounded_columns_and_slack_problems_are_never_out_of_reach():
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    up = np.array([-100.0, -100.0])
    s = adapter(A, up, np.array([-1.0, -np.inf]), np.array([1.0, np.inf]))
    assert s.out_of_reach(A)  # row 0 over the bounded column: out of reach
    s = adapter(A[1:], up[1:], np.array([-1.0, -np.inf]), np.array([1.0, np.inf]))
    assert not s.out_of_reach(A[1:])  # an unbounded column reaches any bound (0 * inf ignored, no NaN)
    soft = QPSolver(SOLVERS["qp"]["osqp"], np.eye(2), 2, 2, 2, False, 1e6, {}, np.array([1.0, 1, -100, -100]),
                    np.array([-1.0, -1, -np.inf, -np.inf]))
    assert not soft.out_of_reach(A)  # slack reaches every bound


def test_two_sided_rows_are_tested_on_both_sides():
    A = np.array([[1.0, 1.0]])
    s = adapter(A, np.array([np.inf]), -np.ones(2), np.ones(2), equality=True, lower_rows=np.array([3.0]))
    assert s.out_of_reach(A)  # the largest A x over the box is 2 < 3
    s = adapter(A, np.array([np.inf]), -np.ones(2), np.ones(2), equality=True, lower_rows=np.array([1.5]))
    assert not s.out_of_reach(A)


SLOW = [x for x in ("proxqp", "osqp", "clarabel", "piqp") if x in installed_solvers("qp")]


@pytest.mark.parametrize("solver", SLOW)
def test_a_step_with_a_row_out_of_reach_is_decided_without_the_solver_as_on_daqp(solver, monkeypatch):
    # inside the set, braking harder than the bounds allow: the hard QP is infeasible for certain
    box = sf.CartesianBox([-0.1, -1, -1], [0.1, 1, 1], gamma=-50.0)
    state = sf.CartesianState([0.099, 0, 0], velocity=[1.0, 0, 0])
    u_nom = np.array([5.0, 0, 0, 0, 0, 0])
    results = {}
    for name in ("daqp", solver):
        filt = sf.SafetyFilter(box, dt=1e-3, backend=sf.QPBackend(name, u_min=-10.0, u_max=10.0,
                                                                   slack_penalty=1e6), check_braking=False)
        results[name] = filt.step(state, u_nom)
    ref, res = results["daqp"], results[solver]
    assert ref.status == sf.Status.RELAXED  # (ProxQP's slack problem often fails: fallback, documented)
    assert res.status in (sf.Status.RELAXED, sf.Status.FALLBACK) and "cannot brake rows [box.x_max" in res.detail
    np.testing.assert_allclose(res.u, ref.u, atol=1e-4)
    calls = []
    cls = type(sf.SafetyFilter(box, dt=1e-3, backend=sf.QPBackend(solver, u_min=-10.0, u_max=10.0),
                               check_braking=False)._solver.solver)
    original = QPSolver.out_of_reach

    def spy(self, A):
        out = original(self, A)
        calls.append(out)
        return out

    monkeypatch.setattr(QPSolver, "out_of_reach", spy)
    filt = sf.SafetyFilter(box, dt=1e-3, backend=sf.QPBackend(solver, u_min=-10.0, u_max=10.0), check_braking=False)
    res = filt.step(state, u_nom)
    assert calls and calls[0] is True and isinstance(filt._solver.solver, cls)
    assert res.status == sf.Status.FALLBACK and "out of reach within the input bounds" in res.detail


@pytest.mark.parametrize("solver", [s for s in ("osqp",) if s in installed_solvers("qp")])
def test_a_first_order_solver_keeps_stage_one_of_the_priority_and_says_so(solver):
    wedge = sf.HalfSpace(np.array([[1.0, 0.0, 0.0], [-0.9, 0.4359, 0.0]]), [0.0, 0.05], -18.0, name="wedge")
    filt = sf.SafetyFilter(wedge, law=sf.make_law("discrete", dt=1e-3),
                           backend=sf.QPBackend(solver, u_min=-30.0, u_max=30.0), system=sf.CartesianSystem(dt=1e-3),
                           check_braking=False)
    res = filt.step(sf.CartesianState([0.016, -0.005, 0.0], velocity=[-1.35, 0.73, 0.0]),
                    np.array([-33.0, 34.5, 0.0, 0.0, 0.0, 0.0]))
    assert res.status == sf.Status.RECOVERING
    assert "stage 2, the closest to u_nom, is not run on a first-order solver" in res.detail
    assert np.abs(res.u).max() <= 30.0


def test_a_daqp_solution_that_misses_a_row_out_of_reach_is_taken_as_infeasible(monkeypatch):
    # a probe saw daqp return a solution (exit flag 1) on a QP whose row no bounded command reaches: the step said
    # "inaccurate" where every certifying solver says "infeasible". daqp is not asked beforehand (the hot path):
    # its solution is, when it misses its rows.
    from safetyfilter.backends.daqp_adapter import DaqpSolver

    box = sf.CartesianBox([-0.1, -1, -1], [0.1, 1, 1], gamma=-50.0)
    state = sf.CartesianState([0.099, 0, 0], velocity=[1.0, 0, 0])
    u_nom = np.array([5.0, 0, 0, 0, 0, 0])
    expected = sf.SafetyFilter(box, dt=1e-3, backend=sf.QPBackend("proxqp", u_min=-10.0, u_max=10.0),
                               check_braking=False, engine="numpy").step(state, u_nom)
    assert expected.status == sf.Status.FALLBACK
    monkeypatch.setattr(DaqpSolver, "solve", lambda self, A: np.zeros(self.nu))  # "solved": du = 0
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(box, dt=1e-3, backend=sf.QPBackend("daqp", u_min=-10.0, u_max=10.0),
                               check_braking=False, engine=engine)
        res = filt.step(state, u_nom)
        assert res.status == sf.Status.FALLBACK, (engine, res.detail)
        assert "found after daqp returned a solution that misses it" in res.detail
        np.testing.assert_allclose(res.u, expected.u, atol=1e-9)
