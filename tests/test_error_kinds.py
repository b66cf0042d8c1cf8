"""The exported error hierarchy on every refusal: a bad constructor argument is a ``sf.ConfigurationError``, a
state that a step cannot use is a ``sf.StateError`` (both ``ValueError``s and ``sf.SafetyFilterError``s), and
every message names the parameter at fault."""

import dataclasses
import importlib.util

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import safetyfilter as sf

GAMMA = -5.0
FINITE = st.floats(-1e3, 1e3, allow_nan=False)


def _config_error(call, match=None):
    """``call()`` raises a ConfigurationError, caught as SafetyFilterError and as ValueError."""
    with pytest.raises(sf.SafetyFilterError, match=match) as info:
        call()
    assert isinstance(info.value, sf.ConfigurationError) and isinstance(info.value, ValueError), info.value
    return info.value


def _state_error(call, match=None):
    with pytest.raises(sf.StateError, match=match) as info:
        call()
    assert isinstance(info.value, sf.SafetyFilterError) and isinstance(info.value, ValueError), info.value
    return info.value


# --- construction errors: ConfigurationError -----------------------------------------------------------------

@given(scale=st.floats(0.0, 1e-13))
def test_zero_halfspace_normal(scale):
    _config_error(lambda: sf.HalfSpace([0.0, 0.0, scale], 1.0, GAMMA), "normal")


@given(radius=st.floats(-1e3, 0.0))
def test_sphere_radius_not_positive(radius):
    _config_error(lambda: sf.Sphere([0, 0, 0], radius, GAMMA), "radius")


@given(lower=st.lists(FINITE, min_size=3, max_size=3), axis=st.integers(0, 2), gap=st.floats(1e-6, 10))
def test_box_lower_above_upper(lower, axis, gap):
    upper = np.array(lower) + 1.0
    upper[axis] = lower[axis] - gap
    _config_error(lambda: sf.CartesianBox(lower, upper, GAMMA), "lower > upper")


def test_joint_bounds_lower_above_upper():
    _config_error(lambda: sf.JointPositionLimits([1.0, 0.0], [0.0, 1.0], GAMMA), "lower > upper")


def test_other_constraint_arguments():
    _config_error(lambda: sf.OrientationCone([0, 0, 1], [0, 0, 1], 4.0, GAMMA), "max_angle")
    _config_error(lambda: sf.Sphere([0, 0, 0], 1.0, GAMMA, keep="around"), "keep")
    _config_error(lambda: sf.ConstraintSet([]))
    box = sf.CartesianBox([-1, -1, -1], [1, 1, 1], GAMMA)
    _config_error(lambda: sf.ConstraintSet([box, box]), "unique")


