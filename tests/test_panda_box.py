"""The panda-box scenario: the seed's experiment on a 7-DoF Panda with mixed task- and joint-space rows.

What it must show (issue 6): the desired trajectory's penetration of every task and joint row within the Euler
bound (any backend here: ``analytic`` and ``qp:daqp`` once it exists), and the actual robot's violations reported
with the torque saturation that caused them.
"""

from __future__ import annotations

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter import metrics
from safetyfilter.control import Push, Pushes
from safetyfilter.plotting import plot_run
from safetyfilter.scenarios.panda import panda_box_tight_joints

BACKENDS = [b for b in ("analytic", "qp:daqp") if b in sf.backend_names()]
BOUNDED_LAWS = ("conventional", "reduced", "discrete")  # the bound is derived for (13) and the corrected reduction


def within_bound(tr) -> tuple[np.ndarray, np.ndarray]:
    """Per row: (penetration, bound); the test of every law below is ``penetration <= bound``."""
    return np.maximum(tr.h.max(axis=0), 0.0), metrics.trajectory_penetration_bound(tr)


@pytest.fixture(scope="module", params=BACKENDS)
def default_runs(request):
    """The registered scenario as the bench runs it (5 s, seed 36): the corrected reduction and the discrete law
    (the conventional one is tested on the shorter ``tight`` run; docs/panda_report.py measures all four)."""
    sc = sf.scenarios.get("panda-box")
    return {law: sf.simulate(sc, law, request.param) for law in ("reduced", "discrete")}


@pytest.fixture(scope="module")
def tight():
    """1.5 s with joint limits tightened until the pushes reach them: joint 0 within +-0.097 rad of the ready
    pose, velocity limits 0.275 rad/s (joints 0-3) and 0.71 rad/s (4-6); a push along +y (joint 0 turns), then
    one into x_min with a twist about z."""
    return panda_box_tight_joints(1.5)


# --- the scenario and the registry -----------------------------------------------------------------------


def test_panda_box_is_the_seed_experiment_on_the_panda():
    assert "panda-box" in sf.scenarios.names() and sf.scenarios.available("panda-box") == (True, "")
    sc = sf.scenarios.get("panda-box")
    robot = sc.system
    assert isinstance(robot, sf.Manipulator) and robot.nv == 7 and sc.dt == 1e-3 and sc.duration == 5.0
    # the base is placed so that the ready pose's TCP is the box centre, pointing down
    p, R = robot.frame_pose(robot.q_home)
    np.testing.assert_allclose(p, [0.635, 0.265, -0.425], atol=1e-12)
    np.testing.assert_allclose(sc.params["base_position"], [0.328109, 0.265, -0.911882], atol=1e-6)
    np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    box, cone = sc.constraints.constraints[:2]
    np.testing.assert_array_equal(box.lower, [0.57, 0.13, -0.50])
    np.testing.assert_array_equal(box.upper, [0.70, 0.40, -0.35])
    assert cone.max_angle == pytest.approx(np.deg2rad(9.0)) and cone.angle(R) == pytest.approx(0.0, abs=1e-9)
    labels = sc.constraints.labels
    assert sum(lab.startswith("joints.") for lab in labels) == 14
    assert sum(lab.startswith("joint_velocity.") for lab in labels) == 14 and len(labels) == 36  # cone: 2 rows
    np.testing.assert_array_equal(sc.input_bounds[1], robot.acceleration_limit)
    np.testing.assert_array_equal(sc.input_bounds[0], -robot.acceleration_limit)
    assert isinstance(sc.nominal, sf.JointSpaceNominal) and isinstance(sc.plant, sf.ComputedTorquePlant)
    np.testing.assert_array_equal(sc.plant.torque_limit, [87.0] * 4 + [12.0] * 3)
    doc = sf.scenarios.describe("panda-box")
    assert "section VI" in doc and "robots" in doc and "gamma_cart" in doc
    assert sf.scenarios.summary("panda-box") == sc.description and "Panda" in sc.description  # for a listing
    assert sf.scenarios.get("panda-box", plant_kind="perfect").plant.exact
    with pytest.raises(ValueError, match="plant"):
        sf.scenarios.get("panda-box", plant_kind="pd")
    with pytest.raises(ValueError, match="gamma_cart"):
        sf.scenarios.get("panda-box", gamma_cart=1.0)


