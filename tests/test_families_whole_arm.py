"""The whole-arm scenarios in the families suite: listed with their own episode count and duration, every
perturbation of the suite runs on them (the model error on their computed-torque robot, whose masses are wrong),
and the body rows' ``h`` along recorded joint states (vectorized, after the run) is the step's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness import bench, simulate, suites
from safetyfilter.harness.suites import Suite


def panda_or_skip() -> None:
    try:
        sf.scenarios.get("panda-clutter", duration=0.01)
    except ImportError as exc:  # the robots extra (example-robot-data)
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def robot():
    return sf.Manipulator.panda(dt=1e-3)


@pytest.fixture(scope="module")
def body(robot):
    return sf.BodySpheres.panda(robot)


def test_the_families_suite_lists_the_whole_arm_scenarios_with_their_own_episodes_and_duration():
    s = bench.suite("families")
    assert set(suites.WHOLE_ARM) <= set(s.scenarios)
    for name in suites.WHOLE_ARM:
        assert s.episodes_for(name) == suites.WHOLE_ARM_EPISODES < s.episodes
        assert s.durations[name] == suites.WHOLE_ARM_DURATION
    assert s.episodes_for("paper-exp") == s.episodes_for("panda-box") == suites.FAMILY_EPISODES
    assert f"whole-arm ones {suites.WHOLE_ARM_EPISODES} of" in s.description  # what `safetyfilter list` prints


@pytest.mark.parametrize("kwargs, match", [
    ({"episodes": 3, "scenario_episodes": {"x": 0}}, "scenario_episodes"),
    ({"episodes": 3, "scenario_episodes": {"x": True}}, "scenario_episodes"),
    ({"episodes": 3, "scenario_episodes": {"x": 1.5}}, "scenario_episodes"),
    ({"scenario_episodes": {"x": 2}}, "needs episodes"),
    ({"episodes": 0}, "episodes"),
    ({"durations": {"x": -1.0}}, "durations"),
    ({"durations": {"x": float("nan")}}, "durations"),
])
def test_bad_suite_counts_are_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Suite("a suite", **kwargs)


def test_run_grid_runs_each_case_its_own_count_of_episodes():
    cases = bench.expand(["paper-exp", "corner"], ["reduced"], ["analytic"], durations={"paper-exp": 0.05,
                                                                                        "corner": 0.05})
    rows = bench.run_grid(cases, episodes=[3, 1])
    assert [r["n_episodes"] for r in rows] == [3, 1]
    assert [e["episode"] for e in rows[0]["episodes"]] == [0, 1, 2]
    with pytest.raises(ValueError, match="one count per case"):
        bench.run_grid(cases, episodes=[2])
    with pytest.raises(ValueError, match="integer >= 1"):
        bench.run_grid(cases, episodes=[2, 0])


def test_a_short_families_cell_of_each_whole_arm_scenario_runs_under_every_perturbation():
    panda_or_skip()
    cases = bench.expand(suites.WHOLE_ARM, ["discrete"], ["qp:daqp"], suites.FAMILY_PERTURBATIONS,
                         dict.fromkeys(suites.WHOLE_ARM, 0.15))
    rows = bench.run_grid(cases, episodes=1)
    assert [(r["scenario"], r["perturbation"]) for r in rows] == [
        (s, p) for s in suites.WHOLE_ARM for p in ("none", "delay=2", "noise=0.001", "model_error=0.2")]
    for r in rows:
        assert r["error"] == "", (r["scenario"], r["perturbation"], r["error"])
        e = r["episodes"][0]
        assert e["steps"] == 150 and e["body_rows"] > 0
        assert np.isfinite(e["body_clearance_mm"]) and np.isfinite(e["overshoot_body_mm"])
        assert set(e["body_clearance_constraints"]) == {"arm", "table", "self"}


def _wrong_masses(name: str, duration: float):
    sc = sf.scenarios.get(name, duration=duration, model_error=0.2)
    exact = sf.scenarios.get(name, duration=duration, plant_kind="computed-torque")
    return sc, exact


@pytest.mark.parametrize("name", ["panda-clutter", "panda-hand"])
def test_the_model_error_cell_runs_a_robot_with_wrong_masses(name):
    panda_or_skip()
    sc, exact = _wrong_masses(name, 0.4)
    assert sc.params["plant"] == "computed-torque" and sf.scenarios.get(name).params["plant"] == "perfect"
    nominal, physics = sc.system.model, sc.plant.physics_model
    for j in range(1, nominal.njoints):
        assert physics.inertias[j].mass == pytest.approx(1.2 * nominal.inertias[j].mass, rel=1e-12)
    wrong, right = simulate(sc, "discrete", "qp:daqp"), simulate(exact, "discrete", "qp:daqp")
    # the filter sees the desired state: the same filtered trajectory, but the robot with wrong masses tracks it
    # worse than the one with the controller's masses
    np.testing.assert_array_equal(wrong.desired["q"], right.desired["q"])
    err_wrong = np.abs(wrong.actual["q"] - wrong.desired["q"]).max()
    err_right = np.abs(right.actual["q"] - right.desired["q"]).max()
    assert err_wrong > 2 * err_right and err_wrong > 1e-6
    assert not np.array_equal(wrong.h_actual, right.h_actual)
    assert wrong.meta["plant_params"]["plant"] == "computed-torque"


def test_a_model_error_on_a_scenario_without_a_physical_plant_is_still_refused():
    panda_or_skip()
    with pytest.raises(ValueError, match="physical model"):
        sf.scenarios.get("panda-box", plant_kind="perfect", model_error=0.2)


@pytest.mark.parametrize("name", ["panda-clutter", "panda-hand"])
def test_the_actual_rows_after_the_run_are_the_numpy_steps_bit_for_bit(name):
    """h_actual (vectorized after the run; the hand's motion replayed) against the numpy engine's rows of each
    recorded actual state, the geometry moved to the step's time as the run did."""
    panda_or_skip()
    sc, _ = _wrong_masses(name, 0.5)
    traj = simulate(sc, "discrete", "qp:daqp")
    for k in range(0, traj.steps, 7):
        for motion in sc.motions:
            motion.apply(traj.t[k])
        rows = sc.constraints.evaluate_state(sc.system, sf.JointState(traj.actual["q"][k], traj.actual["v"][k]))
        np.testing.assert_array_equal(traj.h_actual[k], rows.h)
    if sc.motions:  # the hand did move between the steps checked
        hand = [i for i, lab in enumerate(traj.labels) if lab.startswith("arm.hand")]
        assert np.ptp(traj.h_actual[:, hand], axis=0).max() > 1e-3


def _obstacles(data):
    centres = data.draw(st.lists(st.tuples(*[st.floats(-0.8, 0.8)] * 3), min_size=1, max_size=4))
    radii = data.draw(st.lists(st.floats(0.01, 0.2), min_size=len(centres), max_size=len(centres)))
    normal = data.draw(st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda n: np.linalg.norm(n) > 0.1))
    return [sf.Sphere(np.array(centres), np.array(radii), -5.0, keep="out", name="balls"),
            sf.HalfSpace(list(normal), data.draw(st.floats(-0.5, 0.5)), -5.0, name="plane"),
            sf.CartesianBox([-1.2, -1.0, -0.4], [1.0, 1.1, 1.6], -5.0, name="room"),
            sf.Sphere([0.0, 0.0, 0.4], 1.4, -5.0, keep="in", name="ws")]


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12),
       margin=st.sampled_from([0.0, 0.01, 0.05]))
