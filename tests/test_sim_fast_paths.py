"""The simulation's fast paths give the very trajectory of the step-by-step loop, bit for bit.

``simulate`` steps a plant that has a ``_track`` (the PD double integrator, the computed-torque Panda, perfect
tracking) after the run, along the recorded desired trajectory, when no row needs the actual state during the
run; and it advances the system without re-checking the state the filter has just checked. A plant or a system
whose class overrides ``step`` is stepped by that ``step``, in the loop: the reference here.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.harness import scenarios, simulate
from safetyfilter.systems import panda as panda_module

try:
    panda_module.urdf_path()
    HAVE_PANDA = True
except ImportError:
    HAVE_PANDA = False

needs_panda = pytest.mark.skipif(not HAVE_PANDA, reason="the Panda needs example-robot-data (the robots extra)")


def stepped(plant):
    """A copy of ``plant`` whose class overrides ``step`` (by calling the same ``step``): the loop steps it."""
    cls = type(plant)
    sub = type(f"Stepped{cls.__name__}", (cls,), {"step": lambda self, *args: cls.step(self, *args)})
    out = copy.deepcopy(plant)
    out.__class__ = sub
    return out


def assert_same_trajectory(a, b) -> None:
    for f in dataclasses.fields(a):
        if f.name in ("step_ns", "constraints", "meta"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            assert x.keys() == y.keys(), f.name
            for k in x:
                np.testing.assert_array_equal(x[k], y[k], err_msg=f"{f.name}.{k}", strict=True)
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name, strict=True)
        else:
            assert x == y, f.name
    assert {k: v for k, v in a.meta.items() if k != "plant_params"} == \
        {k: v for k, v in b.meta.items() if k != "plant_params"}


def state_arrays(state) -> dict:
    return {k: v.copy() for k, v in sf.control.state_fields(state).items()}


def compare(name: str, law: str, backend: str, **options) -> None:
    fast = scenarios.get(name, **options)
    slow = scenarios.get(name, **options)
    reference_plant = stepped(slow.plant)
    a = simulate(fast, law, backend)
    b = simulate(slow, law, backend, plant=reference_plant)
    assert_same_trajectory(a, b)
    # the plant ends where N steps leave it
    for k, arr in state_arrays(fast.plant.state).items():
        np.testing.assert_array_equal(arr, state_arrays(reference_plant.state)[k], err_msg=k, strict=True)
    assert fast.plant.saturated == reference_plant.saturated


PERTURBATIONS = st.sampled_from([{}, {"delay": 2}, {"noise": 1e-3}, {"model_error": 0.2}, {"delay": 1, "noise": 1e-3}])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(["paper-sim", "paper-exp", "saturation", "corner", "overconstrained"]),
       law=st.sampled_from(sf.laws.LAW_NAMES), backend=st.sampled_from(["analytic", "qp:daqp"]),
       perturbation=PERTURBATIONS, seed=st.integers(0, 50))
def test_the_cartesian_plant_tracked_after_the_run_is_the_plant_stepped_in_the_loop(name, law, backend,
                                                                                   perturbation, seed):
    options = dict(perturbation, duration=0.4)
    if name == "paper-exp":
        options["seed"] = seed
    if "noise" in perturbation:
        options["noise_seed"] = seed
    compare(name, law, backend, **options)


@pytest.mark.slow
@needs_panda
@pytest.mark.parametrize("name", ["panda-box", "panda-hand"])
@pytest.mark.parametrize("perturbation", [{}, {"model_error": 0.2}, {"noise": 1e-3, "noise_seed": 3}, {"delay": 2}])
def test_the_panda_tracked_after_the_run_is_the_panda_stepped_in_the_loop(name, perturbation):
    # panda-box: the computed-torque robot; panda-hand: perfect tracking, computed torque under the model error
    compare(name, "reduced", "qp:daqp", duration=0.3, **perturbation)


def test_a_system_whose_class_overrides_step_is_stepped_by_it():
    calls = []

    class Counting(sf.CartesianSystem):
        def step(self, state, u, dt=None, out=None):
            calls.append(1)
            return super().step(state, u, dt, out)

    scen = scenarios.get("corner", duration=0.05)
    system = Counting(scen.dt)
    a = simulate(scen.replace(system=system), "reduced", "analytic", engine="numpy")  # (the core: its own systems)
    b = simulate(scenarios.get("corner", duration=0.05), "reduced", "analytic", engine="numpy")
    assert len(calls) == a.steps
    assert_same_trajectory(a, b)


def test_a_plant_whose_class_overrides_step_is_stepped_in_the_loop():
    scen = scenarios.get("paper-sim", duration=0.05)
    seen = []

    class Recording(sf.control.PDDoubleIntegrator):
        def step(self, desired_state, desired_accel, wrench):
            seen.append(desired_state.position.copy())
            super().step(desired_state, desired_accel, wrench)

    plant = Recording(scen.dt)
    traj = simulate(scen, "reduced", "analytic", plant=plant)
    assert len(seen) == traj.steps
    # the setpoint of step k is the desired state at its end
    np.testing.assert_array_equal(np.array(seen[:-1]), traj.desired["position"][1:])


def test_the_last_desired_state_is_checked_before_the_plant_tracks_it(monkeypatch):
    # the run's last desired state is the only one no filter step checked: a state the system refuses there is
    # refused before the plant moves (as the plant's own step in the loop refused it)
    scen = scenarios.get("paper-sim", duration=0.02)
    system = scen.system
    real = type(system)._advance
    n = scen.steps

    def advance(self, state, u, T, out=None):
        out = real(self, state, u, T, out)
        advance.k += 1
        if advance.k == n:
            out.quaternion[:] = [2.0, 0.0, 0.0, 0.0]  # not a unit quaternion
        return out

    advance.k = 0
    monkeypatch.setattr(type(system), "_advance", advance)
    with pytest.raises(sf.StateError, match="unit quaternion"):
        simulate(scen, "reduced", "analytic")


def test_a_step_assigned_on_the_instance_is_stepped_in_the_loop():
    """A wrapper assigned to ``plant.step`` or ``system.step`` (not the class's) is called every step, as the
    loop always called them; the trajectory is the one that wrapper makes (here: a push on the plant's state)."""
    sc = scenarios.get("paper-sim", duration=0.05)
    plant, system = copy.deepcopy(sc.plant), sc.system
    plant_calls, system_calls = [], []
    plant_step, system_step = plant.step, system.step

    def pushed(desired, accel, wrench):
        plant_calls.append(1)
        plant_step(desired, accel, wrench)
        plant.state.position[1] += 1e-6

    def logged(*args, **kwargs):
        system_calls.append(1)
        return system_step(*args, **kwargs)

    plant.step, system.step = pushed, logged
    traj = simulate(sc, "reduced", "analytic", plant=plant)
    n = len(traj.t)
    assert len(plant_calls) == n and len(system_calls) == n
    # the trajectory the same wrapper makes as a subclass's step (the loop's path already)
    ref_sc = scenarios.get("paper-sim", duration=0.05)
    cls = type(ref_sc.plant)

    def pushed_step(self, desired, accel, wrench):
        cls.step(self, desired, accel, wrench)
        self.state.position[1] += 1e-6

    reference = copy.deepcopy(ref_sc.plant)
    reference.__class__ = type("Pushed", (cls,), {"step": pushed_step})
    assert_same_trajectory(traj, simulate(ref_sc, "reduced", "analytic", plant=reference))
    plain = simulate(scenarios.get("paper-sim", duration=0.05), "reduced", "analytic")
    assert not np.array_equal(traj.actual["position"], plain.actual["position"])
