"""The manipulator system: kinematics against finite differences, the quaternion boundary, steps, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.rotations import quat_to_matrix
from safetyfilter.systems import panda as panda_module
from tests.test_constraints import CONSTRAINTS


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=1e-3)


def random_motion(robot, rng, speed=1.0, accel=2.0):
    q = robot.random_configuration(rng, margin=0.1)
    return q, rng.normal(size=robot.nv) * speed, rng.normal(size=robot.nv) * accel


def along(robot, q, v, a, t) -> sf.JointState:
    """State at time t of the joint trajectory q(t) = q + t v + t^2/2 a (on the configuration space)."""
    return sf.JointState(pin.integrate(robot.model, q, t * v + 0.5 * t * t * a), v + t * a)


def rows_along(robot, cs, q, v, a, delta):
    """Rows at t = 0 and h at t = -delta, 0, +delta along the trajectory."""
    rows = cs.evaluate_state(robot, along(robot, q, v, a, 0.0))
    hs = [cs.evaluate_state(robot, along(robot, q, v, a, t)).h.copy() for t in (-delta, 0.0, delta)]
    return rows, hs


def assert_rows_match_fd(robot, cs, q, v, a, delta=1e-4, tol=2e-5):
    """rd-2 rows: hdot vs the first difference, A a + b vs the second; rd-1 rows: A a + b vs the first."""
    rows, (hm, h0, hp) = rows_along(robot, cs, q, v, a, delta)
    first, second = (hp - hm) / (2 * delta), (hp - 2 * h0 + hm) / delta**2
    rd2 = cs.relative_degree == 2
    z = rows.A @ a + rows.b
    np.testing.assert_allclose(rows.h, h0, atol=1e-12)
    np.testing.assert_allclose(rows.hdot[rd2], first[rd2], rtol=tol, atol=tol)
    np.testing.assert_allclose(z[rd2], second[rd2], rtol=tol, atol=tol)
    np.testing.assert_allclose(z[~rd2], first[~rd2], rtol=tol, atol=tol)
    np.testing.assert_array_equal(rows.hdot[~rd2], 0.0)
    return rows


def test_panda_model(robot):
    assert (robot.nq, robot.nv, robot.input_dim) == (7, 7, 7)
    assert robot.frame == "panda_hand_tcp" and robot.identity_jacobian is False
    np.testing.assert_allclose(robot.torque_limit, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(robot.velocity_limit, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(robot.acceleration_limit, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_allclose(robot.u_min, -robot.u_max)
    assert robot.position_lower[3] == pytest.approx(-3.0718) and robot.position_upper[5] == pytest.approx(3.7525)
    p, R = robot.frame_pose(robot.q_home)
    np.testing.assert_allclose(p, [0.3069, 0.0, 0.4869], atol=1e-4)  # Franka's ready pose, TCP pointing down
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)


def test_twist_and_drift_are_the_classical_frame_derivatives(robot, rng):
    """[v; w] = d/dt [p; theta] and J a + drift = d/dt [v; w] (classical, not spatial, acceleration)."""
    d = 1e-5
    for _ in range(10):
        q, v, a = random_motion(robot, rng)
        kin = robot.kinematics(along(robot, q, v, a, 0.0))
        twist, frame_acc = kin.twist.copy(), kin.jacobian @ a + kin.drift
        (pm, Rm), (pp, Rp) = (robot.frame_pose(along(robot, q, v, a, t).q) for t in (-d, d))
        np.testing.assert_allclose((pp - pm) / (2 * d), twist[:3], atol=1e-7)
        np.testing.assert_allclose(pin.log3(Rp @ Rm.T) / (2 * d), twist[3:], atol=1e-7)
        tm, tp = (robot.kinematics(along(robot, q, v, a, t)).twist.copy() for t in (-d, d))
        np.testing.assert_allclose((tp - tm) / (2 * d), frame_acc, atol=1e-5)
        # the spatial acceleration would differ by w x v: make sure the test could tell
        assert np.linalg.norm(np.cross(twist[3:], twist[:3])) > 1e-3


def test_kinematics_views_follow_the_state(robot, rng):
    """Position and rotation are views into Pinocchio's data: they must be refreshed by every call."""
    for _ in range(5):
        q = robot.random_configuration(rng)
        kin = robot.kinematics(robot.state(q))
        p, R = robot.frame_pose(q)
        np.testing.assert_allclose(kin.position, p, atol=1e-14)
        np.testing.assert_allclose(kin.rotation, R, atol=1e-14)
        np.testing.assert_allclose(kin.jacobian, robot.frame_jacobian(q), atol=1e-14)
        np.testing.assert_array_equal(kin.q, q)


