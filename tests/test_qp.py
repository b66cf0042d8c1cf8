"""QP backends: the problem they solve, agreement across solvers, statuses, fallback, registry."""

import sys
import warnings

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter.backends import Problem
from safetyfilter.backends.solvers import SOLVERS, installed_solvers
from safetyfilter.laws import LawResult
from tests.conftest import rotation_about

QP_SOLVERS = installed_solvers("qp")
CVXPY_SOLVERS = installed_solvers("cvxpy")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers and cvxpy warn on every failed solve; statuses say it here
        yield


def paper_exp():
    box = sf.CartesianBox(lower=[0.57, 0.13, -0.5], upper=[0.7, 0.4, -0.35], gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    return sf.ConstraintSet([box, cone])


def sample_state(rng) -> sf.CartesianState:
    """Near or at the box faces and the cone's bound, with random velocities: many active, binding rows."""
    lo, hi = np.array([0.57, 0.13, -0.5]), np.array([0.7, 0.4, -0.35])
    p = rng.uniform(lo, hi)
    for ax in rng.choice(3, rng.integers(0, 4), replace=False):
        p[ax] = (lo if rng.random() < 0.5 else hi)[ax] + rng.normal(0, 0.003)
    tilt = np.array([np.cos(phi := rng.uniform(0, 2 * np.pi)), 0.0, np.sin(phi)])
    q = rotation_about(tilt, np.deg2rad(rng.uniform(0, 10)))
    return sf.CartesianState(p, q, rng.normal(0, 0.4, 3), rng.normal(0, 0.5, 3))


def random_problem(rng, m=8, nu=6, feasible=True):
    """A problem as the filter hands it to a backend: random rows and active set, bounds on z below z_nom.

    ``feasible``: the bounds hold at some ``u`` with ``|u| <= 10`` (so any input bound >= 10 keeps it
    feasible); otherwise they are drawn freely and may contradict each other or the input bounds.
    """
    A = rng.normal(size=(m, nu)) * rng.uniform(0.2, 3.0, (m, 1))
    u_nom = rng.normal(size=nu) * 3
    b = rng.normal(size=m)
    z_nom = A @ u_nom + b
    law = LawResult.empty(m)
    law.active[:] = rng.random(m) < 0.6
    if feasible:
        zhat = A @ rng.uniform(-10, 10, nu) + b + rng.uniform(0, 3, m)
    else:
        zhat = z_nom - rng.uniform(-5, 20, m)
    law.zhat[:] = np.where(law.active, zhat, np.inf)
    np.minimum(z_nom, law.zhat, out=law.z)
    law.binding[:] = law.zhat < z_nom
    law.any_binding = bool(law.binding.any())
    return Problem(u_nom, A, b, z_nom, law)


def solve(backend, prob):
    m, nu = prob.A.shape
    bound = backend.bind(m, nu)
    return bound.solve(prob), bound


def kkt_residual(prob, u, W=None, u_min=None, u_max=None):
    """Stationarity and sign of the multipliers of the inequality QP at u (by least squares on the active set)."""
    nu = u.shape[0]
    W = np.eye(nu) if W is None else W
    du = u - prob.u_nom
    G = [prob.A[prob.law.active]]
    r = [prob.law.zhat[prob.law.active] - prob.z_nom[prob.law.active]]
    if u_max is not None:
        G += [np.eye(nu), -np.eye(nu)]
        r += [u_max - prob.u_nom, prob.u_nom - u_min]
    G, r = np.vstack(G), np.concatenate(r)
    slack = G @ du - r
    act = slack > -1e-7
    lam = np.linalg.lstsq(G[act].T, -W @ du, rcond=None)[0] if act.any() else np.zeros(0)
    stationarity = np.abs(W @ du + G[act].T @ lam).max()
    return max(slack.max(), 0.0), stationarity, lam.min() if lam.size else 0.0


# ---------------------------------------------------------------------------------------------- equality = (14)

@pytest.mark.parametrize("law", [sf.InvarianceLaw(), sf.ChatteringReduction(dt=1e-3)], ids=["conventional", "reduced"])
def test_equality_mode_without_bounds_reproduces_the_analytic_backend(rng, law):
    analytic = sf.SafetyFilter(paper_exp(), law=law, backend=sf.AnalyticBackend())
    qp = sf.SafetyFilter(paper_exp(), law=law, backend=sf.QPBackend(mode="equality"))
    corrected = 0
    for _ in range(400):
        state, u_nom = sample_state(rng), rng.normal(0, 5, 6)
        ra, rq = analytic.step(state, u_nom), qp.step(state, u_nom)
        assert ra.status in (sf.Status.OK, sf.Status.CORRECTED, sf.Status.RECOVERING)  # some samples are outside
        assert rq.status == ra.status
        np.testing.assert_allclose(rq.u, ra.u, rtol=0, atol=1e-9)
        corrected += ra.status != sf.Status.OK
    assert corrected > 100  # the sampler makes rows bind: the comparison is not vacuous


def test_equality_mode_overconstrained_falls_back_to_the_analytic_correction():
    # two parallel half-spaces asking for different accelerations along x: no u meets both as equalities;
    # the analytic backend keeps the tighter one (the other then holds as an inequality)
    planes = sf.HalfSpace(normal=[[1, 0, 0], [1, 0, 0]], offset=[0.7, 0.7005], gamma=[-18.0, -5.0])
    state = sf.CartesianState([0.699, 0, 0], velocity=[0.5, 0, 0])
    res = sf.SafetyFilter(planes, law=sf.InvarianceLaw(),
                          backend=sf.QPBackend(mode="equality")).step(state, np.zeros(6))
    ref = sf.SafetyFilter(planes, law=sf.InvarianceLaw(), backend=sf.AnalyticBackend()).step(state, np.zeros(6))
    assert ref.status == sf.Status.CORRECTED and res.status == sf.Status.FALLBACK
    np.testing.assert_allclose(res.u, ref.u, atol=1e-12)
    # three dependent, non-parallel rows (x, y and x + y) with inconsistent targets: least squares
    planes = sf.HalfSpace(normal=[[1, 0, 0], [0, 1, 0], [1, 1, 0]], offset=[0.7, 0.7, 1.4],
                          gamma=[-18.0, -5.0, -30.0])
    state = sf.CartesianState([0.699, 0.699, 0], velocity=[0.5, 0.5, 0])
    res = sf.SafetyFilter(planes, law=sf.InvarianceLaw(),
                          backend=sf.QPBackend(mode="equality")).step(state, np.zeros(6))
    ref = sf.SafetyFilter(planes, law=sf.InvarianceLaw(), backend=sf.AnalyticBackend()).step(state, np.zeros(6))
    assert ref.active.all() and ref.status == sf.Status.OVERCONSTRAINED and res.status == sf.Status.FALLBACK
    np.testing.assert_allclose(res.u, ref.u, atol=1e-12)


def test_equality_mode_with_bounds(rng):
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0])
    u_nom = np.array([0.0, 3.0, 0, 0, 0, 0])
    ref = sf.SafetyFilter(box, law=sf.InvarianceLaw()).step(state, u_nom).copy()
    loose = sf.SafetyFilter(box, law=sf.InvarianceLaw(),
                            backend=sf.QPBackend(mode="equality", u_min=-100.0)).step(state, u_nom)
    assert loose.status == sf.Status.CORRECTED
    np.testing.assert_allclose(loose.u, ref.u, atol=1e-9)
    # u_max = 1 on y: the nominal 3 is clipped, x still meets its target exactly
    capped = sf.SafetyFilter(box, law=sf.InvarianceLaw(),
                             backend=sf.QPBackend(mode="equality", u_max=[100, 1, 100, 100, 100, 100]))
    res = capped.step(state, u_nom)
    assert res.status == sf.Status.CORRECTED
    np.testing.assert_allclose(res.u, [ref.u[0], 1, 0, 0, 0, 0], atol=1e-9)
    # the target needs u_x = ref.u[0] < -18; u_min = -5 makes it infeasible: (14) clipped, status fallback
    tight = sf.SafetyFilter(box, law=sf.InvarianceLaw(), backend=sf.QPBackend(mode="equality", u_min=-5.0),
                            check_braking=False).step(state, u_nom)  # too tight on purpose
    assert tight.status == sf.Status.FALLBACK
    np.testing.assert_allclose(tight.u, np.maximum(ref.u, -5.0))


