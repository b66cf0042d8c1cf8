"""Recovery from outside the set with input bounds: the strict priority of the QP backend brings the violated
rows back as far as the held rows and the bounds allow. A linear program (scipy's HiGHS) is the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import safetyfilter as sf
from safetyfilter.backends.solvers import installed_solvers

T = 1e-3
GAMMA = -18.0
TOL = 1e-6
QP_SOLVERS = [s for s in installed_solvers("qp") if s != "scs"]  # scs: too slow to converge this tightly
PRIORITY = "the violated rows brought back as far as the held rows and the input bounds allow"


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def wedge() -> sf.HalfSpace:
    """The issue's two-plane wedge: normals [1, 0, 0] and [-0.9, 0.4359, 0] normalized, offsets 0 and 0.05."""
    return sf.HalfSpace(np.array([[1.0, 0.0, 0.0], [-0.9, 0.4359, 0.0]]), [0.0, 0.05], GAMMA, name="wedge")


def law_rows(filt: sf.SafetyFilter, law, state, u_nom):
    """The rows at ``state``, and the law's own verdict on them: violated rows and every row's bound (its
    guard on inactive rows, ``LawResult.fill_bound``), recomputed here through the public API."""
    rows = filt.constraints.evaluate_state(filt.system, state)
    z_nom = rows.A @ u_nom + rows.b
    m = rows.h.shape[0]
    out = law.bind(np.full(m, GAMMA), np.full(m, 2), dt=T).evaluate(rows.h, rows.hdot, z_nom)
    return rows, out.violated.copy(), out.fill_bound().copy()


def lp(rows, violated, bound, lo, hi, cost=None, cap=None):
    """A command within ``[lo, hi]`` that meets every held row's bound (and ``z_v <= cap_v`` on the violated
    rows if ``cap``), minimizing ``cost @ u``; ``None`` if there is none."""
    A, b = rows.A, rows.b
    held = ~violated & np.isfinite(bound)
    A_ub, b_ub = [A[held]], [bound[held] - b[held]]
    if cap is not None:
        A_ub.append(A[violated])
        b_ub.append(cap - b[violated])
    res = linprog(np.zeros(A.shape[1]) if cost is None else cost, A_ub=np.vstack(A_ub),
                  b_ub=np.concatenate(b_ub), bounds=list(zip(lo, hi, strict=True)), method="highs")
    return res.x if res.status == 0 else None


def bounded_filter(constraints, solver, lo, hi):
    # check_braking=False: bounds below |gamma| are part of the draw (the held rows may then be out of reach)
    law = sf.make_law("discrete", dt=T)
    filt = sf.SafetyFilter(constraints, law=law, backend=sf.backend(f"qp:{solver}", u_min=lo, u_max=hi),
                           system=sf.CartesianSystem(dt=T), check_braking=False)
    return filt, law


# ----------------------------------------------------------------------------------------- the wedge

@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_the_wedge_brings_the_violated_row_back_as_far_as_the_held_row_and_bounds_allow(solver):
    # 16 mm past the first plane, moving back at 1.35 m/s and towards the second plane, pushed outward: the
    # hard QP is infeasible (the violated row's bound -200 is out of reach of +-30). Before the fix the violated
    # row's correction was clipped and the held row solved from there: z = +16.8 (accelerating outward) where
    # u = (-1.25, -30) holds the second plane and gives z = -1.25.
    filt, law = bounded_filter([wedge()], solver, -30.0, 30.0)
    state = sf.CartesianState([0.016, -0.005, 0.0], velocity=[-1.35, 0.73, 0.0])
    u_nom = np.array([-33.0, 34.5, 0.0, 0.0, 0.0, 0.0])
    res = filt.step(state, u_nom)
    rows, violated, bound = law_rows(filt, law, state, u_nom)
    assert violated.tolist() == [True, False] and res.status == sf.Status.RECOVERING
    z = rows.A @ res.u + rows.b
    best = lp(rows, violated, bound, np.full(6, -30.0), np.full(6, 30.0), cost=rows.A[0])  # the fastest return
    assert best is not None and rows.A[0] @ best + rows.b[0] < -1.0
    assert z[0] <= rows.A[0] @ best + rows.b[0] + TOL * (1 + abs(bound[0]))  # (stage 2's margin: 1e-7 relative)
    assert z[1] <= bound[1] + TOL and np.abs(res.u).max() <= 30.0  # the held row and the bounds
    np.testing.assert_allclose(res.slack, [z[0] - bound[0], 0.0], atol=1e-6)
    assert PRIORITY in res.detail


