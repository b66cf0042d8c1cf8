"""The orientation cone through its axis: spins through (and near) the axis from inside the kernel stay within
the Euler penetration bound, for every law, with the analytic backend and with qp:daqp."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter.constraints.batch import h_along
from safetyfilter.control import Nominal, PerfectTracking, ZeroWrench
from safetyfilter.metrics import penetration_bound, trajectory_penetration_bound
from safetyfilter.rotations import quat_exp, quat_multiply, quat_to_matrix
from safetyfilter.scenarios import Scenario

T = 1e-3
REFERENCE = np.array([0.0, 1.0, 0.0])


class Spin(Nominal):
    """A constant angular acceleration (world frame): the nominal keeps spinning the axis the same way."""

    def __init__(self, accel):
        self.accel = np.asarray(accel, dtype=float)

    def command(self, t, state, wrench, out):
        out[:3] = 0.0
        out[3:] = self.accel
        return out


def cone_rows_phi(law, cone, state):
    """The law's invariance function on every cone row at ``state`` (public API only)."""
    rows = sf.ConstraintSet([cone]).evaluate_state(sf.CartesianSystem(T), state)
    return law.evaluate(rows.h, rows.hdot, rows.b, cone.gamma).phi


def spin_case(max_angle, depth, tilt_dir, rate, miss, spin_about_axis, push, margin, gamma_floor):
    """A start ``depth * max_angle`` from the axis, spun towards it (``miss`` = 0: through the axis; above:
    passing it at ``alpha0 sin(miss pi / 2)``), with a ``gamma`` that could stop the spin before the far side."""
    alpha0 = depth * max_angle
    u = np.array([np.cos(tilt_dir), 0.0, np.sin(tilt_dir)])  # tilt axis, perpendicular to the reference
    q = quat_exp(u * alpha0)
    y = quat_to_matrix(q) @ REFERENCE  # the body axis (e = reference: alpha = alpha0)
    towards = -u  # rotating about -u turns y back towards the reference, through it
    across = np.cross(y, towards)  # turns y across that plane: a near miss
    w_dir = np.cos(miss * np.pi / 2) * towards + np.sin(miss * np.pi / 2) * across
    w = rate * w_dir / np.linalg.norm(w_dir) + spin_about_axis * y  # a spin about the body axis moves nothing
    # the far side of the cone is alpha0 + max_angle ahead: braking at |gamma| could stop before it (margin < 1
    # leaves room); the test then scales the spin into the law's kernel of the rows, whatever they are
    v_r = rate * abs(np.cos(miss * np.pi / 2))
    gamma = -max(gamma_floor, v_r * v_r / (2.0 * (alpha0 + max_angle)) / margin)
    state = sf.CartesianState([0.0, 0.0, 0.0], q, [0.0, 0.0, 0.0], w)
    return gamma, state, push * w_dir / np.linalg.norm(w_dir)


LAWS = ("conventional", "reduced", "discrete")
BACKENDS = ("analytic", "qp:daqp")


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law_name", LAWS)
@settings(max_examples=20, deadline=None)
@given(max_angle=st.one_of(st.just(np.deg2rad(9.0)), st.floats(0.05, 1.2)),
       depth=st.one_of(st.floats(0.05, 0.999), st.just(4.0 / 9.0)),
       tilt_dir=st.floats(0.0, 2 * np.pi),
       rate=st.one_of(st.floats(0.1, 15.0), st.just(15.0)),
       miss=st.one_of(st.just(0.0), st.floats(0.0, 0.05), st.floats(0.0, 0.25)),
       spin_about_axis=st.one_of(st.just(0.0), st.floats(-5.0, 5.0)),
       push=st.one_of(st.just(0.0), st.floats(0.0, 30.0)),
       margin=st.one_of(st.just(0.999), st.floats(0.3, 0.999)),
       gamma_floor=st.floats(5.0, 30.0),
       brake_room=st.one_of(st.just(1.05), st.floats(1.05, 4.0)))
