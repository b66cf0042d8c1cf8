"""The joint-space nominal (resolved acceleration + posture) and the computed-torque plant on the Panda."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import safetyfilter as sf


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=1e-3)


def smallest_singular_value(robot, q) -> float:
    return float(np.linalg.svd(robot.frame_jacobian(q), compute_uv=False)[-1])


class Constant:
    """A task with a fixed frame acceleration; records what it was called with."""

    def __init__(self, xdd):
        self.xdd, self.calls = np.asarray(xdd, float), []

    def command(self, t, state, wrench, out):
        self.calls.append((t, state.copy(), wrench))
        out[:] = self.xdd
        return out


# --- the nominal -----------------------------------------------------------------------------------------


def test_nominal_reproduces_the_requested_frame_acceleration(robot, rng):
    checked = 0
    while checked < 20:
        q = robot.random_configuration(rng, margin=0.1)
        if smallest_singular_value(robot, q) < 0.06:
            continue
        state = robot.state(q, rng.normal(size=7))
        xdd = rng.normal(size=6) * 3.0
        nominal = sf.JointSpaceNominal(robot, Constant(xdd), q_posture=robot.random_configuration(rng))
        qdd = nominal.command(0.0, state, None, out=np.empty(7))
        kin = robot.kinematics(state)
        np.testing.assert_allclose(kin.jacobian @ qdd + kin.drift, xdd, atol=1e-9)
        assert nominal.damping == 0.0
        checked += 1


def check_nominal_against_numpy(robot, rng, n: int = 40) -> None:
    """``JointSpaceNominal.command`` equals the damped pseudo-inverse and the null-space projector built from
    numpy's full SVD, with the damping switched on (``s_min < singular_region``) at some of the states and off
    at others. This needs a full decomposition (the null space is ``V``'s last column) with the singular
    values in descending order (the damping reads the smallest)."""
    kp, region, max_damping = 40.0, 0.2, 0.1
    damped = 0
    for _ in range(n):
        q = robot.random_configuration(rng, margin=0.05)
        state = robot.state(q, rng.normal(size=7))
        xdd, posture = rng.normal(size=6) * 3.0, robot.random_configuration(rng)
        nominal = sf.JointSpaceNominal(robot, Constant(xdd), q_posture=posture, kp_posture=kp,
                                       singular_region=region, max_damping=max_damping)
        qdd = nominal.command(0.0, state)
        kin = robot.kinematics(state)
        U, s, Vt = np.linalg.svd(kin.jacobian)
        lam2 = 0.0 if s[5] >= region else (1.0 - (s[5] / region) ** 2) * max_damping**2
        damped += lam2 > 0.0
        task = Vt[:6].T @ (s / (s * s + lam2) * (U.T @ (xdd - kin.drift)))
        null = Vt[6:]
        expected = task + null.T @ (null @ (kp * (posture - q) - 2.0 * np.sqrt(kp) * state.v))
        assert nominal.damping == pytest.approx(lam2, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(qdd, expected, rtol=1e-9, atol=1e-9)
    assert 0 < damped < n


def test_the_nominal_is_the_damped_pseudo_inverse_with_eigenpys_svd(robot, rng):
    check_nominal_against_numpy(robot, rng)


@pytest.mark.slow
def test_the_nominal_is_the_damped_pseudo_inverse_without_eigenpys_svd():
    # an eigenpy without its decompositions (older versions): the nominal falls back to numpy's SVD. A fresh
    # interpreter, where they are gone before the nominal's module is imported (and an SVD from them would fail)
    script = """
import numpy as np, pinocchio, eigenpy
del eigenpy.DecompositionOptions, eigenpy.BDCSVD
import safetyfilter as sf
from tests.test_manipulator_control import check_nominal_against_numpy
check_nominal_against_numpy(sf.Manipulator.panda(dt=1e-3), np.random.default_rng(12345))
print("checked")
"""
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=root,
                          timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "checked", proc.stderr


def test_posture_term_lives_in_the_null_space(robot, rng):
    for _ in range(10):
        q = robot.random_configuration(rng, margin=0.1)
        state = robot.state(q, rng.normal(size=7))
        task = Constant(rng.normal(size=6))
        posture = robot.random_configuration(rng)
        with_posture = sf.JointSpaceNominal(robot, task, q_posture=posture, kp_posture=50.0).command(0.0, state)
        without = sf.JointSpaceNominal(robot, task, kp_posture=0.0, kd_posture=0.0).command(0.0, state)
        J = robot.frame_jacobian(q)
        delta = with_posture - without
        assert np.linalg.norm(delta) > 1e-2  # the posture term does something ...
        np.testing.assert_allclose(J @ delta, 0.0, atol=1e-10)  # ... that the frame never sees
        # and it is the projection of the posture PD onto the null space of J
        null = np.linalg.svd(J)[2][6:]
        pd = 50.0 * (posture - q) - 2 * np.sqrt(50.0) * state.v
        np.testing.assert_allclose(delta, null.T @ (null @ pd), atol=1e-10)


def test_posture_pulls_the_elbow_while_the_frame_holds_still(robot):
    """Self-motion: the frame is held (task: brake its twist), the arm drifts towards the posture."""
    q0 = robot.q_home.copy()
    q0[[0, 2]] = [0.4, -0.4]  # shoulder and upper-arm rotation cancel to first order: a different elbow
    state = robot.state(q0)
    p0 = robot.frame_pose(q0)[0]

    def hold(t, frame, wrench, out):
        out[:] = -20.0 * frame.twist
        out[:3] -= 100.0 * (frame.position - p0)
        return out

    err0 = np.linalg.norm(state.q - robot.q_home)
    for kp, factor in ((25.0, 0.7), (0.0, None)):
        nominal = sf.JointSpaceNominal(robot, hold, kp_posture=kp, kd_posture=10.0)
        state = robot.state(q0)
        for k in range(2000):
            robot.step(state, nominal.command(k * 1e-3, state), out=state)
        err = np.linalg.norm(state.q - robot.q_home)
        if factor is None:
            assert err > 0.95 * err0  # without the posture term the elbow stays where it was
        else:
            assert err < factor * err0
        np.testing.assert_allclose(robot.frame_pose(state.q)[0], p0, atol=1e-3)


def test_damping_near_singularities_bounds_the_joint_acceleration(robot, rng):
    found = 0
    for _ in range(4000):
        q = robot.random_configuration(rng)
        if smallest_singular_value(robot, q) > 0.01:
            continue
        state = robot.state(q)
        xdd = rng.normal(size=6)
        nominal = sf.JointSpaceNominal(robot, Constant(xdd), kp_posture=0.0, kd_posture=0.0, max_damping=0.05)
        qdd = nominal.command(0.0, state)
        assert nominal.damping > 0.5 * 0.05**2
        r = xdd - robot.kinematics(state).drift
        assert np.linalg.norm(qdd) <= np.linalg.norm(r) / (2 * 0.05) + 1e-9
        found += 1
        if found == 3:
            break
    assert found == 3


def test_task_interfaces_and_the_frame_state_they_see(robot, rng):
    state = robot.state(robot.random_configuration(rng, 0.1), rng.normal(size=7))
    task = Constant([1.0, 0, 0, 0, 0, 0])
    wrench = np.arange(6.0)
    a = sf.JointSpaceNominal(robot, task).command(0.5, state, wrench)
    t, fs, w = task.calls[-1]
    assert t == 0.5 and w is wrench
    ref = robot.frame_state(state)
    np.testing.assert_allclose(fs.position, ref.position)
    np.testing.assert_allclose(fs.twist, ref.twist)
    np.testing.assert_allclose(abs(fs.quaternion @ ref.quaternion), 1.0)
    # a plain callable that returns a fresh array, or fills the buffer and returns None
    b = sf.JointSpaceNominal(robot, lambda t, s, f, out: np.array([1.0, 0, 0, 0, 0, 0])).command(0.5, state)

    def fill(t, s, f, out):
        out[:] = [1.0, 0, 0, 0, 0, 0]

    c = sf.JointSpaceNominal(robot, fill).command(0.5, state)
    np.testing.assert_allclose(a, b, atol=1e-14)
    np.testing.assert_allclose(a, c, atol=1e-14)


def test_nominal_is_a_nominal_and_resets_its_task(robot):
    """simulate needs a Nominal: reset(times) reaches the task (an admittance precomputes its reference)."""
    p0, _ = robot.frame_pose(robot.q_home)
    ref = sf.control.PoseTrajectory(lambda t: p0 + np.outer(t, [0.1, 0.0, 0.0]))
    adm = sf.control.CartesianAdmittance(ref)
    nominal = sf.JointSpaceNominal(robot, adm)
    assert isinstance(nominal, sf.control.Nominal) and nominal.input_dim == 7
    times = np.arange(5) * 1e-3
    nominal.reset(times)
    calls = []
    pose = ref.pose
    ref.pose = lambda t: (calls.append(t), pose(t))[1]  # a reference read outside the precomputed grid
    state = robot.state()
    for t in times:
        nominal.command(float(t), state, np.zeros(6))
    assert calls == []  # the reference was sampled on the run's grid at reset: no per-step read
    nominal.command(0.5e-3, state, np.zeros(6))
    assert calls == [0.5e-3]  # off the grid it is read where asked
    described = nominal.describe()
    assert described["nominal"] == "joint-space" and described["task"]["nominal"] == "admittance"
    assert sf.JointSpaceNominal(robot, lambda t, s, f, out: out).describe()["task"] == {"task": "<lambda>"}
    sf.JointSpaceNominal(robot, lambda t, s, f, out: out).reset(times)  # a task without reset is fine


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"task": 3.0}, TypeError, "task must have command"),
    ({"kp_posture": -1.0}, ValueError, "kp_posture"),
    ({"kd_posture": np.nan}, ValueError, "kd_posture"),
    ({"max_damping": -0.1}, ValueError, "max_damping"),
    ({"q_posture": np.zeros(6)}, ValueError, r"q_posture must have shape \(7,\)"),
])
def test_bad_nominal_parameters(robot, kwargs, exc, match):
    kwargs = {"task": Constant(np.zeros(6)), **kwargs}
    with pytest.raises(exc, match=match):
        sf.JointSpaceNominal(robot, **kwargs)
    with pytest.raises(TypeError, match="Manipulator"):
        sf.JointSpaceNominal(sf.CartesianSystem(), Constant(np.zeros(6)))


# --- the plant -------------------------------------------------------------------------------------------


def track(robot, plant, steps, amplitude=2.0):
    """Desired: explicit Euler under a smooth q_dd (as the filter's output is integrated); the plant follows,
    given the desired state at the end of each step (the Plant contract, as ``simulate`` calls it).

    Returns the largest joint-position error and torque ratio, and whether any step saturated.
    """
    desired = robot.state()
    plant.reset(desired)
    freq = np.linspace(0.5, 1.5, 7)
    worst, ratio, saturated = 0.0, 0.0, False
    for k in range(steps):
        qdd = amplitude * np.sin(2 * np.pi * freq * k * robot.dt)
        robot.step(desired, qdd, out=desired)
        plant.step(desired, qdd)
        worst = max(worst, float(np.abs(plant.state.q - desired.q).max()))
        ratio, saturated = max(ratio, plant.max_torque_ratio), saturated or plant.saturated
    return worst, ratio, saturated


def test_plant_tracks_exactly_without_saturation(robot):
    """Explicit Euler and exact computed torque: started on the desired state, the actual one stays on it."""
    plant = sf.ComputedTorquePlant(robot)
    worst, ratio, saturated = track(robot, plant, 1500)
    assert worst < 1e-12 and not saturated
    assert 0.05 < ratio < 1.0  # the motion does load the motors
    np.testing.assert_array_equal(plant.applied_torque, plant.last_torque)


def test_plant_follows_the_plant_contract(robot):
    """A Plant: the setpoint of a step is the desired state at its start, kept from the previous call."""
    plant = sf.ComputedTorquePlant(robot)
    assert isinstance(plant, sf.control.Plant) and not plant.exact
    assert plant.describe()["plant"] == "computed-torque"
    start = robot.state(v=np.full(7, 0.3))
    plant.reset(start)
    end = robot.step(start, np.ones(7))
    plant.step(end, np.ones(7))
    np.testing.assert_allclose(plant.state.q, end.q, atol=1e-14)  # one exact step from x_k to x_{k+1} ...
    np.testing.assert_allclose(plant.state.v, end.v, atol=1e-12)
    np.testing.assert_array_equal(plant.setpoint.q, end.q)  # ... and x_{k+1} is the next setpoint (a copy)
    assert plant.setpoint is not end
    # (feeding back on x_{k+1} during the step would have left a velocity error of T (kd + kp T) v ~ 3e-4)


def test_semi_implicit_plant_tracks_closely(robot):
    worst, _, saturated = track(robot, sf.ComputedTorquePlant(robot, integrator="semi-implicit"), 1500)
    assert 1e-9 < worst < 5e-4 and not saturated  # the O(T^2 qdd) lag per step, held down by the feedback


def test_plant_with_a_compensated_moderate_wrench_still_tracks(robot):
    push = np.array([20.0, -10.0, 15.0, 1.0, 0.5, -0.5])
    plant = sf.ComputedTorquePlant(robot)
    desired = robot.state()
    plant.reset(desired)
    for _ in range(500):
        plant.step(desired, np.zeros(7), push)
        assert not plant.saturated
    np.testing.assert_allclose(plant.state.q, desired.q, atol=1e-9)
    np.testing.assert_allclose(plant.external_torque, robot.frame_jacobian(desired.q).T @ push, atol=1e-12)
    # without the feed-forward the feedback alone resists: a steady deviation of J^T f / K_p order
    loose = sf.ComputedTorquePlant(robot, compensate_wrench=False)
    loose.reset(desired)
    for _ in range(2000):
        loose.step(desired, np.zeros(7), push)
    assert not loose.saturated and np.abs(loose.state.q - desired.q).max() > 1e-4


def test_a_large_wrench_saturates_the_torques_and_pushes_the_frame_away(robot):
    plant = sf.ComputedTorquePlant(robot)
    desired = robot.state()
    plant.reset(desired)
    p_des = robot.frame_pose(desired.q)[0]
    shove = np.array([0.0, 0.0, -150.0, 0.0, 0.0, 0.0])  # 150 N down at the TCP, for 0.3 s
    deviation = []
    for k in range(1300):
        plant.step(desired, np.zeros(7), shove if k < 300 else None)
        if k == 299:
            assert plant.saturated and plant.max_torque_ratio > 1.0
            assert (np.abs(plant.applied_torque) <= robot.torque_limit + 1e-12).all()
            assert np.abs(plant.last_torque).max() > np.abs(plant.applied_torque).max()
        deviation.append(np.linalg.norm(robot.frame_pose(plant.state.q)[0] - p_des))
    deviation = np.array(deviation)
    assert deviation[299] > 0.01  # centimetres away while the torques are saturated
    assert deviation[-1] < 1e-3 and not plant.saturated  # and back once the push stops


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"integrator": "rk4"}, "integrator"),
    ({"torque_limit": [87.0] * 6 + [0.0]}, "torque_limit must be > 0"),
    ({"kp": -1.0}, "kp must be >= 0"),
    ({"kd": [1.0] * 3}, r"kd must have shape \(7,\)"),
])
def test_bad_plant_parameters(robot, kwargs, match):
    with pytest.raises(ValueError, match=match):
        sf.ComputedTorquePlant(robot, **kwargs)


def test_bad_plant_input(robot):
    with pytest.raises(ValueError, match="dt"):
        sf.ComputedTorquePlant(sf.Manipulator(robot.model, robot.frame))
    plant = sf.ComputedTorquePlant(robot)
    plant.reset(robot.state())
    with pytest.raises(ValueError, match="wrench must be 6 finite"):
        plant.step(robot.state(), np.zeros(7), np.zeros(3))
    with pytest.raises(ValueError, match="wrench must be 6 finite"):
        plant.step(robot.state(), np.zeros(7), [np.nan] * 6)
    with pytest.raises(ValueError, match=r"desired_accel must have shape \(7,\)"):
        plant.step(robot.state(), np.zeros(6))
