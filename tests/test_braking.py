"""Braking within the actuator's reach: the construction-time check of constant rows, braking_capacity at a
state, and the detail of steps that cannot brake a row. Every figure is compared with an LP (scipy linprog)."""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import safetyfilter as sf
from safetyfilter.braking import out_of_reach_detail, unreachable_rows

T = 1e-3


def lp_min(a: np.ndarray, b: float, lo, hi) -> float:
    """min a . u + b over lo <= u <= hi by linprog (``-inf`` if unbounded)."""
    bounds = [(None if not np.isfinite(lo_j) else lo_j, None if not np.isfinite(hi_j) else hi_j)
              for lo_j, hi_j in zip(lo, hi, strict=True)]
    res = linprog(a, bounds=bounds, method="highs")
    if res.status == 3:
        return -np.inf
    assert res.status == 0, res.message
    return float(res.fun) + b


def qp(lo, hi, **options):
    return sf.QPBackend("daqp", u_min=lo, u_max=hi, **options)


def fast_box(gamma=-18.0, **kwargs):
    box = sf.CartesianBox([-0.5, -np.inf, -np.inf], [0.5, np.inf, np.inf], gamma=gamma)
    return sf.SafetyFilter(box, law=sf.make_law("discrete", dt=T), backend=qp(-5, 5), system=sf.CartesianSystem(T),
                           **kwargs)


# ------------------------------------------------------------------------------ the construction-time check

def test_gamma_beyond_the_bounds_is_refused_naming_row_gamma_and_allowed_braking():
    with pytest.raises(ValueError) as err:
        fast_box()
    msg = str(err.value)
    assert "box.x_min: gamma = -18" in msg and "box.x_max: gamma = -18" in msg
    assert "the bounds allow braking down to -5" in msg and "check_braking=False" in msg


def test_the_bound_itself_is_accepted_and_the_analytic_backend_has_nothing_to_check():
    assert fast_box(gamma=-5.0).input_bounds[0].tolist() == [-5.0] * 6
    box = sf.CartesianBox([-0.5] * 3, [0.5] * 3, gamma=-18.0)
    filt = sf.SafetyFilter(box, law=sf.InvarianceLaw())  # analytic: no bounds
    assert filt.input_bounds == (None, None)


