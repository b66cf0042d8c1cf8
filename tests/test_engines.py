"""The two engines agree: the compiled core and the numpy reference give the same step.

Every row type, law and backend (analytic, qp:daqp, qp:osqp, with and without input bounds), on states
inside, on and outside the set and at the singular points (sphere centres, the cone's axis), single steps and
whole episodes: the same command (1e-11 relative for the analytic backend, the solver's tolerance for a QP),
the same status, and the same kind of ``detail`` (its text with the numbers taken out: the numbers are
round-off apart where least squares are involved). A change to one engine alone breaks these tests.
"""

from __future__ import annotations

import copy
import pickle
import re
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter import engine as engines
from tests.conftest import assert_no_growth

T = 1e-3
LAWS = ("conventional", "reduced", "reduced-paper", "discrete", "ecbf", "dcbf")
BACKENDS = ("analytic", "qp:daqp", "qp:osqp", "qp:daqp+bounds")
ROWS = ("box", "halfspace", "sphere-in", "sphere-out", "cone")
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def make_law(name: str):
    return {"conventional": lambda: sf.InvarianceLaw(), "reduced": lambda: sf.ChatteringReduction(dt=T),
            "reduced-paper": lambda: sf.ChatteringReduction(dt=T, variant="paper"),
            "discrete": lambda: sf.DiscreteInvarianceLaw(dt=T), "ecbf": lambda: sf.ExponentialCBF(),
            "dcbf": lambda: sf.DiscreteCBF(dt=T)}[name]()


def make_backend(name: str):
    if name == "analytic":
        return sf.AnalyticBackend()
    if name == "qp:daqp+bounds":
        return sf.QPBackend("daqp", u_min=-40.0, u_max=40.0, slack_penalty=1e6)
    return sf.backend(name)


def make_rows(kinds, normals) -> list:
    rows = []
    for kind in kinds:
        if kind == "box":
            rows.append(sf.CartesianBox([-0.2, -0.25, -np.inf], [0.2, 0.25, 0.3], gamma=-18.0))
        elif kind == "halfspace":
            rows.append(sf.HalfSpace(normal=normals, offset=[0.15, 0.2], gamma=-10.0))
        elif kind == "sphere-in":
            rows.append(sf.Sphere([0.0, 0.0, 0.0], 0.3, gamma=-10.0, name="room"))
        elif kind == "sphere-out":
            rows.append(sf.Sphere([[0.1, 0.0, 0.0], [0.0, -0.1, 0.05]], [0.05, 0.04], gamma=-15.0, keep="out",
                                  name="obstacle"))
        else:
            rows.append(sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(15.0), gamma=-12.0))
    return rows


def pair(kinds, law, backend, normals):
    """The same filter on each engine."""
    parts = dict(system=sf.CartesianSystem(dt=T), check_braking=False)
    compiled = sf.SafetyFilter(make_rows(kinds, normals), make_law(law), make_backend(backend), engine="compiled",
                               **parts)
    parts = dict(system=sf.CartesianSystem(dt=T), check_braking=False)
    numpy_ = sf.SafetyFilter(make_rows(kinds, normals), make_law(law), make_backend(backend), engine="numpy",
                             **parts)
    return compiled, numpy_


def kind_of(detail):
    return None if detail is None else re.sub(r"[-+]?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?", "#", detail)


def assert_same(a: sf.FilterResult, b: sf.FilterResult, backend: str, where: str) -> None:
    assert a.status == b.status, (f"{where}: status {a.status} (compiled) != {b.status} (numpy); "
                                  f"{a.detail!r} / {b.detail!r}")
    assert kind_of(a.detail) == kind_of(b.detail), f"{where}: detail {a.detail!r} != {b.detail!r}"
    scale = 1.0 + float(np.abs(b.u).max())
    tol = 1e-11 if backend == "analytic" else 1e-6
    if a.status == "overconstrained":
        tol = 1e-9  # least squares by another factorization (SVD of the same matrix)
    if a.status == "inaccurate" and a.detail and "did not converge" in a.detail:
        # the discrete law's prediction stopped before it converged: its last iterate amplifies the engines'
        # last-bit differences (docs/concepts.md: 3.5e-7 relative seen)
        tol = 1e-5
    assert float(np.abs(a.u - b.u).max()) <= tol * scale, f"{where}: u {a.u} != {b.u}"
    for name in ("h", "hdot", "phi", "z_nom", "zhat", "z_law"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(y[np.isfinite(y)]).max(initial=0.0)),
                                   err_msg=f"{where}: {name}")
    np.testing.assert_array_equal(a.active, b.active, err_msg=f"{where}: active")
    np.testing.assert_array_equal(a.binding, b.binding, err_msg=f"{where}: binding")


