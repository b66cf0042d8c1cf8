"""Joint position and velocity limit rows: finite differences, layout, defaults from the URDF, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import safetyfilter as sf
from tests.test_constraints import CONSTRAINTS
from tests.test_manipulator import assert_rows_match_fd, random_motion


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=1e-3)


def test_joint_rows_match_finite_differences(robot, rng):
    cs = sf.ConstraintSet(sf.joint_limits(robot, margin=0.05))
    assert cs.relative_degree.tolist() == [2] * 14 + [1] * 14
    for _ in range(10):
        assert_rows_match_fd(robot, cs, *random_motion(robot, rng))


def test_mixed_rows_match_finite_differences(robot, rng):
    cons = [CONSTRAINTS[name]() for name in ("box", "cone", "sphere-in", "function")]
    cs = sf.ConstraintSet([*sf.joint_limits(robot), *cons])  # joint rows given first: the set reorders
    assert cs.labels[0].startswith("box.") and cs.labels[-1].startswith("joint_velocity.")
    for _ in range(10):
        assert_rows_match_fd(robot, cs, *random_motion(robot, rng))


def test_layout_labels_and_values(robot):
    pos, vel = sf.joint_limits(robot)
    assert pos.labels[:2] == ("joints.q0_min", "joints.q1_min") and pos.labels[10] == "joints.q3_max"
    assert vel.labels[7] == "joint_velocity.v0_max" and vel.space == "joint" == pos.space
    cs = sf.ConstraintSet([pos, vel])
    q = robot.q_home
    v = np.linspace(-1, 1, 7)
    rows = cs.evaluate_state(robot, robot.state(q, v))
    h_pos, h_vel = rows.h[:14], rows.h[14:]
    np.testing.assert_allclose(h_pos, np.r_[robot.position_lower - q, q - robot.position_upper])
    np.testing.assert_allclose(rows.hdot[:14], np.r_[-v, v])
    np.testing.assert_allclose(h_vel, np.r_[-robot.velocity_limit - v, v - robot.velocity_limit])
    np.testing.assert_array_equal(rows.A, np.r_[-np.eye(7), np.eye(7), -np.eye(7), np.eye(7)])
    np.testing.assert_array_equal(rows.b, 0.0)
    # constant rows are written once at allocation and survive evaluation
    rows2 = cs.allocate(7)
    for _ in range(3):
        cs.evaluate(robot.kinematics(robot.state(q, v)), rows2)
    np.testing.assert_array_equal(rows2.A, rows.A)


def test_defaults_gamma_margin_and_selection(robot):
    pos, vel = sf.joint_limits(robot, margin=0.1, velocity_margin=0.2, indices=["panda_joint2", 3])
    assert pos.labels == ("joints.q1_min", "joints.q3_min", "joints.q1_max", "joints.q3_max")
    np.testing.assert_allclose(pos.gamma, [-3.75, -6.25, -3.75, -6.25])  # half of Franka's q_dd max
    np.testing.assert_allclose(pos.upper, robot.position_upper[[1, 3]] - 0.1)
    np.testing.assert_allclose(vel.upper, robot.velocity_limit[[1, 3]] - 0.2)
    (only,) = sf.joint_limits(robot, velocity=False, gamma_position=np.arange(1.0, 8.0) * -1)
    np.testing.assert_allclose(only.gamma, np.r_[-np.arange(1.0, 8.0), -np.arange(1.0, 8.0)])
    generic = sf.Manipulator(robot.model, robot.frame)  # no acceleration limits
    assert (sf.joint_limits(generic)[0].gamma == sf.constraints.joint.DEFAULT_GAMMA).all()


def test_infinite_bounds_give_no_rows():
    lim = sf.JointPositionLimits([-1.0, -np.inf, 0.0], [1.0, 2.0, np.inf], gamma=[-1.0, -2.0, -3.0])
    assert lim.labels == ("joints.q0_min", "joints.q2_min", "joints.q0_max", "joints.q1_max")
    np.testing.assert_array_equal(lim.gamma, [-1, -3, -1, -2])


def test_joint_limits_in_the_filter_stop_a_joint_at_its_limit(robot):
    """A constant nominal acceleration drives joint 0 into its upper limit: braked in time, velocity capped."""
    law = sf.DiscreteInvarianceLaw(dt=1e-3, gamma_min=-50.0)
    filt = sf.SafetyFilter(sf.joint_limits(robot), law=law, system=robot)
    state = robot.state()
    u_nom = np.array([20.0, 0, 0, 0, 0, 0, 0])
    top_q, top_v = -np.inf, -np.inf
    for _ in range(3000):
        res = filt.step(state, u_nom)
        assert res.ok
        robot.step(state, res.u, out=state)
        top_q, top_v = max(top_q, state.q[0]), max(top_v, state.v[0])
    assert top_v <= robot.velocity_limit[0] + 1e-9  # the relative-degree-1 row holds exactly
    assert top_q <= robot.position_upper[0] + 1e-6
    assert state.q[0] == pytest.approx(robot.position_upper[0], abs=1e-3) and abs(state.v[0]) < 1e-3


def test_joint_rows_need_a_system_with_joints():
    with pytest.raises(ValueError, match="joint-space constraints need a system with joints"):
        sf.SafetyFilter([sf.JointVelocityLimits([-1.0], [1.0], gamma=-1.0)], law=sf.InvarianceLaw())
    with pytest.raises(TypeError, match="no value at a frame pose"):
        sf.JointPositionLimits([-1.0], [1.0], gamma=-1.0).value([0, 0, 0], np.eye(3))


@pytest.mark.parametrize(("make", "match"), [
    (lambda: sf.JointPositionLimits([0.0, 1.0], [1.0, 0.0], gamma=-1.0), r"lower > upper at entries \[1\]"),
    (lambda: sf.JointPositionLimits([0.0, np.nan], [1.0, 1.0], gamma=-1.0), "lower contains NaN"),
    (lambda: sf.JointPositionLimits([0.0], [1.0, 2.0], gamma=-1.0), "one shape"),
    (lambda: sf.JointPositionLimits([0.0], [1.0], gamma=0.0), "gamma must be < 0"),
    (lambda: sf.JointVelocityLimits([-1.0, -1.0], [1.0, 1.0], gamma=[-1.0, np.nan]), "gamma contains NaN"),
    (lambda: sf.JointVelocityLimits([-1.0, -1.0], [1.0, 1.0], gamma=[-1.0] * 3), r"gamma must .* shape \(2,\)"),
    (lambda: sf.JointVelocityLimits([-1.0, -1.0], [1.0, 1.0], gamma=-1.0, indices=[2, 2]), "indices.*distinct"),
    (lambda: sf.JointVelocityLimits([-1.0], [1.0], gamma=-1.0, indices=[0.5]), "indices must be 1 integers"),
    (lambda: sf.JointVelocityLimits([-np.inf], [np.inf], gamma=-1.0), "every bound is infinite"),
])
def test_bad_joint_rows_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_shapes_are_checked_against_the_robot(robot):
    with pytest.raises(ValueError, match="nv = 7"):
        sf.SafetyFilter([sf.JointVelocityLimits([-1.0] * 9, [1.0] * 9, gamma=-1.0)], law=sf.InvarianceLaw(),
                        system=robot)
    with pytest.raises(ValueError, match=r"out of range.*nv = 7"):
        sf.SafetyFilter([sf.JointVelocityLimits([-1.0], [1.0], gamma=-1.0, indices=[7])], law=sf.InvarianceLaw(),
                        system=robot)
    with pytest.raises(ValueError, match="margin"):
        sf.joint_limits(robot, margin=2.0)
    with pytest.raises(ValueError, match="velocity_margin"):
        sf.joint_limits(robot, velocity_margin=-0.1)
    with pytest.raises(ValueError, match="'elbow' is not a 1-DoF joint"):
        sf.joint_limits(robot, indices=["elbow"])
    with pytest.raises(ValueError, match=r"\[9\] are not velocity indices"):
        sf.joint_limits(robot, indices=[9])
    with pytest.raises(ValueError, match="gamma_velocity"):
        sf.joint_limits(robot, gamma_velocity=[-1.0, -2.0])