# -------------------------------------------------------------------------------- inequality: solvers agree

@pytest.fixture(scope="module")
def random_problems():
    rng = np.random.default_rng(2024)
    return [random_problem(rng, m=int(rng.integers(2, 11))) for _ in range(40)]


@pytest.fixture(scope="module")
def daqp_solutions(random_problems):
    out = []
    for prob in random_problems:
        status, bound = solve(sf.QPBackend("daqp", u_min=-40, u_max=40), prob)
        out.append((status, bound.u.copy()))
    return out


def test_daqp_meets_the_kkt_conditions(random_problems, daqp_solutions):
    statuses = [s for s, _ in daqp_solutions]
    assert statuses.count(sf.Status.CORRECTED) >= 30 and sf.Status.OK in statuses
    lim = np.full(6, 40.0)
    for prob, (_, u) in zip(random_problems, daqp_solutions, strict=True):
        violation, stationarity, lam_min = kkt_residual(prob, u, u_min=-lim, u_max=lim)
        assert violation <= 1e-9 and stationarity <= 1e-8 and lam_min >= -1e-8


@pytest.mark.parametrize("solver", [s for s in QP_SOLVERS if s != "daqp"])
def test_every_installed_solver_agrees_with_daqp(solver, random_problems, daqp_solutions):
    backend = sf.QPBackend(solver, u_min=-40, u_max=40)
    for prob, (status, u) in zip(random_problems, daqp_solutions, strict=True):
        got, bound = solve(backend, prob)
        assert got == status, bound.detail
        np.testing.assert_allclose(bound.u, u, rtol=0, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("solver", [s for s in ("clarabel", "osqp") if s in CVXPY_SOLVERS])
def test_cvxpy_reference_agrees_with_daqp(solver, random_problems, daqp_solutions):
    backend = sf.CvxpyBackend(solver, u_min=-40, u_max=40)
    for prob, (status, u) in list(zip(random_problems, daqp_solutions, strict=True))[:15]:
        got, bound = solve(backend, prob)
        assert got == status, bound.detail
        np.testing.assert_allclose(bound.u, u, rtol=0, atol=1e-6)


def test_weighted_problem_meets_kkt(rng):
    W = np.diag([1.0, 4.0, 9.0, 1.0, 1.0, 0.25])
    backend = sf.QPBackend(weight=np.diag(W))
    for _ in range(20):
        prob = random_problem(rng)
        status, bound = solve(backend, prob)
        if status == sf.Status.CORRECTED:
            violation, stationarity, lam_min = kkt_residual(prob, bound.u, W=W)
            assert violation <= 1e-9 and stationarity <= 1e-8 and lam_min >= -1e-8


@pytest.mark.parametrize("solver", [s for s in ("daqp", "proxqp") if s in QP_SOLVERS])
def test_persistent_solvers_stay_exact_along_a_sequence(solver, rng):
    # rows switch between active and inactive step to step: a warm start must not keep a row that has lost
    # its bound (daqp 0.11 with inf bounds returns NaN or a wrong point there; see daqp_adapter)
    bound = sf.QPBackend(solver, u_min=-30, u_max=30).bind(7, 6)
    for _ in range(300):
        prob = random_problem(rng, m=7)
        status = bound.solve(prob)
        fresh = sf.QPBackend("quadprog" if "quadprog" in QP_SOLVERS else "daqp", u_min=-30, u_max=30).bind(7, 6)
        assert fresh.solve(prob) == status
        np.testing.assert_allclose(bound.u, fresh.u, rtol=0, atol=1e-6)


@pytest.mark.parametrize("m", [40, 200])
def test_large_row_sets_are_compacted_and_stay_exact(rng, m):
    # more rows than COMPACT_ABOVE; at m = 200 up to ~120 have a bound, so the compact block must grow
    backend = sf.QPBackend("daqp", u_min=-40, u_max=40, slack_penalty=1e6)
    bound = backend.bind(m, 6)
    assert bound.compact and bound.rows == 32
    for _ in range(20):
        prob = random_problem(rng, m=m)
        status = bound.solve(prob)
        assert status == sf.Status.CORRECTED, bound.detail
        violation, stationarity, lam_min = kkt_residual(prob, bound.u, u_min=np.full(6, -40.0),
                                                        u_max=np.full(6, 40.0))
        assert violation <= 1e-9 and stationarity <= 1e-7 and lam_min >= -1e-8
    assert bound.rows >= prob.law.active.sum() or m == 40
    # relaxed with compaction: the slack lands on the right rows
    prob = random_problem(rng, m=m, feasible=False)
    small = sf.QPBackend("daqp", u_min=-2, u_max=2, slack_penalty=1e6).bind(m, 6)
    status = small.solve(prob)
    assert status == sf.Status.RELAXED
    z = prob.A @ small.u + prob.b
    np.testing.assert_allclose(small.slack, np.where(prob.law.active, np.maximum(z - prob.law.zhat, 0), 0),
                               atol=1e-9)


# ------------------------------------------------------------------------------------- statuses and shapes

def wedge():
    """A pyramid apex at x = 0.7: four planes tilted 30 degrees from +x, all active when moving along +x."""
    c, s = np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))
    normals = [[c, s, 0], [c, -s, 0], [c, 0, s], [c, 0, -s]]
    return sf.HalfSpace(normal=normals, offset=np.full(4, 0.7 * c), gamma=-18.0, name="apex")


