"""No silent failure: results that belong to the caller, complete fault paths, strict inputs, catchable errors,
one name per meaning. Everything through the public API (faults are injected by user-written backends or by
wrapping a solver adapter's solve)."""

from __future__ import annotations

import copy
import pickle
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.backends import daqp_adapter
from safetyfilter.backends.base import BoundBackend
from safetyfilter.backends.solvers import SOLVERS, SolverSpec, installed_solvers
from safetyfilter.rotations import quat_exp

LOWER, UPPER = np.array([0.57, 0.13, -0.5]), np.array([0.7, 0.4, -0.35])
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def paper_exp() -> sf.ConstraintSet:
    box = sf.CartesianBox(lower=LOWER, upper=UPPER, gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    return sf.ConstraintSet([box, cone])


@st.composite
def near_faces(draw):
    """A state near (on, or just past) up to three box faces, moving towards them, and a nominal command."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    p = rng.uniform(LOWER, UPPER)
    v = rng.normal(0.0, 0.3, 3)
    for ax in rng.choice(3, rng.integers(1, 4), replace=False):
        upper = rng.random() < 0.5
        depth = rng.uniform(-0.01, 0.002)
        p[ax] = UPPER[ax] + depth if upper else LOWER[ax] - depth
        v[ax] = rng.uniform(0.05, 1.0) * (1 if upper else -1)
    tilt = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), 0.0, np.sin(a)])
    q = quat_exp(tilt * np.deg2rad(9.0) * rng.uniform(0.0, 1.02))
    w = rng.normal(0.0, 0.2, 3)
    return sf.CartesianState(p, q, v, w), rng.normal(0.0, 5.0, 6)


def rows_at(filt: sf.SafetyFilter, state):
    return filt.constraints.evaluate_state(filt.system, state)


# ------------------------------------------------------------------------------ results belong to the caller

@SETTINGS
@given(st.lists(near_faces(), min_size=2, max_size=6), st.sampled_from(["analytic", "qp:daqp"]))
def test_each_result_belongs_to_the_caller(samples, backend):
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3), backend=sf.backend(backend))
    results = [filt.step(s, u) for s, u in samples]
    # the same steps again, each result copied at once: the kept results must equal them, none overwritten
    filt2 = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3), backend=sf.backend(backend))
    out = filt2.new_result()
    for (s, u), kept in zip(samples, results, strict=True):
        fresh = filt2.step(s, u, out=out)
        assert fresh is out
        for name in sf.fields.STEP_FIELDS:
            np.testing.assert_array_equal(getattr(kept, name), getattr(out, name), err_msg=name)
        assert kept.status == out.status and kept.detail == out.detail and kept.violation == out.violation
    assert len({id(r) for r in results}) == len(results)
    copied = results[0].copy()
    copied.u[:] = 123.0
    assert not (results[0].u == 123.0).any()


def test_out_must_be_a_result_of_this_filter():
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw())
    state = sf.CartesianState([0.6, 0.2, -0.4])
    with pytest.raises(sf.ConfigurationError, match="8 rows and 6 inputs"):
        filt.step(state, np.zeros(6), out=sf.FilterResult(3, 6))
    with pytest.raises(sf.ConfigurationError, match="must be a FilterResult"):
        filt.step(state, np.zeros(6), out=np.zeros(6))
    res = filt.step(state, np.zeros(6), out=sf.FilterResult.empty(filt.constraints.size, 6))
    assert res.status == sf.Status.OK


@SETTINGS
@given(near_faces(), st.sampled_from(["analytic", "qp:daqp"]))
def test_violation_and_detail_are_on_every_result(sample, backend):
    state, u_nom = sample
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3), backend=sf.backend(backend))
    res = filt.step(state, u_nom)
    rows = rows_at(filt, state)
    z = rows.A @ res.u + rows.b
    if backend == "analytic":  # its rows are the active rows' targets
        expected = float(np.abs(z - res.z_law)[res.active].max()) if res.binding.any() else 0.0
        assert res.violation == pytest.approx(expected, abs=1e-9)
    else:
        expected = max(0.0, float((z - res.zhat)[res.active].max())) if res.active.any() else 0.0
        assert res.violation == pytest.approx(expected, abs=1e-9)
    assert (res.detail is None) == (res.status in (sf.Status.OK, sf.Status.CORRECTED))
    np.testing.assert_array_equal(res.z_law[res.active], np.minimum(res.z_nom, res.zhat)[res.active])
    assert not hasattr(res, "z")  # one name: the law's target is z_law (z means A u + b, in a Trajectory)


@SETTINGS
@given(near_faces(), st.sampled_from(["conventional", "reduced", "discrete"]), st.sampled_from(["analytic", "qp:daqp"]))
def test_a_backends_own_miss_is_measured_on_the_returned_command(sample, law, backend):
    # on its usual correction the analytic backend measures A u + b - zhat on u itself, the plain QP
    # A u + b - bound over every row, and the filter takes that figure instead of measuring again: it must
    # agree with an independent measurement (the QP's rows include the guards, so its figure may be larger)
    state, u_nom = sample
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law(law, dt=1e-3), backend=sf.backend(backend))
    res = filt.step(state, u_nom)
    miss = filt.bound_backend.miss
    if miss is None:
        return
    measured = measured_violation(filt, state, res)
    if backend == "analytic":
        assert res.status in (sf.Status.CORRECTED, sf.Status.OVERCONSTRAINED, sf.Status.INACCURATE)
        assert miss == pytest.approx(measured, rel=1e-12, abs=1e-15)
    else:
        assert res.status in (sf.Status.CORRECTED, sf.Status.RECOVERING) and miss <= 1e-6
        assert miss >= measured - 1e-12 and res.violation == miss
    assert res.violation >= miss


def test_a_recovering_detail_is_the_results_own_after_copies_and_later_steps():
    # the text of a recovering step is composed when first read: from the result's own record, so a copy,
    # a pickle and a result read after later steps all say what that step saw
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw())
    outside = sf.CartesianState([0.705, 0.2, -0.4], velocity=[0.1, 0, 0])
    res = filt.step(outside, np.zeros(6))
    assert res.status is sf.Status.RECOVERING
    copies = [res.copy(), pickle.loads(pickle.dumps(res)), copy.deepcopy(res), copy.copy(res)]
    for _ in range(3):
        filt.step(sf.CartesianState([0.6, 0.39, -0.36]), np.zeros(6))
    res.h[:] = -5.0  # the caller's arrays: writing them does not rewrite what the step said
    assert res.detail == "recovering: outside the set on rows ['box.x_max'] (by up to 0.005)"
    assert [c.detail for c in copies] == [res.detail] * 4
    out = filt.new_result()
    assert filt.step(outside, np.zeros(6), out=out).detail == res.detail
    shallow = copy.copy(out)  # shares out's arrays, which the next step overwrites
    deeper = sf.CartesianState([0.72, 0.2, -0.4], velocity=[0.1, 0, 0])
    assert filt.step(deeper, np.zeros(6), out=out).status is sf.Status.RECOVERING
    assert shallow.detail == res.detail and "0.02" in out.detail
    assert filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.zeros(6), out=out).detail is None
    res.detail = "set by the caller"
    assert res.detail == "set by the caller"


# ------------------------------------------------------------------------------------------ fault paths

class Faulty(sf.Backend):
    """A user-written backend that corrects like the analytic one, then commits one fault."""

    name = "faulty"

    def __init__(self, fault: str):
        self.fault = fault

    def bind(self, m, nu):
        return _BoundFaulty(self, m, nu)


class _BoundFaulty(BoundBackend):
    def __init__(self, backend, m, nu):
        super().__init__(backend, m, nu)
        self.inner = sf.AnalyticBackend().bind(m, nu)

    def solve(self, problem):
        status = self.inner.solve(problem)
        self.u[:] = self.inner.u
        fault, nu = self.backend.fault, self.nu
        if fault == "raises":
            raise RuntimeError("injected")
        if fault == "nan":
            self.u[0] = np.nan
        elif fault == "nan-ok":
            self.u[:] = np.nan
            return sf.Status.OK
        elif fault == "inf":
            self.u[:] = np.inf
        elif fault == "None":
            self.u = None
        elif fault == "list":
            self.u = self.u.tolist()
        elif fault == "short":
            self.u = np.zeros(nu - 1)
        elif fault == "column":
            self.u = self.u.reshape(nu, 1).copy()
        elif fault == "status-None":
            return None
        elif fault == "status-str":
            return "ok"
        elif fault == "slow":
            time.sleep(1e-3)
        return status


FAULTS = ("raises", "nan", "nan-ok", "inf", "None", "list", "short", "column", "status-None", "status-str")


@SETTINGS
@given(near_faces(), st.sampled_from(FAULTS), st.sampled_from(["conventional", "reduced", "discrete"]))
def test_any_backend_fault_gives_a_finite_fallback_with_detail(sample, fault, law):
    state, u_nom = sample
    # the conventional law has no dt: the filter's system has none, and the last resort must still work
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law(law, dt=1e-3), backend=Faulty(fault))
    res = filt.step(state, u_nom)
    assert np.isfinite(res.u).all() and res.u.shape == (6,)
    assert res.status == sf.Status.FALLBACK
    assert isinstance(res.detail, str) and res.detail and np.isfinite(res.violation)
    filt.step(state, u_nom)  # and the filter goes on


class Claims(sf.Backend):
    """A user-written backend that returns ``u = u_nom`` and claims ``status``, with one more fault."""

    name = "claims"

    def __init__(self, status, fault: str = ""):
        self.status, self.fault = status, fault

    def bind(self, m, nu):
        return _BoundClaims(self, m, nu)


class _BoundClaims(BoundBackend):
    def solve(self, problem):
        self.u[:] = problem.u_nom
        fault = self.backend.fault
        if fault == "nan-slack":
            self.slack[:] = np.nan
        elif fault == "nan-violation":
            self.violation = float("nan")
        elif fault == "text-violation":
            self.violation = "small"
        elif fault == "int-detail":
            self.detail = 12
        return self.backend.status


def binding_state():
    """0.01 m below x_max at 0.8 m/s: the conventional law brakes at gamma (-18) and u_nom pushes outward."""
    return sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0]), np.array([5.0, 0, 0, 0, 0, 0])


def measured_violation(filt, state, res) -> float:
    """Largest excess of A u + b over zhat on the active rows, recomputed from the rows the step enforced: the
    rows at ``state`` (checked), except where the discrete law's exact prediction models them (its linearized
    sampled pseudo input, ``SafetyFilter.enforced_rows``: the cone rows' A depends on the predicted pose)."""
    rows = rows_at(filt, state)
    A, b, _ = filt.enforced_rows()
    if filt.law.name != "discrete":
        np.testing.assert_allclose(A, rows.A, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b, rows.b, rtol=0, atol=1e-9 * (1 + np.abs(rows.b).max()))
    if not res.active.any():
        return 0.0
    return max(0.0, float((A @ res.u + b - res.zhat)[res.active].max()))


@pytest.mark.parametrize("claim", [sf.Status.OK, sf.Status.CORRECTED])
@pytest.mark.parametrize("fault", ["", "nan-violation", "text-violation", "int-detail"])
def test_a_command_that_misses_its_rows_is_never_ok_or_corrected(claim, fault):
    state, u_nom = binding_state()
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=Claims(claim, fault))
    res = filt.step(state, u_nom)
    miss = measured_violation(filt, state, res)
    assert miss > 1.0  # u = u_nom misses the braking row
    assert res.status is sf.Status.INACCURATE
    assert res.violation == pytest.approx(miss)
    assert isinstance(res.detail, str) and "misses the law's bounds" in res.detail and "box.x_max" in res.detail