# ------------------------------------------------------------------------------------- random polytopes

vectors = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v[:2]) > 0.2)


@st.composite
def outside_polytopes(draw):
    """2-6 half-spaces (normals in the plane: 2 inputs, or in space: 3), a state past the first by up to 5 cm
    and within 2 cm of the second (so the second, held, row may bind against the first's return), a velocity
    and a nominal command in any direction (up to 2 m/s, 80 m/s^2), and input bounds 5..60 per input."""
    planar = draw(st.booleans())
    k = draw(st.integers(2, 6))
    normals = np.array([draw(vectors) for _ in range(k)])
    if planar:
        normals[:, 2] = 0.0
    normals = np.array([unit(n) for n in normals])
    assume(abs(normals[0] @ normals[1]) < 0.99)  # the two rows meet
    offsets = np.array([draw(st.floats(0.0, 0.1)) for _ in range(k)])
    h = np.array([draw(st.floats(1e-4, 0.05)), -draw(st.floats(0.0, 0.02))])
    p = np.linalg.lstsq(normals[:2], offsets[:2] + h, rcond=None)[0]  # h_0 = h[0] > 0, h_1 = h[1] <= 0
    v = unit(draw(vectors)) * draw(st.floats(0.0, 2.0))
    push = unit(draw(vectors)) * draw(st.floats(0.0, 80.0))
    if planar:
        p[2] = v[2] = push[2] = 0.0
    hi = np.array([draw(st.floats(5.0, 60.0)) for _ in range(3)] + [60.0] * 3)
    lo = -np.array([draw(st.floats(5.0, 60.0)) for _ in range(3)] + [60.0] * 3)
    return normals, offsets, sf.CartesianState(p, velocity=v), np.concatenate([push, np.zeros(3)]), lo, hi


def check_recovering_step(solver, sample):
    """On a recovering step: if a command within the bounds meets the held rows and makes every violated
    row's z <= 0, no violated row accelerates outward beyond its own bound (z_v <= max(bound_v, 0)); with one
    violated row, z_v is as low as the held rows and the bounds allow (or within the row's bound)."""
    normals, offsets, state, u_nom, lo, hi = sample
    filt, law = bounded_filter([sf.HalfSpace(normals, offsets, GAMMA, name="p")], solver, lo, hi)
    res = filt.step(state, u_nom)
    rows, violated, bound = law_rows(filt, law, state, u_nom)
    assume(violated.any())
    if res.status != sf.Status.RECOVERING:
        assert res.status in (sf.Status.FALLBACK, sf.Status.INACCURATE, sf.Status.RELAXED) and res.detail
        # a failure only where the held rows themselves cannot be met within the bounds
        assert lp(rows, violated, bound, lo, hi) is None or res.status == sf.Status.INACCURATE
        return
    z = rows.A @ res.u + rows.b
    assert np.all(res.u <= hi + 1e-9) and np.all(res.u >= lo - 1e-9)
    held = ~violated & np.isfinite(bound)
    assert np.all(z[held] <= bound[held] + TOL * (1 + np.abs(bound[held])))
    zv, bv = z[violated], bound[violated]
    scale = 1 + np.abs(bv)
    if lp(rows, violated, bound, lo, hi, cap=np.zeros(violated.sum())) is not None:
        assert np.all(zv <= np.maximum(bv, 0.0) + TOL * scale), (zv, bv, res.detail)
    if violated.sum() == 1:
        (i,) = np.flatnonzero(violated)
        best = lp(rows, violated, bound, lo, hi, cost=rows.A[i])
        z_best = rows.A[i] @ best + rows.b[i]
        assert zv[0] <= max(z_best, bv[0]) + TOL * scale[0], (zv, z_best, bv, res.detail)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(outside_polytopes())
def test_no_recovering_step_leaves_a_violated_row_accelerating_outward_where_a_command_brings_it_back(sample):
    check_recovering_step("daqp", sample)


@pytest.mark.parametrize("solver", [s for s in QP_SOLVERS if s != "daqp"])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(sample=outside_polytopes())
def test_every_solver_brings_the_violated_rows_back(solver, sample):
    check_recovering_step(solver, sample)


