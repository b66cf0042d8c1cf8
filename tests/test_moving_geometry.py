"""Moving geometry (issue 23 item 1): spheres, half-spaces and boxes whose geometry moves, given by
``velocity=``/``acceleration=`` and changed between steps by ``update()``.

The rows are relative to the geometry's motion (``hdot`` and the curvature term ``b``), checked against finite
differences of ``h`` along a trajectory on which robot and geometry both move; ``update()`` reaches every filter
built on the constraint (numpy and compiled) and no copy; the discrete law stays exact with the geometry
moving; the braking check is on the relative acceleration, and a row an update leaves short is reported.
"""

from __future__ import annotations

import ast
import copy
import math
import pickle
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter import engine as engines
from tests.conftest import pose_along

T = 1e-3
needs_core = pytest.mark.skipif(not engines.available(), reason="the compiled core is not built")


def sphere(keep="out", **kw):
    return sf.Sphere([0.3, 0.0, 0.0], 0.1, -4.0, keep=keep, name="ob", **kw)


# --- validation -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("make", "kwargs", "names"), [
    (lambda **k: sphere(**k), {"velocity": [1.0, 2.0]}, "ob: velocity"),
    (lambda **k: sphere(**k), {"velocity": [[1.0, 0, 0], [0, 0, 0]]}, "ob: velocity"),
    (lambda **k: sphere(**k), {"acceleration": [np.nan, 0, 0]}, "ob: acceleration"),
    (lambda **k: sphere(**k), {"velocity": "fast"}, "ob: velocity"),
    (lambda **k: sf.HalfSpace([[0, 0, 1], [1, 0, 0]], 1.0, -1.0, name="hs", **k), {"velocity": [1, 2, 3]},
     "hs: velocity"),
    (lambda **k: sf.HalfSpace([0, 0, 1], 1.0, -1.0, name="hs", **k), {"acceleration": np.inf}, "hs: acceleration"),
    (lambda **k: sf.HalfSpace([0, 0, 1e-6], 1.0, -1.0, name="hs", **k), {"velocity": 1e305}, "hs: velocity"),
    (lambda **k: sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx", **k), {"velocity": [1, 2]}, "bx: velocity"),
    (lambda **k: sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx", **k), {"acceleration": np.ones((3, 3))},
     "bx: acceleration"),
    (lambda **k: sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx", **k), {"velocity": [np.nan, 0, 0]},
     "bx: velocity"),
])
def test_constructor_and_update_refuse_bad_motion_naming_it(make, kwargs, names):
    """Every bad motion is refused, naming the constraint and the parameter, at construction and by update()
    (the same validation, the same message)."""
    with pytest.raises(sf.ConfigurationError, match=names) as at_build:
        make(**kwargs)
    con = make(velocity=None)
    with pytest.raises(sf.ConfigurationError, match=names) as at_update:
        con.update(**kwargs)
    assert str(at_update.value) == str(at_build.value)


