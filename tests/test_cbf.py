"""The control barrier function laws (issue 14 item 1): their bounds, their sets, their validation."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf

T = 1e-3
PROPERTY = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def rows(draw, max_rows=12):
    """Rows with random states, nominal inputs, gammas and relative degrees, corners included (h = 0,
    hdot = 0, z_nom = zhat)."""
    m = draw(st.integers(1, max_rows))
    h = np.array(draw(st.lists(st.one_of(st.just(0.0), st.floats(-0.5, 0.5)), min_size=m, max_size=m)))
    hdot = np.array(draw(st.lists(st.one_of(st.just(0.0), st.floats(-5, 5)), min_size=m, max_size=m)))
    z_nom = np.array(draw(st.lists(st.floats(-500, 500), min_size=m, max_size=m)))
    gamma = np.array(draw(st.lists(st.floats(-40, -1), min_size=m, max_size=m)))
    rd = np.array(draw(st.lists(st.sampled_from([1, 2]), min_size=m, max_size=m)))
    return h, hdot, z_nom, gamma, rd


@st.composite
def ecbf_gains(draw):
    """Real negative poles -p1, -p2 (as rates p in 1 .. 1000 / s) and alpha: T p <= 1 at T = 1 ms."""
    p1, p2 = draw(st.floats(1, 1000)), draw(st.floats(1, 1000))
    return p1 + p2, p1 * p2, draw(st.floats(1, 1000))


def check_outputs(res, h, hdot, z_nom, full, p1):
    """The law's outputs from its CBF bound ``full`` on every row (module docstring of safetyfilter.laws.cbf)."""
    active = (full <= z_nom) | (h >= 0)
    np.testing.assert_array_equal(res.active, active)
    np.testing.assert_array_equal(res.zhat, np.where(active, full, np.inf))
    np.testing.assert_array_equal(res.z, np.minimum(z_nom, res.zhat))
    np.testing.assert_array_equal(res.binding, res.zhat < z_nom)
    np.testing.assert_array_equal(res.violated, h > sf.laws.VIOLATION_TOL)
    # the bound backends enforce on every row: the CBF condition itself (above z_nom where inactive)
    np.testing.assert_array_equal(res.fill_bound(), full)
    np.testing.assert_allclose(res.phi, h + np.maximum(hdot, 0) / p1, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
@PROPERTY
@given(rows(), ecbf_gains(), st.booleans())
def test_ecbf_bound_is_minus_k1_hdot_minus_k0_h_on_every_row(r, gains, by_poles):
    h, hdot, z_nom, gamma, rd = r
    k1, k0, alpha = gains
    if by_poles:
        disc = math.sqrt(max(k1 * k1 - 4 * k0, 0.0))
        law = sf.ExponentialCBF(poles=(-(k1 + disc) / 2, -(k1 - disc) / 2), alpha=alpha)
        k0, k1 = law.k0, law.k1
    else:
        law = sf.make_law("ecbf", k0=k0, k1=k1, alpha=alpha)
    kernel = law.bind(gamma, rd, dt=T)
    res = kernel.evaluate(h, hdot, z_nom)
    full = np.where(rd == 2, -k1 * hdot - k0 * h, -alpha * h)
    p1 = (k1 + math.sqrt(max(k1 * k1 - 4 * k0, 0.0))) / 2
    check_outputs(res, h, hdot, z_nom, full, np.where(rd == 2, p1, np.inf))


@pytest.mark.slow
@PROPERTY
@given(rows(), st.floats(1e-4, 1e-2), st.floats(1e-3, 1.0), st.floats(1e-3, 1.0))
def test_dcbf_bound_meets_its_discrete_condition_with_equality_after_one_euler_step(r, dt, g1, g2):
    """Apply zhat for one Euler step: psi1 = gamma1 h + T hdot then meets psi1+ = (1 - gamma2) psi1 (rd 2), and
    h+ = (1 - gamma1) h (rd 1): the discrete CBF condition, binding."""
    h, hdot, z_nom, gamma, rd = r
    law = sf.make_law("dcbf", dt=dt, gamma1=g1, gamma2=g2)
    res = law.bind(gamma, rd).evaluate(h, hdot, z_nom)
    # the bound on every row: with z_nom above any bound every row is active
    full = law.bind(gamma, rd).evaluate(h, hdot, np.full_like(h, np.inf)).zhat
    h1 = h + dt * hdot
    hdot1 = hdot + dt * full
    psi, psi1 = g1 * h + dt * hdot, g1 * h1 + dt * hdot1
    scale = np.abs(g1 * h) + np.abs(dt * hdot) + 1e-300
    rd2 = rd == 2
    np.testing.assert_allclose((psi1 - (1 - g2) * psi)[rd2] / scale[rd2], 0.0, atol=1e-12)
    h1_rd1 = h + dt * full  # on rd-1 rows z = hdot: h+ = h + T z
    np.testing.assert_allclose(h1_rd1[~rd2], ((1 - g1) * h)[~rd2], rtol=1e-12, atol=1e-15)
    check_outputs(res, h, hdot, z_nom, full, np.where(rd2, max(g1, g2) / dt, np.inf))


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    law_name=st.sampled_from(["ecbf", "dcbf"]),
    gains=ecbf_gains(),
    g=st.tuples(st.floats(1e-3, 1.0), st.floats(1e-3, 1.0)),
    hdot0=st.floats(-2.0, 2.0),
    slack=st.floats(0.0, 0.05),
    z_nom=st.lists(st.floats(-500.0, 500.0), min_size=1, max_size=8),
    hold=st.integers(5, 60),
)
def test_linear_rows_never_leave_the_cbf_set_in_sampled_time(law_name, gains, g, hdot0, slack, z_nom, hold):
    """From any state with phi <= 0 (h <= 0 and hdot + p1 h <= 0), under any nominal inputs, the Euler double
    integrator keeps h <= 0 and phi <= 0: the sampled-time invariance of the module docstring."""
    k1, k0, _ = gains
    law = (sf.ExponentialCBF(k0=k0, k1=k1) if law_name == "ecbf"
           else sf.DiscreteCBF(T, gamma1=g[0], gamma2=g[1]))
    kernel = law.bind([-18.0], [2], dt=T)
    p1 = law.p1 if law_name == "ecbf" else max(g) / T
    h = -max(hdot0, 0.0) / p1 - slack  # on or inside the boundary of phi <= 0
    H, V, Z = np.array([h]), np.array([hdot0]), np.zeros(1)
    for zn in z_nom:
        for _ in range(hold):
            Z[0] = zn
            res = kernel.evaluate(H, V, Z)
            assert res.phi[0] <= 1e-12 * (1 + abs(V[0]) / p1)
            z = res.z[0]
            H[0], V[0] = H[0] + T * V[0], V[0] + T * z
            assert H[0] <= 1e-12