def test_more_active_rows_than_translational_inputs_is_solved_by_the_qp():
    state = sf.CartesianState([0.69, 0, 0], velocity=[1.0, 0, 0])
    u_nom = np.array([5.0, 0, 0, 0, 0, 0])
    ref = sf.SafetyFilter(wedge(), law=sf.InvarianceLaw(), backend=sf.AnalyticBackend()).step(state, u_nom).copy()
    assert ref.active.sum() == 4 and ref.status == sf.Status.OVERCONSTRAINED
    for solver in QP_SOLVERS:
        filt = sf.SafetyFilter(wedge(), law=sf.InvarianceLaw(), backend=sf.QPBackend(solver))
        res = filt.step(state, u_nom).copy()
        assert res.status == sf.Status.CORRECTED, solver
        z = filt.step(state, res.u).z_nom  # the realized pseudo input A u + b: the command, fed back as nominal
        assert (z[res.active] <= res.zhat[res.active] + 1e-6).all()
        np.testing.assert_allclose(res.u[1:], 0.0, atol=1e-6)  # symmetric apex: brake straight back
        assert res.u[0] < ref.u[0] + 1e-6  # the least squares of (14) does not brake enough


def test_rank_deficient_rows_are_fine_for_the_qp():
    twin = sf.HalfSpace(normal=[[1, 0, 0], [2, 0, 0]], offset=[0.7, 1.4], gamma=-18.0)
    state = sf.CartesianState([0.69, 0, 0], velocity=[1.0, 0, 0])
    res = sf.SafetyFilter(twin, law=sf.InvarianceLaw(), backend=sf.QPBackend()).step(state, np.zeros(6))
    assert res.status == sf.Status.CORRECTED and res.active.all()
    assert res.u[0] == pytest.approx(-18.0, abs=1e-9)