def test_without_the_robots_extra_it_is_listed_but_names_the_extra(no_robot_models):
    assert "panda-box" in sf.scenarios.names()
    ok, reason = sf.scenarios.available("panda-box")
    assert not ok and "panda-box" in reason and "pip install 'safetyfilter[robots]'" in reason
    assert "\n" not in reason  # one line, for the bench
    assert "Panda" in sf.scenarios.summary("panda-box")  # registered with it: no robot model needed
    with pytest.raises(ImportError, match=r"pip install 'safetyfilter\[robots\]'"):
        sf.scenarios.get("panda-box")
    assert sf.scenarios.available("paper-exp") == (True, "")  # the rest still runs
    with pytest.raises(ValueError, match="unknown scenario"):
        sf.scenarios.available("nope")


def test_simulate_records_joint_states_and_evaluates_the_rows_on_the_actual_robot():
    sc = sf.scenarios.get("panda-box", duration=0.4)
    shove = Pushes([Push(0.05, 0.05, 0.15, 0.05, (80.0, 0, 0, 0, 0, 0))])  # more than the wrist holds (46 N)
    tr = sf.simulate(sc.replace(wrench=shove), "reduced")
    assert tr.desired["q"].shape == (400, 7) and tr.actual["v"].shape == (400, 7)
    assert tr.u.shape == (400, 7) and tr.h.shape == (400, 36)
    assert (np.abs(tr.u) <= sc.system.acceleration_limit + 1e-12).all()  # the applied command is clipped
    assert np.isfinite(tr.torque_ratio).all() and tr.torque_ratio.max() > 1.0 and tr.saturated.any()
    # the actual robot equals the desired one until its torques saturate, and its rows are its own
    first = int(np.argmax(tr.saturated))
    assert np.abs(tr.actual["q"][:first] - tr.desired["q"][:first]).max() < 1e-12
    assert np.abs(tr.actual["q"][-1] - tr.desired["q"][-1]).max() > 1e-4
    robot = sc.system
    for k in (first - 1, 399):
        state = sf.JointState(tr.actual["q"][k], tr.actual["v"][k])
        rows = sc.constraints.evaluate_state(robot, state)
        np.testing.assert_allclose(tr.h_actual[k], rows.h, atol=1e-12)
    np.testing.assert_array_equal(tr.saturated, tr.torque_ratio > 1.0)
    m = sf.evaluate(tr)
    assert list(m) == list(metrics.METRIC_NAMES) and m["failures"] == 0
    assert tr.meta["plant_params"]["plant"] == "computed-torque" and tr.meta["nominal_params"]["task"]["M_p"]


# --- what it must show -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_desired_penetration_of_every_row_stays_within_the_euler_bound(default_runs):
    for law, tr in default_runs.items():
        pen, bound = within_bound(tr)
        assert (pen <= bound).all(), (law, {lab: (p, b) for lab, p, b in zip(tr.labels, pen, bound, strict=True)
                                            if p > b})
        # recovering: steps that start past a row by more than 1e-9 (within the Euler bound just checked)
        assert tr.status_counts().keys() <= {"ok", "corrected", "relaxed", "recovering"}
    reached = {lab for lab, hit in zip(tr.labels, tr.active.any(axis=0), strict=True) if hit}
    assert {"box.x_min", "box.x_max", "cone.angle"} <= reached  # it does meet its boundaries