unit = st.floats(-1.0, 1.0)
vec3 = st.tuples(unit, unit, unit)


@st.composite
def states(draw):
    """States inside, near and outside the rows, and the singular points (centres, the cone's axis)."""
    family = draw(st.sampled_from(("inside", "face", "outside", "centre", "axis", "fast")))
    p = np.array(draw(vec3)) * 0.35
    if family == "centre":
        p = np.array([0.1, 0.0, 0.0]) if draw(st.booleans()) else np.zeros(3)
        p = p + np.array(draw(vec3)) * draw(st.sampled_from((0.0, 1e-13, 1e-4)))
    elif family == "face":
        p[0] = 0.2 + draw(st.sampled_from((-1e-3, 0.0, 2e-10, 1e-3)))
    elif family == "outside":
        p = p * 2.0
    axis = np.array(draw(vec3)) + np.array([1e-3, 0, 0])
    angle = draw(st.sampled_from((0.0, 1e-9, 0.05, 0.2, 0.3, 3.0)) if family == "axis" else st.floats(0.0, 0.4))
    half = 0.5 * angle
    q = np.concatenate([[np.cos(half)], np.sin(half) * axis / np.linalg.norm(axis)])
    speed = 8.0 if family == "fast" else 1.0
    v = np.array(draw(vec3)) * speed
    w = np.array(draw(vec3)) * 3.0 * speed
    return sf.CartesianState(position=p, quaternion=q, velocity=v, angular_velocity=w)


normals_st = st.lists(vec3.filter(lambda n: np.linalg.norm(n) > 0.2), min_size=2, max_size=2)


@SETTINGS
@given(kinds=st.lists(st.sampled_from(ROWS), min_size=1, max_size=4, unique=True),
       law=st.sampled_from(LAWS), backend=st.sampled_from(BACKENDS), normals=normals_st,
       state=states(), u_nom=st.tuples(*[st.floats(-50, 50)] * 6))
def test_one_step_is_the_same_on_both_engines(kinds, law, backend, normals, state, u_nom):
    compiled, reference = pair(kinds, law, backend, normals)
    assert compiled.engine == "compiled" and reference.engine == "numpy"
    u = np.array(u_nom)
    assert_same(compiled.step(state, u), reference.step(state, u), backend, f"{kinds} {law} {backend}")


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS)
def test_whole_episodes_are_the_same_on_both_engines(law, backend):
    """An episode of pushes through every row type: the numpy engine's command drives the state, and the
    compiled engine steps on the same states (out= on both: the results' own buffers)."""
    rng = np.random.default_rng(LAWS.index(law) * 10 + BACKENDS.index(backend))
    normals = [[1.0, 0.2, 0.0], [-0.3, 1.0, 0.1]]
    compiled, reference = pair(ROWS, law, backend, normals)
    state = sf.CartesianState(position=[0.15, 0.05, 0.0], velocity=[0.6, 0.0, 0.0], angular_velocity=[0.0, 0.0, 2.0])
    ra, rb = compiled.new_result(), reference.new_result()
    push = np.zeros(6)
    for k in range(400):
        if k % 50 == 0:
            push = rng.normal(size=6) * np.array([8, 8, 8, 20, 20, 20])
        a, b = compiled.step(state, push, out=ra), reference.step(state, push, out=rb)
        assert_same(a, b, backend, f"{law} {backend} step {k}")
        reference.system.step(state, b.u, out=state)


def test_every_built_in_part_runs_compiled():
    for law in LAWS:
        for backend in BACKENDS:
            compiled, _ = pair(ROWS, law, backend, [[1, 0, 0], [0, 1, 0]])
            assert compiled.engine == "compiled"