def test_no_binding_row_returns_nominal_without_calling_the_solver():
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=sf.QPBackend())

    def boom(A):
        raise AssertionError("the solver must not be called")

    filt.bound_backend.solver.solve = boom
    res = filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.ones(6))
    assert res.status == sf.Status.OK and (res.u == 1.0).all()


def test_nominal_outside_the_bounds_is_clipped_even_with_no_active_row():
    # bounds tighter than the rows' gamma: only the clipping matters here, so the braking check is off
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(),
                           backend=sf.QPBackend(u_min=-2.0, u_max=[2, 2, 2, 1, 1, 1]),
                           check_braking=False)
    res = filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.array([5.0, -5, 0, 3, 0, 0]))
    assert not res.active.any() and res.status == sf.Status.CORRECTED
    np.testing.assert_allclose(res.u, [2, -2, 0, 1, 0, 0], atol=1e-9)


def fast_approach(**options):
    """x_max at 0.7, 1 cm away at 1 m/s: braking at gamma = -18 needs |u_x| >= 18; the bound allows 5."""
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    filt = sf.SafetyFilter(box, law=sf.InvarianceLaw(), backend=sf.QPBackend(u_min=-5, u_max=5, **options),
                           check_braking=False)
    return filt, filt.step(sf.CartesianState([0.69, 0.2, -0.4], velocity=[1.0, 0, 0]), np.ones(6))