@pytest.mark.parametrize("claim", [sf.Status.RELAXED, sf.Status.RECOVERING])
def test_relaxed_without_slack_or_recovering_inside_the_set_is_no_excuse(claim):
    # relaxed with a zero slack, or recovering while no row is violated: the command must still meet the rows
    state, u_nom = binding_state()
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=Claims(claim))
    res = filt.step(state, u_nom)
    assert res.status is sf.Status.INACCURATE
    assert res.violation == pytest.approx(measured_violation(filt, state, res))
    assert "misses the law's bounds" in res.detail and "box.x_max" in res.detail


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
def test_a_large_finite_command_is_not_called_nan(backend):
    # |u|^2 overflows above ~1.3e154 although u is finite: not a "NaN or inf" fallback
    state, _ = binding_state()
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=sf.backend(backend))
    with np.errstate(over="ignore"):
        res = filt.step(state, np.array([1e200, 1e200, 0, 0, 0, 0]))
    assert np.isfinite(res.u).all()
    assert "NaN or inf" not in (res.detail or "")
    if res.status is sf.Status.CORRECTED:
        assert measured_violation(filt, state, res) <= 1e-6
    else:  # the QP's own check may judge the solution (in du) unusable and fall back: with a reason
        assert res.status in (sf.Status.INACCURATE, sf.Status.FALLBACK) and res.detail


