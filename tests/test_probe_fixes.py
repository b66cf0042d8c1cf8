"""Regressions for the defects an outside probe found: each through the public API."""

import copy
import inspect
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.laws import LAW_NAMES, LAW_OPTIONS


def box_and_cone():
    return [sf.CartesianBox(lower=[-1, -1, -1], upper=[1, 1, 1], gamma=-2.0),
            sf.OrientationCone(axis=[0, 0, 1], reference=[0, 0, 1], max_angle=0.15, gamma=-12.0)]


# --- 5. every keyword of a law's class is an option of its name ------------------------------------------------

LAW_CLASSES = {"conventional": sf.InvarianceLaw, "reduced": sf.ChatteringReduction,
               "reduced-paper": sf.ChatteringReduction, "discrete": sf.DiscreteInvarianceLaw,
               "ecbf": sf.ExponentialCBF, "dcbf": sf.DiscreteCBF}


@pytest.mark.parametrize("name", LAW_NAMES)
def test_every_constructor_keyword_of_a_law_is_an_option_of_its_name(name):
    keywords = {p.name for p in inspect.signature(LAW_CLASSES[name]).parameters.values()} - {"dt", "variant"}
    assert set(LAW_OPTIONS[name]) == keywords


@given(st.booleans())
def test_the_conventional_law_takes_recovery_by_name(recovery):
    law = sf.make_law("conventional", recovery=recovery)
    assert law.recovery is recovery and law.describe() == sf.InvarianceLaw(recovery=recovery).describe()
    assert pickle.loads(pickle.dumps(law)).recovery is recovery


def test_recovery_must_be_a_bool():
    with pytest.raises(sf.ConfigurationError, match="recovery must be True or False"):
        sf.make_law("conventional", recovery=1)


# --- 6, 7. unknown keywords on functions, methods and classmethods; the subclass named --------------------------

def _filter():
    return sf.SafetyFilter(box_and_cone(), dt=1e-3)


@pytest.mark.parametrize("call, name", [
    (lambda: sf.simulate("paper-exp", duration=0.01, bogus=1), "simulate"),
    (lambda: sf.evaluate(sf.simulate("paper-exp", duration=0.01), bogus=1), "evaluate"),
    (lambda: sf.load_results("nowhere.sqlite", bogus=1), "load_results"),
    (lambda: _filter().step(sf.CartesianState([0, 0, 0]), np.zeros(6), bogus=1), "SafetyFilter.step"),
    (lambda: sf.Manipulator.panda(bogus=1), "Manipulator.panda"),
    (lambda: sf.Manipulator.from_urdf("x.urdf", "tcp", bogus=1), "Manipulator.from_urdf"),
    (lambda: sf.CvxpyBackend("clarabel", bogus=1), "CvxpyBackend"),
])
def test_an_unknown_keyword_names_the_callable(call, name):
    with pytest.raises(sf.ConfigurationError) as info:
        call()
    assert str(info.value).startswith(f"{name} takes no option 'bogus'; valid options: ")


def test_the_step_keeps_its_signature_and_works_after_copies():
    filt = _filter()
    assert list(inspect.signature(sf.SafetyFilter.step).parameters) == ["self", "state", "u_nom", "out"]
    s = sf.CartesianState([0.5, 0, 0], velocity=[0.3, 0, 0])
    out = filt.new_result()
    for other in (copy.deepcopy(filt), pickle.loads(pickle.dumps(filt))):
        np.testing.assert_array_equal(other.step(s, np.ones(6), out=out).u, filt.step(s, np.ones(6)).u)


# --- 8. the analytic backend refuses QP options (docs/backends.md says so) --------------------------------------

@pytest.mark.parametrize("option", ["u_min", "u_max", "weight", "slack_penalty", "mode"])
def test_the_analytic_backend_refuses_qp_options(option):
    with pytest.raises(sf.ConfigurationError, match=f"takes no option '{option}'; valid options: rcond"):
        sf.backend("analytic", **{option: -1.0})


# --- 10. a masked u_nom is refused, on both engines -------------------------------------------------------------