@pytest.mark.parametrize(("con", "kwargs", "names"), [
    (sphere(), {"center": [[0, 0, 0], [1, 1, 1]]}, "ob: center"),
    (sphere(), {"center": [0, np.nan, 0]}, "ob: center"),
    (sf.HalfSpace([[0, 0, 1], [1, 0, 0]], 1.0, -1.0, name="hs"), {"offset": [1, 2, 3]}, "hs: offset"),
    (sf.HalfSpace([0, 0, 1], 1.0, -1.0, name="hs"), {"offset": np.nan}, "hs: offset"),
    (sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx"), {"upper": [1, 1, -2]}, "bx: lower > upper"),
    (sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx"), {"upper": [1, 1, np.inf]}, "bx: update keeps the rows"),
    (sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx"), {"lower": [1, 1]}, "bx: lower"),
    (sf.HalfSpace([0, 0, 1], 1.0, -1.0, name="hs"), {"acceleration": 1.0}, "hs: acceleration: .* built still"),
    (sf.CartesianBox([-1] * 3, [1] * 3, -1.0, name="bx"), {"acceleration": [0, 0, 1.0]},
     "bx: acceleration: .* built still"),
    (sphere(), {"speed": 1.0}, "Sphere.update takes no option 'speed'"),
])
def test_update_refuses_bad_geometry_and_changes_nothing(con, kwargs, names):
    """A refused update names the parameter and leaves every value as it was."""
    before = {k: getattr(con, k).copy() for k in ("d", "d_velocity", "d_acceleration", "center", "velocity",
                                                    "acceleration") if hasattr(con, k)}
    with pytest.raises(sf.ConfigurationError, match=names):
        con.update(**kwargs)
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(con, k), v)


def test_the_live_buffers_stay_read_only_and_update_writes_them_in_place():
    s = sphere(velocity=[0.1, 0, 0])
    hs = sf.HalfSpace([0, 0, 2.0], 1.0, -1.0, velocity=0.5)
    ids = [id(s.center), id(s.velocity), id(s.acceleration), id(hs.d), id(hs.d_velocity), id(hs.d_acceleration)]
    s.update(center=[1, 2, 3], velocity=[0, 1, 0], acceleration=[0, 0, 1])
    hs.update(offset=4.0, velocity=1.0, acceleration=-2.0)
    assert ids == [id(s.center), id(s.velocity), id(s.acceleration), id(hs.d), id(hs.d_velocity),
                   id(hs.d_acceleration)]
    np.testing.assert_array_equal(hs.d, [2.0])  # scaled with the normal, as the offset
    np.testing.assert_array_equal(hs.d_velocity, [0.5])
    np.testing.assert_array_equal(hs.d_acceleration, [-1.0])
    for arr in (s.center, s.velocity, s.acceleration, hs.d, hs.d_velocity, hs.d_acceleration):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    with pytest.raises(sf.ConfigurationError):
        s.velocity = np.zeros((1, 3))


def test_a_new_place_without_its_motion_is_still():
    """The documented rule: ``update(center=...)`` (``offset=``, ``lower=``/``upper=``) without ``velocity=`` /
    ``acceleration=`` sets them to zero; a motion keyword alone keeps the place."""
    s = sphere(velocity=[0.1, 0, 0], acceleration=[0, 0.2, 0])
    s.update(velocity=[0.3, 0, 0])
    np.testing.assert_array_equal(s.center, [[0.3, 0, 0]])
    np.testing.assert_array_equal(s.acceleration, [[0, 0.2, 0]])
    s.update(center=[0.5, 0, 0])
    np.testing.assert_array_equal(s.velocity, np.zeros((1, 3)))
    np.testing.assert_array_equal(s.acceleration, np.zeros((1, 3)))
    box = sf.CartesianBox([-1, -1, -np.inf], [1, 1, 1], -1.0, velocity=[(0.1, 0, 0), (0.2, 0, 0)])
    np.testing.assert_array_equal(box.d_velocity, [-0.1, 0, 0.2, 0, 0])  # rows x_min, y_min, x_max, y_max, z_max
    box.update(upper=[2, 2, 2])
    np.testing.assert_array_equal(box.d, [1, 1, 2, 2, 2])
    np.testing.assert_array_equal(box.d_velocity, np.zeros(5))


@pytest.mark.parametrize("clone", [copy.copy, copy.deepcopy, lambda c: pickle.loads(pickle.dumps(c))])
def test_copies_are_independent_and_keep_their_values(clone):
    s = sphere(velocity=[0.1, 0, 0])
    hs = sf.HalfSpace([0, 0, 1.0], 1.0, -1.0, velocity=0.5)
    box = sf.CartesianBox([-1] * 3, [1] * 3, -1.0, acceleration=[0, 0, 0.1])
    cs, chs, cbox = clone(s), clone(hs), clone(box)
    s.update(center=[9, 9, 9], velocity=[1, 1, 1])
    hs.update(offset=7.0, velocity=3.0)
    box.update(lower=[-2] * 3, acceleration=[0, 0, 1.0])
    np.testing.assert_array_equal(cs.center, [[0.3, 0, 0]])
    np.testing.assert_array_equal(cs.velocity, [[0.1, 0, 0]])
    np.testing.assert_array_equal(chs.d, [1.0])
    np.testing.assert_array_equal(chs.offset, [1.0])
    np.testing.assert_array_equal(chs.d_velocity, [0.5])
    np.testing.assert_array_equal(cbox.lower, [-1] * 3)
    np.testing.assert_array_equal(cbox.d_acceleration, [0, 0, -0.1, 0, 0, 0.1])
    chs.update(offset=2.0)  # and the other way round
    np.testing.assert_array_equal(chs.offset, [2.0])
    np.testing.assert_array_equal(hs.d, [7.0])
    with pytest.raises(ValueError, match="read-only"):
        cs.velocity[0, 0] = 1.0


# --- the rows against finite differences -----------------------------------------------------------------------


def _geometry_at(con, t, c0, v0, a0):
    """A copy of ``con`` with its geometry where constant acceleration takes it at ``t`` (the reference: no
    ``ahead``, only update() and value())."""
    moved = copy.deepcopy(con)
    x = c0 + t * v0 + 0.5 * t * t * a0
    if isinstance(con, sf.Sphere):
        moved.update(center=x)
    elif isinstance(con, sf.HalfSpace):
        moved.update(offset=x)
    else:
        moved.update(lower=x[0], upper=x[1])
    return moved


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["sphere-in", "sphere-out", "halfspace", "box"]),
       scale=st.sampled_from([0.1, 1.0, 5.0]))
