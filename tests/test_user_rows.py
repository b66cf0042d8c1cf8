"""A user's own rows (issue 20, item 3): a row that raises gets a fallback command; what its functions return is
checked (strings, masked and object arrays refused); ``check_gradient`` compares the given gradient and curvature
with finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

from .conftest import random_quaternion

T = 1e-3
BOX = dict(lower=[-0.5, -0.5, -0.5], upper=[0.5, 0.5, 0.5], gamma=-10.0)
ERRORS = [ZeroDivisionError, ValueError, KeyError, RuntimeError, FloatingPointError, sf.StateError]


class Flaky:
    """A function that raises ``error`` on the calls listed in ``fail`` (0-based), else ``h = x - 0.3``."""

    def __init__(self, error, fail):
        self.error, self.fail, self.calls = error, set(fail), 0

    def __call__(self, p, R):
        k, self.calls = self.calls, self.calls + 1
        if k in self.fail:
            raise self.error("boom in the user row")
        return p[0] - 0.3


def _grad(p, R):
    return np.array([1.0, 0, 0, 0, 0, 0])


def _state(rng) -> sf.CartesianState:
    return sf.CartesianState(rng.uniform(-0.4, 0.4, 3), random_quaternion(rng), rng.normal(scale=0.5, size=3),
                             rng.normal(scale=0.5, size=3))


# --- a row that raises -----------------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), error=st.sampled_from(ERRORS), law=st.sampled_from(sf.LAW_NAMES),
       where=st.sampled_from(["function", "gradient", "curvature"]), backend=st.sampled_from(["analytic", "qp:daqp"]),
       with_dt=st.booleans())
def test_a_row_that_raises_gives_a_fallback_command_naming_the_row(seed, error, law, where, backend, with_dt):
    """Regression: a ZeroDivisionError in a FunctionConstraint escaped step and the robot got no command."""
    if not with_dt and law not in ("conventional",):
        with_dt = True  # the other laws need the system's step
    rng = np.random.default_rng(seed)
    boom = Flaky(error, fail=range(10**6))
    ok = Flaky(error, fail=())
    kwargs = {"function": ok, "gradient": _grad, "curvature": lambda p, R, v, w: 0.0}
    kwargs[where] = boom if where == "function" else (lambda *a: boom(a[0], a[1]))
    if where == "function":  # the size is found by calling the function once: give it
        kwargs["size"] = 1
    fn = sf.FunctionConstraint(kwargs.pop("function"), gamma=-10.0, name="mine", **kwargs)
    box = sf.CartesianBox(**BOX)
    system = sf.CartesianSystem(dt=T if with_dt else None)
    filt = sf.SafetyFilter([box, fn], sf.make_law(law, dt=T), sf.backend(backend), system)
    state = _state(rng)
    u_nom = rng.normal(scale=5.0, size=6)
    res = filt.step(state, u_nom)
    assert res.status == sf.Status.FALLBACK
    assert "'mine'" in res.detail and error.__name__ in res.detail and "boom in the user row" in res.detail
    assert np.isfinite(res.u).all()
    rows = filt.constraints.rows_of(fn)
    assert np.isnan(res.h[rows]).all() and not res.active[rows].any()
    box_rows = filt.constraints.rows_of(box)
    np.testing.assert_allclose(res.h[box_rows], sf.ConstraintSet([box]).evaluate_state(system, state).h)
    if with_dt:  # the last resort with a dt: the system's brake, which needs no row
        np.testing.assert_array_equal(res.u, system.brake(state, np.zeros(6)))
        assert "system.brake" in res.detail
    else:
        assert "(14)" in res.detail


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(sf.LAW_NAMES), backend=st.sampled_from(["analytic",
                                                                                                  "qp:daqp"]))
def test_after_a_failed_row_the_next_steps_are_those_of_a_fresh_filter(seed, law, backend):
    """A failed step leaves nothing behind: the constant rows (written once at allocation) are intact."""
    rng = np.random.default_rng(seed)
    flaky = Flaky(ZeroDivisionError, fail=())
    fn = sf.FunctionConstraint(flaky, gamma=-10.0, size=1, gradient=_grad, name="mine")
    twin = sf.FunctionConstraint(Flaky(ZeroDivisionError, fail=()), gamma=-10.0, size=1, gradient=_grad, name="mine")
    make = lambda con: sf.SafetyFilter([sf.CartesianBox(**BOX), con, sf.HalfSpace([0, 1, 1], 0.4, -8.0)],  # noqa: E731
                                       sf.make_law(law, dt=T), sf.backend(backend), sf.CartesianSystem(dt=T))
    filt, fresh = make(fn), make(twin)
    statuses = []
    for k in range(4):
        state, u_nom = _state(rng), rng.normal(scale=5.0, size=6)
        flaky.fail = {flaky.calls} if k == 1 else set()  # step 1's first call (the discrete law calls it more)
        res = filt.step(state, u_nom)
        statuses.append(res.status)
        if k == 1:
            assert res.status == sf.Status.FALLBACK
            continue
        ref = fresh.step(state, u_nom)
        assert res.status == ref.status
        np.testing.assert_array_equal(res.h, ref.h)
        if filt._pred is None:
            np.testing.assert_array_equal(res.u, ref.u)
        else:  # the exact prediction linearizes at the last command (the brake here): the same to its tolerance
            np.testing.assert_allclose(res.u, ref.u, rtol=1e-9, atol=1e-9)


def test_a_row_that_raises_on_a_manipulator_gives_the_brake():
    try:
        robot = sf.Manipulator.panda(dt=T)
    except ImportError as exc:
        pytest.skip(str(exc))
    fn = sf.FunctionConstraint(Flaky(ZeroDivisionError, fail=range(10)), gamma=-10.0, size=1, name="mine")
    filt = sf.SafetyFilter([fn], sf.DiscreteInvarianceLaw(T), system=robot)
    state = robot.state(v=np.full(robot.nv, 0.1))
    res = filt.step(state, np.zeros(robot.nv))
    assert res.status == sf.Status.FALLBACK and "'mine' raised ZeroDivisionError" in res.detail
    np.testing.assert_array_equal(res.u, robot.brake(state, np.zeros(robot.nv)))


# --- what user functions return ----------------------------------------------------------------------------

BAD_VALUES = {
    "a string": "0.1",
    "bytes": b"0.1",
    "a list of strings": ["0.1"],
    "a masked array": np.ma.masked_array([0.1], mask=[True]),
    "an object array": np.array([0.1], dtype=object),
    "None": None,
}


@pytest.mark.parametrize("what", list(BAD_VALUES))
def test_a_function_value_that_is_not_numbers_is_refused(what):
    """Regression: "0.1", a masked array and an object array were converted to a number."""
    value = BAD_VALUES[what]
    with pytest.raises(sf.ConfigurationError, match="mine: function returned"):
        sf.FunctionConstraint(lambda p, R: value, gamma=-1.0, name="mine")
    con = sf.FunctionConstraint(lambda p, R: value, gamma=-1.0, size=1, name="mine")
    with pytest.raises(sf.ConfigurationError, match="mine: function returned"):
        sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(), sf.CartesianState([0, 0, 0]))


@pytest.mark.parametrize("what", list(BAD_VALUES))
@pytest.mark.parametrize("which", ["gradient", "curvature"])
def test_a_gradient_or_curvature_that_is_not_numbers_is_refused(what, which):
    value = BAD_VALUES[what]
    if which == "gradient" and isinstance(value, np.ndarray):
        value = np.resize(value, 6) if not np.ma.isMaskedArray(value) else np.ma.masked_array(np.zeros(6), mask=True)
    kwargs = {"gradient": _grad}
    kwargs[which] = (lambda p, R: value) if which == "gradient" else (lambda p, R, v, w: value)
    con = sf.FunctionConstraint(lambda p, R: p[0], gamma=-1.0, name="mine", **kwargs)
    with pytest.raises(sf.ConfigurationError, match=f"mine: {which} returned"):
        sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(), sf.CartesianState([0, 0, 0], velocity=[1, 0, 0]))


def test_a_bad_value_in_a_filter_is_a_fallback_that_says_what_was_returned():
    con = sf.FunctionConstraint(lambda p, R: "0.1", gamma=-1.0, size=1, name="mine")
    filt = sf.SafetyFilter([con], sf.DiscreteInvarianceLaw(T), system=sf.CartesianSystem(dt=T))
    res = filt.step(sf.CartesianState([0, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.FALLBACK and "mine: function returned" in res.detail and "'0.1'" in res.detail


@pytest.mark.parametrize("value", [0.25, np.float32(0.25), 1, np.array([0.25]), [0.25], np.int64(1)])
def test_real_numbers_of_any_numeric_type_are_taken(value):
    con = sf.FunctionConstraint(lambda p, R: value, gamma=-1.0, name="mine")
    rows = sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(), sf.CartesianState([0, 0, 0]))
    assert rows.h[0] == float(np.asarray(value).ravel()[0])


# --- check_gradient ----------------------------------------------------------------------------------------

def _quadratic(rng):
    """``h = 0.5 p^T Q p + q^T p + s^T R e3`` (m rows), with its analytic gradient and curvature."""
    m = int(rng.integers(1, 4))
    Q = rng.normal(size=(m, 3, 3))
    Q = Q + Q.transpose(0, 2, 1)
    q, s = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    e3 = np.array([0.0, 0.0, 1.0])

    def h(p, R):
        return 0.5 * np.einsum("i,kij,j->k", p, Q, p) + q @ p + s @ (R @ e3)

    def grad(p, R):
        r = R @ e3
        return np.hstack([Q @ p + q, np.cross(r, s)])  # d/dtheta s.(exp(theta) r) = (r x s)

    def curv(p, R, v, w):
        r = R @ e3
        # d2/ds2 of 0.5 (p+sv)Q(p+sv) + s.(exp(s w) r): v Q v + s.(w x (w x r))
        return np.einsum("i,kij,j->k", v, Q, v) + s @ np.cross(w, np.cross(w, r))

    return m, h, grad, curv


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_right_gradient_and_curvature_pass_the_check(seed):
    rng = np.random.default_rng(seed)
    _, h, grad, curv = _quadratic(rng)
    state = _state(rng)
    con = sf.FunctionConstraint(h, gamma=-1.0, gradient=grad, curvature=curv, name="quad")
    report = sf.check_gradient(con, state)
    assert report["rows"] == con.labels
    assert (report["gradient_error"] <= report["gradient_tolerance"]).all()
    assert (report["curvature_error"] <= report["curvature_tolerance"]).all()
    np.testing.assert_allclose(report["numeric_gradient"], grad(state.position, state.rotation), atol=1e-5)
    sf.FunctionConstraint(h, gamma=-1.0, gradient=grad, curvature=curv, check_gradient=True, check_state=state)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), row=st.integers(0, 2), which=st.sampled_from(["gradient", "curvature"]))
def test_a_wrong_gradient_or_curvature_is_refused_naming_the_row(seed, row, which):
    """Regression: a sign-flipped gradient gave 79 ok steps while h reached 10.8."""
    rng = np.random.default_rng(seed)
    m, h, grad, curv = _quadratic(rng)
    row = row % m
    velocity = rng.normal(size=3) + np.array([1.0, 0.0, 0.0])
    state = sf.CartesianState(rng.uniform(-0.4, 0.4, 3), random_quaternion(rng), velocity, rng.normal(size=3))
    if which == "gradient":
        def wrong(p, R):
            G = grad(p, R)
            G[row] *= -1.0
            return G
        kwargs = {"gradient": wrong, "curvature": curv}
    else:
        def wrong(p, R, v, w):
            c = curv(p, R, v, w)
            c[row] += 1.0 + abs(c[row])
            return c
        kwargs = {"gradient": grad, "curvature": wrong}
    con = sf.FunctionConstraint(h, gamma=-1.0, name="quad", **kwargs)
    if which == "gradient" and np.linalg.norm(grad(state.position, state.rotation)[row]) < 1e-3:
        return  # a gradient near zero is its own negative
    label = con.labels[row]
    with pytest.raises(sf.ConfigurationError, match=rf"{label}.*{which}.*tolerance"):
        sf.check_gradient(con, state)
    with pytest.raises(sf.ConfigurationError, match=rf"{label}.*{which}"):
        sf.FunctionConstraint(h, gamma=-1.0, name="quad", check_gradient=True, check_state=state, **kwargs)


def test_the_flag_checks_at_the_first_evaluation_and_a_filter_falls_back():
    def h(p, R):
        return p[0] - 0.3

    con = sf.FunctionConstraint(h, gamma=-10.0, gradient=lambda p, R: -_grad(p, R), check_gradient=True, name="wall")
    system = sf.CartesianSystem(dt=T)
    state = sf.CartesianState([0.2, 0, 0], velocity=[0.5, 0, 0])
    with pytest.raises(sf.ConfigurationError, match=r"wall\.h.*gradient"):
        sf.ConstraintSet([con]).evaluate_state(system, state)
    filt = sf.SafetyFilter([con], sf.DiscreteInvarianceLaw(T), system=system)
    for _ in range(3):  # refused on every step until fixed, never ok
        res = filt.step(state, np.array([5.0, 0, 0, 0, 0, 0]))
        assert res.status == sf.Status.FALLBACK and "wall.h" in res.detail and "gradient" in res.detail
        state = system.step(state, res.u)
    right = sf.FunctionConstraint(h, gamma=-10.0, gradient=_grad, check_gradient=True, name="wall")
    assert sf.SafetyFilter([right], sf.DiscreteInvarianceLaw(T), system=system).step(state, np.zeros(6)).ok


def test_the_check_without_an_analytic_gradient_is_refused():
    con = sf.FunctionConstraint(lambda p, R: p[0], gamma=-1.0)
    with pytest.raises(sf.ConfigurationError, match="gradient"):
        sf.check_gradient(con, sf.CartesianState([0, 0, 0]))
    with pytest.raises(sf.ConfigurationError, match="check_gradient"):
        sf.FunctionConstraint(lambda p, R: p[0], gamma=-1.0, check_gradient="yes")
    with pytest.raises(TypeError, match="FunctionConstraint"):
        sf.check_gradient(sf.CartesianBox(**BOX), sf.CartesianState([0, 0, 0]))


def test_the_check_reports_the_values_it_compared():
    con = sf.FunctionConstraint(lambda p, R: 2.0 * p[0], gamma=-1.0, gradient=_grad, name="w")
    with pytest.raises(sf.ConfigurationError) as info:
        sf.check_gradient(con, sf.CartesianState([0, 0, 0], velocity=[1, 0, 0]), rtol=1e-4)
    msg = str(info.value)
    assert "w.h" in msg and "analytic [1" in msg and "numeric [2" in msg and "tolerance" in msg
    right = sf.FunctionConstraint(lambda p, R: p[0], gamma=-1.0, gradient=_grad, name="w")
    report = sf.check_gradient(right, sf.CartesianState([0, 0, 0], velocity=[0, 1, 0]))
    assert report["curvature"] is None and math.isfinite(report["gradient_tolerance"][0])


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
def test_a_row_that_raises_only_at_a_predicted_pose_is_a_fallback_naming_it(backend):
    """The discrete law's exact prediction evaluates the rows at the poses one and two steps ahead: a row that
    raises there gives the step's fallback naming it, as at the step's own pose (never an exception)."""
    calls = {"n": 0}

    def h(p, R):  # fine at the step's own pose (the first call of a step), raises at the predicted ones
        calls["n"] += 1
        if calls["n"] > 1:
            raise ZeroDivisionError("boom at the predicted pose")
        return np.array([np.linalg.norm(p) - 0.3])

    def grad(p, R):
        return np.concatenate([p / np.linalg.norm(p), np.zeros(3)])[None]

    row = sf.FunctionConstraint(h, gamma=-10.0, size=1, gradient=grad, name="ball")
    filt = sf.SafetyFilter(row, sf.DiscreteInvarianceLaw(T), sf.backend(backend), sf.CartesianSystem(dt=T))
    res = filt.step(sf.CartesianState([0.299, 0.0, 0.0], velocity=[0.5, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.FALLBACK, res
    assert "'ball' raised ZeroDivisionError" in res.detail and "predicted" in res.detail
    assert np.isfinite(res.u).all()


def test_check_gradient_keeps_checking_until_a_curvature_that_matters_was_compared():
    """A wrong curvature passes a check at rest (both are 0 there): the flag keeps checking until a check compared
    a curvature that is not ~0, so a filter started at rest still refuses the wrong row once it moves (a probe
    found the robot leaving the set by 0.52 m when the first check at rest ended the checks)."""
    r = 0.3

    def h(p, R):
        return np.array([np.hypot(p[0], p[1]) - r])  # a keep-in cylinder about z

    def grad(p, R):
        rho = np.hypot(p[0], p[1])
        return np.array([[p[0] / rho, p[1] / rho, 0.0, 0.0, 0.0, 0.0]])

    def wrong_curvature(p, R, v, w):
        rho = np.hypot(p[0], p[1])
        n = np.array([p[0], p[1]]) / rho
        v = v[:2]
        return np.array([-5.0 * (v @ v - (n @ v) ** 2) / rho])  # -5 times the true one

    row = sf.FunctionConstraint(h, gamma=-10.0, size=1, gradient=grad, curvature=wrong_curvature, name="cyl",
                                check_gradient=True)
    filt = sf.SafetyFilter(row, law=sf.ChatteringReduction(dt=T), system=sf.CartesianSystem(dt=T))
    at_rest = filt.step(sf.CartesianState([0.2, 0.0, 0.0]), np.zeros(6))
    assert at_rest.status == sf.Status.OK  # nothing to compare yet: both curvatures are 0
    moving = filt.step(sf.CartesianState([0.2, 0.0, 0.0], velocity=[0.0, 0.5, 0.0]), np.zeros(6))
    assert moving.status == sf.Status.FALLBACK and "cyl" in moving.detail and "curvature" in moving.detail
