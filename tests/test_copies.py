"""Copies, pickles and threads: a copy behaves exactly as the original, and filters never share per-step state."""

from __future__ import annotations

import copy
import dataclasses
import pickle
import sys
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter import control, scenarios

from .conftest import random_quaternion

COPIES = {"deepcopy": copy.deepcopy, "pickle": lambda obj: pickle.loads(pickle.dumps(obj))}
SLOW = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
BOX_LO, BOX_HI = np.array([-0.2, -0.2, -0.2]), np.array([0.2, 0.2, 0.2])


def _backend_or_skip(name: str) -> sf.Backend:
    try:
        return sf.backend(name)
    except ImportError as exc:
        pytest.skip(f"{name} is not installed here: {exc}")


def _panda_or_skip(dt: float = 1e-3) -> sf.Manipulator:
    try:
        return sf.Manipulator.panda(dt=dt)
    except ImportError as exc:
        pytest.skip(str(exc))


def _cartesian_set() -> sf.ConstraintSet:
    return sf.ConstraintSet([
        sf.CartesianBox(BOX_LO, BOX_HI, gamma=-10.0),
        sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.4, gamma=-8.0),
        sf.Sphere([0.0, 0.0, 0.0], 0.3, gamma=-9.0, name="ball"),
        sf.HalfSpace([[1.0, 1.0, 0.0], [0.0, -1.0, 1.0]], [0.22, 0.25], gamma=-7.0, name="planes"),
    ])


def _random_cartesian(rng: np.random.Generator) -> tuple[sf.CartesianState, np.ndarray]:
    """A state near the box faces moving about, and a nominal command: many steps have binding rows."""
    axis = rng.normal(size=3)
    q = random_quaternion(rng) if rng.random() < 0.3 else np.r_[np.cos(0.2), np.sin(0.2) * axis / np.linalg.norm(axis)]
    state = sf.CartesianState(rng.uniform(BOX_LO * 1.05, BOX_HI * 1.05), q, rng.normal(scale=0.5, size=3),
                              rng.normal(scale=0.5, size=3))
    return state, rng.normal(scale=5.0, size=6)


def _run(filt: sf.SafetyFilter, inputs) -> tuple[list[np.ndarray], list[str]]:
    us, statuses = [], []
    for state, u_nom in inputs:
        res = filt.step(state, u_nom)
        us.append(res.u.copy())
        statuses.append(str(res.status))
    return us, statuses


def _assert_same_run(a, b) -> None:
    assert a[1] == b[1]
    for ua, ub in zip(a[0], b[0], strict=True):
        np.testing.assert_array_equal(ua, ub)