def test_hdot_and_the_pseudo_input_match_finite_differences_with_the_geometry_moving(seed, kind, scale):
    """d/dt h (central differences, robot and geometry both moving) equals hdot, and d^2/dt^2 h equals
    z = A a + b, for moving spheres (in, out), half-spaces and boxes."""
    rng = np.random.default_rng(seed)
    state = sf.CartesianState(position=rng.normal(size=3) * 0.3, velocity=rng.normal(size=3) * scale,
                              angular_velocity=rng.normal(size=3))
    accel = rng.normal(size=6) * 3.0 * scale
    if kind.startswith("sphere"):
        c0, v0, a0 = rng.normal(size=(2, 3)) * 0.5, rng.normal(size=(2, 3)) * scale, rng.normal(size=(2, 3)) * scale
        con = sf.Sphere(c0, 0.2, -4.0, keep=kind.split("-")[1], velocity=v0, acceleration=a0)
    elif kind == "halfspace":
        c0, v0, a0 = rng.normal(size=2) * 0.5, rng.normal(size=2) * scale, rng.normal(size=2) * scale
        con = sf.HalfSpace(rng.normal(size=(2, 3)), c0, -4.0, velocity=v0, acceleration=a0)
    else:
        mid = rng.normal(size=3) * 0.2
        c0 = np.stack([mid - 1.0, mid + 1.0])
        v0, a0 = rng.normal(size=(2, 3)) * scale, rng.normal(size=(2, 3)) * scale
        con = sf.CartesianBox(c0[0], c0[1], -4.0, velocity=v0, acceleration=a0)
    rows = sf.ConstraintSet([con]).evaluate_state(sf.CartesianSystem(dt=T), state)
    delta = 1e-4 / (1.0 + scale)
    h = [_geometry_at(con, t, c0, v0, a0).value(*pose_along(state, accel, t)) for t in (-delta, 0.0, delta)]
    hdot_fd = (h[2] - h[0]) / (2 * delta)
    hddot_fd = (h[2] - 2 * h[1] + h[0]) / delta**2
    np.testing.assert_allclose(rows.h, h[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows.hdot, hdot_fd, rtol=1e-6, atol=1e-8 * (1 + scale))
    np.testing.assert_allclose(rows.A @ accel + rows.b, hddot_fd, rtol=1e-4, atol=1e-4 * (1 + scale) ** 2)
    # the geometry's motion is in the rows: without it they differ (the test can fail)
    still = copy.deepcopy(con)
    still.update(velocity=np.zeros_like(v0) if kind != "box" else np.zeros(3),
                 **({"acceleration": np.zeros_like(a0) if kind != "box" else np.zeros(3)}))
    rows0 = sf.ConstraintSet([still]).evaluate_state(sf.CartesianSystem(dt=T), state)
    assert np.abs(rows0.hdot - rows.hdot).max() > 1e-6 * scale


# --- update reaches every filter ------------------------------------------------------------------------------


def _filters(cons, engine, **kw):
    return sf.SafetyFilter(cons, dt=T, engine=engine, **kw)


@needs_core
@pytest.mark.parametrize("law", ["discrete", "conventional", "ecbf"])
def test_update_reaches_a_numpy_and_a_compiled_filter_built_before_it(law):
    """Two filters (numpy, compiled) on one sphere, one half-space and one box, built before the update, step as a
    filter built after it (the compiled core reads the live arrays, not a copy made at construction)."""
    def parts():
        return [sphere(velocity=[0.0, 0, 0]), sf.HalfSpace([1, 0, 0], 0.6, -4.0, velocity=0.0, name="wall"),
                sf.CartesianBox([-1] * 3, [1] * 3, -4.0, velocity=[0, 0, 0], name="box")]
    cons = parts()
    lawobj = sf.make_law(law, dt=T)
    filters = [sf.SafetyFilter(cons, law=lawobj, system=sf.CartesianSystem(dt=T), engine=e)
               for e in ("numpy", "compiled")]
    assert [f.engine for f in filters] == ["numpy", "compiled"]
    new = dict(center=[0.2, 0.01, 0], velocity=[-0.5, 0, 0], acceleration=[-1.0, 0.5, 0])
    cons[0].update(**new)
    cons[1].update(offset=0.25, velocity=-0.3, acceleration=-0.5)
    cons[2].update(upper=[0.3, 1, 1], velocity=[-0.2, 0, 0], acceleration=[0.1, 0, 0])
    after = parts()
    after[0].update(**new)
    after[1].update(offset=0.25, velocity=-0.3, acceleration=-0.5)
    after[2].update(upper=[0.3, 1, 1], velocity=[-0.2, 0, 0], acceleration=[0.1, 0, 0])
    ref = sf.SafetyFilter(after, law=lawobj, system=sf.CartesianSystem(dt=T), engine="numpy")
    state = sf.CartesianState(position=[0.05, 0, 0], velocity=[0.4, 0, 0])
    u_nom = np.array([2.0, 0, 0, 0, 0, 0])
    r = ref.step(state, u_nom)
    stale = sf.SafetyFilter(parts(), law=lawobj, system=sf.CartesianSystem(dt=T), engine="numpy").step(state, u_nom)
    moved = [0, 1, 2, 5]  # the sphere, the wall, the box's x_min and x_max (the box translates along x)
    assert (np.abs(stale.hdot - r.hdot)[moved] > 0.1).all() and (np.abs(stale.z_nom - r.z_nom)[moved] > 0.09).all()
    for f in filters:
        res = f.step(state, u_nom)
        assert res.status == r.status, f.engine
        np.testing.assert_allclose(res.u, r.u, rtol=1e-12, atol=1e-12, err_msg=f.engine)
        np.testing.assert_allclose(res.hdot, r.hdot, rtol=1e-12, atol=1e-15, err_msg=f.engine)
        np.testing.assert_allclose(res.z_nom, r.z_nom, rtol=1e-12, atol=1e-12, err_msg=f.engine)


# --- the laws with the geometry moving ------------------------------------------------------------------------


def sinusoid(c0, v0, a_amp, omega):
    """The geometry's path: drifting at v0 and swaying with acceleration a_amp cos(omega t) (jerk <= a_amp omega)."""
    e = np.array([-1.0, 0.3, 0.0])
    dx = a_amp / omega**2

    def at(t):
        return (c0 + v0 * t + dx * (1.0 - np.cos(omega * t)) * e, v0 + dx * omega * np.sin(omega * t) * e,
                a_amp * np.cos(omega * t) * e)
    return at


def constant_acceleration(c0, v0, a):
    def at(t):
        return c0 + v0 * t + 0.5 * t * t * a, v0 + t * a, a
    return at


def _approach(law, backend, engine, path, steps=500, cons_kind="sphere", u_push=6.0):
    """An episode: the frame pushed at a keep-out sphere (or a plane) whose centre (offset) follows ``path``,
    updated with its velocity and acceleration before every step; returns the rows' h, the statuses and us."""
    c0, v0, _ = path(0.0)
    if cons_kind == "sphere":
        con = sf.Sphere(c0, 0.1, -4.0, keep="out", name="ob", velocity=v0)
    else:
        con = sf.HalfSpace([1, 0, 0], c0[0], -4.0, name="wall", velocity=v0[0])
    system = sf.CartesianSystem(dt=T)
    filt = sf.SafetyFilter([con], law=sf.make_law(law, dt=T), backend=backend, system=system, engine=engine)
    state = sf.CartesianState(position=np.zeros(3))
    H, S, U = [], [], []
    for k in range(steps):
        c, v, a = path(k * T)
        if cons_kind == "sphere":
            con.update(center=c, velocity=v, acceleration=a)
        else:
            con.update(offset=c[0], velocity=v[0], acceleration=a[0])
        u_nom = np.concatenate([u_push * np.array([1.0, 0.02, 0.0]) - 2.0 * state.velocity, np.zeros(3)])
        res = filt.step(state, u_nom)
        H.append(float(con.value(state.position, np.eye(3)).max()))
        S.append(res.status)
        U.append(res.u.copy())
        state = system.step(state, res.u)
    return np.array(H), S, np.array(U)


motions = dict(seed=st.integers(0, 2**32 - 1), a_amp=st.floats(0.0, 2.0), omega=st.floats(1.0, 30.0),
               speed=st.floats(0.0, 0.5))


def _backend(bounded):
    return sf.backend("qp:daqp", u_min=-10.0, u_max=10.0, slack_penalty=1e6) if bounded else None


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(0.0, 2.0), speed=st.floats(0.0, 0.5), bounded=st.booleans())
def test_the_discrete_law_never_lets_a_moving_keep_out_sphere_in(seed, a, speed, bounded):
    """A keep-out sphere approaching with a constant acceleration (|a_g| <= 2 m/s^2, any direction) that the
    braking covers (|gamma| = 4 m/s^2, bounds 10 m/s^2 per axis): the discrete law's exact prediction, which
    advances the centre to the predicted times (c + v t + a t^2 / 2), keeps the frame out to round-off (1e-12),
    analytic or qp:daqp with bounds."""
    rng = np.random.default_rng(seed)
    c0 = np.array([0.25, rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05)])
    acc = a * rng.normal(size=3) / np.linalg.norm(rng.normal(size=3))
    acc *= a / max(np.linalg.norm(acc), 1e-300)
    H, S, _ = _approach("discrete", _backend(bounded), "auto",
                        constant_acceleration(c0, np.array([-speed, 0.0, 0.0]), acc))
    assert H[0] < 0
    assert set(S) <= {"ok", "corrected"}, set(S)
    assert H.max() <= 1e-12, H.max()


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a_amp=st.floats(0.0, 2.0), omega=st.floats(1.0, 30.0), speed=st.floats(0.0, 0.5), bounded=st.booleans())
def test_a_varying_acceleration_costs_the_discrete_law_its_jerk_term_only(a_amp, omega, speed, bounded):
    """A centre whose acceleration varies (a sinusoid, jerk j <= a_amp omega): the prediction's constant
    acceleration misses its place two steps ahead by at most j (2 T)^3 / 6, and the penetration stays below it
    (docs/laws.md, "Moving geometry")."""
    H, _, _ = _approach("discrete", _backend(bounded), "auto",
                        sinusoid(np.array([0.25, 0.01, 0.0]), np.array([-speed, 0.0, 0.0]), a_amp, omega))
    assert H.max() <= a_amp * omega * (2 * T) ** 3 / 6 + 1e-12, H.max()


