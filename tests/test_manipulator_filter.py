"""The safety filter on the Panda with mixed task- and joint-space rows (analytic backend)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import safetyfilter as sf
from safetyfilter.rotations import quat_to_matrix

T = 1e-3


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=T)


def scene(robot, face_offset=0.08):
    """Box around the ready pose with its +x face ``face_offset`` ahead of the TCP, a 9 deg cone about the
    TCP's z axis (pointing down), and the URDF joint limits."""
    p0, _ = robot.frame_pose(robot.q_home)
    box = sf.CartesianBox(p0 + np.array([-0.2, -0.3, -0.25]), p0 + np.array([face_offset, 0.3, 0.25]), gamma=-5.0)
    cone = sf.OrientationCone([0, 0, 1], [0, 0, -1], np.deg2rad(9.0), gamma=-12.0)
    return [box, cone, *sf.joint_limits(robot)]


class Admittance:
    """A minimal translational admittance with an orientation hold: ``M p_dd = f - D v``."""

    def __init__(self, R0, mass=5.0, damping=40.0):
        self.R0, self.mass, self.damping = R0, mass, damping

    def command(self, t, frame, wrench, out):
        R = quat_to_matrix(frame.quaternion)
        out[:3] = (wrench[:3] - self.damping * frame.velocity) / self.mass
        out[3:] = 100.0 * pin.log3(self.R0 @ R.T) - 20.0 * frame.angular_velocity
        return out


def run(robot, law, wrench_of_t, steps, plant=None):
    filt = sf.SafetyFilter(scene(robot), law=law, system=robot)
    nominal = sf.JointSpaceNominal(robot, Admittance(robot.frame_pose(robot.q_home)[1]))
    state = robot.state()
    if plant is not None:
        plant.reset(state)
    box_rows = [i for i, lab in enumerate(filt.labels) if lab.startswith("box.")]
    u_nom = np.zeros(7)
    log = {"h": [], "status": set(), "h_actual": [], "saturated": []}
    for k in range(steps):
        f = wrench_of_t(k * T)
        nominal.command(k * T, state, f, out=u_nom)
        res = filt.step(state, u_nom)
        log["h"].append(res.h.copy())
        log["status"].add(res.status)
        if plant is not None:  # the actual pose at the same time as the desired one
            p = robot.frame_pose(plant.state.q)[0]
            log["h_actual"].append(filt.constraints.constraints[0].value(p, np.eye(3)))
        robot.step(state, res.u, out=state)
        if plant is not None:  # towards the desired state at the end of the step (the Plant contract)
            plant.step(state, res.u, f)
            log["saturated"].append(plant.saturated)
    log["h"] = np.array(log["h"])
    log["box_rows"] = box_rows
    log["labels"] = filt.labels
    log["state"] = state
    return log


PUSH_X = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # 20 N along +x: the admittance drives at up to 0.5 m/s


@pytest.mark.parametrize(("name", "law", "bound"), [
    ("conventional", sf.InvarianceLaw(), 2e-3),  # about T * |hdot| at contact
    ("reduced", sf.ChatteringReduction(dt=T, n=10, g=0.5, gamma_min=-50.0), 1e-4),
    ("discrete", sf.DiscreteInvarianceLaw(dt=T, gamma_min=-50.0), 2e-5),  # exact to first order through J(q)
])
def test_an_approach_to_a_box_face_is_braked(robot, name, law, bound):
    log = run(robot, law, lambda t: PUSH_X, 1200)
    x_max = log["labels"].index("box.x_max")
    h = log["h"]
    # recovering: the steps that start past the face by more than 1e-9 (the law's own Euler penetration)
    assert log["status"] <= {sf.Status.OK, sf.Status.CORRECTED, sf.Status.RECOVERING}
    assert h[:, x_max].max() <= bound
    assert h[-1, x_max] > -2e-3  # it came to rest on the face ...
    v_x = robot.kinematics(log["state"]).twist[0]
    assert abs(v_x) < 1e-2  # ... and stopped there, pushed on
    others = np.delete(np.arange(h.shape[1]), x_max)
    assert h[:, others].max() < bound  # the cone and the joint rows hold too


def test_without_the_filter_the_push_crosses_the_face(robot):
    p0, R0 = robot.frame_pose(robot.q_home)
    nominal = sf.JointSpaceNominal(robot, Admittance(R0))
    state = robot.state()
    for k in range(1200):
        robot.step(state, nominal.command(k * T, state, PUSH_X), out=state)
    assert robot.frame_pose(state.q)[0][0] > p0[0] + 0.2


def test_the_actual_robot_leaves_the_box_only_while_its_torques_saturate(robot):
    """As the seed's Fig. 11: the desired pose never leaves the box; the actual one follows it exactly until a
    shove that the motors cannot hold pushes it out, and returns when the shove ends."""
    def wrench(t):
        if t < 0.6:
            return PUSH_X  # pushed onto the face
        if t < 0.9:
            return np.array([100.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # a shove the wrist motors (12 Nm) cannot hold
        return np.zeros(6)

    plant = sf.ComputedTorquePlant(robot)
    log = run(robot, sf.DiscreteInvarianceLaw(dt=T, gamma_min=-50.0), wrench, 1500, plant=plant)
    x_max = log["labels"].index("box.x_max")
    h_des = log["h"][:, x_max]
    h_act = np.array(log["h_actual"])[:, 3]  # x_max is the box's 4th row: x_min, y_min, z_min, x_max, ...
    saturated = np.array(log["saturated"])
    first = int(np.argmax(saturated))
    assert not saturated[:600].any() and saturated[600:900].any()
    assert h_des.max() <= 2e-5
    assert np.abs(h_act[:first] - h_des[:first]).max() < 1e-9  # the actual follows exactly until then ...
    assert h_act.max() > 5e-3  # ... is pushed out by millimetres at least while the torques saturate ...
    assert not saturated[-300:].any() and abs(h_act[-1] - h_des[-1]) < 1e-3  # ... and returns after the shove