class _CopyingData(pin.Data):
    """Pinocchio data as older bindings give it: ``oMf[i]`` a copy of the placement, not a view into the data."""

    @property
    def oMf(self):
        return [pin.SE3(M) for M in pin.Data.oMf.__get__(self)]


class _CopyingModel(pin.Model):
    def createData(self):
        return _CopyingData(self)


def test_kinematics_read_the_pose_anew_where_views_would_be_stale(robot, rng):
    """Bindings that return copies of data.oMf[i] are detected at construction; then every call reads it."""
    model = _CopyingModel(robot.model)
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.random_configuration(rng))
    assert not np.shares_memory(data.oMf[robot.frame_id].translation, data.oMf[robot.frame_id].translation)
    old = sf.Manipulator(model, robot.frame)
    for workspace in (old, old.bind()):  # the robot's own kinematics and a filter's
        for _ in range(5):
            q = robot.random_configuration(rng)
            kin = workspace.kinematics(robot.state(q))
            p, R = robot.frame_pose(q)
            np.testing.assert_allclose(kin.position, p, atol=1e-14)
            np.testing.assert_allclose(kin.rotation, R, atol=1e-14)
            np.testing.assert_allclose(kin.jacobian, robot.frame_jacobian(q), atol=1e-14)
    q = robot.random_configuration(rng)
    np.testing.assert_allclose(old.frame_state(old.state(q)).position, robot.frame_pose(q)[0], atol=1e-14)


@pytest.mark.parametrize("name", sorted(CONSTRAINTS))
def test_task_rows_on_the_manipulator_match_finite_differences(robot, name, rng):
    cs = sf.ConstraintSet([CONSTRAINTS[name]()])
    for _ in range(10):
        assert_rows_match_fd(robot, cs, *random_motion(robot, rng))


def test_cone_near_its_boundary_on_the_manipulator(robot, rng):
    """A cone about the frame's current axis, tilted to within a few degrees of its bound."""
    for alpha_max in np.deg2rad([1.0, 9.0, 40.0]):
        for _ in range(5):
            q, v, a = random_motion(robot, rng, speed=0.5)
            y = robot.frame_pose(q)[1][:, 1]
            perp = np.cross(y, rng.normal(size=3))
            ref = pin.exp3(alpha_max * perp / np.linalg.norm(perp)) @ y  # alpha = alpha_max at t = 0
            cone = sf.OrientationCone([0, 1, 0], ref, max_angle=1.02 * alpha_max, gamma=-12.0)
            rows = assert_rows_match_fd(robot, sf.ConstraintSet([cone]), q, v, a, delta=1e-5)
            assert rows.h[0] == pytest.approx(-0.02 * alpha_max, abs=1e-9)


def test_frame_state_converts_pinocchio_quaternions_at_the_boundary(robot, rng):
    out = None
    for _ in range(20):
        q, v, _ = random_motion(robot, rng)
        state = robot.state(q, v)
        fs = robot.frame_state(state)
        M = pin.SE3(*reversed(robot.frame_pose(q)))
        xyzw = pin.SE3ToXYZQUAT(M)[3:]
        w_first = np.array([xyzw[3], *xyzw[:3]])
        assert np.allclose(fs.quaternion, w_first) or np.allclose(fs.quaternion, -w_first)
        np.testing.assert_allclose(quat_to_matrix(fs.quaternion), M.rotation, atol=1e-12)
        np.testing.assert_allclose(fs.position, M.translation, atol=1e-14)
        np.testing.assert_allclose(fs.twist, robot.kinematics(state).twist, atol=1e-12)
        # written into a buffer, the quaternion stays on the buffer's hemisphere
        if out is None:
            out = fs.copy()
        out.quaternion[:] = -fs.quaternion
        robot.frame_state(state, out=out)
        np.testing.assert_allclose(out.quaternion, -fs.quaternion, atol=1e-12)