def test_a_relaxed_step_with_a_nan_slack_falls_back():
    state, u_nom = binding_state()
    res = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(),
                          backend=Claims(sf.Status.RELAXED, "nan-slack")).step(state, u_nom)
    assert res.status is sf.Status.FALLBACK and "slack has NaN" in res.detail
    assert np.isfinite(res.u).all() and np.isfinite(res.slack).all()


@pytest.mark.parametrize("claim", [sf.Status.INACCURATE, sf.Status.OVERCONSTRAINED])
def test_a_status_without_a_reason_gets_one(claim):
    state, u_nom = binding_state()
    res = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=Claims(claim)).step(state, u_nom)
    assert res.status is claim and "without saying why" in res.detail


@settings(max_examples=60, deadline=None)
@given(near_faces(), st.floats(0.0, 20.0), st.sampled_from(["analytic", "qp:daqp"]),
       st.sampled_from(["conventional", "reduced", "discrete"]))
def test_ok_or_corrected_means_the_returned_command_meets_its_rows(sample, exponent, backend, law):
    # a huge u_nom: u = u_nom + du rounds away the correction (|u_nom| 1e20 gives u = 0), which a backend
    # checking its du cannot see; the filter measures on u
    state, u_nom = sample
    u_nom = u_nom * 10.0 ** exponent
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law(law, dt=1e-3), backend=sf.backend(backend))
    res = filt.step(state, u_nom)
    assert np.isfinite(res.u).all() and res.violation >= 0.0
    if res.status in (sf.Status.OK, sf.Status.CORRECTED):
        assert measured_violation(filt, state, res) <= 1e-6
    else:
        assert res.detail