def test_defaults_and_the_documented_braking_figures():
    """The defaults (a double pole at -100/s; dcbf 0.1 per step at 1 ms, the same law) and the docstring's
    figures: braking peak and binding distance on a row coasting at 0.3, 0.4, 0.5 m/s towards its boundary."""
    ecbf, dcbf = sf.make_law("ecbf"), sf.make_law("dcbf", dt=T)
    assert (ecbf.k0, ecbf.k1, ecbf.alpha) == (1e4, 200.0, 100.0)
    assert (dcbf.gamma1, dcbf.gamma2) == (0.1, 0.1)
    for v, peak, binds in ((0.3, 11.6, 6e-3), (0.4, 15.5, 8e-3), (0.5, 19.4, 10e-3)):
        for law in (ecbf, dcbf):
            kernel = law.bind([-18.0], [2], dt=T)
            H, V, Z = np.array([-0.2]), np.array([v]), np.zeros(1)
            strongest, bound_at = 0.0, None
            for _ in range(3000):
                res = kernel.evaluate(H, V, Z)
                if bound_at is None and res.any_binding:
                    bound_at = -H[0]
                strongest = min(strongest, res.z[0])
                H[0], V[0] = H[0] + T * V[0], V[0] + T * res.z[0]
            assert strongest == pytest.approx(-peak, abs=0.05), (law.name, v)
            assert bound_at == pytest.approx(binds, abs=T * v + 1e-12), (law.name, v)
            assert H[0] <= 0