@pytest.mark.parametrize("engine", ["numpy", "compiled"])
@given(mask=st.lists(st.booleans(), min_size=6, max_size=6))
@settings(max_examples=10, deadline=None)
def test_a_masked_u_nom_is_a_state_error(engine, mask):
    filt = sf.SafetyFilter(box_and_cone(), dt=1e-3, engine=engine)
    with pytest.raises(sf.StateError, match="masked array"):
        filt.step(sf.CartesianState([0, 0, 0]), np.ma.masked_array(np.zeros(6), mask=mask))


# --- 11. bools and strings are not numbers ----------------------------------------------------------------------

G = -2.0
BOOL_CASES = [
    (lambda: sf.Sphere(center=[0, 0, 0], radius=True, gamma=G), sf.ConfigurationError, "radius"),
    (lambda: sf.Sphere(center=[True, False, False], radius=1.0, gamma=G), sf.ConfigurationError, "center"),
    (lambda: sf.Sphere(center=[1.0, True, 0.0], radius=1.0, gamma=G), sf.ConfigurationError, "center"),
    (lambda: sf.CartesianBox(lower=[False] * 3, upper=[True] * 3, gamma=G), sf.ConfigurationError, "lower"),
    (lambda: sf.CartesianBox(lower=np.zeros(3), upper=np.ones(3, dtype=bool), gamma=G), sf.ConfigurationError,
     "upper"),
    (lambda: sf.OrientationCone(axis=[True, False, False], reference=[0, 0, 1], max_angle=0.1, gamma=G),
     sf.ConfigurationError, "axis"),
    (lambda: sf.QPBackend("daqp", u_min=True), sf.ConfigurationError, "u_min"),
    (lambda: sf.QPBackend("daqp", u_max=[1.0, True]), sf.ConfigurationError, "u_max"),
    (lambda: sf.QPBackend("daqp", weight=True), sf.ConfigurationError, "weight"),
    (lambda: sf.CartesianState(position=[True, False, True]), sf.StateError, "position"),
    (lambda: sf.CartesianState(position="abc"), sf.StateError, "position"),
    (lambda: sf.CartesianState(position=["1", "2", "3"]), sf.StateError, "position"),
]


@pytest.mark.parametrize("case", range(len(BOOL_CASES)))
def test_bools_and_strings_are_refused_with_the_parameters_error_kind(case):
    call, kind, name = BOOL_CASES[case]
    with pytest.raises(kind, match=name):
        call()


@given(st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_numbers_are_still_taken(p):
    np.testing.assert_array_equal(sf.CartesianState(position=p).position, p)
    np.testing.assert_array_equal(sf.CartesianState(position=np.array(p, dtype=np.float32)).position,
                                  np.array(p, dtype=np.float32))


# --- 13, 14. a FunctionConstraint's function cannot write into the state; a probe that raises is named ----------

def _writer(p, R):
    p[0] = 5.0
    return p[0] - 1.0


@pytest.mark.parametrize("engine", ["numpy", "auto"])  # the compiled core refuses a FunctionConstraint
@given(x=st.floats(-0.5, 0.5))
@settings(max_examples=10, deadline=None)
def test_a_function_that_writes_into_its_pose_is_a_fallback_and_the_state_is_unchanged(engine, x):
    con = sf.FunctionConstraint(_writer, gamma=-2.0, size=1, name="writer")
    filt = sf.SafetyFilter([con], dt=1e-3, engine=engine)
    state = sf.CartesianState([x, 0.0, 0.0])
    before = state.position.copy()
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.FALLBACK and "writer" in res.detail and "read-only" in res.detail
    np.testing.assert_array_equal(state.position, before)


def test_a_function_that_raises_at_the_size_probe_is_a_configuration_error_naming_it():
    def bad_float(p, R):
        return 1.0 / float(p[0])

    with pytest.raises(sf.ConfigurationError, match=r"bad_float.*ZeroDivisionError.*size="):
        sf.FunctionConstraint(bad_float, gamma=-2.0, name="f")
    assert sf.FunctionConstraint(bad_float, gamma=-2.0, size=1).size == 1  # with size=, no probe


# ----------------------------------------------------------------- states whose arrays were replaced in place

@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("field, value", [("position", np.array([0.69, 0.2, -0.4, 7.0])),
                                          ("position", np.array([0.69, 0.2])), ("position", "abc"),
                                          ("twist", np.zeros(7)), ("position", np.zeros(3, complex))])
def test_a_cartesian_state_array_replaced_by_another_size_is_refused_naming_it(engine, field, value):
    # found by a probe: a 4-vector position stepped "corrected" (its 4th entry ignored); a short one fell back
    filt = sf.SafetyFilter(sf.CartesianBox([0, 0, -1], [0.7, 0.7, 1], gamma=-18.0), dt=1e-3, engine=engine)
    state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[1.0, 0, 0])
    setattr(state, field, value)
    with pytest.raises(sf.StateError, match=rf"state\.{field} must be"):
        filt.step(state, np.zeros(6))