@pytest.mark.parametrize("mode", ["raise", "warn"])
def test_non_finite_rows_are_a_state_error_under_strict_floating_point_too(mode):
    # an angular velocity of 1e160 makes the cone's curvature overflow; with np.seterr(all="raise") the
    # finiteness check's product (inf * 0) must not escape as a FloatingPointError
    box = sf.CartesianBox(lower=[-0.1] * 3, upper=[0.1] * 3, gamma=-10.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=0.15, gamma=-12.0)
    filt = sf.SafetyFilter([box, cone], law=sf.make_law("conventional", dt=1e-3))
    state = sf.CartesianState([0.05, 0, 0], velocity=[0.1, 0, 0], angular_velocity=[1e160, 0, 1e160])
    with np.errstate(all=mode), pytest.raises(sf.StateError, match=r"cone\.angle"):
        filt.step(state, np.array([1.0, 0, 0, 0, 0, 0]))


def test_a_slow_backend_is_only_slow():
    state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0])
    res = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=Faulty("slow")).step(state, np.zeros(6))
    ref = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw()).step(state, np.zeros(6))
    assert res.status == ref.status == sf.Status.CORRECTED
    np.testing.assert_array_equal(res.u, ref.u)


SOLVER_FAULTS = ("raises", "nan", "inf", "list", "short", "one", "column", "violating", "outside-bounds")


