"""simulate(), Trajectory, the scenario registry."""

import numpy as np
import pytest

import safetyfilter as sf
from safetyfilter.constraints.batch import h_along
from safetyfilter.control import PerfectTracking, Push, Pushes
from safetyfilter.rotations import quat_to_matrix

from .conftest import random_quaternion

SHORT = 0.4  # s: these tests check bookkeeping, not behaviour


@pytest.fixture(scope="module")
def corner_run():
    return sf.simulate(sf.scenarios.get("corner", duration=1.2), law="conventional")


def test_trajectory_arrays_have_one_row_per_step(corner_run):
    tr = corner_run
    n, m = 1200, len(tr.labels)
    assert tr.steps == n and tr.duration == pytest.approx(1.2)
    np.testing.assert_allclose(tr.t, np.arange(n) * 1e-3)
    for name in ("h", "hdot", "phi", "z_nom", "zhat", "z_law", "z", "b", "slack", "h_actual"):
        assert getattr(tr, name).shape == (n, m), name
    for name in ("active", "binding"):
        assert getattr(tr, name).dtype == bool and getattr(tr, name).shape == (n, m)
    assert tr.u.shape == tr.u_nom.shape == (n, 6) and tr.wrench.shape == (n, 6)
    assert tr.desired["position"].shape == (n, 3) and tr.desired["quaternion"].shape == (n, 4)
    assert tr.actual["velocity"].shape == (n, 3) and tr.actual["angular_velocity"].shape == (n, 3)
    assert tr.step_ns.dtype == np.int64 and (tr.step_ns > 0).all()
    assert set(tr.status_names()) <= set(tr.status_legend)
    assert tr.meta["scenario"] == "corner" and tr.meta["law"] == "conventional" and tr.meta["backend"] == "analytic"


def test_the_desired_state_is_explicit_euler_of_the_recorded_command(corner_run):
    tr, T = corner_run, 1e-3
    p, v = tr.desired["position"], tr.desired["velocity"]
    np.testing.assert_allclose(p[1:], p[:-1] + T * v[:-1], atol=1e-15)
    np.testing.assert_allclose(v[1:], v[:-1] + T * tr.u[:-1, :3], atol=1e-14)


def test_recorded_rows_are_those_of_the_recorded_states(corner_run):
    tr = corner_run
    np.testing.assert_allclose(h_along(tr.constraints, tr.desired["position"], tr.desired["quaternion"]), tr.h,
                               atol=1e-15)
    np.testing.assert_allclose(h_along(tr.constraints, tr.actual["position"], tr.actual["quaternion"]), tr.h_actual,
                               atol=1e-15)
    # the PD robot is not the desired trajectory
    assert np.abs(tr.actual["position"] - tr.desired["position"]).max() > 1e-4


def test_realized_pseudo_input_meets_the_law_on_active_rows(corner_run):
    tr = corner_run
    act = tr.active
    assert act.sum(axis=1).max() == 3  # the corner: three rows at once
    np.testing.assert_allclose(tr.z[act], tr.z_law[act], atol=1e-9)
    # z = A u + b of the applied command: for the box rows +-u of their axis
    box = tr.constraints.rows_of(tr.constraints.constraints[0])
    np.testing.assert_allclose(tr.z[:, box], np.hstack([-tr.u[:, :3], tr.u[:, :3]]), atol=1e-12)


def test_batch_rows_match_the_constraints_one_pose_at_a_time(rng):
    cs = sf.ConstraintSet([sf.CartesianBox([0.5, 0.1, -0.6], [0.7, 0.4, -0.3], -18.0),
                           sf.OrientationCone([0, 1, 0], [0, 0.6, 0.8], 0.3, -12.0),
                           sf.Sphere([[0.6, 0.2, -0.4], [0, 0, 0]], [0.2, 0.5], -10.0, keep="out"),
                           sf.FunctionConstraint(lambda p, R: p[0] * p[1] - R[0, 0], -5.0, name="fn")])
    P = rng.normal(size=(30, 3))
    Q = np.array([random_quaternion(rng) for _ in range(30)])
    expect = np.array([np.concatenate([c.value(p, quat_to_matrix(q)) for c in cs]) for p, q in zip(P, Q, strict=True)])
    np.testing.assert_allclose(h_along(cs, P, Q), expect, atol=1e-12)