def test_opt_out_constructs_and_steps_report_the_row_they_cannot_brake():
    filt = fast_box(check_braking=False)
    assert filt.check_braking is False
    # 1 cm before x_max at 1 m/s: braking needs 50 m/s^2, the bounds give 5
    res = filt.step(sf.CartesianState([0.49, 0, 0], velocity=[1.0, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.FALLBACK
    assert "cannot brake rows [box.x_max (bound" in res.detail and "reachable -5)" in res.detail
    assert "box.x_min" not in res.detail
    with pytest.raises(TypeError, match="check_braking must be True or False"):
        fast_box(check_braking="no")


def test_a_manipulators_task_rows_are_not_checked_its_joint_rows_are():
    robot = panda()
    box = sf.CartesianBox([0.2, -0.5, 0.2], [0.6, 0.5, 0.8], gamma=-18.0)  # A = G J(q): varies, not checked
    sf.SafetyFilter([box], law=sf.make_law("reduced", dt=T), backend=qp(robot.u_min, robot.u_max), system=robot)
    joints = sf.joint_limits(robot, velocity=False, gamma_position=-0.5 * robot.acceleration_limit)
    sf.SafetyFilter(joints, law=sf.make_law("reduced", dt=T), backend=qp(robot.u_min, robot.u_max), system=robot)
    g = -0.5 * robot.acceleration_limit
    g[1] = -8.0  # joint 1 accelerates at most 7.5 rad/s^2
    joints = sf.joint_limits(robot, velocity=False, gamma_position=g)
    with pytest.raises(ValueError, match=r"joints\.q1_min: gamma = -8, the bounds allow braking down to -7\.5"):
        sf.SafetyFilter(joints, law=sf.make_law("reduced", dt=T), backend=qp(robot.u_min, robot.u_max), system=robot)


bound_value = st.one_of(st.floats(0.1, 30.0), st.just(np.inf))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(normals=st.lists(st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.05),
                        min_size=1, max_size=6),
       gammas=st.lists(st.floats(-40.0, -0.1), min_size=6, max_size=6),
       lo=st.lists(bound_value, min_size=6, max_size=6), hi=st.lists(bound_value, min_size=6, max_size=6),
       shift=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6))
def test_check_accepts_exactly_when_a_bounded_command_reaches_gamma(normals, gammas, lo, hi, shift):
    # random linear rows, bounds asymmetric, one-sided infinite, or not containing 0 (shifted)
    # components below 1e-6 are zero: the LP solver's tolerance drops them, while against an unbounded input
    # they do give unlimited braking (exactly, not to a tolerance: what the check computes)
    N = np.array(normals)
    N[np.abs(N) < 1e-6] = 0.0
    k = N.shape[0]
    gamma = np.array(gammas[:k])
    lo, hi = -np.array(lo), np.array(hi)
    mid = np.array(shift) * np.minimum(np.where(np.isfinite(lo), -lo, 1.0), np.where(np.isfinite(hi), hi, 1.0))
    lo, hi = lo + mid, hi + mid
    planes = sf.HalfSpace(N, np.ones(k), gamma=gamma, name="p")
    unit = N / np.linalg.norm(N, axis=1)[:, None]
    reach = np.array([lp_min(np.r_[n, 0, 0, 0], 0.0, lo, hi) for n in unit])
    assume(np.all(np.abs(reach - gamma) > 1e-7))  # off the boundary, where the LP's tolerance could decide
    expected_bad = {planes.labels[i] for i in np.flatnonzero(gamma < reach)}
    try:
        sf.SafetyFilter(planes, law=sf.make_law("discrete", dt=T), backend=qp(lo, hi), system=sf.CartesianSystem(T))
    except ValueError as exc:
        named = set(re.findall(r"(p\.\w+): gamma =", str(exc)))
        assert named == expected_bad
    else:
        assert not expected_bad
    # the opt-out always constructs
    sf.SafetyFilter(planes, law=sf.make_law("discrete", dt=T), backend=qp(lo, hi), system=sf.CartesianSystem(T),
                    check_braking=False)


# ---------------------------------------------------------------------------- braking_capacity at a state

@functools.cache
def panda():
    return sf.Manipulator.panda(dt=T)


def lp_capacity(filt, state) -> np.ndarray:
    rows = filt.constraints.evaluate_state(filt.system, state)
    lo, hi = filt.input_bounds
    return np.array([lp_min(rows.A[i], rows.b[i], lo, hi) for i in range(rows.A.shape[0])])


unit3 = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=60, deadline=None)
@given(p=st.tuples(*[st.floats(-0.6, 0.6)] * 3), v=st.tuples(*[st.floats(-3, 3)] * 3),
       w=st.tuples(*[st.floats(-10, 10)] * 3), axis=unit3, angle=st.floats(0.0, np.pi),
       limit=st.floats(0.5, 30.0), skew=st.floats(0.2, 3.0))