def inject(monkeypatch, fault: str, soft: bool = False):
    """Wrap the daqp adapter's solve (hard problem, or the slack problem with ``soft``) with one fault."""
    real = daqp_adapter.DaqpSolver.solve

    def solve(self, A):
        x = real(self, A)
        if self.soft != soft or x is None:
            return x
        x = np.array(x)
        if fault == "raises":
            raise RuntimeError("injected")
        if fault == "nan":
            x[0] = np.nan
        elif fault == "inf":
            x[:] = np.inf
        elif fault == "list":
            return x.tolist()
        elif fault == "short":
            return x[:-1]
        elif fault == "one":
            return x[:1]  # numpy would stretch it over every input
        elif fault == "column":
            return x.reshape(-1, 1)
        elif fault == "violating":
            x += 0.5  # a point off its rows
        elif fault == "outside-bounds":
            x += 50.0  # far outside the input bounds
        elif fault == "zero":
            x[:] = 0.0  # u = u_nom
        return x

    monkeypatch.setattr(daqp_adapter.DaqpSolver, "solve", solve)


@SETTINGS
@given(near_faces(), st.sampled_from(SOLVER_FAULTS), st.booleans())
def test_any_solver_fault_gives_a_finite_command_within_the_bounds(monkeypatch, sample, fault, bounded):
    state, u_nom = sample
    with monkeypatch.context() as mp:
        inject(mp, fault)
        bounds = {"u_min": -30.0, "u_max": 30.0} if bounded else {}
        filt = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3), backend=sf.QPBackend(**bounds))
        res = filt.step(state, u_nom)
    assert np.isfinite(res.u).all()
    if bounded:
        assert np.abs(res.u).max() <= 30.0
    if res.binding.any() or (bounded and np.abs(u_nom).max() > 30):  # the solver ran
        assert res.status in (sf.Status.FALLBACK, sf.Status.INACCURATE, sf.Status.CORRECTED, sf.Status.RECOVERING)
        if res.status not in (sf.Status.CORRECTED, sf.Status.RECOVERING):  # (recovering: corrected, from outside)
            assert res.detail
        else:  # only a shifted point can still meet every row (checked independently here)
            if fault not in ("violating", "outside-bounds"):
                # outside the set the QP solves in two stages (strict priority): a stage whose solution is
                # malformed is refused, the other stage's command kept, and the detail says which found none
                assert res.status == sf.Status.RECOVERING and "found none" in res.detail, (res.status, res.detail)
            assert res.violation <= 1e-6
            rows = rows_at(filt, state)
            held = res.active & (res.h <= 1e-9)  # recovering: the violated rows may miss (strict priority)
            checked = held if res.status == sf.Status.RECOVERING else res.active
            assert ((rows.A @ res.u + rows.b - res.zhat)[checked] <= 1e-6).all()


@pytest.mark.parametrize("bounded", [False, True])
@pytest.mark.parametrize("fault", ["list", "short", "one", "column"])
def test_a_solution_of_the_wrong_shape_falls_back(monkeypatch, fault, bounded):
    # an x of shape (1,) would be stretched over every input by u = u_nom + x: never a command
    state, u_nom = binding_state()
    with monkeypatch.context() as mp:
        inject(mp, fault)
        bounds = {"u_min": -30.0, "u_max": 30.0} if bounded else {}
        res = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw(), backend=sf.QPBackend(**bounds)).step(state, u_nom)
    assert res.status is sf.Status.FALLBACK and "not a" in res.detail
    assert np.isfinite(res.u).all()