def test_the_manipulator_steps_the_same_on_both_engines():
    robot = sf.Manipulator.panda(dt=T)
    p0, _ = robot.frame_pose(robot.q_home)
    rng = np.random.default_rng(7)

    def scene():
        box = sf.CartesianBox(p0 + np.array([-0.2, -0.3, -0.25]), p0 + np.array([0.05, 0.3, 0.25]), gamma=-5.0)
        cone = sf.OrientationCone([0, 0, 1], [0, 0, -1], np.deg2rad(9.0), gamma=-12.0)
        return [box, cone, *sf.joint_limits(robot)]

    for law in LAWS:
        for backend in ("analytic", "qp:daqp"):
            a_f = sf.SafetyFilter(scene(), make_law(law), make_backend(backend), system=robot, engine="compiled")
            b_f = sf.SafetyFilter(scene(), make_law(law), make_backend(backend), system=robot, engine="numpy")
            for k in range(60):
                state = robot.state(q=robot.q_home + rng.normal(size=7) * 0.3, v=rng.normal(size=7) * 0.5)
                u = rng.normal(size=7) * 5.0
                assert_same(a_f.step(state, u), b_f.step(state, u), backend, f"panda {law} {backend} {k}")


def test_unsupported_parts_are_named():
    fc = sf.FunctionConstraint(lambda p, R: np.array([p[0] - 1.0]), gamma=-10.0,
                               gradient=lambda p, R: np.array([[1.0, 0, 0, 0, 0, 0]]), name="wall")
    box = sf.CartesianBox([-1, -1, -1], [1, 1, 1], gamma=-10.0)
    with pytest.raises(sf.ConfigurationError, match="'wall' \\(FunctionConstraint\\)"):
        sf.SafetyFilter([box, fc], sf.DiscreteInvarianceLaw(dt=T), engine="compiled")
    auto = sf.SafetyFilter([box, fc], sf.DiscreteInvarianceLaw(dt=T))
    assert auto.engine == "numpy"
    with pytest.raises(sf.ConfigurationError, match="engine must be one of"):
        sf.SafetyFilter(box, sf.DiscreteInvarianceLaw(dt=T), engine="fast")

    class MyLaw(sf.DiscreteInvarianceLaw):
        pass

    with pytest.raises(sf.ConfigurationError, match="the law \\(MyLaw\\)"):
        sf.SafetyFilter(box, MyLaw(dt=T), engine="compiled")
    assert engines.unsupported(sf.ConstraintSet(box), sf.DiscreteInvarianceLaw(dt=T), sf.AnalyticBackend(),
                               sf.CartesianSystem(dt=T)) == []


def test_a_compiled_step_with_out_allocates_nothing():
    box = sf.CartesianBox([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], gamma=-18.0)
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)
    filt = sf.SafetyFilter([box, cone], sf.ChatteringReduction(dt=T))
    assert filt.engine == "compiled"
    state = sf.CartesianState(position=[0.195, 0.0, 0.0], velocity=[0.5, 0, 0])
    u, out = np.zeros(6), filt.new_result()
    for _ in range(100):  # warm up (first-call caches)
        filt.step(state, u, out=out)
    assert out.status == "corrected"
    assert_no_growth(lambda: filt.step(state, u, out=out), 2000)


def test_a_compiled_step_releases_the_gil():
    box = sf.CartesianBox([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], gamma=-18.0)
    filt = sf.SafetyFilter(box, sf.DiscreteInvarianceLaw(dt=T))
    state = sf.CartesianState(position=[0.195, 0.0, 0.0], velocity=[0.5, 0, 0])
    filt.step(state, np.zeros(6))
    assert filt._core.released_gil  # the core checks, inside its step, that this thread does not hold the GIL


def test_threads_step_their_own_filters_as_alone():
    """Two threads, each with its own compiled filter on one shared system: each gets the commands it gets
    alone (the filters share no per-step state)."""
    system = sf.CartesianSystem(dt=T)
    box = sf.CartesianBox([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], gamma=-18.0)
    states = [sf.CartesianState(position=[0.1 + 0.09 * k / 500, 0.0, 0.0], velocity=[0.5, 0.1, 0]) for k in range(500)]
    alone = [sf.SafetyFilter(box, sf.DiscreteInvarianceLaw(dt=T), system=system).step(s, np.zeros(6)).u.copy()
             for s in states]
    results: dict[int, list] = {}

    def work(i):
        filt = sf.SafetyFilter(box, sf.DiscreteInvarianceLaw(dt=T), system=system)
        results[i] = [filt.step(s, np.zeros(6)).u.copy() for s in states]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        np.testing.assert_array_equal(np.array(results[i]), np.array(alone))


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda f: pickle.loads(pickle.dumps(f))])
def test_copies_keep_the_engine_and_step_the_same(clone):
    box = sf.CartesianBox([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], gamma=-18.0)
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(box, sf.DiscreteInvarianceLaw(dt=T), engine=engine)
        twin = clone(filt)
        assert twin.engine == engine
        state = sf.CartesianState(position=[0.195, 0.0, 0.0], velocity=[0.5, 0, 0])
        a, b = filt.step(state, np.zeros(6)), twin.step(state, np.zeros(6))
        np.testing.assert_array_equal(a.u, b.u)
        assert a.status == b.status == "corrected"