# --- filters on the Cartesian system: every law and every installed backend -------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("backend", sf.backend_names())
@settings(max_examples=4, **SLOW)
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(sf.LAW_NAMES))
def test_copied_filter_gives_the_same_commands(backend, how, seed, law):
    """A copy made before the first step gives bit-identical commands and statuses on a random run."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    filt = sf.SafetyFilter(_cartesian_set(), sf.make_law(law, dt=dt), _backend_or_skip(backend),
                           sf.CartesianSystem(dt=dt))
    twin = COPIES[how](filt)
    assert twin.labels == filt.labels and twin.dt == filt.dt
    inputs = [_random_cartesian(rng) for _ in range(12)]
    _assert_same_run(_run(twin, inputs), _run(filt, inputs))


@pytest.mark.parametrize("how", list(COPIES))
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(sf.LAW_NAMES), first=st.integers(0, 10))
def test_analytic_filter_copied_mid_run_continues_identically(how, seed, law, first):
    """The analytic backend and the laws keep nothing between steps: a copy made at any time agrees bit for bit."""
    rng = np.random.default_rng(seed)
    filt = sf.SafetyFilter(_cartesian_set(), sf.make_law(law, dt=1e-3), sf.AnalyticBackend(),
                           sf.CartesianSystem(dt=1e-3))
    _run(filt, [_random_cartesian(rng) for _ in range(first)])
    twin = COPIES[how](filt)
    inputs = [_random_cartesian(rng) for _ in range(10)]
    _assert_same_run(_run(twin, inputs), _run(filt, inputs))


def _closed_loop_max_x(filt: sf.SafetyFilter, system, steps: int) -> float:
    """Push at 20 m/s^2 into the box face x = BOX_HI[0] and return the largest x reached."""
    state = sf.CartesianState([0.1, 0.0, 0.0], velocity=[0.5, 0.0, 0.0])
    u_nom = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    x_max = -np.inf
    for _ in range(steps):
        res = filt.step(state, u_nom)
        system.step(state, res.u, out=state)
        x_max = max(x_max, float(state.position[0]))
    return x_max


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
def test_copied_filter_follows_the_state_it_is_given(how, backend):
    """Regression: a copied filter read the state it was copied at, and the frame left the box by 52 mm."""
    dt = 1e-3
    system = sf.CartesianSystem(dt=dt)
    filt = sf.SafetyFilter(sf.CartesianBox(BOX_LO, BOX_HI, gamma=-10.0), sf.DiscreteInvarianceLaw(dt),
                           _backend_or_skip(backend), system)
    filt.step(sf.CartesianState([0.0, 0.0, 0.0]), np.zeros(6))  # copied mid-life, as in a long-running process
    twin = COPIES[how](filt)
    x_twin = _closed_loop_max_x(twin, twin.system, 600)
    x_orig = _closed_loop_max_x(filt, system, 600)
    assert x_orig <= BOX_HI[0] + 1e-9
    assert x_twin <= BOX_HI[0] + 1e-9
    assert x_twin == x_orig


# --- manipulators --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("how", list(COPIES))
def test_copied_manipulator_reads_every_state(how):
    """Regression: an unpickled Manipulator kept the pose it was pickled at (its views into Pinocchio's data)."""
    robot = _panda_or_skip()
    robot.kinematics(robot.state())
    twin = COPIES[how](robot)
    assert twin.nq == robot.nq and twin.frame == robot.frame
    np.testing.assert_array_equal(twin.acceleration_limit, robot.acceleration_limit)
    rng = np.random.default_rng(3)
    for _ in range(10):
        state = robot.state(robot.random_configuration(rng, 0.1), rng.normal(size=robot.nv))
        mine, theirs = robot.kinematics(state), twin.kinematics(state)
        for attr in ("position", "rotation", "twist", "jacobian", "drift"):
            np.testing.assert_array_equal(getattr(theirs, attr), getattr(mine, attr), err_msg=attr)
        np.testing.assert_array_equal(twin.frame_pose(state.q)[0], robot.frame_pose(state.q)[0])


def _panda_filter(robot, backend: str = "analytic", law: str = "reduced") -> sf.SafetyFilter:
    p0 = robot.frame_pose(robot.q_home)[0]
    box = sf.CartesianBox(p0 - 0.05, p0 + 0.05, gamma=-5.0)
    return sf.SafetyFilter([box, *sf.joint_limits(robot)], sf.make_law(law, dt=robot.dt),
                           _backend_or_skip(backend), robot)


@pytest.mark.parametrize("how", list(COPIES))
def test_copied_panda_filter_keeps_the_box(how):
    """Regression: a copied Panda filter let the TCP leave the box by 220 mm with every status ok."""
    robot = _panda_or_skip()
    filt = COPIES[how](_panda_filter(robot))
    robot_c = filt.system
    p0 = robot_c.frame_pose(robot_c.q_home)[0]
    state = robot_c.state()
    u_nom = np.zeros(robot_c.nv)
    u_nom[0] = 5.0  # swing the base joint: the TCP moves sideways out of the box
    worst = 0.0
    for _ in range(500):
        res = filt.step(state, u_nom)
        robot_c.step(state, res.u, out=state)
        worst = max(worst, float(np.max(np.abs(robot_c.frame_pose(state.q)[0] - p0))))
    assert worst <= 0.05 + 1e-4


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
def test_copied_panda_filter_gives_the_same_commands(how, backend):
    robot = _panda_or_skip()
    filt = _panda_filter(robot, backend)
    twin = COPIES[how](filt)
    rng = np.random.default_rng(11)
    inputs = [(robot.state(robot.random_configuration(rng, 0.2), rng.normal(scale=0.5, size=robot.nv)),
               rng.normal(scale=5.0, size=robot.nv)) for _ in range(30)]
    ours, theirs = _run(filt, inputs), _run(twin, inputs)
    _assert_same_run(theirs, ours)
    assert set(ours[1]) - {"ok"}  # some steps correct the command: the comparison is not vacuous


# --- threads ------------------------------------------------------------------------------------------------

def _concurrently(jobs) -> list:
    """Run the callables in threads started together, with the interpreter switching threads very often."""
    results = [None] * len(jobs)
    barrier = threading.Barrier(len(jobs))

    def work(i):
        barrier.wait()
        results[i] = jobs[i]()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(jobs))]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    return results