def test_a_joint_state_array_replaced_by_a_list_is_refused_naming_it():
    robot = sf.Manipulator.panda(dt=1e-3)
    filt = sf.SafetyFilter(sf.joint_limits(robot), dt=1e-3, system=robot)
    state = robot.state()
    state.q = state.q.tolist()
    with pytest.raises(sf.StateError, match=r"state\.q and state\.v must be float arrays"):
        filt.step(state, np.zeros(robot.nv))


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("value", [np.ma.masked_array([0.69, 0.2, -0.4], mask=[0, 1, 0]),
                                   np.array(["0.69", "0.2", "-0.4"]), np.array([True, False, True]),
                                   (True, 0.2, 0.1), np.array([0.69, 0.2, -0.4], dtype=object)])
def test_a_cartesian_state_array_of_another_kind_is_refused_by_both_engines(engine, value):
    # the second probe: a masked position stepped "corrected" compiled and "recovering" on numpy; text fell back
    filt = sf.SafetyFilter(sf.CartesianBox([0, 0, -1], [0.7, 0.7, 1], gamma=-18.0), dt=1e-3, engine=engine)
    state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[1.0, 0, 0])
    state.position = value
    with pytest.raises(sf.StateError, match=r"state\.position must be 3 real numbers"):
        filt.step(state, np.zeros(6))
    with pytest.raises(sf.StateError, match=r"state\.position must be"):
        sf.CartesianSystem(dt=1e-3).step(state, np.zeros(6))


@pytest.mark.parametrize("value", [[0.69, 0.2, -0.4], np.array([0.69, 0.2, -0.4], np.float32),
                                   np.repeat([0.69, 0.2, -0.4], 2)[::2], np.array([0, 0, 0])])
def test_a_cartesian_state_array_of_numbers_steps_alike_on_both_engines(value):
    results = []
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(sf.CartesianBox([0, 0, -1], [0.7, 0.7, 1], gamma=-18.0), dt=1e-3, engine=engine)
        state = sf.CartesianState([0.69, 0.2, -0.4], velocity=[1.0, 0, 0])
        state.position = value
        results.append(filt.step(state, np.zeros(6)))
    assert results[0].status == results[1].status
    np.testing.assert_allclose(results[0].u, results[1].u, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("kind", ["masked", "object", "text", "complex"])
def test_a_joint_state_array_of_another_kind_is_refused_naming_it(kind):
    robot = sf.Manipulator.panda(dt=1e-3)
    state = robot.state()
    q = state.q
    state.q = {"masked": np.ma.masked_array(q, mask=[0] * 6 + [1]), "object": q.astype(object),
               "text": q.astype(str), "complex": q.astype(complex)}[kind]
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(sf.joint_limits(robot), dt=1e-3, system=robot, engine=engine)
        with pytest.raises(sf.StateError, match=r"state\.q must be 7 real numbers"):
            filt.step(state, np.zeros(robot.nv))
    with pytest.raises(sf.StateError, match=r"state\.q must be 7 real numbers"):
        robot.step(state, np.zeros(robot.nv))
