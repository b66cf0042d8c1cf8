"""The discrete law exact in sampled time on every row (issue 21 item 1): the prediction through the system's own
integrator, property tests on nonlinear rows, and the seed's scenarios at round-off."""

import copy
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.rotations import quat_exp, quat_multiply

T = 1e-3
TOL = 1e-12
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _quat(rotvec):
    return quat_multiply(quat_exp(np.asarray(rotvec, float)), np.array([1.0, 0.0, 0.0, 0.0]))


def test_cartesian_prediction_is_the_integrators_pose_to_the_last_bit(rng):
    system = sf.CartesianSystem(dt=T)
    pred = system.predictor()
    for _ in range(50):
        x = sf.CartesianState(rng.normal(size=3), _quat(rng.normal(size=3)), rng.normal(size=3),
                              rng.normal(0, 5, 3))
        u = rng.normal(0, 30, 6)
        x1 = system.step(x, u)
        x2 = system.step(x1, np.zeros(6))
        kin1 = pred.next_pose(x)
        np.testing.assert_array_equal(kin1.position, x1.position)
        np.testing.assert_array_equal(kin1.quaternion, x1.quaternion)
        kin2 = pred.pose_after(u)
        np.testing.assert_array_equal(kin2.position, x2.position)
        np.testing.assert_array_equal(kin2.quaternion, x2.quaternion)


def test_cartesian_prediction_jacobian_is_the_derivative_of_the_pose_by_the_input(rng):
    """A row's G at the predicted pose times ``jacobian`` is ``d h(x_{k+2}) / d u`` over ``T^2`` (the left Jacobian
    of the orientation update included: without it the rotation part is off by about ``T |w| / 2``)."""
    system = sf.CartesianSystem(dt=T)
    pred = system.predictor()
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.6, gamma=-10.0)
    sphere = sf.Sphere([0.1, -0.2, 0.3], 0.5, gamma=-10.0)
    cons = sf.ConstraintSet([cone, sphere])
    rows = cons.allocate(6, False)
    for _ in range(20):
        x = sf.CartesianState(rng.normal(0, 0.1, 3), _quat(rng.normal(0, 0.3, 3)), rng.normal(size=3),
                              rng.normal(0, 20, 3))
        u = rng.normal(0, 30, 6)
        pred.next_pose(x)
        cons.evaluate(pred.pose_after(u), rows)
        A = rows.A.copy()
        h0 = rows.h.copy()
        fd = np.zeros_like(A)
        eps = 1e-2
        for j in range(6):
            du = np.zeros(6)
            du[j] = eps
            cons.evaluate(pred.pose_after(u + du), rows)
            hp = rows.h.copy()
            cons.evaluate(pred.pose_after(u - du), rows)
            fd[:, j] = (hp - rows.h) / (2 * eps * T * T)
        assert np.isfinite(h0).all()
        np.testing.assert_allclose(A[[0, 2]], fd[[0, 2]], atol=1e-5)


def test_manipulator_prediction_is_the_integrators_pose(rng):
    robot = sf.Manipulator.panda(dt=T)
    pred = robot.predictor()
    for _ in range(10):
        x = robot.state(robot.random_configuration(rng, 0.2), rng.normal(0, 0.5, robot.nv))
        u = rng.normal(0, 3, robot.nv)
        x2 = robot.step(robot.step(x, u), np.zeros(robot.nv))
        pred.next_pose(x)
        kin2 = pred.pose_after(u)
        p, R = robot.frame_pose(x2.q)
        np.testing.assert_allclose(kin2.position, p, atol=1e-15)
        np.testing.assert_allclose(kin2.rotation, R, atol=1e-15)
        np.testing.assert_allclose(kin2.jacobian, robot.frame_jacobian(x2.q), atol=1e-14)


def _pushes(data, n_segments, size, scale):
    """Piecewise-constant nominal inputs: (length, value) segments, each entry in [-scale, scale]."""
    segs = []
    for _ in range(n_segments):
        length = data.draw(st.integers(20, 120))
        value = np.array(data.draw(st.lists(st.floats(-scale, scale), min_size=size, max_size=size)))
        segs.append((length, value))
    return segs