def test_value_at_along_states_is_each_states_step_bit_for_bit(robot, body, data, seed, n, margin):
    rng = np.random.default_rng(seed)
    Q = np.array([robot.random_configuration(rng) for _ in range(n)])
    if data.draw(st.booleans()):  # corners: the joint limits themselves
        Q[0] = robot.model.lowerPositionLimit
        Q[-1] = robot.model.upperPositionLimit
    arm = sf.ArmClearance(body, _obstacles(data), -5.0, margin=margin)
    selfc = sf.SelfClearance(body, -5.0, margin=margin)
    cs = sf.ConstraintSet([arm, selfc, *sf.joint_limits(robot)])
    ref = np.array([cs.evaluate_state(robot, robot.state(q)).h.copy() for q in Q])
    np.testing.assert_array_equal(arm.value_at(Q), ref[:, cs.rows_of(arm)])
    np.testing.assert_array_equal(selfc.value_at(Q), ref[:, cs.rows_of(selfc)])
    np.testing.assert_array_equal(np.array([arm.value_at(q) for q in Q]), ref[:, cs.rows_of(arm)])
    np.testing.assert_array_equal(body.positions(Q), np.array([body.positions(q) for q in Q]))
    from safetyfilter.constraints.batch import h_along_joint_states, joint_rows_along

    assert joint_rows_along(cs)
    v = rng.normal(size=(n, robot.nv))
    ref_v = np.array([cs.evaluate_state(robot, robot.state(q, w)).h.copy() for q, w in zip(Q, v, strict=True)])
    np.testing.assert_array_equal(h_along_joint_states(cs, robot, Q, v), ref_v)


def test_positions_along_states_refuse_bad_shapes(body):
    with pytest.raises(ValueError, match="nq"):
        body.positions(np.zeros((3, body.robot.nq + 1)))
    with pytest.raises(ValueError, match="NaN"):
        body.positions(np.full((2, body.robot.nq), np.nan))
    assert body.positions(np.zeros((0, body.robot.nq))).shape == (0, body.size, 3)