def test_frame_state_from_the_steps_kinematics_is_the_same(robot, rng):
    """The nominal's shortcut (pose and twist read from kinematics(state), quaternion by Shepperd's method on
    floats) gives the forward-kinematics frame state, on the buffer's hemisphere, in every branch of Shepperd's
    method (random rotations visit all four)."""
    out = robot.frame_state(robot.state())
    branches = set()
    for _ in range(200):
        q, v, _ = random_motion(robot, rng)
        state = robot.state(q, v)
        ref = robot.frame_state(state)
        R = robot.frame_pose(q)[1]
        d = np.diag(R)
        branches.add("trace" if d.sum() > 0 else "xyz"[int(np.argmax(d))])
        previous = out.quaternion.copy()
        robot.frame_state(state, out=out, kinematics=robot.kinematics(state))
        np.testing.assert_allclose(out.position, ref.position, atol=1e-14)
        np.testing.assert_allclose(out.twist, ref.twist, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(out.quaternion), R, atol=1e-12)
        assert abs(np.linalg.norm(out.quaternion) - 1.0) < 1e-14
        assert out.quaternion @ previous >= 0.0  # continuous with the previous call
    assert branches == {"trace", "x", "y", "z"}


def test_euclidean_configuration_space_steps_as_pinocchio(robot, rng):
    assert robot.euclidean
    for _ in range(20):
        q, v, a = random_motion(robot, rng)
        new = robot.step(robot.state(q, v), a)
        np.testing.assert_array_equal(new.q, pin.integrate(robot.model, q, 1e-3 * v))  # bit for bit


def test_step_is_explicit_euler_in_place(robot, rng):
    q, v, a = random_motion(robot, rng)
    state = robot.state(q, v)
    new = robot.step(state, a)
    np.testing.assert_allclose(new.q, q + 1e-3 * v, atol=1e-15)
    np.testing.assert_allclose(new.v, v + 1e-3 * a, atol=1e-15)
    assert robot.step(state, a, out=state) is state
    np.testing.assert_array_equal(state.q, new.q)
    np.testing.assert_array_equal(state.v, new.v)
    np.testing.assert_array_equal(robot.step(state, a, dt=0.0 + 2e-3).v, state.v + 2e-3 * a)


def test_brake_stops_within_acceleration_limits(robot):
    state = robot.state(v=[0.001, -0.5, 0, 0, 0, 0, 0.0])
    out = robot.brake(state, np.empty(7))
    np.testing.assert_allclose(out, [-1.0, 7.5, 0, 0, 0, 0, 0])


def test_from_urdf_with_another_frame_and_a_base_offset():
    path = panda_module.urdf_path()
    full = sf.Manipulator.from_urdf(path, frame="panda_hand", dt=1e-3)
    assert full.nv == 9 and full.acceleration_limit is None and full.u_min is None
    moved = sf.Manipulator.from_urdf(path, frame="panda_hand", locked_joints=["panda_finger_joint1",
                                     "panda_finger_joint2"], base_position=[0.1, 0.0, 0.8])
    assert moved.nv == 7
    q = moved.q_home + 0.3
    p0 = sf.Manipulator.from_urdf(path, "panda_hand", locked_joints=panda_module.LOCKED_JOINTS).frame_pose(q)[0]
    np.testing.assert_allclose(moved.frame_pose(q)[0], p0 + np.array([0.1, 0.0, 0.8]), atol=1e-12)


def test_missing_robots_extra_names_it(no_robot_models):
    with pytest.raises(ImportError, match=r"safetyfilter\[robots\]"):
        sf.Manipulator.panda()


def test_the_urdf_is_found_again_after_a_failure(no_robot_models, monkeypatch):
    with pytest.raises(ImportError):
        panda_module.urdf_path()
    monkeypatch.undo()  # the extra is "installed" again: the failure was not remembered
    assert panda_module.urdf_path().is_file()