def test_filters_sharing_a_cartesian_system_in_two_threads():
    """Regression: two filters sharing one system object read each other's states in two threads."""
    system = sf.CartesianSystem(dt=1e-3)
    rng = np.random.default_rng(5)
    runs = [[_random_cartesian(rng) for _ in range(1500)] for _ in range(2)]

    def make():
        return sf.SafetyFilter(_cartesian_set(), sf.make_law("reduced", dt=1e-3), sf.AnalyticBackend(), system)

    alone = [_run(make(), inputs) for inputs in runs]
    filters = [make() for _ in runs]
    together = _concurrently([lambda f=f, x=x: _run(f, x) for f, x in zip(filters, runs, strict=True)])
    for a, b in zip(alone, together, strict=True):
        _assert_same_run(b, a)


def test_filters_sharing_a_manipulator_in_two_threads():
    """Regression: two Panda filters sharing one Manipulator differed by up to 693 rad/s^2 in two threads."""
    robot = _panda_or_skip()
    rng = np.random.default_rng(6)
    runs = [[(robot.state(robot.random_configuration(rng, 0.2), rng.normal(scale=0.5, size=robot.nv)),
              rng.normal(scale=5.0, size=robot.nv)) for _ in range(400)] for _ in range(2)]
    alone = [_run(_panda_filter(robot), inputs) for inputs in runs]
    filters = [_panda_filter(robot) for _ in runs]
    together = _concurrently([lambda f=f, x=x: _run(f, x) for f, x in zip(filters, runs, strict=True)])
    for a, b in zip(alone, together, strict=True):
        _assert_same_run(b, a)


# --- the parts: constraints, sets, systems, laws, backends --------------------------------------------------

@pytest.mark.parametrize("how", list(COPIES))
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_copied_constraint_sets_give_the_same_rows(how, seed):
    rng = np.random.default_rng(seed)
    cs = _cartesian_set()
    fn = sf.FunctionConstraint(lambda p, R: np.array([p @ p - 0.05, R[2, 2] - 1.5]), gamma=-5.0, name="fn")
    for original in (cs, sf.ConstraintSet([*cs.constraints, fn])):
        twin = COPIES[how](original) if original is cs else copy.deepcopy(original)  # lambdas do not pickle
        assert twin.labels == original.labels
        for con in twin:
            assert twin.rows_of(con) == original.rows_of(original.constraints[twin.constraints.index(con)])
        system = COPIES[how](sf.CartesianSystem(dt=1e-3))
        for _ in range(5):
            state, _ = _random_cartesian(rng)
            a, b = original.evaluate_state(system, state), twin.evaluate_state(system, state)
            for attr in ("h", "hdot", "A", "b"):
                np.testing.assert_array_equal(getattr(b, attr), getattr(a, attr))


@pytest.mark.parametrize("how", list(COPIES))
def test_copied_constraints_keep_their_rows(how):
    robot = _panda_or_skip()
    cons = [*_cartesian_set().constraints, *sf.joint_limits(robot)]
    twins = [COPIES[how](con) for con in cons]
    cs, cs_twin = sf.ConstraintSet(cons), sf.ConstraintSet(twins)
    rng = np.random.default_rng(2)
    for _ in range(5):
        state = robot.state(robot.random_configuration(rng), rng.normal(size=robot.nv))
        a, b = cs.evaluate_state(robot, state), cs_twin.evaluate_state(robot, state)
        for attr in ("h", "hdot", "A", "b"):
            np.testing.assert_array_equal(getattr(b, attr), getattr(a, attr))


@pytest.mark.parametrize("how", list(COPIES))
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(sf.LAW_NAMES))
def test_copied_laws_give_the_same_bounds(how, seed, law):
    rng = np.random.default_rng(seed)
    original = sf.make_law(law, dt=1e-3)
    twin = COPIES[how](original)
    assert twin.describe() == original.describe()
    m = 8
    gamma, rd = -rng.uniform(1, 20, m), rng.choice([1, 2], m)
    h, hdot, z = rng.normal(scale=0.01, size=m), rng.normal(size=m), rng.normal(scale=10, size=m)
    a, b = original.evaluate(h, hdot, z, gamma, rd), twin.evaluate(h, hdot, z, gamma, rd)
    for attr in ("phi", "active", "zhat", "z", "binding"):
        np.testing.assert_array_equal(getattr(b, attr), getattr(a, attr))


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("name", sf.backend_names())
def test_copied_backends_keep_their_options(how, name):
    original = _backend_or_skip(name)
    twin = COPIES[how](original)
    assert type(twin) is type(original) and twin.describe() == original.describe()