def infeasible_case():
    """Braking needs more than the input bounds give: the hard QP is infeasible, the slack one is not."""
    state = sf.CartesianState([0.695, 0.2, -0.4], velocity=[1.0, 0, 0])
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3),
                           backend=sf.QPBackend(u_min=-4.0, u_max=4.0, slack_penalty=1e6),
                           check_braking=False)  # bounds too tight to brake on purpose
    return filt, state, np.full(6, 3.0)


@pytest.mark.parametrize("fault", ["zero", "outside-bounds", "nan", "raises", "column"])
def test_a_bad_slack_solution_is_not_returned_as_relaxed(monkeypatch, fault):
    filt, state, u_nom = infeasible_case()
    good = filt.step(state, u_nom)
    assert good.status == sf.Status.RELAXED and good.detail
    with monkeypatch.context() as mp:
        inject(mp, fault, soft=True)
        res = filt.step(state, u_nom)
    assert res.status != sf.Status.RELAXED, res.detail
    assert res.status in (sf.Status.FALLBACK, sf.Status.INACCURATE) and res.detail
    assert np.isfinite(res.u).all() and np.abs(res.u).max() <= 4.0
    assert not np.array_equal(res.u, u_nom)


@pytest.mark.skipif("osqp" not in installed_solvers("qp"), reason="osqp not installed")
@pytest.mark.parametrize("slack_penalty", [None, 1e6])
def test_a_loose_solver_never_returns_a_command_outside_the_input_bounds(slack_penalty):
    # OSQP stopped at 0.1: on main its answers left the bounds by up to 20 (status inaccurate)
    filt = sf.SafetyFilter(paper_exp(), law=sf.make_law("reduced", dt=1e-3),
                           backend=sf.QPBackend("osqp", u_min=-4.0, u_max=4.0, slack_penalty=slack_penalty,
                                                settings={"eps_abs": 0.1, "eps_rel": 0.1, "polishing": False}),
                           check_braking=False)  # bounds too tight to brake on purpose
    rng = np.random.default_rng(3)
    statuses = set()
    for _ in range(200):
        p = rng.uniform(LOWER, UPPER)
        p[0] = 0.69 + rng.uniform(0, 0.012)
        tilt = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), 0.0, np.sin(a)])
        state = sf.CartesianState(p, quat_exp(tilt * np.deg2rad(9.0) * rng.uniform(0.8, 1.02)),
                                  velocity=[rng.uniform(0.2, 1.5), 0, 0], angular_velocity=rng.normal(0, 0.5, 3))
        res = filt.step(state, rng.normal(0, 5, 6))
        assert np.isfinite(res.u).all() and np.abs(res.u).max() <= 4.0, res
        statuses.add(res.status)
        if res.status not in (sf.Status.OK, sf.Status.CORRECTED):
            assert res.detail
    assert statuses - {sf.Status.OK, sf.Status.CORRECTED}  # the loose solver did miss


# ------------------------------------------------------------------------------------------ strict inputs

@pytest.mark.parametrize("u_nom", [np.zeros(1), [0.0], np.zeros((6, 1)), np.zeros(7), 0.0])
def test_u_nom_of_another_shape_is_refused(u_nom):
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw())
    with pytest.raises(ValueError, match=r"u_nom must have shape exactly \(6,\)"):
        filt.step(sf.CartesianState([0.6, 0.2, -0.4]), u_nom)


def test_non_numeric_u_nom_is_called_so():
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw())
    with pytest.raises(ValueError, match="must be an array of numbers"):
        filt.step(sf.CartesianState([0.6, 0.2, -0.4]), ["a"] * 6)