def test_perfect_tracking_shares_the_desired_arrays():
    tr = sf.simulate(sf.scenarios.get("corner", duration=SHORT), plant=PerfectTracking())
    assert tr.actual is tr.desired and tr.h_actual is tr.h


def test_laws_and_backends_by_name_or_object_give_the_same_run():
    sc = sf.scenarios.get("paper-sim", duration=SHORT, plant_kind="perfect")
    a = sf.simulate(sc, "reduced", "analytic", law_params={"n": 7})
    b = sf.simulate(sc, sf.ChatteringReduction(1e-3, n=7), sf.AnalyticBackend())
    np.testing.assert_array_equal(a.u, b.u)
    assert a.meta["n"] == b.meta["n"] == 7


def test_a_law_whose_dt_differs_from_the_scenario_is_refused():
    sc = sf.scenarios.get("corner", duration=SHORT)
    with pytest.raises(ValueError, match="dt"):
        sf.simulate(sc, sf.ChatteringReduction(dt=2e-3))
    with pytest.raises(ValueError, match="dt"):
        sf.simulate(sc, sf.DiscreteInvarianceLaw(dt=1e-4))


def test_bad_names_and_arguments_are_refused():
    sc = sf.scenarios.get("corner", duration=SHORT)
    with pytest.raises(ValueError, match="conventional"):
        sf.simulate(sc, "nope")
    with pytest.raises(ValueError, match="analytic"):
        sf.simulate(sc, "reduced", "qp:nosuch")
    with pytest.raises(ValueError, match="law_params"):
        sf.simulate(sc, sf.InvarianceLaw(), law_params={"n": 3})
    with pytest.raises(ValueError, match="paper-sim"):
        sf.simulate("nosuch-scenario")


def test_input_bounds_clip_the_applied_command():
    sc = sf.scenarios.get("corner", duration=1.0)
    lim = 5.0
    bounded = sc.replace(input_bounds=(-lim, lim))
    tr = sf.simulate(bounded, "conventional")
    assert np.abs(tr.u).max() <= lim
    free = sf.simulate(sc.replace(), "conventional")
    assert np.abs(free.u).max() > lim  # the conventional law brakes at 18 m/s^2 unbounded
    with pytest.raises(ValueError, match="u_min"):
        sc.replace(input_bounds=([1.0] * 6, [0.0] * 6))


def test_a_wrench_array_or_callable_is_accepted_like_a_profile():
    sc = sf.scenarios.get("corner", duration=SHORT)
    times = np.arange(sc.steps) * sc.dt
    W = sc.wrench.sample(times)
    a = sf.simulate(sc, "reduced")
    b = sf.simulate(sc.replace(wrench=W), "reduced")
    c = sf.simulate(sc.replace(wrench=lambda t: sc.wrench(t)), "reduced")
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_allclose(a.u, c.u, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        sf.simulate(sc.replace(wrench=W[:-1]))


def test_a_run_leaves_the_scenario_reusable():
    sc = sf.scenarios.get("paper-sim", duration=SHORT)
    a, b = sf.simulate(sc, "conventional"), sf.simulate(sc, "conventional")
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.actual["position"], b.actual["position"])


