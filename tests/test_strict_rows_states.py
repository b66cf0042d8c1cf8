"""Strict inputs: user gradients of the wrong shape, states changed in place, degenerate half-space normals."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

from .conftest import random_quaternion

DT = 1e-3


def _planes(m: int) -> np.ndarray:
    normals = np.zeros((m, 3))
    normals[:, 0] = 1.0
    normals[:, 1] = np.linspace(-0.5, 0.5, m)
    return normals / np.linalg.norm(normals, axis=1)[:, None]


def _function_constraint(m: int, gradient_shape) -> sf.FunctionConstraint:
    """m planes ``n_i . p <= 0.1`` whose analytic gradient is returned in ``gradient_shape``."""
    N = _planes(m)
    G = np.hstack([N, np.zeros((m, 3))])

    def grad(p, R):
        out = G.T if gradient_shape == "transposed" else G
        return out.reshape(gradient_shape) if isinstance(gradient_shape, tuple) else out

    return sf.FunctionConstraint(lambda p, R: N @ p - 0.1, gamma=-10.0, gradient=grad, name="planes")


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 7), layout=st.sampled_from(["transposed", "flat", "column", "batched"]))
def test_gradient_of_any_other_shape_is_refused(m, layout):
    """Regression: a transposed gradient was reshaped silently (10.9 mm penetration, status corrected)."""
    shapes = {"transposed": (6, m), "flat": (6 * m,), "column": (6 * m, 1), "batched": (1, m, 6)}
    shape = shapes[layout]
    if shape == (m, 6) or (m == 1 and shape == (6,)):
        return  # the right shape in disguise (a 6 x 6 transpose, one flat row): nothing to refuse
    con = _function_constraint(m, shape)
    filt = sf.SafetyFilter(con, sf.DiscreteInvarianceLaw(DT), system=sf.CartesianSystem(dt=DT))
    state = sf.CartesianState([0.09, 0.0, 0.0], velocity=[0.5, 0.0, 0.0])
    res = filt.step(state, np.zeros(6))  # a row that raises: the command of last resort, the error in the detail
    assert res.status == sf.Status.FALLBACK
    assert re.search(rf"planes: gradient returned shape \({'.*'}\), expected \({m}, 6\)", res.detail)
    with pytest.raises(ValueError, match=rf"planes: gradient returned shape \({'.*'}\), expected \({m}, 6\)"):
        sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(dt=DT), state)


@settings(max_examples=20, deadline=None)
@given(m=st.integers(1, 6), seed=st.integers(0, 2**32 - 1))
def test_gradient_of_the_right_shape_gives_the_exact_rows(m, seed):
    """(m, 6) (and (6,) for one row) is used as given: the rows equal those of the same planes as a HalfSpace."""
    rng = np.random.default_rng(seed)
    con = _function_constraint(m, (6,) if m == 1 and seed % 2 else (m, 6))
    ref = sf.HalfSpace(_planes(m), 0.1, gamma=-10.0)
    system = sf.CartesianSystem(dt=DT)
    state = sf.CartesianState(rng.normal(scale=0.1, size=3), random_quaternion(rng), rng.normal(size=3),
                              rng.normal(size=3))
    a = sf.ConstraintSet([con]).evaluate_state(system, state)
    b = sf.ConstraintSet([ref]).evaluate_state(system, state)
    np.testing.assert_allclose(a.h, b.h, atol=1e-15)
    np.testing.assert_allclose(a.A, b.A, atol=1e-15)
    np.testing.assert_allclose(a.b, b.b, atol=1e-7)  # curvature by differences of the (constant) gradient


def test_scalar_curvature_for_many_rows_is_refused():
    N = _planes(3)
    G = np.hstack([N, np.zeros((3, 3))])
    con = sf.FunctionConstraint(lambda p, R: N @ p - 0.1, gamma=-10.0, gradient=lambda p, R: G,
                                curvature=lambda p, R, v, w: 0.0, name="planes")
    with pytest.raises(ValueError, match=r"planes: curvature returned shape \(1,\), expected \(3,\)"):
        sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(dt=DT), sf.CartesianState([0, 0, 0]))


# --- states changed in place -----------------------------------------------------------------------------

def _cone_filter() -> sf.SafetyFilter:
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.3, gamma=-8.0)
    return sf.SafetyFilter([cone, sf.CartesianBox([-1, -1, -1], [1, 1, 1], gamma=-5.0)],
                           sf.make_law("reduced", dt=DT), system=sf.CartesianSystem(dt=DT))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1),
       log_scale=st.one_of(st.floats(-30.0, -1e-5), st.floats(1e-5, 30.0)))
def test_quaternion_changed_in_place_to_non_unit_is_refused(seed, log_scale):
    """Regression: a quaternion scaled in place was read as a valid rotation (every orientation row off)."""
    rng = np.random.default_rng(seed)
    state = sf.CartesianState([0.0, 0.0, 0.0], random_quaternion(rng))
    state.quaternion *= math.exp(log_scale)  # |q| off by at least 1e-5
    filt = _cone_filter()
    with pytest.raises(ValueError, match=r"state\.quaternion must be a unit quaternion"):
        filt.step(state, np.zeros(6))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_quaternion_changed_in_place_to_nan_or_inf_is_refused(bad):
    state = sf.CartesianState([0.0, 0.0, 0.0])
    state.quaternion[2] = bad
    with pytest.raises(ValueError, match=r"state\.quaternion must be a unit quaternion"):
        _cone_filter().step(state, np.zeros(6))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rel=st.floats(-9e-7, 9e-7))
def test_quaternions_within_the_tolerance_are_accepted(seed, rel):
    """What CartesianState accepts at construction (|q| within 1e-6 of 1) is accepted in place too, and the
    system's own Euler steps keep the quaternion valid."""
    rng = np.random.default_rng(seed)
    state = sf.CartesianState([0.0, 0.0, 0.0], random_quaternion(rng), angular_velocity=rng.normal(size=3))
    filt, system = _cone_filter(), sf.CartesianSystem(dt=DT)
    for _ in range(50):
        res = filt.step(state, rng.normal(size=6))
        system.step(state, res.u, out=state)
    state.quaternion *= 1.0 + rel
    filt.step(state, np.zeros(6))