def test_braking_capacity_of_sphere_and_cone_rows_is_the_lp_minimum(p, v, w, axis, angle, limit, skew):
    q = sf.rotations.quat_exp(np.asarray(axis) / np.linalg.norm(axis) * angle)
    state = sf.CartesianState(p, q, v, w)
    cons = [sf.Sphere((0, 0, 0), 0.3, gamma=-18.0), sf.Sphere([[0.2, 0, 0]], 0.1, gamma=-3.0, keep="out", name="ob"),
            sf.OrientationCone([0, 1, 0], [0, 1, 0], np.deg2rad(9.0), gamma=-12.0)]
    lo, hi = -limit * np.ones(6), limit * np.r_[skew, 1, 1, skew, 1, 1]
    filt = sf.SafetyFilter(cons, law=sf.make_law("discrete", dt=T), backend=qp(lo, hi), system=sf.CartesianSystem(T))
    cap = sf.braking_capacity(filt, state)
    ref = lp_capacity(filt, state)
    np.testing.assert_allclose(cap.capacity, ref, rtol=1e-7, atol=1e-5)  # HiGHS drops ~1e-7 coefficients
    assert cap.labels == ("sphere.in", "ob.out", "cone.angle", "cone.far")
    clear = np.abs(ref - cap.gamma) > 1e-6  # away from ties (the LP's own tolerance)
    np.testing.assert_array_equal(cap.short[clear], (ref > cap.gamma)[clear])
    np.testing.assert_allclose(cap.margin(), cap.gamma - cap.capacity)
    assert not cap.constant.any()


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.0, 1.0))
def test_braking_capacity_of_panda_rows_is_the_lp_minimum(seed, speed):
    robot = panda()
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_lower, robot.position_upper
    q = lo + rng.uniform(0.05, 0.95, lo.shape) * (hi - lo)
    v = speed * rng.uniform(-1, 1, robot.nv) * robot.velocity_limit
    state = robot.state(q, v)
    p, R = robot.frame_pose(q)
    cons = [sf.CartesianBox(p - 0.1, p + 0.1, gamma=-2.5), sf.Sphere(p, 0.2, gamma=-4.0),
            sf.OrientationCone([0, 1, 0], R[:, 1], np.deg2rad(9.0), gamma=-12.0), *sf.joint_limits(robot)]
    filt = sf.SafetyFilter(cons, law=sf.make_law("reduced", dt=T), backend=qp(robot.u_min, robot.u_max), system=robot)
    cap = sf.braking_capacity(filt, state)
    np.testing.assert_allclose(cap.capacity, lp_capacity(filt, state), rtol=1e-7, atol=1e-6)
    # joint rows (A = +-e_j, b = 0) are the constant ones: their capacity is minus the acceleration limit
    joint = np.array([lab.startswith("joint") for lab in cap.labels])
    np.testing.assert_array_equal(cap.constant, joint)
    assert (cap.capacity[joint] < 0).all() and not cap.short[joint].any()


def test_braking_capacity_without_bounds_is_unlimited_on_rows_an_input_moves():
    cons = [sf.Sphere((0, 0, 0), 0.3, gamma=-18.0)]
    cap = sf.braking_capacity(sf.SafetyFilter(cons, law=sf.InvarianceLaw()),
                              sf.CartesianState([0.1, 0, 0], velocity=[0, 1, 0]))
    assert cap.capacity.tolist() == [-np.inf] and not cap.short.any()
    cap = sf.braking_capacity(sf.SafetyFilter(cons, law=sf.InvarianceLaw(), backend=qp(-5, 5)),
                              sf.CartesianState([0.0, 0, 0]))
    assert cap.capacity.tolist() == [0.0] and cap.short.all()  # at the centre no input moves the row


# ---------------------------------------------------------------------- per step: rows out of the bounds' reach

@settings(max_examples=100, deadline=None)
@given(m=st.integers(1, 6), seed=st.integers(0, 2**32 - 1), limit=st.floats(0.5, 20.0))
def test_unreachable_rows_are_the_rows_whose_lp_minimum_exceeds_their_bound(m, seed, limit):
    rng = np.random.default_rng(seed)
    A, b = rng.normal(size=(m, 6)), rng.normal(0, 5, m)
    A[rng.random((m, 6)) < 0.3] = 0.0
    zhat = np.where(rng.random(m) < 0.3, np.inf, rng.normal(-limit, 2 * limit, m))
    lo, hi = -limit * rng.uniform(0.2, 1, 6), limit * rng.uniform(0.2, 1, 6)
    lo[rng.random(6) < 0.15] = -np.inf
    reach = np.array([lp_min(A[i], b[i], lo, hi) for i in range(m)])
    finite = np.isfinite(zhat)
    assume(np.all(np.abs(reach[finite] - zhat[finite]) > 1e-6))
    np.testing.assert_array_equal(unreachable_rows(A, b, zhat, lo, hi), reach > zhat)