def test_without_the_motion_the_discrete_law_is_run_into():
    """The same approach with the sphere's motion left out (update(center=...) only: taken as still) is
    penetrated: the property above can fail, and what assuming still costs is real."""
    con = sf.Sphere([0.25, 0, 0], 0.1, -4.0, keep="out", name="ob")
    system = sf.CartesianSystem(dt=T)
    filt = sf.SafetyFilter([con], dt=T, system=system)
    state = sf.CartesianState(position=np.zeros(3))
    worst = -np.inf
    for k in range(600):
        con.update(center=[0.25 - 0.5 * k * T, 0, 0])
        res = filt.step(state, np.concatenate([2.0 * np.array([1.0, 0, 0]) - 2.0 * state.velocity, np.zeros(3)]))
        worst = max(worst, float(con.value(state.position, np.eye(3))[0]))
        state = system.step(state, res.u)
    assert worst > 1e-4


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a_amp=st.floats(0.0, 2.0), omega=st.floats(4.0, 30.0), speed=st.floats(0.0, 0.5))
def test_the_ecbf_keeps_a_moving_plane_within_its_documented_bound(a_amp, omega, speed):
    """ecbf with qp:daqp and input bounds (60 m/s^2: the ECBF's own braking, up to p |hdot| / e, must be
    deliverable) on a plane approaching with |d_acceleration| <= a_max: the penetration stays below
    T a_max (1/p1 + 1/p2) / 2 (docs/laws.md, "Moving geometry": explicit Euler misses the offset's T^2 a / 2 per
    step, which the CBF's contraction sums)."""
    backend = sf.backend("qp:daqp", u_min=-60.0, u_max=60.0, slack_penalty=1e6)
    c0 = np.array([0.25, 0.0, 0.0])
    H, _, _ = _approach("ecbf", backend, "auto", sinusoid(c0, np.array([-speed, 0, 0]), a_amp, omega),
                        cons_kind="plane", u_push=1.0)
    law = sf.make_law("ecbf", dt=T)
    p1, p2 = law.p1, law.k1 - law.p1
    bound = T * a_amp * (1.0 / p1 + 1.0 / p2) / 2.0
    assert H.max() <= bound + 1e-12, (H.max(), bound)
    assert max(H) > -0.2  # (it came near)


