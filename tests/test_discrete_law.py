"""The discrete invariance law: exact for the Euler double integrator (issue 8)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

T = 1e-3


def brute_force_stopping_distance(v, dt, gamma):
    """Simulate braking at |gamma| under explicit Euler until the rate is <= 0."""
    travelled = 0.0
    while v > 0:
        travelled += dt * v
        v -= dt * abs(gamma)
    return travelled


def test_stopping_distance_matches_a_braking_simulation(rng):
    for _ in range(200):
        v, gamma = rng.uniform(-0.5, 2.0), -rng.uniform(1.0, 40.0)
        assert sf.stopping_distance(v, T, gamma) == pytest.approx(brute_force_stopping_distance(v, T, gamma),
                                                                   rel=1e-10, abs=1e-15)


def test_stopping_distance_recursion_and_continuous_bound(rng):
    v = rng.uniform(0.0, 2.0, 1000)
    gamma = -rng.uniform(1.0, 40.0, 1000)
    D = sf.stopping_distance(v, T, gamma)
    # braking one step: D(v) = T v + D(v - T a) for v > 0 (what makes the kernel invariant)
    np.testing.assert_allclose(D, T * v + sf.stopping_distance(v - T * np.abs(gamma), T, gamma), rtol=1e-12,
                               atol=1e-16)
    # at most the continuous stopping distance plus one step
    assert np.all(D <= T * v + v * v / (2 * np.abs(gamma)) + 1e-15)
    assert np.all(sf.stopping_distance(-v, T, gamma) == 0)


def test_inverse_is_the_largest_rate_with_that_distance(rng):
    d = rng.uniform(0.0, 0.05, 1000)
    gamma = -rng.uniform(1.0, 40.0, 1000)
    v = sf.stopping_distance_inverse(d, T, gamma)
    np.testing.assert_allclose(sf.stopping_distance(v, T, gamma), d, rtol=1e-9, atol=1e-15)
    assert np.all(sf.stopping_distance(v + 1e-9, T, gamma) > d)
    # past the boundary: d / T, continuous at 0
    np.testing.assert_allclose(sf.stopping_distance_inverse(-d, T, gamma), -d / T)
    eps = 1e-15
    assert abs(sf.stopping_distance_inverse(eps, T, -18.0) - sf.stopping_distance_inverse(-eps, T, -18.0)) < 1e-11


def test_bound_lands_exactly_on_the_kernel_boundary(rng):
    law = sf.DiscreteInvarianceLaw(T, gamma_min=-1e9)
    for _ in range(500):
        gamma = -rng.uniform(1.0, 40.0)
        h, hdot = -rng.uniform(0.0, 0.02), rng.uniform(-0.2, 1.0)
        res = law.evaluate(h, hdot, 1e6, gamma)
        zhat = res.zhat[0]
        h1, hdot1 = h + T * hdot, hdot + T * zhat
        kernel_next = h1 + sf.stopping_distance(hdot1, T, gamma)
        if h1 <= 0:
            assert abs(kernel_next) <= 1e-14
        else:  # already past the boundary after this step: back on it after the next
            assert h1 + T * hdot1 == pytest.approx(0.0, abs=1e-15)


def test_bound_is_continuous_while_sliding_along_the_boundary():
    law = sf.DiscreteInvarianceLaw(T)
    h = np.array([-1e-17, 0.0, 1e-17])
    res = law.evaluate(h, 0.0, 1.0, -18.0)
    assert np.ptp(res.zhat) < 1e-10 and np.all(np.abs(res.zhat) < 1e-10)


def test_phi_is_the_kernel_function_and_active_rows_bind():
    law = sf.DiscreteInvarianceLaw(T)
    h, hdot, z_nom = np.array([-0.01, -0.01, -0.01]), np.array([0.3, 0.3, -0.3]), np.array([50.0, -50.0, 0.0])
    res = law.evaluate(h, hdot, z_nom, -18.0)
    np.testing.assert_allclose(res.phi, h + sf.stopping_distance(hdot, T, -18.0))
    np.testing.assert_array_equal(res.active, res.zhat <= z_nom)
    np.testing.assert_array_equal(res.binding, res.active & (res.zhat < z_nom))
    np.testing.assert_array_equal(res.z, np.minimum(z_nom, res.zhat))


def test_gamma_min_only_limits_recovery_from_outside_the_kernel(rng):
    law = sf.DiscreteInvarianceLaw(T, gamma_min=-18.0)  # = gamma: no margin at all
    for _ in range(300):
        hdot = rng.uniform(0.0, 1.0)
        h = -sf.stopping_distance(hdot, T, -18.0) - rng.uniform(0.0, 1e-3)  # inside the kernel
        res = law.evaluate(h, hdot, 1e3, -18.0)
        assert res.zhat[0] >= -18.0 - 1e-9


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    gamma=st.floats(-60.0, -1.0),
    hdot0=st.floats(-1.0, 1.5),
    slack=st.floats(0.0, 0.05),
    z_nom=st.lists(st.floats(-300.0, 300.0), min_size=1, max_size=8),
    hold=st.integers(5, 60),
)
def test_linear_rows_never_become_positive_from_inside_the_kernel(gamma, hdot0, slack, z_nom, hold):
    """From any state in the kernel, under any nominal inputs, the Euler double integrator stays in h <= 0."""
    h = -float(sf.stopping_distance(hdot0, T, gamma)) - slack
    hdot = hdot0
    kernel = sf.DiscreteInvarianceLaw(T, gamma_min=gamma).bind([gamma], [2])
    H, V, Z = np.array([h]), np.array([hdot]), np.zeros(1)
    for zn in z_nom:
        for _ in range(hold):
            Z[0] = zn
            z = kernel.evaluate(H, V, Z).z[0]
            H[0], V[0] = H[0] + T * V[0], V[0] + T * z
            assert H[0] <= 1e-12


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
def test_discrete_law_refuses_a_system_with_another_step(dt):
    wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0)
    if dt == T:
        sf.SafetyFilter([wall], law=sf.DiscreteInvarianceLaw(T), system=sf.CartesianSystem(dt=dt))
    else:
        with pytest.raises(ValueError, match="dt"):
            sf.SafetyFilter([wall], law=sf.DiscreteInvarianceLaw(T), system=sf.CartesianSystem(dt=dt))


def test_active_rows_match_the_closed_form_whatever_the_shortcut(rng):
    """The kernel skips the exact bound when a cheap test shows no row can bind: it must never hide one."""
    law = sf.DiscreteInvarianceLaw(T, gamma_min=-200.0)
    for _ in range(300):
        m = 7
        gamma = -rng.uniform(1.0, 40.0, m)
        h = -np.abs(rng.normal(0, 0.01, m)) * rng.uniform(0, 1, m) ** 3
        hdot = rng.normal(0, 0.3, m)
        z_nom = rng.normal(0, 30, m)
        res = law.evaluate(h, hdot, z_nom, gamma)
        zhat = (sf.stopping_distance_inverse(-(h + T * hdot), T, gamma) - hdot) / T
        zhat = np.maximum(zhat, -200.0)
        np.testing.assert_array_equal(res.active, zhat <= z_nom)
        np.testing.assert_allclose(res.z, np.minimum(z_nom, zhat), rtol=1e-12, atol=1e-9)


@pytest.mark.slow
def test_paper_sim_box_rows_never_penetrate_and_chatter_no_more_than_the_reduction():
    """Issue 8 on paper-sim: linear rows at round-off, switches and tv_u no worse than the corrected reduction."""
    runs = {law: sf.simulate(sf.scenarios.get("paper-sim"), law=law, backend="analytic")
            for law in ("reduced", "discrete")}
    disc, red = (sf.evaluate(runs[law]) for law in ("discrete", "reduced"))
    traj = runs["discrete"]
    box_rows = [traj.row(label) for label in traj.labels if label.startswith("box.")]
    assert traj.h[:, box_rows].max() <= 1e-12
    assert disc["switches"] <= red["switches"] and disc["tv_u"] <= red["tv_u"]
    # the cone is nonlinear: exact to first order only; its penetration is measured (and tiny)
    cone = traj.row("cone.angle")
    assert 0.0 <= traj.h[:, cone].max() < 1e-5


def test_the_shortcut_never_hides_an_active_row_in_a_mixed_set(rng):
    """Joint position (relative degree 2) and velocity rows (degree 1) together, as on a manipulator: the kernel
    with its cheap "nothing is active" test gives what the full computation gives, idle steps included."""
    law = sf.DiscreteInvarianceLaw(T, gamma_min=-200.0)
    rd = np.array([2] * 7 + [1] * 7)
    kernel = law.bind(np.full(14, -7.5), rd)
    idle = 0
    for _ in range(2000):
        h = -np.abs(rng.normal(0, 0.05, 14)) * rng.uniform(0.02, 1, 14)
        h[rng.uniform(size=14) < 0.005] *= -1.0  # now and then a row past its boundary
        hdot = np.where(rd == 2, rng.normal(0, 0.1, 14), 0.0)
        z_nom = rng.normal(0, 2, 14)
        a = kernel.evaluate(h, hdot, z_nom).copy()
        # the full computation, from the law's definition through the public D^-1
        d = -(h + T * hdot)
        zhat = np.where(rd == 2, (sf.stopping_distance_inverse(d, T, -7.5) - hdot) / T, -h / T)
        zhat = np.maximum(zhat, -200.0)
        active = (zhat <= z_nom) | (h >= 0)
        np.testing.assert_array_equal(a.active, active)
        np.testing.assert_allclose(a.z, np.where(active, np.minimum(z_nom, zhat), z_nom), rtol=1e-12, atol=1e-12)
        idle += not a.active.any()
    assert 200 < idle < 1800  # both kinds of step were exercised