def test_spins_through_the_axis_stay_within_the_euler_bound(law_name, backend, max_angle, depth, tilt_dir, rate,
                                                            miss, spin_about_axis, push, margin, gamma_floor,
                                                            brake_room):
    # the documented domain: one step sweeps at most half the zone around the axis: T |w| <= z / 2
    rate = min(rate, max_angle / (8.0 * T))
    gamma, x0, accel = spin_case(max_angle, depth, tilt_dir, rate, miss, spin_about_axis, push, margin,
                                 gamma_floor)
    a = -gamma
    # gamma_min: from barely more than gamma (where the seed form fails under the reductions too: they cannot
    # brake a spin through the axis harder than gamma_min) to room for all the reductions ask near the boundary
    law = sf.make_law(law_name, dt=T,
                      **({} if law_name == "conventional" else {"gamma_min": -brake_room * (a + push)}))
    cone = sf.OrientationCone([0, 1, 0], REFERENCE, max_angle, gamma=gamma)
    # start inside the law's own kernel on every cone row (the discrete kernel is a little smaller)
    while (cone_rows_phi(law, cone, x0) > 0).any():
        x0.twist[3:] *= 0.99
    speed = float(np.linalg.norm(x0.twist[3:]))
    duration = min(1.5, 2.0 * (2 * max_angle + depth * max_angle) / max(speed, 1e-3) + 2 * speed / a + 0.05)
    sc = Scenario(name="cone-spin", description="a spin through the cone's axis", dt=T, duration=duration,
                     system=sf.CartesianSystem(T), constraints=[cone], initial_state=x0, nominal=Spin(accel),
                     wrench=ZeroWrench(), plant=PerfectTracking())
    tr = sf.simulate(sc, law, backend)
    # the batch evaluation (used on the actual state after a run) agrees with the per-step rows
    np.testing.assert_allclose(h_along(tr.constraints, tr.desired["position"], tr.desired["quaternion"]), tr.h,
                               atol=1e-12)
    alpha = np.array([cone.angle(quat_to_matrix(q)) for q in tr.desired["quaternion"]])
    overshoot = float(alpha.max() - max_angle)
    # the step that crosses the axis hands the braking from one row to the other: the larger bound of the two
    bound = float(trajectory_penetration_bound(tr).max())
    assert overshoot <= bound + 1e-12, (overshoot, bound, dict(zip(tr.labels, trajectory_penetration_bound(tr),
                                                                  strict=True)))


@pytest.mark.parametrize("through_axis", [True, False])
def test_batch_rows_match_per_pose_rows_on_and_near_the_axis(through_axis, rng):
    cone = sf.OrientationCone([0.3, 0.2, 1.0], [1.0, -1.0, 0.5], 0.4, gamma=-7.0, through_axis=through_axis)
    assert cone.size == (2 if through_axis else 1)
    # the body axis mapped to the reference, then tilted by 0 to 2 zones (0.1 rad) and some random poses
    k = np.cross(cone.axis, cone.reference)
    to_r = quat_exp(k / np.linalg.norm(k) * np.arctan2(np.linalg.norm(k), cone.axis @ cone.reference))
    tilts = [np.cross(cone.reference, rng.normal(size=3)) for _ in range(40)]
    angles = np.concatenate([[0.0, 1e-12, 0.1, 0.1 + 1e-9], rng.uniform(0.0, 0.2, 36)])
    Q = [quat_multiply(quat_exp(t / np.linalg.norm(t) * a), to_r) for t, a in zip(tilts, angles, strict=True)]
    Q = np.array(Q + [quat_exp(rng.normal(size=3)) for _ in range(20)])
    P = rng.normal(size=(len(Q), 3))
    expect = np.array([cone.value(p, quat_to_matrix(q)) for p, q in zip(P, Q, strict=True)])
    np.testing.assert_allclose(h_along(sf.ConstraintSet([cone]), P, Q), expect, atol=1e-12)
    if through_axis:  # the far row is the near one mirrored about -max_angle + z
        np.testing.assert_allclose(expect[:, 1], -expect[:, 0] - 2 * cone.max_angle + 2 * cone.axis_zone, atol=1e-15)