def test_overflow_names_the_rows_and_the_culprit():
    filt = sf.SafetyFilter(paper_exp(), law=sf.InvarianceLaw())
    tilted = quat_exp(np.array([0.1, 0.0, 0.1]))
    with pytest.raises(ValueError, match=r"overflows on the rows \['cone") as err:
        filt.step(sf.CartesianState([0.6, 0.2, -0.4], tilted), np.full(6, 1.7e308))
    assert "u_nom" in str(err.value)
    with pytest.raises(ValueError, match=r"Phi overflows on the rows \['box.x_max'"):
        filt.step(sf.CartesianState([0.6, 0.2, -0.4], velocity=[1e160, 0, 0]), np.zeros(6))


def test_unknown_options_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match=r"'gammamin'.*gamma_min"):
        sf.make_law("reduced", 1e-3, gammamin=-100.0)
    with pytest.raises(ValueError, match="'n'"):
        sf.make_law("discrete", 1e-3, n=5)
    with pytest.raises(ValueError, match=r"'u_min'.*rcond"):
        sf.backend("analytic", u_min=-1.0)
    with pytest.raises(ValueError, match=r"'slackpenalty'.*slack_penalty"):
        sf.backend("qp:daqp", slackpenalty=1e6)
    with pytest.raises(ValueError, match="backend_options"):
        sf.scenarios.get("paper-sim").replace(backend_options={"slackpenalty": 1.0})


@pytest.mark.parametrize("solver", installed_solvers("qp"))
def test_unknown_solver_settings_are_refused(solver):
    with pytest.raises(ValueError, match="no setting 'bogus_setting'"):
        sf.QPBackend(solver, settings={"bogus_setting": 1})
    known = dict(SOLVERS["qp"][solver].settings)
    sf.QPBackend(solver, settings=known)  # its own table's settings are valid


def test_a_run_says_which_scenario_defaults_a_backend_did_not_take():
    sc = sf.scenarios.get("saturation").replace(duration=0.01)
    traj = sf.simulate(sc, law="discrete", backend="analytic")
    assert {"backend_options.slack_penalty", "backend_options.u_min", "backend_options.u_max"} <= set(
        traj.meta["not_applied"])
    assert sf.simulate(sc, law="reduced", backend="qp:daqp").meta["not_applied"] == []
    with pytest.raises(ValueError, match="'u_min'"):
        sf.simulate(sc, law="reduced", backend="analytic", backend_options={"u_min": -1.0})


# ------------------------------------------------------------------------------------ errors and names

def test_errors_are_catchable_by_kind():
    assert issubclass(sf.ConfigurationError, sf.SafetyFilterError) and issubclass(sf.ConfigurationError, ValueError)
    assert issubclass(sf.StateError, ValueError) and issubclass(sf.SolverNotInstalledError, ImportError)
    spec = SolverSpec("nothere", "qp", "daqp", "nothere", ("no_such_module_for_this_test",), "nothere", "solvers")
    with pytest.raises(sf.SolverNotInstalledError, match=r"safetyfilter\[solvers\]"):
        spec.require()
    with pytest.raises(sf.ConfigurationError, match="valid choices"):
        sf.backend("qp:nope")
    with pytest.raises(sf.ConfigurationError):
        sf.QPBackend(mode="nope")


def test_trajectory_status_compares_with_status():
    traj = sf.simulate(sf.scenarios.get("saturation").replace(duration=0.6), law="reduced", backend="qp:daqp")
    counts = traj.status_counts()
    assert counts.get("relaxed", 0) > 0
    for status in sf.Status:
        assert (traj.status == status).sum() == counts.get(status.value, 0)
        assert (traj.status == status.value).sum() == counts.get(status.value, 0)
    assert sf.evaluate(traj)["relaxed"] == counts["relaxed"]
    # z: the realized pseudo input A u + b; z_law: the law's target (FilterResult.z_law)
    act = traj.active
    np.testing.assert_allclose(traj.z_law[act], np.minimum(traj.z_nom, traj.zhat)[act])
