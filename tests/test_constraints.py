"""Every row's hdot, A and b against finite differences of h along trajectories (seed eqs. (8)-(9))."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.rotations import quat_multiply, quat_to_matrix
from tests.conftest import fd_check, random_quaternion, rotation_about


def random_state(rng, position_scale=1.0, speed=1.0, quaternion=None):
    return sf.CartesianState(
        position=rng.normal(size=3) * position_scale,
        quaternion=random_quaternion(rng) if quaternion is None else quaternion,
        velocity=rng.normal(size=3) * speed,
        angular_velocity=rng.normal(size=3) * speed,
    )


def assert_rows_match_fd(constraint, state, accel, rtol=1e-6, atol=1e-6, delta=1e-4):
    rows, hdot_fd, hddot_fd = fd_check(constraint, state, accel, delta)
    np.testing.assert_allclose(rows.hdot, hdot_fd, rtol=rtol, atol=atol)
    np.testing.assert_allclose(rows.A @ accel + rows.b, hddot_fd, rtol=rtol, atol=atol)
    return rows


CONSTRAINTS = {
    "box": lambda: sf.CartesianBox([-0.5, -np.inf, -0.2], [0.7, 0.4, np.inf], gamma=-18.0),
    "halfspace": lambda: sf.HalfSpace([[1.0, 2.0, -0.5], [0.0, 0.0, 3.0]], [0.3, -0.1], gamma=-5.0),
    "sphere-in": lambda: sf.Sphere([0.1, -0.2, 0.3], 1.5, gamma=-4.0, keep="in"),
    "sphere-out": lambda: sf.Sphere([[0.1, -0.2, 0.3], [1.0, 1.0, 0.0]], [0.4, 0.2], gamma=-4.0, keep="out"),
    "cone": lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0),
    "cone-skew": lambda: sf.OrientationCone([0.3, 0.2, 1.0], [1.0, -1.0, 0.5], 0.7, gamma=-3.0),
    "cone-seed": lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0, through_axis=False),
    "cone-wide-zone": lambda: sf.OrientationCone([0.3, 0.2, 1.0], [1.0, -1.0, 0.5], 2.5, gamma=-3.0, axis_zone=1.2),
    "function": lambda: sf.FunctionConstraint(
        lambda p, R: np.array([p @ p + R[0, 1] - 1.0, np.sin(p[0]) * R[2, 2]]), gamma=-2.0),
}


@pytest.mark.parametrize("name", sorted(CONSTRAINTS))
def test_rows_match_finite_differences_along_random_trajectories(name, rng):
    con = CONSTRAINTS[name]()
    for _ in range(25):
        state = random_state(rng)
        accel = rng.normal(size=6) * 2.0
        assert_rows_match_fd(con, state, accel, rtol=2e-5, atol=2e-5)


@pytest.mark.parametrize("angle_deg", [0.5, 8.9, 9.0, 9.1, 30.0, 120.0, 179.0])
def test_cone_near_and_far_from_its_boundary(angle_deg, rng):
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)
    for _ in range(10):
        tilt = np.cross([0, 1, 0], rng.normal(size=3))  # an axis perpendicular to y
        spin = rotation_about([0, 1, 0], rng.uniform(-np.pi, np.pi))
        from safetyfilter.rotations import quat_multiply

        q = quat_multiply(rotation_about(tilt, np.deg2rad(angle_deg)), spin)
        state = random_state(rng, quaternion=q, speed=0.5)
        # near alpha = pi the curvature grows like 1/sin(alpha): a shorter difference step
        rows = assert_rows_match_fd(cone, state, rng.normal(size=6), rtol=1e-5, atol=1e-5, delta=1e-5)
        f = cone.regularized(np.deg2rad(angle_deg))  # alpha outside the zone around the axis (4.5 deg)
        z = cone.axis_zone
        assert z == pytest.approx(np.deg2rad(4.5))
        assert (f == np.deg2rad(angle_deg)) == (angle_deg >= 4.5)
        np.testing.assert_allclose(rows.h, [f - np.deg2rad(9.0), -f - np.deg2rad(9.0) + 2 * z], atol=1e-12)
        np.testing.assert_allclose(rows.A[:, :3], 0.0)  # the cone never sees the linear input


def test_cone_matches_seed_eq_25(rng):
    """tan(alpha) = sqrt(qx_1^2 + qx_3^2) / qx_2 with qx = q j q^-1 (the body y axis in the world)."""
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)
    for _ in range(20):
        q = random_quaternion(rng)
        y = quat_to_matrix(q)[:, 1]
        alpha = np.arctan2(np.hypot(y[0], y[2]), y[1])
        assert abs(cone.angle(quat_to_matrix(q)) - alpha) < 1e-12


def test_cone_degenerate_axis_gives_zero_gradient():
    """The seed's row at alpha = 0: no direction, zeros. The default rows are smooth there: gradient zero, the
    curvature |w x r|^2 / z (the limit of the zone's f'' alpha_dot^2 + f' w . n_dot), checked against FD."""
    state = sf.CartesianState([0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0.3, 0.2, 0.1])
    seed = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0, through_axis=False)
    rows = sf.ConstraintSet([seed]).evaluate_state(sf.CartesianSystem(), state)
    assert rows.h[0] == pytest.approx(-np.deg2rad(9.0))
    assert np.all(rows.A == 0) and rows.b[0] == 0 and rows.hdot[0] == 0
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)
    z = cone.axis_zone
    rows = assert_rows_match_fd(cone, state, np.array([0, 0, 0, 1.0, -2.0, 0.5]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(rows.h, [z / 2 - np.deg2rad(9.0), -z / 2 - np.deg2rad(9.0) + 2 * z], atol=1e-15)
    assert np.all(rows.A == 0) and np.all(rows.hdot == 0)
    np.testing.assert_allclose(rows.b, np.array([1, -1]) * (0.3**2 + 0.1**2) / z, rtol=1e-12)


def near_axis_state(rng, cone, alpha, speed):
    """A pose at angle alpha from the reference (rotated about a random axis across it), a random twist."""
    r = cone.reference
    tilt = np.cross(r, rng.normal(size=3))
    y_pose = quat_multiply(rotation_about(tilt, alpha), rotation_about(r, rng.uniform(-np.pi, np.pi)))
    # the body axis e is mapped to r by the rotation taking e to r, then tilted
    e = cone.axis
    k = np.cross(e, r)
    to_r = rotation_about(k, np.arctan2(np.linalg.norm(k), e @ r)) if np.linalg.norm(k) > 1e-12 else np.array(
        [1.0, 0, 0, 0])
    return random_state(rng, quaternion=quat_multiply(y_pose, to_r), speed=speed)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), zone_fraction=st.floats(0.05, 0.5),
       alpha_fraction=st.one_of(st.just(0.0), st.floats(0.0, 0.05), st.floats(0.0, 2.5)),
       through=st.booleans(), speed=st.floats(0.1, 15.0))
def test_cone_rows_match_fd_through_and_near_the_axis(seed, zone_fraction, alpha_fraction, through, speed):
    """States on, near and around the axis (inside and outside the zone), random twists up to 15 rad/s: hdot,
    A and b of both rows against central differences of h along the trajectory (the default rows are smooth
    across the axis, so the difference may straddle it)."""
    rng = np.random.default_rng(seed)
    m = 0.6
    if through:
        cone = sf.OrientationCone([0.3, 0.2, 1.0], [1.0, -1.0, 0.5], m, gamma=-5.0, axis_zone=zone_fraction * m)
        z = cone.axis_zone
    else:
        cone = sf.OrientationCone([0.3, 0.2, 1.0], [1.0, -1.0, 0.5], m, gamma=-5.0, through_axis=False)
        z = zone_fraction * m
    alpha = alpha_fraction * z
    state = near_axis_state(rng, cone, alpha, speed / 1.7)
    assert cone.angle(quat_to_matrix(state.quaternion)) == pytest.approx(alpha, abs=1e-9)
    accel = rng.normal(size=6) * 5.0
    w = np.linalg.norm(state.angular_velocity) + 1.0
    # the difference step is short against the length over which the curvature changes (z for the default
    # rows, alpha for the seed's) and stays off f's step in curvature at alpha = z (and the seed row's kink at
    # the axis): a trajectory that passes within 3 delta |w| of one of them is no smooth test case
    length = z if through else alpha
    assume(length > 1e-4)
    delta = 1e-4 * min(1.0, length / w)
    assume(abs(alpha - z) > 3 * delta * w or not through)
    assume(through or alpha > 3 * delta * w)
    scale = 1.0 + w**2 / length  # the curvature, up to about |w|^2 / z (seed: / alpha)
    assert_rows_match_fd(cone, state, accel, rtol=1e-4, atol=1e-7 * scale + 1e-15 / delta**2, delta=delta)


def test_box_skips_infinite_bounds_and_orders_rows_as_eq_17():
    box = sf.CartesianBox([0.57, -np.inf, -0.5], [0.70, 0.4, np.inf], gamma=-18.0)
    assert box.labels == ("box.x_min", "box.z_min", "box.x_max", "box.y_max")
    h = box.value([0.6, 0.1, -0.4], np.eye(3))
    np.testing.assert_allclose(h, [0.57 - 0.6, -0.5 + 0.4, 0.6 - 0.70, 0.1 - 0.4])


def test_halfspace_is_a_signed_distance():
    hs = sf.HalfSpace([0.0, 0.0, 2.0], 1.0, gamma=-1.0)  # z <= 0.5
    assert hs.value([0, 0, 0.75], np.eye(3))[0] == pytest.approx(0.25)


def test_sphere_keep_in_and_out_signs():
    p = [0.0, 0.0, 2.0]
    assert sf.Sphere([0, 0, 0], 1.0, gamma=-1.0, keep="in").value(p, np.eye(3))[0] == pytest.approx(1.0)
    assert sf.Sphere([0, 0, 0], 1.0, gamma=-1.0, keep="out").value(p, np.eye(3))[0] == pytest.approx(-1.0)


def test_function_constraint_with_analytic_terms_matches_fd(rng):
    center = np.array([0.2, 0.1, -0.3])

    def h(p, R):
        return (p - center) @ (p - center) - 0.25

    def grad(p, R):
        return np.concatenate([2 * (p - center), np.zeros(3)])

    def curv(p, R, v, w):
        return 2 * v @ v

    analytic = sf.FunctionConstraint(h, gamma=-1.0, gradient=grad, curvature=curv, name="analytic")
    grad_only = sf.FunctionConstraint(h, gamma=-1.0, gradient=grad, name="grad_only")
    numeric = sf.FunctionConstraint(h, gamma=-1.0, name="numeric")
    for _ in range(10):
        state = random_state(rng)
        accel = rng.normal(size=6)
        ref = assert_rows_match_fd(analytic, state, accel)
        for con in (grad_only, numeric):
            rows = assert_rows_match_fd(con, state, accel, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(rows.A, ref.A, atol=1e-7)
            np.testing.assert_allclose(rows.b, ref.b, rtol=1e-5, atol=1e-5)


def test_constraint_set_stacks_rows_and_labels():
    box = sf.CartesianBox([0.57, -np.inf, -np.inf], [0.70, np.inf, np.inf], gamma=-18.0)
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)
    cs = sf.ConstraintSet([box, cone])
    assert cs.size == 4 and cs.labels == ("box.x_min", "box.x_max", "cone.angle", "cone.far")
    np.testing.assert_array_equal(cs.gamma, [-18, -18, -12, -12])
    np.testing.assert_array_equal(cs.relative_degree, [2, 2, 2, 2])
    assert cs.rows_of(cone) == slice(2, 4)
    seed = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0, name="seed", through_axis=False)
    assert sf.ConstraintSet([box, seed]).labels == ("box.x_min", "box.x_max", "seed.angle")
    with pytest.raises(ValueError, match="unique"):
        sf.ConstraintSet([box, sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=-1.0)])
    with pytest.raises(TypeError, match="Constraint"):
        sf.ConstraintSet([box, "cone"])


def test_constant_rows_survive_repeated_evaluation(rng):
    """Linear rows write G once at allocation: later passes must not disturb it."""
    box = CONSTRAINTS["box"]()
    cone = CONSTRAINTS["cone"]()
    cs = sf.ConstraintSet([box, cone])
    system = sf.CartesianSystem()
    rows = cs.allocate(6, True)
    for _ in range(5):
        state = random_state(rng)
        cs.evaluate(system.kinematics(state), rows)
        fresh = cs.evaluate_state(system, state)
        np.testing.assert_array_equal(rows.A, fresh.A)
        np.testing.assert_array_equal(rows.b, fresh.b)


@pytest.mark.parametrize("through_axis", [True, False])
def test_cone_at_pi_has_a_direction_back(through_axis):
    """At alpha = pi (the axis pointing away from the reference) every rotation across r turns it back in: the
    row takes a fixed one, and braking along it lowers the angle (recovery from pi has a direction)."""
    cone = sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0, through_axis=through_axis)
    state = sf.CartesianState([0, 0, 0], rotation_about([1, 0, 0], np.pi), [0, 0, 0], [0, 0, 0])
    rows = sf.ConstraintSet([cone]).evaluate_state(sf.CartesianSystem(), state)
    assert rows.h[0] == pytest.approx(np.pi - np.deg2rad(9.0))
    n = rows.A[0, 3:]
    assert np.linalg.norm(n) == pytest.approx(1.0) and abs(n @ cone.reference) < 1e-12
    filt = sf.SafetyFilter([cone], law=sf.make_law("reduced", dt=1e-3))
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.RECOVERING and np.linalg.norm(res.u[3:]) > 0
    after = filt.system.step(state, res.u)
    after = filt.system.step(after, np.zeros(6))
    assert cone.angle(after.rotation) < np.pi - 1e-9