@pytest.mark.slow
def test_the_actual_robot_leaves_only_where_the_desired_does_or_its_torques_saturate(default_runs):
    """The seed's Fig. 11: each violation episode of the actual robot either follows the desired trajectory's own
    (Euler-bounded) penetration, or is caused by saturated torques; with seed 36 the wrist saturates at the
    x_min face and pushes the actual TCP past it, further than the desired one ever goes."""
    for law in ("reduced", "discrete"):
        tr = default_runs[law]
        episodes = metrics.violation_episodes(tr)
        assert episodes
        for ep in episodes:
            assert ep["tracked_before"]
            assert ep["saturated"] or ep["max_violation"] <= ep["desired_max"] + 1e-12, (law, ep)
            assert ep["saturated"] == (ep["max_torque_ratio"] > 1.0)
        caused = [ep for ep in episodes if ep["saturated"]]  # ... further out than the desired one on that row
        assert any(ep["max_violation"] > 2 * max(ep["desired_max"], 0.0) + 1e-7 for ep in caused), (law, episodes)


@pytest.mark.slow
def test_joint_rows_stay_within_the_bound_when_the_pushes_reach_them(tight):
    for law in BOUNDED_LAWS:
        tr = sf.simulate(tight, law)
        pen, bound = within_bound(tr)
        assert (pen <= bound).all(), (law, {lab: (p, b) for lab, p, b in zip(tr.labels, pen, bound, strict=True)
                                            if p > b})
        active = tr.active.any(axis=0)
        joint_pos = [i for i, lab in enumerate(tr.labels) if lab.startswith("joints.")]
        joint_vel = [i for i, lab in enumerate(tr.labels) if lab.startswith("joint_velocity.")]
        assert active[joint_pos].any() and active[joint_vel].sum() >= 3, law
        if law != "conventional":  # the exact one-step bound -h/T: a velocity limit is crossed by one step at most
            assert pen[joint_vel].max() <= 1e-3 * np.abs(tr.z[:, joint_vel]).max()


def test_plot_of_a_manipulator_run(tmp_path):
    tr = sf.simulate(sf.scenarios.get("panda-box", duration=0.3), "reduced")
    fig = plot_run(tr, tmp_path / "panda.png")
    assert len(fig.axes) == 2 * 5  # x, y, z, the angle, and the actuators beside the joint rows
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "max |tau| / tau_max [ratio]" in labels and "max h of joint rows [rad, rad/s]" in labels
    assert "x acceleration [m/s^2]" in labels
    # the coordinates drawn from the rows are the frame's
    x = fig.axes[0].lines[1].get_ydata()  # desired
    robot = sf.scenarios.get("panda-box").system
    np.testing.assert_allclose(x[[0, -1]], [robot.frame_pose(tr.desired["q"][k])[0][0] for k in (0, -1)], atol=1e-12)
    assert (tmp_path / "panda.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_box_gamma_is_within_the_braking_the_joint_limits_deliver_over_the_default_run(default_runs):
    # the docstring's justification of gamma_cart = -2.5: at every (25th) state of the run the box rows can brake
    # harder than -2.5 within the acceleration limits, and never as hard as the seed's -18
    sc = sf.scenarios.get("panda-box")
    tr = default_runs["reduced"]
    filt = sf.SafetyFilter(sc.constraints, law=sf.make_law("reduced", dt=sc.dt),
                           backend=sf.backend("qp:daqp", u_min=sc.input_bounds[0], u_max=sc.input_bounds[1]),
                           system=sc.system)
    box = [i for i, lab in enumerate(filt.labels) if lab.startswith("box.")]
    caps = np.array([sf.braking_capacity(filt, sf.JointState(tr.desired["q"][k], tr.desired["v"][k])).capacity
                     for k in range(0, tr.steps, 25)])
    assert (caps[:, box] < sc.params["gamma_cart"] - 3.0).all() and (caps[:, box] > -18.0).all()
    assert "docs/panda_report.py braking" in sc.doc
