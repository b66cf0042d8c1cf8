"""The sphere's rows at and near its centre: smooth in the keep-in sphere's centre zone (no curvature kick far
inside the set), a direction at the keep-out sphere's centre (recovery, not a zero row), and the Jacobian and
curvature against finite differences on, near and across the zone's edge."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from tests.conftest import fd_check

R, GAMMA = 0.2, -10.0
INVARIANCE_LAWS = ("conventional", "reduced", "discrete")
ALL_LAWS = (*INVARIANCE_LAWS, "ecbf", "dcbf")


def run_pass(law_name, miss, dt, speed=1.0, start=-0.1, steps=None, backend=None, direction=(1.0, 0.0, 0.0),
             zone=None):
    """A frame coasting (u_nom = 0) on a straight line passing ``miss`` from the centre of a keep-in sphere,
    through the public API; returns per step the distance to the centre, the status, h and the command."""
    sphere = sf.Sphere([0, 0, 0], R, gamma=GAMMA, **({} if zone is None else {"center_zone": zone}))
    system = sf.CartesianSystem(dt)
    filt = sf.SafetyFilter(sphere, law=sf.make_law(law_name, dt=dt), system=system,
                           backend=backend or sf.AnalyticBackend())
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    across = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    state = sf.CartesianState(position=start * d + miss * across, velocity=speed * d)
    steps = steps or round(0.6 / dt)
    out = []
    for _ in range(steps):
        res = filt.step(state, np.zeros(6))
        out.append((float(np.linalg.norm(state.position)), res.status, float(res.h[0]), res.u.copy()))
        state = system.step(state, res.u, out=state)
    return out


@pytest.mark.parametrize("miss", [1e-4, 3e-4, 0.0])
@pytest.mark.parametrize("law_name", ALL_LAWS)
def test_keep_in_pass_near_the_centre_is_not_corrected_far_inside(law_name, miss):
    """Issue 20 item 1: 0.1 mm from the centre at 1 m/s the discrete and CBF laws got corrections of 8e3 to
    3.6e6 m/s^2 while 0.2 m inside, then left the sphere and diverged. Far from the face (more than the
    stopping distance V^2 / (2 |gamma|) = 0.05 m plus 2 cm from it) no step is corrected, the run stays
    inside (up to the laws' Euler penetration, a few T V), and the braking at the face is that of the pass
    through the centre itself."""
    dt = 1e-3
    steps = run_pass(law_name, miss, dt)
    far = R - 1.0 ** 2 / (2 * abs(GAMMA)) - 0.02
    for rho, status, _, u in steps:
        if rho < far:
            assert status == "ok", (rho, status, u)
    assert max(h for _, _, h, _ in steps) <= 3 * dt * 1.0
    # the brake at the face is the one of the pass through the centre itself (no curvature there)
    through = run_pass(law_name, 0.0, dt)
    largest = max(float(np.abs(u).max()) for *_, u in through)
    assert max(float(np.abs(u).max()) for *_, u in steps) <= 1.05 * largest


@pytest.mark.parametrize("miss", [0.0, 1e-4, 3e-4])
def test_keep_in_pass_at_a_long_step_does_not_blow_up(miss):
    """dt = 0.05 from the centre: the discrete law was kicked out of the sphere within 3 steps (h = 25 m, then an
    overflow). Now it brakes only within its stopping distance plus a step of the face, does not leave (up to
    the nonlinear row's second-order Euler term off a radial path) and asks no more than the braking it may count on."""
    dt = 0.05
    steps = run_pass("discrete", miss, dt, start=-0.05, steps=20)
    for rho, status, _, _ in steps:
        if rho < R - 0.05 - 2 * dt * 1.0:
            assert status == "ok"
    # exact on a radial path; off it the row is nonlinear and the Euler step leaves nanometres (docs/limitations)
    assert max(h for _, _, h, _ in steps) <= (1e-9 if miss == 0 else 1e-6)
    assert max(float(np.abs(u).max()) for *_, u in steps) <= abs(GAMMA) * (1 + 1e-6)


@settings(max_examples=40, deadline=None)
@given(law_name=st.sampled_from(INVARIANCE_LAWS), miss_fraction=st.one_of(st.just(0.0), st.floats(0.0, 1.0)),
       speed_fraction=st.floats(0.05, 0.9), zone_fraction=st.floats(0.1, 0.5),
       direction=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       backend=st.sampled_from(["analytic", "qp:daqp"]))
def test_passes_through_the_centre_zone_are_never_corrected_inside_it(law_name, miss_fraction, speed_fraction,
                                                                      zone_fraction, direction, backend):
    """The documented guarantee: a straight coasting pass through the zone at V^2 <= 2 |gamma| (r - z) is not
    corrected inside the zone (nor anywhere its distance Phi is below -2 T V), and it brakes as on the distance
    row: it stays within a few T V of the surface."""
    assume(np.linalg.norm(direction) > 0.1)
    dt = 1e-3
    z = zone_fraction * R
    speed = np.sqrt(speed_fraction * 2 * abs(GAMMA) * (R - z))
    steps = run_pass(law_name, miss_fraction * z, dt, speed=speed, start=-0.5 * R, steps=int(0.8 * R / speed / dt)
                     + 200, backend=sf.backend(backend), direction=direction, zone=z)
    for rho, status, _, u in steps:
        if rho < z or rho - R + speed**2 / (2 * abs(GAMMA)) < -2 * dt * speed:
            assert status == "ok", (rho, status, u)
    assert max(h for _, _, h, _ in steps) <= 3 * dt * speed + 1e-12


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp"])
@pytest.mark.parametrize("law_name", ALL_LAWS)
@pytest.mark.parametrize(("position", "velocity"), [([0, 0, 0], [0, 0, 0]), ([0, 0, 0], [0.0, 1.0, 0]),
                                                    ([1e-13, 0, 0], [0, 0, 0]), ([1e-4, 0, 0], [0, 1.0, 0])])
def test_keep_out_centre_recovers_with_a_direction(law_name, backend, position, velocity):
    """The keep-out sphere's centre is deep in violation: the step says `recovering` with a detail naming the
    row, and pushes outwards along one direction by no more than the law's bound (before: a zero row,
    `overconstrained` or `inaccurate` with u = u_nom = 0)."""
    dt = 1e-3
    filt = sf.SafetyFilter(sf.Sphere([0, 0, 0], R, gamma=GAMMA, keep="out"), law=sf.make_law(law_name, dt=dt),
                           system=sf.CartesianSystem(dt), backend=sf.backend(backend))
    res = filt.step(sf.CartesianState(position=position, velocity=velocity), np.zeros(6))
    assert res.status == "recovering"
    assert "sphere.out" in res.detail
    assert np.isfinite(res.u).all()
    assert np.isfinite(res.zhat[0])
    # |A| = 1 on a keep-out row, and its curvature is <= 0: the command is at most the law's bound
    assert np.linalg.norm(res.u) <= abs(res.zhat[0]) * (1 + 1e-9) + 1e-9
    assert res.u @ np.r_[res.u[:3], 0, 0, 0] >= 0


@pytest.mark.parametrize("law_name", INVARIANCE_LAWS)
def test_keep_out_frame_started_at_the_centre_returns_to_the_surface(law_name):
    dt = 1e-3
    sphere = sf.Sphere([0, 0, 0], R, gamma=GAMMA, keep="out")
    system = sf.CartesianSystem(dt)
    filt = sf.SafetyFilter(sphere, law=sf.make_law(law_name, dt=dt), system=system, backend=sf.AnalyticBackend())
    state = sf.CartesianState(position=[0, 0, 0])
    hs = []
    for _ in range(2000):
        res = filt.step(state, np.zeros(6))
        assert np.isfinite(res.u).all()
        hs.append(float(res.h[0]))
        state = system.step(state, res.u, out=state)
    assert hs[-1] <= 1e-9  # back outside the sphere (h <= 0)


def test_keep_in_rows_are_the_distance_outside_the_zone_and_smooth_inside():
    sphere = sf.Sphere([0.1, 0, 0], R, gamma=GAMMA)
    z = sphere.center_zone[0]
    assert z == pytest.approx(R / 2)
    for rho in (0.0, 0.5 * z, z, 1.5 * z, R, 2 * R):
        h = sphere.value([0.1 + rho, 0, 0], np.eye(3))[0]
        expect = (rho * rho + z * z) / (2 * z) - R if rho < z else rho - R
        assert h == pytest.approx(expect, abs=1e-15)
    # values_along agrees with value, on and off the zone
    P = np.array([[0.1, 0, 0], [0.1 + 0.3 * z, 0.2 * z, 0], [0.1 + z, 0, 0], [0.5, 0.1, 0]])
    Q = np.tile([1.0, 0, 0, 0], (4, 1))
    np.testing.assert_allclose(sphere.values_along(P, Q)[:, 0], [sphere.value(p, np.eye(3))[0] for p in P],
                               atol=1e-15)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rho_fraction=st.one_of(st.just(0.0), st.floats(0.0, 0.01),
                                                             st.floats(0.0, 3.0)),
       zone_fraction=st.floats(0.05, 0.5), speed=st.floats(0.01, 5.0), keep=st.sampled_from(["in", "out"]))
def test_sphere_rows_match_finite_differences_on_and_near_the_centre(seed, rho_fraction, zone_fraction, speed,
                                                                     keep):
    """hdot, A and b against central differences of h along the trajectory, on, near and across the centre zone
    of the keep-in row (smooth there: a difference may straddle the centre) and off the keep-out centre."""
    rng = np.random.default_rng(seed)
    c = rng.normal(size=3)
    z = zone_fraction * R
    sphere = sf.Sphere(c, R, gamma=GAMMA, keep=keep, center_zone=z if keep == "in" else None)
    rho = rho_fraction * z
    d = rng.normal(size=3)
    v = rng.normal(size=3)
    state = sf.CartesianState(position=c + rho * d / np.linalg.norm(d), velocity=speed * v / np.linalg.norm(v),
                              angular_velocity=rng.normal(size=3))
    accel = rng.normal(size=6) * 5.0
    # the step stays off the zone's edge (a step in curvature) and, for keep-out, off the centre (a kink)
    length = z if keep == "in" else rho
    assume(length > 1e-4)
    delta = 1e-4 * min(1.0, length / (speed + 1.0))
    assume(abs(rho - z) > 3 * delta * (speed + 1.0) if keep == "in" else rho > 3 * delta * (speed + 1.0))
    rows, hdot_fd, hddot_fd = fd_check(sphere, state, accel, delta)
    scale = 1.0 + (speed + 1.0) ** 2 / length
    # central differences are off by delta^2 |h'''| / 6, and |h'''| <= 3 |v| |a| / length near the centre
    truncation = delta**2 * (speed + 1.0) * (np.abs(accel).sum() + 1.0) / length
    np.testing.assert_allclose(rows.hdot, hdot_fd, rtol=1e-5, atol=1e-9 + truncation)
    np.testing.assert_allclose(rows.A @ accel + rows.b, hddot_fd, rtol=1e-4, atol=1e-7 * scale + 1e-15 / delta**2)
    if keep == "in":  # bounded everywhere: |b| <= |v|^2 / z
        assert abs(rows.b[0]) <= speed**2 / z * (1 + 1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"center_zone": 0.0}, "center_zone must be in"),
    ({"center_zone": 0.11}, "center_zone must be in"),
    ({"center_zone": [0.05, 0.05]}, "center_zone must be a scalar"),
    ({"center_zone": 0.05, "keep": "out"}, "center_zone applies to keep='in' only"),
])
def test_center_zone_is_validated(kwargs, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.Sphere([0, 0, 0], R, gamma=GAMMA, **kwargs)
