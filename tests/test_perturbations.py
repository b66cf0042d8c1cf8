"""Perturbations (delay, noise, model error): zero reproduces the plain run bit for bit, and a perturbed run
differs from the plain one by the perturbation alone (each checked by replaying the run's own record)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.errors import ConfigurationError
from safetyfilter.harness import perturbations as pt

ARRAYS = [f.name for f in dataclasses.fields(sf.Trajectory)
          if f.name not in ("step_ns", "meta", "constraints", "status_legend", "labels", "dt")]
LAWS = st.sampled_from(["conventional", "reduced", "discrete"])


def _same(a: sf.Trajectory, b: sf.Trajectory) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            for k in x:
                assert np.array_equal(x[k], y[k]), f"{name}.{k}"
        elif x is None:
            assert y is None, name
        else:
            x, y = np.asarray(x), np.asarray(y)
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name


def _state(template, traj, k, which="desired"):
    s = template.copy()
    rec = getattr(traj, which)
    for name in ("position", "quaternion", "twist"):
        getattr(s, name)[...] = rec[name][k]
    return s


@settings(max_examples=8, deadline=None)
@given(law=LAWS, seed=st.integers(0, 50), plant=st.sampled_from(["pd", "stiff", "perfect"]))
def test_zero_perturbations_reproduce_the_plain_run_exactly(law, seed, plant):
    plain = sf.simulate(sf.scenarios.get("paper-exp", duration=1.5, seed=seed, plant_kind=plant), law, "qp:daqp")
    zero = sf.simulate(sf.scenarios.get("paper-exp", duration=1.5, seed=seed, plant_kind=plant, delay=0,
                                        noise=0.0, model_error=0.0, noise_seed=3), law, "qp:daqp")
    _same(plain, zero)
    assert "perturbation" not in zero.meta


@settings(max_examples=8, deadline=None)
@given(law=LAWS, delay=st.integers(1, 6), seed=st.integers(0, 50))
def test_delay_shifts_the_applied_command_and_nothing_else(law, delay, seed):
    sc = sf.scenarios.get("paper-exp", duration=1.5, seed=seed, delay=delay)
    traj = sf.simulate(sc, law, "qp:daqp")
    assert traj.meta["perturbation"]["delay_steps"] == delay
    # the command that reached the integrator: the filter's, `delay` steps late, zero before
    assert np.array_equal(traj.u_applied[delay:], traj.u[:-delay])
    assert not traj.u_applied[:delay].any()
    # the desired state is the Euler integral of the delayed command, bit for bit
    system = sf.CartesianSystem(sc.dt)
    for k in range(0, traj.steps - 1, 97):
        nxt = system.step(_state(sc.initial_state, traj, k), traj.u_applied[k])
        for name in ("position", "quaternion", "twist"):
            assert np.array_equal(getattr(nxt, name), traj.desired[name][k + 1]), (k, name)
    # the realized pseudo input is the delayed command's
    z = np.einsum("kmi,ki->km", _A(sc, traj), traj.u_applied) + traj.b
    rows = list(range(len(traj.labels)))
    if law == "discrete":  # on the cone rows z is the exact prediction's sampled pseudo input (docs/laws.md)
        rows = [i for i, label in enumerate(traj.labels) if label.startswith("box.")]
    assert np.allclose(traj.z[:, rows], z[:, rows], rtol=1e-12, atol=1e-12)


def _A(sc, traj):
    out = np.empty((traj.steps, sc.constraints.size, 6))
    for k in range(traj.steps):
        out[k] = sc.constraints.evaluate_state(sc.system, _state(sc.initial_state, traj, k)).A
    return out


@settings(max_examples=6, deadline=None)
@given(law=st.sampled_from(["conventional", "reduced"]), sigma=st.sampled_from([1e-4, 1e-3, 5e-3]),
       seed=st.integers(0, 50))
def test_noise_reaches_the_filter_and_the_nominal_only(law, sigma, seed):
    sc = sf.scenarios.get("paper-exp", duration=1.0, seed=seed, noise=sigma)
    traj = sf.simulate(sc, law, "qp:daqp")
    assert traj.meta["perturbation"]["noise_sigma"] == sigma
    noise = pt.NoisyMeasurement(sc.initial_state, traj.steps, sigma, seed)  # the documented seed: the scenario's
    filt = sf.SafetyFilter(sc.constraints, law=sf.make_law(law, dt=sc.dt), backend=sf.backend("qp:daqp"),
                           system=sc.system)
    nominal = sf.scenarios.get("paper-exp", duration=1.0, seed=seed).nominal
    nominal.reset(traj.t)
    system, u_nom = sf.CartesianSystem(sc.dt), np.zeros(6)
    for k in range(traj.steps):
        true = _state(sc.initial_state, traj, k)
        seen = noise.measure(k, true)
        nominal.command(traj.t[k], seen, traj.wrench[k], u_nom)
        assert np.array_equal(u_nom, traj.u_nom[k]), k  # the nominal saw the measured state
        res = filt.step(seen, traj.u_nom[k])
        if k % 50 == 0:
            assert np.allclose(res.u, traj.u[k], rtol=1e-9, atol=1e-9), k  # so did the filter
            assert np.allclose(res.h, traj.h_seen[k], rtol=0, atol=1e-12)
            true_h = sc.constraints.evaluate_state(sc.system, true).h
            assert np.allclose(true_h, traj.h[k], rtol=0, atol=1e-12)  # h: the rows on the true state
            if k + 1 < traj.steps:  # the truth integrates the filter's command without noise
                nxt = system.step(true, traj.u[k])
                assert np.array_equal(nxt.position, traj.desired["position"][k + 1])
    assert not np.array_equal(traj.h, traj.h_seen)


def test_noise_scaling_per_field():
    sigma, n = 2e-3, 40000
    noise = pt.NoisyMeasurement(sf.CartesianState([0.5, 0.2, 0.1]), n, sigma, seed=7)
    assert np.allclose(noise.samples["position"].std(axis=0), sigma, rtol=0.03)
    assert np.allclose(noise.samples["twist"].std(axis=0), pt.VELOCITY_SCALE * sigma, rtol=0.03)
    assert np.allclose(noise.samples["quaternion"].std(axis=0), pt.ORIENTATION_SCALE * sigma, rtol=0.03)
    assert np.allclose(np.linalg.norm(noise.rotations, axis=1), 1.0, atol=1e-15)
    # the measured orientation is rotated by the drawn rotation vector: angle |r| from the truth
    q = np.array([0.9, 0.1, -0.3, 0.2])
    x = sf.CartesianState([0.5, 0.2, 0.1], quaternion=q / np.linalg.norm(q))
    seen = noise.measure(5, x)
    angle = 2 * np.arccos(min(1.0, abs(float(seen.quaternion @ x.quaternion))))
    assert np.isclose(angle, np.linalg.norm(noise.samples["quaternion"][5]), rtol=1e-6)
    again = pt.NoisyMeasurement(sf.CartesianState([0.5, 0.2, 0.1]), n, sigma, seed=7)
    assert np.array_equal(again.samples["twist"], noise.samples["twist"])


@settings(max_examples=6, deadline=None)
@given(fraction=st.sampled_from([-0.5, -0.2, 0.2, 1.0]), seed=st.integers(0, 50),
       plant=st.sampled_from(["pd", "stiff"]))
def test_model_error_changes_the_robot_only(fraction, seed, plant):
    plain_sc = sf.scenarios.get("paper-exp", duration=1.5, seed=seed, plant_kind=plant)
    plain = sf.simulate(plain_sc, "reduced", "qp:daqp")
    sc = sf.scenarios.get("paper-exp", duration=1.5, seed=seed, plant_kind=plant, model_error=fraction)
    traj = sf.simulate(sc, "reduced", "qp:daqp")
    # the filter's side is the plain run's, bit for bit: the filter sees the desired state, not the robot
    for name in ("u", "u_nom", "h", "zhat", "z"):
        assert np.array_equal(getattr(traj, name), getattr(plain, name)), name
    assert np.array_equal(traj.desired["position"], plain.desired["position"])
    assert not np.array_equal(traj.actual["position"], plain.actual["position"])
    # the robot's physics: masses, inertias and damping times 1 + fraction, its controller unchanged
    robot = pt.model_error_plant(plain_sc.plant, fraction)
    assert np.isclose(robot.mass, plain_sc.plant.mass * (1 + fraction))
    assert np.isclose(robot.inertia, plain_sc.plant.inertia * (1 + fraction))
    assert np.isclose(robot.viscous, plain_sc.plant.viscous * (1 + fraction))
    robot.reset(plain_sc.initial_state)
    for k in range(traj.steps - 1):
        robot.step(_state(sc.initial_state, traj, k + 1), traj.u[k], traj.wrench[k])
        if k % 100 == 0:
            assert np.array_equal(robot.state.position, traj.actual["position"][k + 1]), k


def test_model_error_on_the_panda_scales_a_copy_of_the_model():
    plain_sc = sf.scenarios.get("panda-box", duration=0.6)
    sc = sf.scenarios.get("panda-box", duration=0.6, model_error=0.2)
    masses = [i.mass for i in plain_sc.plant.model.inertias]
    assert [i.mass for i in sc.plant.physics_model.inertias] == pytest.approx([m * 1.2 for m in masses])
    assert [i.mass for i in sc.plant.model.inertias] == pytest.approx(masses)  # the controller's model
    assert np.allclose(sc.plant.physics_model.inertias[3].inertia, plain_sc.plant.model.inertias[3].inertia * 1.2)
    plain, traj = sf.simulate(plain_sc, "reduced", "qp:daqp"), sf.simulate(sc, "reduced", "qp:daqp")
    assert np.array_equal(traj.desired["q"], plain.desired["q"])
    assert not np.allclose(traj.actual["q"], plain.actual["q"], rtol=0, atol=1e-9)


def test_delay_and_noise_on_the_panda():
    traj = sf.simulate(sf.scenarios.get("panda-box", duration=0.4, delay=3, noise=1e-3), "reduced", "qp:daqp")
    assert np.array_equal(traj.u_applied[3:], traj.u[:-3])
    assert traj.h_seen is not None and not np.array_equal(traj.h_seen, traj.h)


@pytest.mark.parametrize("options, word", [
    ({"delay": -1}, "delay"), ({"delay": 1.5}, "delay"), ({"delay": True}, "delay"), ({"noise": -1e-3}, "noise"),
    ({"noise": float("nan")}, "noise"), ({"model_error": -1.0}, "model_error"), ({"noise_seed": -2}, "noise_seed"),
    ({"model_error": 0.2, "plant_kind": "perfect"}, "model_error"),
])
def test_bad_perturbations_are_refused_by_name(options, word):
    with pytest.raises(ConfigurationError, match=word):
        sf.scenarios.get("paper-exp", **options)


def test_every_scenario_takes_the_perturbation_options():
    from safetyfilter.harness import sweep

    for name in sf.scenarios.names():
        assert {"delay", "noise", "model_error", "noise_seed"} <= set(sf.scenarios.registry.option_names(name))
        assert {"delay", "noise", "model_error"} <= set(sweep.scenario_options(name))  # --param delay=0,2 works
    with pytest.raises(ValueError, match="model_error"):  # the message lists them
        sf.scenarios.get("paper-sim", typo=1)


def test_labels():
    assert pt.Perturbation().label() == "none"
    assert pt.Perturbation(delay=2, model_error=0.2).label() == "delay=2 model_error=0.2"