def test_rows_that_are_each_reachable_but_conflict_are_said_to_be_within_reach():
    A = np.zeros((2, 6))
    A[0, 0], A[1, 0] = 1.0, -1.0  # u_x <= -1 and -u_x <= -1: infeasible, each alone within +-5
    detail = out_of_reach_detail(("a", "b"), A, np.zeros(2), np.array([-1.0, -1.0]), -5 * np.ones(6), 5 * np.ones(6))
    assert "no row's upper bound is out of the input bounds' reach alone" in detail
    assert out_of_reach_detail(("a", "b"), A, np.zeros(2), np.array([-1.0, -1.0]), None, None) is None


@pytest.mark.parametrize("law", ["reduced", "discrete"])
@pytest.mark.parametrize("slack", [None, 1e5])
def test_sphere_pushed_outward_beyond_the_bounds_names_its_row_in_the_steps_detail(law, slack):
    # the example: radius 0.3 m, gamma -18, bounds +-5 m/s^2, a constant outward push (3 m/s^2) from the
    # centre: the sphere cannot be checked at construction; the steps that cannot brake it say so
    filt = sf.SafetyFilter([sf.Sphere((0, 0, 0), 0.3, gamma=-18.0)], law=sf.make_law(law, dt=T),
                           backend=qp(-5, 5, slack_penalty=slack), system=sf.CartesianSystem(T))
    system, x = filt.system, sf.CartesianState((0.0, 0, 0))
    push = np.array([3.0, 0, 0, 0, 0, 0])
    failed = recovering = 0
    for _ in range(800):
        res = filt.step(x, push)
        if res.ok:
            assert res.detail is None
        else:
            named = "cannot brake rows [sphere.in (bound" in (res.detail or "")
            assert res.copy().detail == res.detail
            if res.status is sf.Status.RECOVERING:  # outside: named exactly when its bound is out of reach
                recovering += 1
                cap = sf.braking_capacity(filt, x).capacity[0]
                assert named == (cap > res.zhat[0] + 1e-9 * (1 + abs(res.zhat[0])))
            else:
                failed += 1
                assert res.status in (sf.Status.RELAXED, sf.Status.FALLBACK) and named
        system.step(x, res.u, out=x)
    assert failed > 0 and recovering > 0


# ------------------------------------------------------------------------------------------- the scenarios

def test_every_registered_scenario_constructs_with_a_bounded_qp():
    for name in sf.scenarios.names():
        if not sf.scenarios.available(name)[0]:
            continue
        sc = sf.scenarios.get(name)
        traj = sf.simulate(sc, "discrete", "qp:daqp", duration=2 * sc.dt)
        assert traj.steps == 2
        assert sc.check_braking == (name != "saturation"), name


def test_saturation_opts_out_of_the_braking_check_on_purpose_and_says_why():
    sc = sf.scenarios.get("saturation")
    assert sc.check_braking is False and "check_braking=False" in sc.doc
    assert sc.describe()["check_braking"] is False
    with pytest.raises(ValueError, match=r"box\.x_max: gamma = -18, the bounds allow braking down to -4"):
        sf.simulate(sc.replace(check_braking=True), "reduced", "qp:daqp", duration=0.01)
    with pytest.raises(TypeError, match="check_braking must be True or False"):
        sc.replace(check_braking=None)


def test_copies_and_pickles_keep_the_opt_out():
    import copy
    import pickle

    filt = fast_box(check_braking=False)
    for twin in (copy.deepcopy(filt), pickle.loads(pickle.dumps(filt))):
        assert twin.check_braking is False
        state = sf.CartesianState([0.49, 0, 0], velocity=[1.0, 0, 0])
        assert "cannot brake rows [box.x_max" in twin.step(state, np.zeros(6)).detail