# the slack problem has multipliers ~ slack_penalty * slack (1e7 here): beyond what ADMM (osqp) and proxqp's
# augmented Lagrangian reliably converge on; they may end in the fallback instead (documented)
FRAGILE_SLACK = ("osqp", "proxqp")


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_infeasible_step_is_relaxed_with_the_slack_reported(solver):
    filt, res = fast_approach(solver=solver, slack_penalty=1e6)
    if solver in FRAGILE_SLACK and res.status == sf.Status.FALLBACK:
        np.testing.assert_allclose(res.u, [-5, 1, 1, 1, 1, 1])
        return
    assert res.status == sf.Status.RELAXED, filt.bound_backend.detail
    np.testing.assert_allclose(res.u, [-5, 1, 1, 1, 1, 1], atol=1e-5)  # brake as hard as allowed, rest nominal
    np.testing.assert_allclose(res.slack, [0.0, 13.0], atol=1e-4)  # z = -5 where the law asks for -18
    # the next, feasible step clears the slack
    res = filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.zeros(6))
    assert res.status == sf.Status.OK and not res.slack.any()


def test_slack_is_not_used_when_the_hard_problem_is_feasible(rng):
    hard, soft = sf.QPBackend(u_min=-40, u_max=40), sf.QPBackend(u_min=-40, u_max=40, slack_penalty=1e6)
    for _ in range(30):
        prob = random_problem(rng)
        (s1, b1), (s2, b2) = solve(hard, prob), solve(soft, prob)
        assert s1 == s2 and s1 != sf.Status.RELAXED
        np.testing.assert_array_equal(b1.u, b2.u)
        assert not b2.slack.any()


def test_relaxed_solution_is_the_least_violating_one(rng):
    # random infeasible problems: every solver's slack problem against daqp's (the same problem, solved exactly
    # by an active set; daqp's native soft constraints are NOT this problem, see daqp_adapter)
    others = [s for s in QP_SOLVERS if s not in (*FRAGILE_SLACK, "daqp")]
    relaxed = 0
    for _ in range(30):
        prob = random_problem(rng, m=5, feasible=False)
        s0, b0 = solve(sf.QPBackend("daqp", u_min=-2, u_max=2, slack_penalty=1e6), prob)
        assert s0 != sf.Status.FALLBACK, b0.detail
        relaxed += s0 == sf.Status.RELAXED
        for solver in others:
            s1, b1 = solve(sf.QPBackend(solver, u_min=-2, u_max=2, slack_penalty=1e6), prob)
            assert s1 == s0, (solver, b1.detail)
            np.testing.assert_allclose(b1.u, b0.u, atol=1e-5)
            np.testing.assert_allclose(b1.slack, b0.slack, atol=1e-5)
    assert relaxed >= 10