class Coast(Nominal):
    """No nominal acceleration: the start's spin carries the body axis through the cone's axis."""

    def command(self, t, state, wrench, out):
        out[:] = 0.0
        return out


@pytest.mark.slow
@pytest.mark.parametrize(("law_name", "rate"), [("conventional", 12.0), ("conventional", 15.0), ("reduced", 12.0),
                                                ("reduced", 15.0), ("discrete", 12.0)])
@settings(max_examples=12, deadline=None)
@given(depth=st.one_of(st.just(5.0 / 9.0), st.floats(0.05, 0.999)), tilt_dir=st.floats(0.0, 2 * np.pi),
       miss=st.one_of(st.just(0.0), st.floats(0.0, 0.25)), backend=st.sampled_from(BACKENDS))
def test_spins_started_outside_the_kernel_overshoot_by_the_phi_they_leave_the_zone_with(law_name, rate, depth,
                                                                                       tilt_dir, miss, backend):
    """Issue 20 item 5: a 9 degree cone (gamma -12) spun through its axis at 12 or 15 rad/s from inside it.
    Such a start is far outside the far row's kernel (stopping at 12 rad/s^2 takes rate^2 / 24 rad), so the
    Euler bound from a kernel start does not apply. What holds: in the zone the near row's Phi becomes
    positive; the conventional law (13) brakes an active row at exactly gamma and never lowers a positive
    Phi, so the overshoot is at most the near row's Phi where the spin leaves the zone after the axis, plus
    the Euler bound of the steps from there (the reduction and the discrete law brake harder and stay well
    below it). Measured: conventional 2.29 deg from 5 deg at 12 rad/s about world z (ratio to the bound
    about 0.98 in the worst cases), reduced 0.001 deg, discrete 0."""
    max_angle = np.deg2rad(9.0)
    cone = sf.OrientationCone([0, 1, 0], REFERENCE, max_angle, gamma=-12.0)
    alpha0 = depth * max_angle
    u = np.array([np.cos(tilt_dir), 0.0, np.sin(tilt_dir)])
    q = quat_exp(u * alpha0)
    y = quat_to_matrix(q) @ REFERENCE
    w_dir = np.cos(miss * np.pi / 2) * -u + np.sin(miss * np.pi / 2) * np.cross(y, -u)
    x0 = sf.CartesianState([0.0, 0.0, 0.0], q, [0.0, 0.0, 0.0], rate * w_dir / np.linalg.norm(w_dir))
    law = sf.make_law(law_name, dt=T)
    assert cone_rows_phi(law, cone, x0)[1] > 0  # outside the far row's kernel
    sc = Scenario(name="cone-spin", description="a fast spin through the cone's axis", dt=T, duration=0.6,
                  system=sf.CartesianSystem(T), constraints=[cone], initial_state=x0, nominal=Coast(),
                  wrench=ZeroWrench(), plant=PerfectTracking())
    tr = sf.simulate(sc, law, backend)
    alpha = np.array([cone.angle(quat_to_matrix(q)) for q in tr.desired["quaternion"]])
    closest = int(np.argmin(alpha[: int(3 * alpha0 / (rate * T)) + 5]))
    leave = np.flatnonzero((np.arange(alpha.size) > closest) & (alpha >= cone.axis_zone))[0]
    after = slice(leave, None)
    bound = max(float(tr.phi[leave, 0]), 0.0) + float(
        penetration_bound(tr.h[after], tr.hdot[after], tr.z[after], tr.gamma, T, tr.b[after])[0])
    overshoot = float(alpha.max() - max_angle)
    assert overshoot <= bound + 1e-12, (np.rad2deg(overshoot), np.rad2deg(bound))