@needs_core
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**motions, law=st.sampled_from(["discrete", "conventional", "ecbf"]),
       backend=st.sampled_from(["analytic", "qp:daqp"]), kind=st.sampled_from(["sphere", "plane"]))
def test_the_engines_agree_on_moving_rows(seed, a_amp, omega, speed, law, backend, kind):
    """Whole episodes with the geometry moving: the same statuses on both engines, u to 1e-12 relative on the
    analytic backend and to the solver's tolerance on the QP."""
    c0 = np.array([0.25, 0.01, 0.0])
    v0 = np.array([-speed, 0, 0])

    def make():
        return None if backend == "analytic" else sf.backend("qp:daqp", u_min=-10.0, u_max=10.0, slack_penalty=1e6)
    path = sinusoid(c0, v0, a_amp, omega)
    _, Sa, Ua = _approach(law, make(), "numpy", path, steps=300, cons_kind=kind)
    _, Sb, Ub = _approach(law, make(), "compiled", path, steps=300, cons_kind=kind)
    assert Sa == Sb
    tol = 1e-12 if backend == "analytic" else 1e-7
    np.testing.assert_allclose(Ub, Ua, rtol=tol, atol=tol)


# --- braking on the relative acceleration -----------------------------------------------------------------------


def test_the_construction_check_counts_the_geometrys_acceleration():
    """gamma = -2 with bounds of 3 m/s^2: fine for a still plane, refused for one accelerating at 1.5 m/s^2
    towards the robot (the braking relative to it is 1.5)."""
    qp = sf.backend("qp:daqp", u_min=-3.0, u_max=3.0)
    sf.SafetyFilter([sf.HalfSpace([1, 0, 0], 0.5, -2.0, velocity=0.0)], dt=T, backend=qp)
    with pytest.raises(sf.ConfigurationError, match=re.escape("halfspace.plane: gamma = -2, the bounds allow "
                                                              "braking down to -1.5")):
        sf.SafetyFilter([sf.HalfSpace([1, 0, 0], 0.5, -2.0, acceleration=-1.5)], dt=T,
                        backend=sf.backend("qp:daqp", u_min=-3.0, u_max=3.0))


