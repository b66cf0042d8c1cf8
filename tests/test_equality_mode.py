"""``QPBackend(mode="equality")`` on every solver: the active rows are equalities, the guards of the other rows
inequalities. Clarabel and the qpsolvers route (SCS) once made every row with a bound an equality, so a step with
an active row and a guard on the opposite face was called infeasible (found by a probe); daqp is the reference."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.backends.solvers import installed_solvers

T = 1e-3
# piqp: an interior-point method on rows whose two bounds are equal; it calls some such steps infeasible
# (documented in docs/backends.md), so it is not held to daqp here
SOLVERS = [s for s in ("proxqp", "osqp", "clarabel", "highs", "scs") if s in installed_solvers("qp")]


def box() -> sf.CartesianBox:
    return sf.CartesianBox(lower=[0.0, 0.0, -np.inf], upper=[0.70, 0.7, np.inf], gamma=-18.0)


corner_states = st.tuples(st.floats(0.6, 0.7), st.floats(0.6, 0.7), st.floats(-0.5, 1.5), st.floats(-0.5, 1.5),
                          st.lists(st.floats(-50, 50), min_size=6, max_size=6), st.booleans())


@pytest.mark.parametrize("solver", SOLVERS)
@settings(max_examples=30, deadline=None)
@given(corner_states)
def test_equality_mode_solves_what_daqp_solves(solver, sample):
    # near the upper corner, moving out: the x_max / y_max rows active (equalities), x_min / y_min guarded
    x, y, vx, vy, u_nom, bounds = sample
    kw = {"u_min": -200.0, "u_max": 200.0} if bounds else {}
    state = sf.CartesianState([x, y, 0.0], velocity=[vx, vy, 0.0])
    results = {}
    for name in ("daqp", solver):
        filt = sf.SafetyFilter(box(), sf.ChatteringReduction(dt=T), backend=sf.QPBackend(name, mode="equality", **kw))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (SCS warns on its own accuracy; the backend checks the solution)
            results[name] = filt.step(state, np.array(u_nom))
    ref, res = results["daqp"], results[solver]
    assert res.status == ref.status, (res.detail, ref.detail)
    np.testing.assert_allclose(res.u, ref.u, atol=1e-4 * (1 + np.abs(ref.u).max()))


@pytest.mark.parametrize("solver", [s for s in ("clarabel",) if s in installed_solvers("qp")])
def test_a_change_of_the_active_rows_rebuilds_clarabel_with_the_new_cones(solver):
    filt = sf.SafetyFilter(box(), sf.ChatteringReduction(dt=T), backend=sf.QPBackend(solver, mode="equality"))
    ref = sf.SafetyFilter(box(), sf.ChatteringReduction(dt=T), backend=sf.QPBackend("daqp", mode="equality"))
    # one row active, then two, then one again: the number of equality rows changes between the steps
    for p, v in (([0.69, 0.3, 0], [1.0, 0, 0]), ([0.69, 0.69, 0], [1.0, 1.0, 0]), ([0.3, 0.69, 0], [0, 1.0, 0])):
        state, u_nom = sf.CartesianState(p, velocity=v), np.array([5.0, 5.0, 0, 0, 0, 0])
        a, b = filt.step(state, u_nom), ref.step(state, u_nom)
        assert a.status == b.status == sf.Status.CORRECTED
        np.testing.assert_allclose(a.u, b.u, atol=1e-6)