def _episode(filt, system, x, segments, rows_of_interest=None, gamma_min=-200.0):
    """Run the filter on the pushes; return the largest h after every step and the statuses seen. Episodes where
    a bound is clamped at gamma_min (the braking needed is beyond it) are rejected (outside the guarantee)."""
    worst, statuses = -np.inf, set()
    h_rows = None
    for length, value in segments:
        for _ in range(length):
            res = filt.step(x, value)
            statuses.add(res.status.value)
            assume(not (res.active & (res.zhat <= gamma_min + 1e-9)).any())
            assume(res.status.value not in ("overconstrained", "relaxed", "fallback"))
            x = system.step(x, res.u)
            h_rows = filt.constraints.evaluate_state(system, x).h
            h = h_rows if rows_of_interest is None else h_rows[rows_of_interest]
            worst = max(worst, float(h.max()))
    return worst, statuses


def _backend(kind):
    if kind == "analytic":
        return sf.AnalyticBackend()
    return sf.QPBackend("daqp", u_min=np.full(6, -300.0), u_max=np.full(6, 300.0))


@SETTINGS
@given(data=st.data(), backend=st.sampled_from(["analytic", "qp"]))
def test_discrete_law_never_penetrates_a_cone(data, backend):
    max_angle = data.draw(st.floats(0.1, 0.6))
    gamma = data.draw(st.floats(-30.0, -5.0))
    start = data.draw(st.floats(0.0, 0.8)) * max_angle
    direction = data.draw(st.floats(0.0, 2 * np.pi))
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], max_angle, gamma=gamma)
    filt = sf.SafetyFilter([cone], law=sf.DiscreteInvarianceLaw(T), backend=_backend(backend),
                           system=sf.CartesianSystem(dt=T))
    x = sf.CartesianState(np.zeros(3), _quat([start * np.cos(direction), start * np.sin(direction), 0.0]))
    segments = _pushes(data, 4, 6, 25.0)
    worst, statuses = _episode(filt, filt.system, x, segments)
    assert worst <= TOL
    assert "recovering" not in statuses and "inaccurate" not in statuses


@SETTINGS
@given(data=st.data(), keep=st.sampled_from(["in", "out"]), backend=st.sampled_from(["analytic", "qp"]),
       with_box=st.booleans())
def test_discrete_law_never_penetrates_spheres(data, keep, backend, with_box):
    """Keep-in and keep-out spheres, alone or with a box (a linear row coupled with the sphere in the position)."""
    radius = data.draw(st.floats(0.1, 0.5))
    gamma = data.draw(st.floats(-30.0, -5.0))
    cons = [sf.Sphere([0.0, 0.0, 0.0], radius, gamma=gamma, keep=keep)]
    if keep == "in":
        p0 = np.array(data.draw(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))) * radius
    else:
        d = np.array(data.draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)))
        assume(np.linalg.norm(d) > 0.1)
        p0 = d / np.linalg.norm(d) * radius * data.draw(st.floats(1.2, 2.0))
    if with_box:
        half = np.abs(p0) + data.draw(st.floats(0.02, 0.3))
        cons.append(sf.CartesianBox(-half, half, gamma=gamma))
    filt = sf.SafetyFilter(cons, law=sf.DiscreteInvarianceLaw(T), backend=_backend(backend),
                           system=sf.CartesianSystem(dt=T))
    x = sf.CartesianState(p0)
    segments = _pushes(data, 4, 6, 25.0)
    worst, statuses = _episode(filt, filt.system, x, segments)
    assert worst <= TOL
    assert "recovering" not in statuses and "inaccurate" not in statuses


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), backend=st.sampled_from(["analytic", "qp"]))
def test_discrete_law_never_penetrates_the_panda_task_rows(data, backend):
    """The Panda's box and cone (task rows, nonlinear in q) with its joint limits, random joint pushes, from the
    ready pose at rest; the QP with the robot's acceleration limits."""
    robot = sf.Manipulator.panda(dt=T)
    p, R = robot.frame_pose(robot.q_home)
    half = np.array(data.draw(st.lists(st.floats(0.005, 0.03), min_size=3, max_size=3)))
    box = sf.CartesianBox(p - half, p + half, gamma=-2.5)
    y = R[:, 1]
    cone = sf.OrientationCone([0, 1, 0], y, np.deg2rad(9.0), gamma=-12.0)
    cons = [box, cone, *sf.joint_limits(robot)]
    be = sf.AnalyticBackend() if backend == "analytic" else sf.QPBackend(
        "daqp", u_min=robot.u_min, u_max=robot.u_max, slack_penalty=1e6)
    filt = sf.SafetyFilter(cons, law=sf.DiscreteInvarianceLaw(T), backend=be, system=robot)
    task = np.arange(filt.constraints.task_size)
    segments = _pushes(data, 4, robot.nv, 6.0)
    worst, statuses = _episode(filt, robot, robot.state(), segments, rows_of_interest=task)
    assume("corrected" in statuses)  # episodes that meet a boundary
    assert worst <= TOL
    assert "recovering" not in statuses and "inaccurate" not in statuses