def test_registry_names_get_describe_register():
    assert {"paper-sim", "paper-exp", "corner"} <= set(sf.scenarios.names())
    a, b = sf.scenarios.get("paper-exp"), sf.scenarios.get("paper-exp")
    assert a.nominal is not b.nominal and a.plant is not b.plant  # fresh objects
    assert sf.scenarios.get("paper-exp", seed=3).seed == 3
    for name in sf.scenarios.names():
        doc = sf.scenarios.describe(name)
        assert "M_p" in doc and "10 kg" in doc, name
    assert "Table I" in sf.scenarios.describe("paper-sim")
    with pytest.raises(ValueError, match="paper-sim"):
        sf.scenarios.get("nope")
    with pytest.raises(ValueError, match="seed"):
        sf.scenarios.get("corner", seed=1)

    def tiny(duration: float = 0.1):
        """A test scenario."""
        base = sf.scenarios.get("corner", duration=duration)
        return base.replace(name="tiny", wrench=Pushes([Push(0.0, 0.05, 0.0, 0.05, (1, 0, 0, 0, 0, 0))]))

    name = "test-tiny"
    sf.scenarios.register(name, tiny)
    try:
        assert name in sf.scenarios.names()
        assert sf.simulate(sf.scenarios.get(name), "reduced").steps == 100
        with pytest.raises(ValueError, match="already registered"):
            sf.scenarios.register(name, tiny)
        sf.scenarios.register(name, tiny, replace=True)
    finally:
        assert sf.scenarios.unregister(name) is tiny
    assert name not in sf.scenarios.names()
    with pytest.raises(ValueError, match="unknown scenario"):
        sf.scenarios.get(name)
    with pytest.raises(ValueError, match="unknown scenario"):
        sf.scenarios.unregister(name)
    sf.scenarios.register(name, tiny)  # the name is free again: no "already registered"
    assert sf.scenarios.unregister(name) is tiny


def test_a_name_registered_anew_after_unregister_keeps_nothing_of_the_old_one():
    def unavailable():
        raise ImportError("needs the moon: pip install moon")

    def moon():
        """A scenario that cannot run here."""
        return sf.scenarios.get("corner")

    sf.scenarios.register("test-moon", moon, requires=unavailable, summary="on the moon")
    try:
        assert not sf.scenarios.available("test-moon")[0]
    finally:
        sf.scenarios.unregister("test-moon")
    sf.scenarios.register("test-moon", moon)  # the same name, registered anew: nothing of the old one remains
    try:
        assert sf.scenarios.available("test-moon") == (True, "")
        assert sf.scenarios.summary("test-moon") == sf.scenarios.get("corner").description
    finally:
        sf.scenarios.unregister("test-moon")


def test_a_scenario_summary_is_its_description_and_can_be_registered_up_front():
    for name in ("paper-sim", "paper-exp", "corner", "overconstrained", "saturation"):
        assert sf.scenarios.summary(name) == sf.scenarios.get(name).description
    with pytest.raises(ValueError, match="unknown scenario"):
        sf.scenarios.summary("nope")
    built = []

    def costly(duration: float = 0.1):
        """A test scenario that counts its builds."""
        built.append(duration)
        return sf.scenarios.get("corner", duration=duration).replace(name="test-costly")

    with pytest.raises(ValueError, match="one line"):
        sf.scenarios.register("test-costly", costly, summary="two\nlines")
    with pytest.raises(TypeError, match="summary"):
        sf.scenarios.register("test-costly", costly, summary=3)
    assert "test-costly" not in sf.scenarios.names()  # a refused registration registers nothing
    sf.scenarios.register("test-costly", costly, summary="  a corner, costly to build ")
    try:
        assert sf.scenarios.summary("test-costly") == "a corner, costly to build" and built == []
        sf.scenarios.register("test-costly", costly, replace=True)  # without a summary: the built description
        assert sf.scenarios.summary("test-costly") == sf.scenarios.get("corner").description and built == [0.1]
    finally:
        sf.scenarios.unregister("test-costly")


def test_scenario_validation():
    sc = sf.scenarios.get("corner")
    with pytest.raises(ValueError, match="dt"):
        sc.replace(dt=2e-3)  # the system integrates at 1 ms
    with pytest.raises(ValueError, match="law_params"):
        sc.replace(law_params={"m": 3})
    with pytest.raises(ValueError, match="duration"):
        sc.replace(duration=0.0)


def test_a_plant_that_replaces_its_state_is_recorded_all_the_same():
    class Copying(PerfectTracking):
        exact = False

        def step(self, desired_state, desired_accel, wrench):
            self.state = desired_state.copy()  # new arrays every step

    sc = sf.scenarios.get("corner", duration=SHORT)
    tr = sf.simulate(sc, "reduced", plant=Copying())
    # the actual state recorded at step k is the desired one of step k
    np.testing.assert_array_equal(tr.actual["position"], tr.desired["position"])
    np.testing.assert_allclose(tr.h_actual, tr.h, atol=1e-15)