@pytest.mark.parametrize("solver", [s for s in ("clarabel",) if s in CVXPY_SOLVERS])
def test_cvxpy_backend_relaxes_and_reproduces_14_too(solver, rng):
    filt = sf.SafetyFilter(fast_approach()[0].constraints, law=sf.InvarianceLaw(),
                           backend=sf.CvxpyBackend(solver, u_min=-5, u_max=5, slack_penalty=1e6),
                           check_braking=False)
    res = filt.step(sf.CartesianState([0.69, 0.2, -0.4], velocity=[1.0, 0, 0]), np.ones(6))
    assert res.status == sf.Status.RELAXED
    np.testing.assert_allclose(res.slack, [0.0, 13.0], atol=1e-5)
    law = sf.ChatteringReduction(dt=1e-3)
    analytic = sf.SafetyFilter(paper_exp(), law=law)
    eq = sf.SafetyFilter(paper_exp(), law=law, backend=sf.CvxpyBackend(solver, mode="equality"))
    for _ in range(10):
        state, u_nom = sample_state(rng), rng.normal(0, 5, 6)
        np.testing.assert_allclose(eq.step(state, u_nom).u, analytic.step(state, u_nom).u, atol=1e-6)


def test_infeasible_without_slack_falls_back_to_braking_as_hard_as_allowed():
    filt, res = fast_approach()
    assert res.status == sf.Status.FALLBACK and not res.ok
    assert "infeasible" in filt.bound_backend.detail
    np.testing.assert_allclose(res.u, [-5, 1, 1, 1, 1, 1])  # (14) asks u_x = -18, clipped to u_min
    assert not res.slack.any()


@pytest.mark.parametrize("failure", ["raise", "nan", "none"])
def test_solver_failure_gives_the_analytic_fallback_never_nan(failure):
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    filt = sf.SafetyFilter(box, law=sf.InvarianceLaw(), backend=sf.QPBackend())
    bad = {"raise": lambda A: 1 / 0, "nan": lambda A: np.full(6, np.nan), "none": lambda A: None}[failure]
    filt.bound_backend.solver.solve = bad
    res = filt.step(sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0]), np.zeros(6))
    ref = sf.SafetyFilter(box, law=sf.InvarianceLaw()).step(sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0]),
                                                            np.zeros(6))
    assert res.status == sf.Status.FALLBACK and np.isfinite(res.u).all()
    np.testing.assert_allclose(res.u, ref.u)  # the correction (14), not the nominal command
    assert res.u[0] <= -18


def test_inaccurate_solutions_are_flagged():
    # a mock solver off by 1e-3 on every input ...
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    filt = sf.SafetyFilter(box, law=sf.InvarianceLaw(), backend=sf.QPBackend())
    real = filt.bound_backend.solver.solve
    state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0])
    exact = filt.step(state, np.zeros(6)).u.copy()
    filt.bound_backend.solver.solve = lambda A: real(A) + 1e-4
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.INACCURATE and filt.bound_backend.violation == pytest.approx(1e-4)
    np.testing.assert_allclose(res.u, exact + 1e-4)  # kept: a small miss does not switch laws
    # ... way off: the fallback (14) violates less, so it is returned instead
    filt.bound_backend.solver.solve = lambda A: real(A) + 1.0
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.FALLBACK and "violates its own constraints by 1" in filt.bound_backend.detail
    np.testing.assert_allclose(res.u, exact, atol=1e-12)
    # ... and OSQP at loose tolerances without polishing (what its defaults would ship)
    if "osqp" in QP_SOLVERS:
        loose = {"eps_abs": 1e-2, "eps_rel": 1e-2, "polishing": False}
        rng = np.random.default_rng(7)
        statuses = [solve(sf.QPBackend("osqp", settings=loose), random_problem(rng))[0] for _ in range(10)]
        assert sf.Status.INACCURATE in statuses


