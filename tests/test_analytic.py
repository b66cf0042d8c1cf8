import numpy as np

import safetyfilter as sf
from safetyfilter.backends import Problem
from safetyfilter.laws import LawResult


def problem(A, z_nom, z, active, u_nom=None):
    m, nu = A.shape
    u_nom = np.zeros(nu) if u_nom is None else u_nom
    law = LawResult.empty(m)
    law.active[:] = active
    law.z[:] = z
    law.binding[:] = active & (z != z_nom)
    law.any_binding = bool(law.binding.any())
    b = z_nom - A @ u_nom
    return Problem(u_nom, A, b, z_nom, law)


def test_eq_14_sets_every_active_row_to_its_target(rng):
    for k in range(1, 7):
        A = rng.normal(size=(8, 6))
        u_nom = rng.normal(size=6)
        z_nom = A @ u_nom + rng.normal(size=8)
        active = np.zeros(8, bool)
        active[rng.choice(8, k, replace=False)] = True
        z = np.where(active, z_nom - rng.uniform(0.1, 1, 8), z_nom)
        prob = problem(A, z_nom, z, active, u_nom)
        solver = sf.AnalyticBackend().bind(8, 6)
        assert solver.solve(prob) == sf.Status.CORRECTED
        np.testing.assert_allclose(A[active] @ solver.u + prob.b[active], z[active], atol=1e-10)
        # and it is the minimum-norm correction: u - u_nom in the row space of A_K
        A_K = A[active]
        du = solver.u - u_nom
        np.testing.assert_allclose(A_K.T @ np.linalg.lstsq(A_K.T, du, rcond=None)[0], du, atol=1e-10)


def test_no_binding_row_returns_nominal_even_when_overconstrained(rng):
    A = rng.normal(size=(9, 6))
    z_nom = rng.normal(size=9)
    solver = sf.AnalyticBackend().bind(9, 6)
    assert solver.solve(problem(A, z_nom, z_nom, np.ones(9, bool))) == sf.Status.OK
    np.testing.assert_array_equal(solver.u, 0.0)


def test_more_active_rows_than_inputs_is_overconstrained_and_finite(rng):
    A = rng.normal(size=(4, 3))
    z_nom = np.zeros(4)
    z = -np.ones(4)
    solver = sf.AnalyticBackend().bind(4, 3)
    assert solver.solve(problem(A, z_nom, z, np.ones(4, bool))) == sf.Status.OVERCONSTRAINED
    assert np.isfinite(solver.u).all()
    np.testing.assert_allclose(solver.u, np.linalg.lstsq(A, z, rcond=None)[0], atol=1e-12)


def test_rank_deficient_rows_are_overconstrained():
    A = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0], [0, 0, 0]])
    solver = sf.AnalyticBackend().bind(3, 3)
    status = solver.solve(problem(A[:3], np.zeros(3), np.array([-1.0, -1.0, 1.0]), np.ones(3, bool)))
    assert status == sf.Status.OVERCONSTRAINED
    np.testing.assert_allclose(solver.u, np.linalg.pinv(A[:3]) @ [-1.0, -1.0, 1.0], atol=1e-12)
    solver = sf.AnalyticBackend().bind(1, 3)
    assert solver.solve(problem(A[3:], np.zeros(1), -np.ones(1), np.ones(1, bool))) == sf.Status.OVERCONSTRAINED
    np.testing.assert_array_equal(solver.u, 0.0)


def test_parallel_rows_keep_the_tightest(rng):
    """A joint's position and velocity rows share the direction e_i: redundant, not overconstrained."""
    A = np.array([[1.0, 0, 0], [2.0, 0, 0], [0, 1.0, 0]])
    solver = sf.AnalyticBackend().bind(3, 3)
    # consistent targets: both met exactly; inconsistent: the tighter one binds, the other is met as <=
    for z, expect in (([-1.0, -2.0, 0.5], [-1.0, 0.5, 0]), ([-1.0, -6.0, 0.5], [-3.0, 0.5, 0])):
        prob = problem(A, np.zeros(3), np.array(z), np.ones(3, bool))
        assert solver.solve(prob) == sf.Status.CORRECTED
        np.testing.assert_allclose(solver.u, expect, atol=1e-12)
        assert (A @ solver.u <= np.array(z) + 1e-12).all()
    # opposite directions (x <= -1 and x >= 1) cannot both hold: still overconstrained, finite
    B = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    solver = sf.AnalyticBackend().bind(2, 3)
    assert solver.solve(problem(B, np.zeros(2), np.array([-1.0, -1.0]), np.ones(2, bool))) == \
        sf.Status.OVERCONSTRAINED
    assert np.isfinite(solver.u).all()
    # more rows than inputs, but only three directions: corrected
    C = np.vstack([A, 3.0 * A[2]])
    solver = sf.AnalyticBackend().bind(4, 3)
    z = np.array([-1.0, -6.0, 0.5, 3.0])
    assert solver.solve(problem(C, np.zeros(4), z, np.ones(4, bool))) == sf.Status.CORRECTED
    assert (C @ solver.u <= z + 1e-12).all()


def test_a_corrected_step_of_the_active_set_loop_carries_no_detail():
    # a first round of (14) over too many nearly parallel rows is a least-squares one (its detail says so);
    # the round that then meets every row is corrected, and the earlier round's text must not stay behind
    box = sf.CartesianBox(lower=[-0.1] * 3, upper=[0.1] * 3, gamma=-10.0)
    rng = np.random.default_rng(5)
    normals = np.array([np.array([1.0, 0, 0]) + 1e-7 * rng.normal(size=3) for _ in range(3)]
                       + [[1, 1e-10, 0], [1, 0, 1e-12]])
    planes = sf.HalfSpace(normals, [0.1, 0.1, 0.1000001, 0.1, 0.1], gamma=-10.0, name="par")
    filt = sf.SafetyFilter(sf.ConstraintSet([box, planes]), sf.make_law("discrete", dt=1e-3))
    state = sf.CartesianState([0.0990723869579114, -0.08303774082280141, -0.09929623299708101],
                              velocity=[0.3600229060787783, 0.3348263938196334, -0.22937275792269757])
    u_nom = np.array([623.4463619281919, -3670.810733554241, 876.1876323106545, -3111.509279837468,
                      -3072.118324547273, 1951.5267824071536])
    res = filt.step(state, u_nom)
    assert res.status is sf.Status.CORRECTED and res.detail is None
    rows = filt.constraints.evaluate_state(filt.system, state)
    assert ((rows.A @ res.u + rows.b - res.zhat)[res.active] <= 1e-6).all()