@pytest.mark.parametrize("engine", ["numpy", pytest.param("compiled", marks=needs_core)])
def test_an_update_that_leaves_a_row_short_is_in_every_steps_detail(engine):
    """After update() gives a plane an acceleration the bounds cannot brake at gamma, the next steps (also ok
    ones) name the row in their detail; an update back within reach clears it."""
    hs = sf.HalfSpace([1, 0, 0], 0.5, -2.0, velocity=0.0, name="wall")
    filt = sf.SafetyFilter([hs], dt=T, backend=sf.backend("qp:daqp", u_min=-3.0, u_max=3.0), engine=engine)
    state = sf.CartesianState(position=np.zeros(3))
    assert filt.step(state, np.zeros(6)).detail is None
    hs.update(acceleration=-1.5)
    for _ in range(2):
        res = filt.step(state, np.zeros(6))
        assert res.status == "ok"
        assert "wall.plane: gamma = -2, the bounds brake down to -1.5 relative to the geometry" in res.detail
    hs.update(acceleration=-0.5)
    assert filt.step(state, np.zeros(6)).detail is None


def test_braking_capacity_is_on_the_relative_acceleration():
    """braking_capacity of a keep-out sphere accelerating towards the frame: less by the component of its
    acceleration along the normal (z = n . (a - a_c) + curvature)."""
    s = sphere()
    filt = sf.SafetyFilter([s], dt=T, backend=sf.backend("qp:daqp", u_min=-3.0, u_max=3.0))
    state = sf.CartesianState(position=[0.1, 0, 0])
    before = sf.braking_capacity(filt, state).capacity[0]
    s.update(acceleration=[-1.0, 0, 0])  # towards the frame (at -x of the centre)
    after = sf.braking_capacity(filt, state).capacity[0]
    assert before == pytest.approx(-3.0)
    assert after == pytest.approx(-2.0)
    assert math.isfinite(after)


@pytest.mark.parametrize("make", [lambda **kw: sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=-1.0, **kw),
                                  lambda **kw: sf.HalfSpace([0, 0, 1], 1.0, gamma=-1.0, **kw)])
def test_the_advice_of_the_still_acceleration_error_works(make):
    """The error for an acceleration on geometry built still says how to build it: doing so is accepted."""
    still = make()
    with pytest.raises(sf.ConfigurationError, match=r"build it with velocity=(\S+)") as err:
        still.update(acceleration=[1.0, 0, 0] if isinstance(still, sf.CartesianBox) else 1.0)
    advice = err.value.args[0].split("build it with velocity=")[1].split(" (or")[0]
    moving = make(velocity=ast.literal_eval(advice))  # the advice, as written in the message
    moving.update(acceleration=[1.0, 0, 0] if isinstance(moving, sf.CartesianBox) else 1.0)
    assert moving.moving