# ------------------------------------------------------------------------------------- registry, validation

def test_backend_names_build_backends_with_options():
    names = sf.backend_names()
    assert names[0] == "analytic" and "qp:daqp" in names
    for name in names:
        assert sf.backend(name).name == name
    b = sf.backend("qp:daqp", u_min=-3, u_max=3, weight=2.0, slack_penalty=1e5, mode="inequality")
    assert isinstance(b, sf.QPBackend) and b.slack_penalty == 1e5 and b.u_max.tolist() == 3
    if CVXPY_SOLVERS:
        assert isinstance(sf.backend(f"cvxpy:{CVXPY_SOLVERS[0]}"), sf.CvxpyBackend)


def test_unknown_solver_lists_the_valid_choices():
    with pytest.raises(ValueError, match=r"unknown qp solver 'nosuch'; valid choices: daqp, proxqp, osqp"):
        sf.backend("qp:nosuch")
    with pytest.raises(ValueError, match="unknown cvxpy solver"):
        sf.CvxpyBackend("gurobi")
    with pytest.raises(ValueError, match="unknown backend 'nope'"):
        sf.backend("nope")


@pytest.mark.parametrize("name, module, extra", [
    ("qp:quadprog", "quadprog", "gpl"), ("qp:clarabel", "clarabel", "solvers"), ("cvxpy:clarabel", "cvxpy", "cvxpy"),
])
def test_missing_solver_names_the_pip_extra(monkeypatch, name, module, extra):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail as if it were not installed
    with pytest.raises(ImportError, match=rf"pip install 'safetyfilter\[{extra}\]'"):
        sf.backend(name)
    assert name not in sf.backend_names()


def test_solver_table_settings_are_accurate_by_construction():
    osqp = SOLVERS["qp"]["osqp"].settings
    assert osqp["eps_abs"] <= 1e-7 and osqp["polishing"]
    assert SOLVERS["qp"]["proxqp"].settings["check_duality_gap"]
    assert SOLVERS["qp"]["quadprog"].extra == "gpl" and SOLVERS["qp"]["daqp"].extra is None


@pytest.mark.parametrize("kwargs, match", [
    ({"mode": "both"}, "mode"), ({"u_min": 1.0, "u_max": -1.0}, "u_min must be <= u_max"),
    ({"u_min": np.inf}, "u_min may not be"), ({"u_max": [1.0, np.nan]}, "u_max contains NaN"),
    ({"weight": -1.0}, "weight must be > 0"), ({"weight": [[1.0, 2.0], [2.0, 1.0]]}, "positive definite"),
    ({"weight": [[1.0, 0.5], [0.0, 1.0]]}, "symmetric"), ({"slack_penalty": 0.0}, "slack_penalty"),
    ({"mode": "equality", "slack_penalty": 1e6}, "inequality. only"), ({"settings": 3}, "settings"),
    ({"check_tol": -1.0}, "check_tol"),
])
def test_bad_options_are_refused(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        sf.QPBackend(**kwargs)


def test_sizes_are_checked_when_bound_to_a_filter():
    with pytest.raises(ValueError, match=r"u_min must be a scalar or have shape \(6,\)"):
        sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=sf.QPBackend(u_min=[-1, -1, -1]))
    with pytest.raises(ValueError, match="weight"):
        sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=sf.QPBackend(weight=np.eye(3)))


def test_describe_reports_the_solver_settings():
    d = sf.QPBackend("daqp", u_max=2.0, settings={"iter_limit": 50}).describe()
    assert d["backend"] == "qp:daqp" and d["settings"]["primal_tol"] == 1e-9 and d["settings"]["iter_limit"] == 50
