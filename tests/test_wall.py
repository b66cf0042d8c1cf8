"""The 1-D wall of the foundation issue: x <= 0.7 under a spring pulling through it.

Spring K = 600 N/m, damper D = 80 Ns/m, mass M = 10 kg, towards a reference oscillating through the wall
(0.65 + 0.15 sin(pi t) m), T_A = 1 ms, gamma = -18, 6 s (three contacts).
"""

import numpy as np
import pytest

import safetyfilter as sf

T, K, D, M, DURATION = 1e-3, 600.0, 80.0, 10.0, 6.0


def run_wall(law):
    wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0, name="wall")
    system = sf.CartesianSystem(dt=T)
    filt = sf.SafetyFilter([wall], law=law, backend=sf.AnalyticBackend(), system=system)
    state = sf.CartesianState([0.6, 0, 0])
    steps = round(DURATION / T)
    x, u, binding = np.zeros(steps), np.zeros(steps), np.zeros(steps, bool)
    u_nom = np.zeros(6)
    for k in range(steps):
        ref = 0.65 + 0.15 * np.sin(np.pi * k * T)
        u_nom[0] = (-D * state.velocity[0] - K * (state.position[0] - ref)) / M
        res = filt.step(state, u_nom)
        x[k], u[k], binding[k] = state.position[0], res.u[0], res.binding[0]
        state = system.step(state, res.u)
    switches = int(np.count_nonzero(binding[1:] != binding[:-1]))
    return {"switches": switches, "tv_u": float(np.abs(np.diff(u)).sum() / DURATION),
            "penetration": max(0.0, float(x.max() - 0.7))}


LAWS = {
    "conventional": lambda: sf.InvarianceLaw(),
    "reduced-paper": lambda: sf.ChatteringReduction(T, variant="paper"),
    "reduced": lambda: sf.ChatteringReduction(T),
    "discrete": lambda: sf.DiscreteInvarianceLaw(T),
    "ecbf": lambda: sf.ExponentialCBF(),
    "dcbf": lambda: sf.DiscreteCBF(T),
}

@pytest.fixture(scope="module")
def wall_runs():
    return {name: run_wall(make()) for name, make in LAWS.items()}


def test_corrected_reduction_switches_far_less_than_conventional(wall_runs):
    conv, red = wall_runs["conventional"], wall_runs["reduced"]
    assert conv["switches"] >= 10 * red["switches"]
    assert red["tv_u"] <= 0.2 * conv["tv_u"]
    assert red["penetration"] < conv["penetration"]


def test_penetration_stays_within_one_step_of_the_contact_speed(wall_runs):
    # explicit Euler moves x one step on the old velocity: penetration is O(T_A |xdot|) at contact, < 1 mm here
    for run in wall_runs.values():
        assert run["penetration"] < 1e-3


def test_discrete_law_does_not_penetrate_and_chatters_no_more(wall_runs):
    disc, red = wall_runs["discrete"], wall_runs["reduced"]
    assert disc["penetration"] <= 1e-12
    assert disc["switches"] <= red["switches"] and disc["tv_u"] <= red["tv_u"]


if __name__ == "__main__":  # python -m tests.test_wall prints the figures
    for name, make in LAWS.items():
        print(f"{name:14s}", run_wall(make()))