def test_the_urdf_path_is_kept_until_refresh(monkeypatch, tmp_path):
    found = panda_module.urdf_path()
    copy = tmp_path / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / panda_module.URDF_SUBPATH
    copy.parent.mkdir(parents=True)
    copy.write_text(found.read_text())

    class Listed(str):  # an entry of the installed-file list of example-robot-data, now at tmp_path
        def locate(self):
            return copy

    monkeypatch.setattr(panda_module.importlib.metadata, "files", lambda name: [Listed(copy.as_posix())])
    assert panda_module.urdf_path() == found  # found once per process: the file list is not read again
    assert panda_module.urdf_path(refresh=True) == copy
    copy.unlink()  # removed since: looked up again, without refresh
    monkeypatch.undo()
    assert panda_module.urdf_path() == found
    assert panda_module.urdf_path(refresh=True) == found


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"frame": "panda_gripper"}, "panda_hand_tcp"),
    ({"frame": "panda_hand", "dt": 0.0}, "dt"),
    ({"frame": "panda_hand", "locked_joints": ["thumb"]}, "locked_joints.*panda_joint1"),
    ({"frame": "panda_hand", "base_rotation": np.ones((3, 3))}, "base_rotation"),
    ({"frame": "panda_hand", "acceleration_limit": [1.0] * 8}, "acceleration_limit"),
])
def test_bad_construction_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sf.Manipulator.from_urdf(panda_module.urdf_path(), **kwargs)


def test_missing_urdf_file():
    with pytest.raises(FileNotFoundError, match=r"no_such\.urdf"):
        sf.Manipulator.from_urdf("/tmp/no_such.urdf", frame="tool")


@pytest.mark.parametrize(("q", "v", "match"), [
    ([0.0] * 6, None, r"shape \(7,\)"),
    ([0.0] * 7, [0.0] * 9, r"shape \(7,\)"),
    ([np.nan] + [0.0] * 6, None, "q contains NaN"),
    ([0.0] * 7, [np.inf] + [0.0] * 6, "v contains NaN or inf"),
])
def test_bad_states_are_refused(robot, q, v, match):
    with pytest.raises(ValueError, match=match):
        robot.state(q, v)


def test_validate_state(robot):
    with pytest.raises(TypeError, match="JointState"):
        robot.validate_state(sf.CartesianState([0, 0, 0]))
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        robot.validate_state(sf.JointState(np.zeros(9), np.zeros(9)))
    with pytest.raises(ValueError, match=r"u must have shape \(7,\)"):
        robot.step(robot.state(), np.zeros(6))
    with pytest.raises(ValueError, match="dt"):
        sf.Manipulator(robot.model, robot.frame).step(robot.state(), np.zeros(7))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.1, 2.0))
def test_task_rows_stay_the_true_derivatives_near_singular_poses(robot, seed, speed):
    """Issue 20 item 1's audit: near the Panda's singular poses (the arm stretched, q2 = 0 and q4 at its limit,
    the wrist near q6 = 0: smallest singular value of J below the nominal's 0.05 singular region) every task
    row's A = G J and drift b = G Jdot v + c are the first and second derivatives of h along the joint motion
    (central differences): a singular J loses rank but stays bounded, and so does b (at most |v|^2 times the
    second derivatives of the kinematics and of h), so no curvature term grows there."""
    rng = np.random.default_rng(seed)
    q = np.zeros(robot.nq)
    q[[0, 2, 4, 6]] = rng.uniform(-2.5, 2.5, 4)
    q[1] = rng.uniform(-0.05, 0.05)
    q[3] = robot.position_upper[3] - rng.uniform(0.0, 0.05)
    q[5] = rng.uniform(0.0, 0.1)
    assert np.linalg.svd(robot.frame_jacobian(q), compute_uv=False).min() < 0.05
    v = rng.normal(size=robot.nv) * speed
    a = rng.normal(size=robot.nv) * 2.0
    for name in sorted(CONSTRAINTS):
        assert_rows_match_fd(robot, sf.ConstraintSet([CONSTRAINTS[name]()]), q, v, a, delta=1e-5, tol=1e-4)