def test_the_other_laws_do_not_predict():
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.3, gamma=-12.0)
    for law in (sf.InvarianceLaw(), sf.ChatteringReduction(T), sf.ExponentialCBF()):
        filt = sf.SafetyFilter([cone], law=law, system=sf.CartesianSystem(dt=T))
        assert filt._pred is None and filt._A is filt._rows.A
    filt = sf.SafetyFilter([cone], law=sf.DiscreteInvarianceLaw(T), system=sf.CartesianSystem(dt=T))
    assert filt._pred is not None
    box = sf.CartesianBox([-1, -1, -1], [1, 1, 1], gamma=-18.0)  # linear rows on the Cartesian system: exact
    assert sf.SafetyFilter([box], law=sf.DiscreteInvarianceLaw(T), system=sf.CartesianSystem(dt=T))._pred is None


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_made_mid_run_gives_the_same_commands(how, rng):
    """The prediction linearizes at the last command: a copy carries it, so an analytic filter's copy made
    mid-run commands bit for bit what the original does."""
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.2, gamma=-12.0)
    system = sf.CartesianSystem(dt=T)
    filt = sf.SafetyFilter([cone], law=sf.DiscreteInvarianceLaw(T), system=system)
    x = sf.CartesianState(np.zeros(3), _quat([0.1, 0.0, 0.0]))
    u_nom = np.array([0.0, 0.0, 0.0, 20.0, 5.0, 0.0])
    for _ in range(60):
        x = system.step(x, filt.step(x, u_nom).u)
    other = copy.deepcopy(filt) if how == "deepcopy" else pickle.loads(pickle.dumps(filt))
    for _ in range(60):
        a, b = filt.step(x, u_nom), other.step(x, u_nom)
        np.testing.assert_array_equal(a.u, b.u)
        assert a.status is b.status
        x = system.step(x, a.u)
    assert (a.active).any()


def _run(scenario, backend):
    traj = sf.simulate(sf.scenarios.get(scenario), law="discrete", backend=backend)
    return traj, sf.evaluate(traj)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, backend", [("paper-sim", "analytic"), ("paper-exp", "analytic"),
                                               ("paper-sim", "qp:daqp"), ("panda-box", "qp:daqp")])
def test_seed_scenarios_under_the_discrete_law_never_penetrate(scenario, backend):
    """Issue 21 item 1: on every row of the seed's scenarios, overshoot <= 1e-12 and no recovering step (before:
    paper-sim's cone 2.6e-7 rad with 2403 recovering steps, paper-exp's 1.6e-10 rad, panda-box's box 1.5e-8 m
    and cone 1.1e-7 rad with 513)."""
    traj, metrics = _run(scenario, backend)
    assert traj.h.max() <= TOL
    assert metrics["recovering"] == 0
    assert (traj.status != "recovering").all() and (traj.status != "inaccurate").all()