def test_a_large_set_recovers_as_its_near_rows_alone_do():
    # more than 32 rows: the QP holds a block of the rows that have a bound; the two stages run on that block
    far = np.random.default_rng(1).normal(size=(38, 3))
    planes = sf.HalfSpace(far, np.full(38, 5.0) * np.linalg.norm(far, axis=1), GAMMA, name="far")
    state = sf.CartesianState([0.016, -0.005, 0.0], velocity=[-1.35, 0.73, 0.0])
    u_nom = np.array([-33.0, 34.5, 0.0, 0.0, 0.0, 0.0])
    small, law = bounded_filter([wedge()], "daqp", -30.0, 30.0)
    large, _ = bounded_filter([wedge(), planes], "daqp", -30.0, 30.0)
    res_small, res_large = small.step(state, u_nom), large.step(state, u_nom)
    assert res_large.status == sf.Status.RECOVERING
    rows, violated, bound = law_rows(small, law, state, u_nom)
    best = lp(rows, violated, bound, np.full(6, -30.0), np.full(6, 30.0), cost=rows.A[0])
    assert rows.A[0] @ res_large.u <= rows.A[0] @ best + TOL * (1 + abs(bound[0]))
    np.testing.assert_allclose(res_large.u, res_small.u, atol=1e-9)
    assert PRIORITY in res_large.detail


def test_highs_returns_on_a_recovering_step_it_used_to_cycle_on():
    """HiGHS's QP solver cycled for minutes on this step's stage-1 problem (found by a probe): its iteration and
    time limits make it return, and the step says which stage found no solution."""
    pytest.importorskip("highspy")
    normals = np.array([[0.928, 0.373, 0], [0.897, 0.442, 0], [0.847, 0.531, 0]])
    rows = sf.HalfSpace(normal=normals, offset=[0.238, 0.185, 0.132], gamma=[-10.29, -22.42, -18.66])
    ub = np.array([12.4, 27.2, 16.2, 19.4, 46.3, 20.4])
    filt = sf.SafetyFilter(rows, dt=1e-3, backend=sf.QPBackend("highs", u_min=-ub, u_max=ub, slack_penalty=1e6),
                           check_braking=False)
    res = filt.step(sf.CartesianState(position=[0.5176, 0.4027, 0], velocity=[-3.778, -0.3495, 0]),
                    np.array([4.27, 4.35, 0, 0, 0, 0]))
    assert res.status in (sf.Status.RECOVERING, sf.Status.RELAXED, sf.Status.FALLBACK)
    assert res.detail and np.isfinite(res.u).all() and (np.abs(res.u) <= ub + 1e-9).all()


SOLVE_ERRORS = [  # (normals, position): stage 1 stopped HiGHS with kSolveError (the second: after the first fix)
    ([[0.6246950475544243, 0.6246950475544243, 0.4685212856658182], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0],
      [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], [0.04201562118716424, -0.015625000000000014, 0.031511715890373174]),
    ([[0.7280815819773799, 0.6131213321914779, 0.30656066609573895], [1.0, 0.0, 0.0],
      [0.0, 0.7281850612831526, 0.6853805632814891], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]],
     [-0.015624999999999997, 0.05561871359593716, 0.02780935679796858]),
]


@pytest.mark.parametrize("case", range(len(SOLVE_ERRORS)))
def test_highs_recovers_where_its_unregularized_qp_stops_with_a_solve_error(case):
    """Stage 1 of these steps (copies of one plane, a nearly flat Hessian) stops HiGHS with ``kSolveError``
    under the accurate settings (regularization 0, tolerances 1e-10); found by the random polytopes in CI. The
    adapter runs it again with HiGHS's defaults: the step recovers as on every other solver."""
    pytest.importorskip("highspy")
    normals = np.array(SOLVE_ERRORS[case][0])
    state = sf.CartesianState(SOLVE_ERRORS[case][1])
    lo = np.array([-5.0] * 3 + [-60.0] * 3)
    sample = (normals, np.zeros(5), state, np.zeros(6), lo, -lo)
    check_recovering_step("highs", sample)
    filt, _ = bounded_filter([sf.HalfSpace(normals, np.zeros(5), GAMMA, name="p")], "highs", lo, -lo)
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.RECOVERING, res.detail
    h = filt._solver._rec.solver._h
    assert h.getOptionValue("qp_regularization_value")[1] == 0.0  # the retry put the accurate settings back
    assert h.getOptionValue("primal_feasibility_tolerance")[1] == 1e-10