@pytest.mark.parametrize("gradient", [np.zeros((6, 1)), np.zeros((2, 6)), np.zeros(5)])
def test_function_gradient_of_the_wrong_shape(gradient):
    fc = sf.FunctionConstraint(lambda p, R: p[2] - 1.0, GAMMA, gradient=lambda p, R: gradient)
    rows = sf.ConstraintSet([fc])
    err = _config_error(lambda: rows.evaluate_state(sf.CartesianSystem(), sf.CartesianState([0, 0, 0])), "gradient")
    # in a filter, a row that raises gives the command of last resort, with the error in the detail
    filt = sf.SafetyFilter([fc], law=sf.make_law("reduced", dt=1e-3))
    res = filt.step(sf.CartesianState([0, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.FALLBACK and f"ConfigurationError: {err}" in res.detail


def test_scenario_registry():
    _config_error(lambda: sf.scenarios.get("corner", nope=1), "nope")
    _config_error(lambda: sf.scenarios.get("no-such-scenario"), "no-such-scenario")
    scenario = sf.scenarios.get("corner")
    _config_error(lambda: dataclasses.replace(scenario, law_params={"nope": 1.0}), "law_params")


@pytest.mark.parametrize("dt", [-1, 0, "abc", True, float("nan"), 1j])
@pytest.mark.parametrize("law", ["conventional", "ecbf"])
def test_continuous_laws_refuse_a_bad_dt(law, dt):
    err = _config_error(lambda: sf.make_law(law, dt=dt), "dt")
    assert "step from the system" in str(err)


@pytest.mark.parametrize("law", ["conventional", "ecbf"])
def test_continuous_laws_take_a_valid_dt_or_none(law):
    # a loop over LAW_NAMES passes one dt to every law (the harness does): a valid step is not refused
    assert sf.make_law(law).name == sf.make_law(law, dt=1e-3).name


# --- bad numbers: the message names the parameter -----------------------------------------------------------

NOT_A_NUMBER = st.one_of(st.sampled_from(["abc", "x", "", "1e-3s", True, False, 1j, 1 + 0j, [1.0, 2.0]]),
                         st.text(st.characters(whitelist_categories=("L",)), min_size=1, max_size=5))

PARAMETERS = {
    "dt": [lambda v: sf.ChatteringReduction(dt=v), lambda v: sf.CartesianSystem(dt=v),
           lambda v: sf.DiscreteInvarianceLaw(dt=v), lambda v: sf.make_law("reduced", dt=v)],
    "gamma": [lambda v: sf.HalfSpace([0, 0, 1], 1.0, gamma=v), lambda v: sf.Sphere([0, 0, 0], 1.0, gamma=v),
              lambda v: sf.JointPositionLimits([-1.0], [1.0], gamma=v)],
    "eps": [lambda v: sf.FunctionConstraint(lambda p, R: p[2], GAMMA, eps=v)],
    "slack_penalty": [lambda v: sf.QPBackend(slack_penalty=v)],
    "check_tol": [lambda v: sf.QPBackend(check_tol=v)],
    "rcond": [lambda v: sf.AnalyticBackend(rcond=v)],
    "gamma_min": [lambda v: sf.ChatteringReduction(1e-3, gamma_min=v), lambda v: sf.DiscreteInvarianceLaw(1e-3,
                                                                                                       gamma_min=v)],
    "g": [lambda v: sf.ChatteringReduction(1e-3, g=v)],
    "max_angle": [lambda v: sf.OrientationCone([0, 0, 1], [0, 0, 1], v, GAMMA)],
    "axis_zone": [lambda v: sf.OrientationCone([0, 0, 1], [0, 0, 1], 1.0, GAMMA, axis_zone=v)],
}
CASES = [(name, make) for name, makes in PARAMETERS.items() for make in makes]


@pytest.mark.parametrize(("name", "make"), CASES)
@given(value=NOT_A_NUMBER)
def test_a_bad_number_names_its_parameter(name, make, value):
    err = _config_error(lambda: make(value))
    assert name in str(err), err
    assert "could not convert" not in str(err) and "not supported" not in str(err), err


@pytest.mark.parametrize("value", ["abc", True, 1j])
def test_system_step_dt(value):
    system = sf.CartesianSystem(dt=1e-3)
    _config_error(lambda: system.step(sf.CartesianState([0, 0, 0]), np.zeros(6), dt=value), "dt")


@pytest.mark.parametrize(("gradient", "what"), [(np.array(["a"] * 6), "real numbers"),
                                                ([["0", "0", "1", "0", "x", "0"]], "real numbers"),
                                                (np.ones(6) * (1 + 1j), "complex"),
                                                (np.ones(6) + 0j, "complex")])
def test_function_gradient_not_real_numbers(gradient, what):
    fc = sf.FunctionConstraint(lambda p, R: p[2] - 1.0, GAMMA, gradient=lambda p, R: gradient)
    rows = sf.ConstraintSet([fc])
    err = _config_error(lambda: rows.evaluate_state(sf.CartesianSystem(), sf.CartesianState([0, 0, 0])), "gradient")
    assert what in str(err)
    res = sf.SafetyFilter([fc], law=sf.make_law("reduced", dt=1e-3)).step(sf.CartesianState([0, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.FALLBACK and str(err) in res.detail


@pytest.mark.skipif(importlib.util.find_spec("osqp") is None, reason="osqp not installed")
@pytest.mark.parametrize(("setting", "value"), [("eps_abs", "a"), ("max_iter", 1.5), ("eps_rel", None)])
def test_solver_setting_of_the_wrong_type(setting, value):
    _config_error(lambda: sf.QPBackend("osqp", settings={setting: value}), setting)


@pytest.mark.skipif(importlib.util.find_spec("osqp") is None, reason="osqp not installed")
def test_solver_settings_of_the_right_type():
    sf.QPBackend("osqp", settings={"eps_abs": 1e-6, "max_iter": 100, "polishing": False})


def test_solver_setting_type_daqp():
    _config_error(lambda: sf.QPBackend("daqp", settings={"iter_limit": "many"}), "iter_limit")
    sf.QPBackend("daqp", settings={"iter_limit": 50, "primal_tol": 1e-8})


def test_joint_limits_of_a_cartesian_system():
    with pytest.raises(TypeError, match="robot"):
        sf.joint_limits(sf.CartesianSystem())


# --- state errors: StateError --------------------------------------------------------------------------------

def _cartesian_filter():
    return sf.SafetyFilter([sf.CartesianBox([-1, -1, -1], [1, 1, 1], GAMMA)], law=sf.make_law("reduced", dt=1e-3))


@given(w=st.floats(-10, 10, allow_nan=False).filter(lambda w: abs(abs(w) - 1.0) > 1e-3))
def test_quaternion_changed_in_place(w):
    state = sf.CartesianState([0, 0, 0])
    state.quaternion[0] = w
    _state_error(lambda: sf.CartesianSystem().validate_state(state), "quaternion")
    _state_error(lambda: _cartesian_filter().step(state, np.zeros(6)), "quaternion")


def test_quaternion_nan_in_place():
    state = sf.CartesianState([0, 0, 0])
    state.quaternion[1] = np.nan
    _state_error(lambda: sf.CartesianSystem().validate_state(state), "quaternion")


@given(norm=st.floats(0.0, 10.0).filter(lambda n: abs(n - 1.0) > 1e-3))
def test_non_unit_quaternion_at_construction(norm):
    _state_error(lambda: sf.CartesianState([0, 0, 0], quaternion=[norm, 0, 0, 0]), "quaternion")


def test_bad_cartesian_state_arrays():
    _state_error(lambda: sf.CartesianState([0, np.nan, 0]), "position")
    _state_error(lambda: sf.CartesianState([0, 0]), "position")
    _state_error(lambda: sf.CartesianState([0, 0, 0], velocity=[0, np.inf, 0]), "velocity")


def test_wrong_state_type_stays_a_type_error():
    with pytest.raises(TypeError, match="CartesianState"):
        sf.CartesianSystem().validate_state(np.zeros(13))


@pytest.mark.parametrize("u_nom", [np.zeros(6, dtype=bool), np.ones(6, dtype=bool), [True] * 6])
def test_bool_u_nom(u_nom):
    _state_error(lambda: _cartesian_filter().step(sf.CartesianState([0, 0, 0]), u_nom), "u_nom")


def test_cartesian_step_u_shape():
    _state_error(lambda: sf.CartesianSystem(1e-3).step(sf.CartesianState([0, 0, 0]), np.zeros(5)), "u")


def test_joint_state_not_finite():
    _state_error(lambda: sf.JointState([0.0, np.nan]), "q")
    _state_error(lambda: sf.JointState([0.0, 0.0], [np.inf, 0.0]), "v")
    _state_error(lambda: sf.JointState(np.zeros((2, 2))), "q")


@pytest.fixture(scope="module")
def panda():
    pytest.importorskip("pinocchio")
    return sf.Manipulator.panda(dt=1e-3)


def test_manipulator_state_checks(panda):
    state = panda.state()
    state.v[2] = np.nan  # changed in place after construction
    _state_error(lambda: panda.validate_state(state), "finite")
    _state_error(lambda: panda.validate_state(sf.JointState(np.zeros(3))), "shape")
    _state_error(lambda: panda.state(q=np.zeros(3)), "q")
    _state_error(lambda: panda.state(v=np.full(panda.nv, np.inf)), "v")
    _state_error(lambda: panda.step(panda.state(), np.zeros(panda.nv + 1)), "u")
    with pytest.raises(TypeError, match="JointState"):
        panda.validate_state(sf.CartesianState([0, 0, 0]))


def test_manipulator_construction(panda):
    _config_error(lambda: sf.Manipulator(panda.model, "no_such_frame"), "no_such_frame")
    _config_error(lambda: sf.Manipulator(panda.model, panda.frame, dt=True), "dt")
    _config_error(lambda: sf.Manipulator(panda.model, panda.frame, acceleration_limit=np.zeros(panda.nv)),
                  "acceleration_limit")


@pytest.mark.parametrize("make", [lambda: sf.ChatteringReduction(dt="1e-3"), lambda: sf.CartesianSystem(dt="1e-3"),
                                  lambda: sf.DiscreteInvarianceLaw(dt=b"0.001")])
def test_a_number_given_as_text_is_refused(make):
    with pytest.raises(sf.ConfigurationError, match="dt"):
        make()


def test_a_file_that_is_not_a_results_store_is_a_configuration_error(tmp_path):
    bad = tmp_path / "garbage.db"
    bad.write_bytes(b"not sqlite at all, " * 100)
    with pytest.raises(sf.ConfigurationError, match=r"garbage\.db"):
        sf.load_results(bad)