@pytest.fixture(scope="module")
def panda():
    try:
        return sf.Manipulator.panda(dt=DT)
    except ImportError as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("field", ["q", "v"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_joint_state_changed_in_place_to_nan_or_inf_is_refused(panda, field, bad):
    filt = sf.SafetyFilter(sf.joint_limits(panda), sf.make_law("reduced", dt=DT), system=panda)
    state = panda.state()
    getattr(state, field)[3] = bad
    with pytest.raises(ValueError, match=r"state must be finite \(no NaN or inf\)"):
        filt.step(state, np.zeros(panda.nv))
    with pytest.raises(ValueError, match=r"state must be finite"):
        panda.validate_state(state)


# --- half-space normals --------------------------------------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), log10_scale=st.floats(-11.9, 150.0), offset=st.floats(-1.0, 1.0))
def test_halfspace_normal_of_any_normalizable_length_is_normalized(seed, log10_scale, offset):
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    scale = 10.0 ** log10_scale
    con = sf.HalfSpace(direction * scale, offset * scale, gamma=-5.0)
    np.testing.assert_allclose(con.S[0], direction, rtol=1e-12, atol=1e-12)
    p = rng.normal(size=3)
    assert con.value(p, np.eye(3))[0] == pytest.approx(direction @ p - offset, abs=1e-12)


@pytest.mark.parametrize("normal", [[1e308, 1e308, 0.0], [1e200, 0.0, 0.0], [-1e160, 1e160, 1e160]])
def test_halfspace_normal_whose_norm_overflows_is_refused(normal):
    """Regression: [1e308, 1e308, 0] overflowed in the norm and became a zero normal (a row that never binds)."""
    with pytest.raises(ValueError, match=r"plane: normal rows \[1\] cannot be normalized: its norm overflows"):
        sf.HalfSpace([[1.0, 0.0, 0.0], normal], [0.0, 0.5], gamma=-5.0, name="plane")


@pytest.mark.parametrize("normal, offset", [
    ([1e-320, 0.0, 0.0], 0.1),  # subnormal: zero to round-off
    ([0.0, 0.0, 0.0], 0.0),
    ([1e-13, 1e-13, 0.0], 0.0),
    ([1e-10, 0.0, 0.0], 1e300),  # offset / |normal| overflows
])
def test_halfspace_degenerate_normals_are_refused(normal, offset):
    with pytest.raises(ValueError, match=r"plane: normal rows \[1\] cannot be normalized"):
        sf.HalfSpace([[1.0, 0.0, 0.0], normal], [0.0, offset], gamma=-5.0, name="plane")