# --- scenarios and trajectories -----------------------------------------------------------------------------

def _assert_same_trajectory(a: sf.Trajectory, b: sf.Trajectory) -> None:
    for f in dataclasses.fields(sf.Trajectory):
        if f.name in ("step_ns", "constraints", "meta"):  # wall time; objects compared through their rows
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            assert x.keys() == y.keys(), f.name
            for key in x:
                np.testing.assert_array_equal(y[key], x[key], err_msg=f"{f.name}[{key}]")
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(y, x, err_msg=f.name)
        else:
            assert x == y, f.name


def _short(name: str) -> scenarios.Scenario:
    ok, why = scenarios.available(name)
    if not ok:
        pytest.skip(why)
    sc = scenarios.get(name)
    return sc.replace(duration=min(sc.duration, 0.15 if name == "panda-box" else 0.6))


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("name", scenarios.names())
def test_copied_scenarios_simulate_the_same_trajectory(name, how):
    """Regression: an unpickled Scenario raised KeyError (and an unpickled robot froze its pose)."""
    sc = _short(name)
    twin = COPIES[how](sc)  # before the original runs: its nominal and plant are reset by every run anyway
    law = "reduced"
    ours = sf.simulate(sc, law, "qp:daqp" if name in ("overconstrained", "saturation") else "analytic")
    theirs = sf.simulate(twin, law, "qp:daqp" if name in ("overconstrained", "saturation") else "analytic")
    _assert_same_trajectory(ours, theirs)
    # and the trajectory itself survives a copy
    _assert_same_trajectory(ours, COPIES[how](ours))


@pytest.mark.parametrize("how", list(COPIES))
def test_copied_control_objects(how):
    """The plants and nominal controllers a Scenario holds survive a copy and give the same commands."""
    robot = _panda_or_skip()
    sc = _short("panda-box")
    nominal, plant = sc.nominal, sc.plant
    assert isinstance(nominal, control.JointSpaceNominal)
    twin_nominal, twin_plant = COPIES[how](nominal), COPIES[how](plant)
    times = np.arange(5) * sc.dt
    nominal.reset(times)
    twin_nominal.reset(times)
    rng = np.random.default_rng(4)
    for t in times:
        state = robot.state(robot.random_configuration(rng, 0.2), rng.normal(scale=0.3, size=robot.nv))
        np.testing.assert_array_equal(twin_nominal.command(float(t), state, np.zeros(6)),
                                      nominal.command(float(t), state, np.zeros(6)))
    start = robot.state()
    plant.reset(start)
    twin_plant.reset(start)
    for _ in range(5):
        u = rng.normal(size=robot.nv)
        np.testing.assert_array_equal(twin_plant.step(start, u).q.copy(), plant.step(start, u).q.copy())


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copied_result_keeps_its_arrays_one_buffer(how, engine):
    """A deep-copied or unpickled ``FilterResult`` is one buffer as the original: written through ``out=`` its
    arrays show the step (they were independent copies of the views: ``u`` stayed zero), and a write into an
    array reaches ``copy()``."""
    if engine == "compiled" and not sf.engine.available():
        pytest.skip("the compiled core is not built here")
    filt = sf.SafetyFilter([sf.CartesianBox(lower=BOX_LO, upper=BOX_HI, gamma=-18.0)], sf.InvarianceLaw(),
                           sf.QPBackend("daqp", u_min=-400.0, u_max=400.0), check_braking=False, engine=engine)
    state = sf.CartesianState([0.201, 0.0, 0.0], velocity=[0.5, 0.0, 0.0])
    ref = filt.step(state, np.zeros(6))
    out = COPIES[how](filt.new_result())
    res = filt.step(state, np.zeros(6), out=out)
    assert res is out and res.status == ref.status == sf.Status.RECOVERING
    np.testing.assert_array_equal(res.u, ref.u)
    np.testing.assert_array_equal(res.h, ref.h)
    assert res.detail == ref.detail
    again = COPIES[how](res)
    again.u[:] = 5.0
    np.testing.assert_array_equal(again.copy().u, 5.0)
    assert again.detail == ref.detail and again.size == res.size