def test_the_enforced_rows_are_the_same_on_both_engines():
    """With the discrete law's exact prediction (a cone): the rows each step enforced, on every step of an
    episode (the steps the core completes and those it hands to the numpy engine)."""
    normals = [[1.0, 0.2, 0.0], [-0.3, 1.0, 0.1]]
    compiled, reference = pair(("box", "cone"), "discrete", "analytic", normals)
    assert compiled._pred is not None
    state = sf.CartesianState(position=[0.15, 0.0, 0.0], velocity=[0.6, 0.0, 0.0], angular_velocity=[0.0, 0.0, 3.0])
    for k in range(300):
        push = np.array([5.0, 0, 0, 0, 0, 10.0]) if k < 150 else np.array([-5.0, 0, 0, 0, 0, -10.0])
        a, b = compiled.step(state, push), reference.step(state, push)
        assert_same(a, b, "analytic", f"step {k}")
        for x, y in zip(compiled.enforced_rows(), reference.enforced_rows(), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        reference.system.step(state, b.u, out=state)


def _outcome(filt, state, u):
    try:
        res = filt.step(state, u)
    except Exception as exc:  # the kind and the text of an error are part of the behaviour
        return (type(exc).__name__, str(exc))
    return (str(res.status), kind_of(res.detail), res.u.tolist())


@pytest.mark.parametrize("replace", ["strided-twist", "strided-position", "strided-quaternion", "short-position",
                                     "long-twist", "column-position", "list-position", "list-quaternion",
                                     "complex-position", "matrix-quaternion"])
def test_a_state_whose_arrays_were_replaced_steps_as_on_the_numpy_engine(replace):
    """Arrays replaced in place by views, other sizes or non-arrays: the compiled engine gives the numpy
    engine's outcome (the same step, fallback or error)."""
    compiled, reference = pair(ROWS, "reduced", "analytic", [[1.0, 0.2, 0.0], [-0.3, 1.0, 0.1]])
    outcomes = []
    for filt in (compiled, reference):
        state = sf.CartesianState(position=[0.1, 0.05, 0.1], velocity=[0.3, 0.1, 0.0], angular_velocity=[0, 0, 0.2])
        if replace == "strided-twist":
            state.twist = np.repeat(state.twist, 2)[::2]
        elif replace == "strided-position":
            state.position = np.repeat(state.position, 2)[::2]
        elif replace == "strided-quaternion":
            state.quaternion = np.repeat(state.quaternion, 2)[::2]
        elif replace == "short-position":
            state.position = np.zeros(2)
        elif replace == "long-twist":
            state.twist = np.zeros(7)
        elif replace == "column-position":
            state.position = np.zeros((3, 1))
        elif replace == "list-position":
            state.position = [0.1, 0.05, 0.1]
        elif replace == "list-quaternion":
            state.quaternion = [1.0, 0.0, 0.0, 0.0]
        elif replace == "complex-position":
            state.position = np.zeros(3, complex)
        else:
            state.quaternion = np.array([[1.0, 0.0], [0.0, 0.0]])
        outcomes.append(_outcome(filt, state, np.zeros(6)))
    assert outcomes[0] == outcomes[1]


@pytest.mark.parametrize("law", ["reduced", "discrete", "conventional"])
def test_a_closed_loop_along_several_faces_is_the_same_on_both_engines(law):
    """The pyramid's apex (`overconstrained`): the pose slides along four planes, with h at round-off of 0 on
    many steps. Both engines sum the rows' products in one order, so the laws' ties go the same way: the same
    statuses over the whole run, and the same command on the numpy run's states."""
    runs = {engine: sf.simulate("overconstrained", law, "analytic", engine=engine) for engine in ("compiled", "numpy")}
    assert runs["compiled"].meta["engine"] == "compiled" and runs["numpy"].meta["engine"] == "numpy"
    assert runs["compiled"].status_counts() == runs["numpy"].status_counts()
    np.testing.assert_allclose(runs["compiled"].u, runs["numpy"].u, rtol=0, atol=1e-9)


def _panda_scene(robot):
    p0, _ = robot.frame_pose(robot.q_home)
    box = sf.CartesianBox(p0 + np.array([-0.2, -0.3, -0.25]), p0 + np.array([0.05, 0.3, 0.25]), gamma=-5.0)
    cone = sf.OrientationCone([0, 0, 1], [0, 0, -1], np.deg2rad(9.0), gamma=-12.0)
    return [box, cone, *sf.joint_limits(robot)]


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), speed=st.sampled_from((0.0, 0.5, 4.0)))
def test_the_cores_kinematics_are_the_python_ones(seed, speed):
    """The core's kinematics (Pinocchio's C++ library on the model handed over by saveToString): the frame's
    pose, ``J``, twist and classical drift equal ManipulatorKinematics' (Pinocchio's Python bindings) to 1e-12,
    and the step on them gives the command of the step on the Python kinematics (``step_frame``)."""
    robot = sf.Manipulator.panda(dt=T)
    rng = np.random.default_rng(seed)
    state = robot.state(q=robot.random_configuration(rng), v=rng.normal(size=7) * speed)
    filt = sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot, engine="compiled")
    assert filt._core.computes_kinematics
    u = rng.normal(size=7) * 5.0
    a = filt.step(state, u)
    p, R, twist, J, drift = filt._core.frame_kinematics()
    kin = robot.bind().kinematics(state)
    for x, y, name in ((p, kin.position, "p"), (R, kin.rotation, "R"), (twist, kin.twist, "twist"),
                       (J, kin.jacobian, "J"), (drift, kin.drift, "drift")):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * (1.0 + np.abs(y).max()), err_msg=name)
    # the same rows, law and backend on the Python side's kinematics
    code = filt._core.step_frame(kin.position, kin.rotation, kin.twist, kin.jacobian, kin.drift, kin.q, kin.qd, u)
    assert code >= 0
    np.testing.assert_allclose(filt._u, a.u, rtol=0, atol=1e-12 * (1.0 + np.abs(a.u).max()))