def test_dcbf_is_the_ecbf_with_poles_gamma_over_t():
    rng = np.random.default_rng(3)
    h, hdot, z_nom = rng.normal(0, 0.05, 50), rng.normal(0, 1, 50), rng.normal(0, 100, 50)
    rd = rng.integers(1, 3, 50)
    d = sf.DiscreteCBF(2e-3, gamma1=0.3, gamma2=0.05).evaluate(h, hdot, z_nom, -10.0, rd)
    e = sf.ExponentialCBF(poles=(-150.0, -25.0), alpha=150.0).evaluate(h, hdot, z_nom, -10.0, rd)
    for name in ("phi", "zhat", "z", "active"):
        np.testing.assert_allclose(getattr(d, name), getattr(e, name), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"k0": 0.0}, "k0 must be"),
    ({"k0": -1.0}, "k0 must be"),
    ({"k1": math.nan}, "k1 must be"),
    ({"k1": True}, "k1 must be"),
    ({"alpha": 0.0}, "alpha must be"),
    ({"k0": 1e4, "k1": 100.0}, r"k1\^2 must be >= 4 k0"),
    ({"poles": (-1.0, 2.0)}, "poles must be two real numbers < 0"),
    ({"poles": (-1.0,)}, "poles must be two real numbers"),
    ({"poles": (-1.0, -2.0), "k0": 2.0}, "either poles or k0 and k1"),
])
def test_ecbf_refuses_bad_gains_naming_them(kwargs, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.make_law("ecbf", **kwargs)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"gamma1": 0.0}, "gamma1 must be"),
    ({"gamma2": 1.5}, r"gamma2 must be in \(0, 1\]"),
    ({"gamma1": "a"}, "gamma1 must be"),
])
def test_dcbf_refuses_bad_rates_naming_them(kwargs, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.make_law("dcbf", dt=T, **kwargs)


def test_make_law_refuses_unknown_options_and_a_missing_dt():
    with pytest.raises(sf.ConfigurationError, match="valid options: alpha, k0, k1, poles"):
        sf.make_law("ecbf", gamma_min=-200)
    with pytest.raises(sf.ConfigurationError, match="valid options: gamma1, gamma2"):
        sf.make_law("dcbf", dt=T, k0=1.0)
    with pytest.raises(sf.ConfigurationError, match="needs dt"):
        sf.make_law("dcbf")


def test_ecbf_refuses_a_step_its_euler_model_would_overshoot():
    """T p1 <= 1 and T alpha <= 1 (module docstring); with the filter's dt the check is at construction."""
    wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0)
    sf.SafetyFilter([wall], law=sf.ExponentialCBF(poles=(-1000.0, -1000.0)), system=sf.CartesianSystem(dt=T))
    with pytest.raises(sf.ConfigurationError, match=r"p1 = 1001 1/s is too fast for the step dt = 0\.001"):
        sf.SafetyFilter([wall], law=sf.ExponentialCBF(poles=(-1001.0, -10.0)), system=sf.CartesianSystem(dt=T))
    with pytest.raises(sf.ConfigurationError, match="alpha"):
        sf.ExponentialCBF(alpha=2000.0).bind([-1.0], [1], dt=T)


def test_dcbf_refuses_a_system_with_another_step():
    wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0)
    with pytest.raises(sf.ConfigurationError, match="dt"):
        sf.SafetyFilter([wall], law=sf.DiscreteCBF(T), system=sf.CartesianSystem(dt=2 * T))


def test_a_wall_run_with_each_cbf_law_holds_the_wall_and_settles_on_it():
    """Through the public filter: pushed into a wall at 20 m/s^2 from 0.5 m/s, the desired trajectory stays
    inside and settles on the boundary (exponentially: no step crosses it)."""
    for law in (sf.make_law("ecbf"), sf.make_law("dcbf", dt=T)):
        wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0)
        filt = sf.SafetyFilter([wall], law=law, backend=sf.backend("qp:daqp"), system=sf.CartesianSystem(dt=T))
        state = sf.CartesianState([0.6, 0, 0], velocity=[0.5, 0, 0])
        for _ in range(3000):
            res = filt.step(state, np.array([20.0, 0, 0, 0, 0, 0]))
            assert res.status in (sf.Status.OK, sf.Status.CORRECTED), res.status
            filt.system.step(state, res.u, out=state)
            assert state.position[0] <= 0.7 + 1e-12
        assert state.position[0] == pytest.approx(0.7, abs=1e-6)