def test_a_compiled_manipulator_step_makes_no_pinocchio_call_from_python(monkeypatch):
    import pinocchio as pin

    robot = sf.Manipulator.panda(dt=T)
    filt = sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot, engine="compiled")
    state, u = robot.state(v=np.full(7, 0.2)), np.zeros(7)
    before = filt.step(state, u)

    def boom(*args, **kwargs):
        raise AssertionError("a Pinocchio call from Python on the compiled step")

    for name in ("computeJointJacobiansTimeVariation", "computeJointJacobians", "updateFramePlacement",
                 "getFrameJacobian", "getFrameJacobianTimeVariation", "forwardKinematics", "framesForwardKinematics"):
        monkeypatch.setattr(pin, name, boom)
    after = filt.step(state, u)
    np.testing.assert_array_equal(before.u, after.u)
    assert before.status == after.status
    assert filt._core.released_gil


def test_a_core_built_against_another_pinocchio_does_not_take_the_manipulator(monkeypatch):
    robot = sf.Manipulator.panda(dt=T)
    monkeypatch.setattr(engines, "_CORE_PINOCCHIO", "0.0.1")
    with pytest.raises(sf.ConfigurationError, match=r"built against Pinocchio 0\.0\.1 and this process runs Pinocchio"):
        sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot, engine="compiled")
    assert sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot).engine == "numpy"
    # the Cartesian system needs no Pinocchio: still compiled
    box = sf.CartesianBox([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2], gamma=-18.0)
    assert sf.SafetyFilter(box, sf.ChatteringReduction(dt=T)).engine == "compiled"
    monkeypatch.setattr(engines, "_CORE_PINOCCHIO", None)
    assert any("has no Pinocchio" in part for part in engines.unsupported(
        sf.ConstraintSet(_panda_scene(robot)), sf.ChatteringReduction(dt=T), sf.AnalyticBackend(), robot))


@pytest.mark.parametrize("replace", ["nan-q", "inf-v", "short-q", "long-v", "strided-q", "strided-v", "column-q",
                                     "list-q", "complex-v", "not-a-joint-state"])
def test_a_joint_state_whose_arrays_were_replaced_steps_as_on_the_numpy_engine(replace):
    """The compiled manipulator step checks the joint state as the numpy engine does (the same error, or the
    same step on arrays of any strides)."""
    robot = sf.Manipulator.panda(dt=T)
    outcomes = []
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot, engine=engine)
        state = robot.state(v=np.full(7, 0.2))
        if replace == "nan-q":
            state.q[3] = np.nan
        elif replace == "inf-v":
            state.v[0] = np.inf
        elif replace == "short-q":
            state.q = np.zeros(6)
        elif replace == "long-v":
            state.v = np.zeros(8)
        elif replace == "strided-q":
            state.q = np.repeat(state.q, 2)[::2]
        elif replace == "strided-v":
            state.v = np.repeat(state.v, 2)[::2]
        elif replace == "column-q":
            state.q = state.q.reshape(7, 1)
        elif replace == "list-q":
            state.q = state.q.tolist()
        elif replace == "complex-v":
            state.v = state.v.astype(complex)
        else:
            state = sf.CartesianState(position=[0.3, 0.0, 0.5])
        outcomes.append(_outcome(filt, state, np.zeros(7)))
    assert outcomes[0] == outcomes[1]


def test_a_huge_joint_state_is_judged_as_on_the_numpy_engine():
    """Finiteness is the sum of q plus the sum of v on both engines (an overflow of a partial sum included)."""
    robot = sf.Manipulator.panda(dt=T)
    outcomes = []
    for engine in ("compiled", "numpy"):
        filt = sf.SafetyFilter(_panda_scene(robot), sf.ChatteringReduction(dt=T), system=robot, engine=engine)
        state = robot.state()
        state.q[:] = [1.5e308, 0, 0, 0, 0, 0, 0]
        state.v[:] = [1e308, -1e308, 0, 0, 0, 0, 0]
        outcomes.append(_outcome(filt, state, np.zeros(7)))
    assert outcomes[0] == outcomes[1]


@pytest.mark.parametrize("backend", ["qp:daqp", "qp:osqp", "qp:daqp+bounds"])
def test_the_predicted_qp_steps_run_in_the_core_and_are_the_numpy_ones(backend):
    """The discrete law's exact prediction with a QP backend (box + cone): the core iterates it (Newton: after
    each QP solve it predicts at the command and asks Python for another solve while the model misses), so the
    predicted steps no longer go to the numpy engine (``numpy_steps``: only those whose QP Python resumes, the
    infeasible ones with input bounds); every step of the episode is the numpy engine's."""
    normals = [[1.0, 0.2, 0.0], [-0.3, 1.0, 0.1]]
    compiled, reference = pair(("box", "cone"), "discrete", backend, normals)
    core = compiled._core
    state = sf.CartesianState(position=[0.15, 0.0, 0.0], velocity=[0.6, 0.0, 0.0], angular_velocity=[0.0, 0.0, 3.0])
    resumed = 0
    for k in range(300):
        push = np.array([5.0, 0, 0, 0, 0, 10.0]) if k < 150 else np.array([-5.0, 0, 0, 0, 0, -10.0])
        before = core.numpy_steps
        a, b = compiled.step(state, push), reference.step(state, push)
        assert_same(a, b, backend, f"step {k}")
        if core.numpy_steps > before:
            resumed += 1
            assert b.status not in ("ok", "corrected"), f"step {k}: a {b.status} step went to numpy"
        reference.system.step(state, b.u, out=state)
    assert core.predicted_steps > 100
    assert resumed == core.numpy_steps
    if "bounds" not in backend:
        assert core.numpy_steps == 0


@SETTINGS
@given(backend=st.sampled_from(("qp:daqp", "qp:osqp", "qp:daqp+bounds")), state=states(),
       u_nom=st.tuples(*[st.floats(-50, 50)] * 6), normals=normals_st)
def test_one_predicted_qp_step_is_the_same_on_both_engines(backend, state, u_nom, normals):
    compiled, reference = pair(("box", "cone", "sphere-out"), "discrete", backend, normals)
    u = np.array(u_nom)
    assert_same(compiled.step(state, u), reference.step(state, u), backend, f"{backend}")

