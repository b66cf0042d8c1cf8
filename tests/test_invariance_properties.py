"""The set holds for the whole set (coupled rows) and is regained from outside (recovery): property tests.

Every test drives the public filter in a closed loop on the Cartesian system (explicit Euler, T = 1 ms) from
states and pushes that hypothesis draws.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import safetyfilter as sf

T = 1e-3
HELD = (sf.Status.OK, sf.Status.CORRECTED)
PROPERTY = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


vectors = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.2)


@st.composite
def polytopes(draw):
    """2-8 half-spaces with the origin inside, gamma -5..-30 each."""
    k = draw(st.integers(2, 8))
    normals = np.array([unit(draw(vectors)) for _ in range(k)])
    offsets = np.array([draw(st.floats(0.03, 0.4)) for _ in range(k)])
    gammas = np.array([draw(st.floats(-30, -5)) for _ in range(k)])
    return normals, offsets, gammas


def push_sequence(seed, steps, magnitude):
    """A person-like push: a direction held for 0.2-0.5 s, its magnitude, plus noise (m/s^2)."""
    rng = np.random.default_rng(seed)
    out, k = np.zeros((steps, 3)), 0
    while k < steps:
        n = int(rng.integers(200, 500))
        out[k:k + n] = unit(rng.normal(size=3)) * magnitude * rng.uniform(0.3, 1.0)
        k += n
    return out + rng.normal(scale=0.1 * magnitude, size=(steps, 3))


def closed_loop(filt, state, pushes, damping=2.0):
    """Run the filter against the pushes; yields (result, state after the step)."""
    for push in pushes:
        u_nom = np.concatenate([push - damping * state.velocity, np.zeros(3)])
        res = filt.step(state, u_nom)
        filt.system.step(state, res.u, out=state)
        yield res, state


EXACT_LAWS = ["discrete", "ecbf", "dcbf"]
"""The laws whose set is invariant for the sampled system on linear rows (the discrete kernel, the CBF sets)."""


@pytest.mark.slow
@pytest.mark.parametrize("law", EXACT_LAWS)
@PROPERTY
@given(polytopes(), vectors, st.floats(0, 1.0), st.floats(10, 100), st.integers(0, 2**32 - 1))
def test_discrete_law_with_a_qp_never_leaves_a_convex_polytope(law, poly, vdir, speed, magnitude, seed):
    """Coupled rows: with the discrete law (and the CBF laws) and qp:daqp, linear rows never penetrate while
    the QP is feasible."""
    normals, offsets, gammas = poly
    v0 = unit(vdir) * speed
    # start at the origin, inside every row's set phi <= 0 (the discrete kernel h + D(hdot) <= 0, the CBF set)
    hdot0 = normals @ v0
    law_obj = sf.make_law(law, dt=T)
    assume(np.all(law_obj.evaluate(-offsets, hdot0, np.zeros_like(offsets), gammas).phi <= 0))
    cons = [sf.HalfSpace(n, d, g, name=f"p{i}") for i, (n, d, g) in enumerate(zip(normals, offsets, gammas,
                                                                                  strict=True))]
    filt = sf.SafetyFilter(cons, law=law_obj, backend=sf.backend("qp:daqp"),
                           system=sf.CartesianSystem(dt=T))
    state = sf.CartesianState(np.zeros(3), velocity=v0)
    for res, after in closed_loop(filt, state, push_sequence(seed, 800, magnitude)):
        if res.status not in HELD:
            break  # infeasible (an acute corner the rows cannot all brake in): the claim is void from here
        h = normals @ after.position - offsets
        assert h.max() <= 1e-9, (h.max(), res.status)


@pytest.mark.slow
@pytest.mark.parametrize("law", EXACT_LAWS)
@PROPERTY
@given(polytopes(), vectors, st.floats(0, 1.0), st.floats(10, 100), st.integers(0, 2**32 - 1))
def test_analytic_backend_penetrates_only_after_saying_overconstrained(law, poly, vdir, speed, magnitude, seed):
    """The closed form with the active-set loop: a penetration follows a step that said it could not hold
    (``overconstrained``, or ``inaccurate``: nearly parallel rows, e.g. normals 1e-5 apart, make (14) lose digits,
    and the filter measures the returned command missing a bound by a few 1e-6)."""
    normals, offsets, gammas = poly
    v0 = unit(vdir) * speed
    law_obj = sf.make_law(law, dt=T)
    assume(np.all(law_obj.evaluate(-offsets, normals @ v0, np.zeros_like(offsets), gammas).phi <= 0))
    cons = [sf.HalfSpace(normals, offsets, gammas, name="poly")]
    filt = sf.SafetyFilter(cons, law=law_obj, backend=sf.AnalyticBackend(),
                           system=sf.CartesianSystem(dt=T))
    state = sf.CartesianState(np.zeros(3), velocity=v0)
    for res, after in closed_loop(filt, state, push_sequence(seed, 800, magnitude)):
        if res.status not in HELD:
            assert res.status in (sf.Status.OVERCONSTRAINED, sf.Status.INACCURATE) and res.detail
            break
        assert (normals @ after.position - offsets).max() <= 1e-9


BOX_LOWER, BOX_UPPER = np.array([0.5, -0.2, -0.6]), np.array([0.7, 0.2, -0.3])
RECOVERY_TIME = 3.0
"""Seconds within which a box state up to 1 m outside, moving outward at up to 5 m/s, is admissible again
(the conventional law's last millimetres take up to 2 s: see InvarianceLaw)."""


def box_rows(p):
    return np.concatenate([BOX_LOWER - p, p - BOX_UPPER])


@pytest.mark.slow
@pytest.mark.parametrize("law", ["conventional", "reduced", *EXACT_LAWS])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(vectors, st.floats(0.01, 1.0), vectors, st.floats(0, 5.0), vectors, st.floats(0, 20.0))
def test_recovery_from_outside_a_box_holds_the_held_rows_and_comes_back(law, pdir, depth, vdir, speed, fdir, push):
    """From up to 1 m outside, moving at up to 5 m/s, pushed at up to 20 m/s^2: the rows that held stay within
    the law's Euler bound, the state is admissible again within RECOVERY_TIME, and until then every step says
    recovering (or a failure)."""
    centre = (BOX_LOWER + BOX_UPPER) / 2
    # a point `depth` beyond the box surface along a random ray from the centre
    d = unit(pdir)
    half = (BOX_UPPER - BOX_LOWER) / 2
    t_exit = np.min(np.where(np.abs(d) > 1e-12, half / np.maximum(np.abs(d), 1e-12), np.inf))
    p0 = centre + d * (t_exit + depth)
    v0 = unit(vdir) * speed
    box = sf.CartesianBox(BOX_LOWER, BOX_UPPER, gamma=-18.0)
    cset = sf.ConstraintSet([box])
    h0 = box_rows(p0)
    hdot0 = np.concatenate([-v0, v0])
    law_obj = sf.make_law(law, dt=T)
    phi0 = law_obj.evaluate(h0, hdot0, np.zeros(6), cset.gamma).phi
    held = (h0 <= 0) & (phi0 <= 0)  # the rows the promise covers: inside their law's kernel at the start
    filt = sf.SafetyFilter(cset, law=law_obj, backend=sf.backend("qp:daqp"), system=sf.CartesianSystem(dt=T))
    state = sf.CartesianState(p0, velocity=v0)
    pushes = np.tile(unit(fdir) * push, (int(RECOVERY_TIME / T), 1))
    hs, hdots, zs, admissible_at = [], [], [], None
    for k, (res, after) in enumerate(closed_loop(filt, state, pushes, damping=0.0)):
        if admissible_at is None:
            assert res.status in (sf.Status.RECOVERING, sf.Status.OVERCONSTRAINED, sf.Status.FALLBACK), res.status
            assert res.status != sf.Status.RECOVERING or np.asarray(res.h).max() > 0
        hs.append(res.h.copy())
        hdots.append(res.hdot.copy())
        zs.append(np.concatenate([-res.u[:3], res.u[:3]]))  # the box rows' realized pseudo input
        if admissible_at is None and box_rows(after.position).max() <= 1e-9:
            admissible_at = (k + 1) * T
    assert admissible_at is not None, f"still outside after {RECOVERY_TIME} s: {box_rows(state.position).max()}"
    H, Hd, Z = np.array(hs), np.array(hdots), np.array(zs)
    bound = sf.metrics.penetration_bound(H, Hd, Z, cset.gamma, T)
    worst = H.max(axis=0)
    if law in EXACT_LAWS:
        bound = np.full(6, 1e-9)  # exact for linear rows
    assert np.all(worst[held] <= bound[held] + 1e-12), (worst[held], bound[held])


@pytest.mark.slow
def test_the_issues_recovery_example_before_and_after():
    """1 m past x_max of the seed's box, moving outward at 5 m/s, pushed outward: every law is back inside
    and the opposite face (13 cm away) holds within the law's band."""
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    for law in ("conventional", "reduced", *EXACT_LAWS):
        filt = sf.SafetyFilter([box], law=sf.make_law(law, dt=T), backend=sf.backend("qp:daqp"),
                               system=sf.CartesianSystem(dt=T))
        state = sf.CartesianState([1.70, 0, 0], velocity=[5.0, 0, 0])
        first_in, opposite = None, 0.0
        for k, (_, after) in enumerate(closed_loop(filt, state, np.tile([5.0, 0, 0], (3000, 1)), damping=0.0)):
            opposite = max(opposite, 0.57 - after.position[0])
            if first_in is None and 0.57 <= after.position[0] <= 0.70 + 1e-9:
                first_in = (k + 1) * T
        assert first_in is not None and first_in < 1.0, law
        assert opposite < {"conventional": 5e-3, "reduced": 1e-4}.get(law, 1e-12), (law, opposite)


def test_conventional_law_outside_within_its_band_is_eq_13_unless_stalled():
    """The recovery rule leaves (13) as printed within 100 T^2 |gamma| of the boundary, unless the row has
    stalled there (returning slower than h / 2 s)."""
    law = sf.InvarianceLaw()
    kernel = law.bind([-18.0], [2], dt=T)
    depth = 100 * T * T * 18.0
    for h, hdot in ((0.5 * depth, -1e-3), (0.5 * depth, -1e-17), (2 * depth, -1e-3),
                    (2 * depth, -math.sqrt(2 * 18 * 2 * depth) - 1e-3)):
        out = kernel.evaluate(np.array([h]), np.array([hdot]), np.array([5.0]))
        brake_back = hdot > (-math.sqrt(2 * 18 * h) if h > depth else -h / 2.0)
        assert out.zhat[0] == (-18.0 if brake_back else 0.0)
    seed = sf.InvarianceLaw(recovery=False).bind([-18.0], [2], dt=T)
    assert seed.evaluate(np.array([0.5]), np.array([-1e-3]), np.array([5.0])).zhat[0] == 0.0


def quat_about(axis, angle):
    axis = unit(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


CONE_RECOVERY_TIME = 1.5
"""Seconds within which an orientation up to 180 deg off a 9 deg cone, turning at up to 2 rad/s and twisted
outward at up to 5 rad/s^2, is admissible again (measured worst: 0.84 s from 180 deg)."""


@pytest.mark.slow
@pytest.mark.parametrize("law", ["conventional", "reduced", "discrete"])
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(vectors, st.floats(0.2, math.pi), st.floats(-2.0, 2.0), st.floats(0, 5.0))
def test_recovery_from_any_cone_angle(law, tilt_axis, angle, spin, push):
    """From up to 180 deg off the cone's axis, turning in the tilt plane at up to 2 rad/s either way: admissible
    again within CONE_RECOVERY_TIME, recovering until then, and the far-side row (which holds) never violated.
    (A spin with a component across the tilt plane is not covered: see OrientationCone, tangential speed.)"""
    e = np.array([0.0, 1.0, 0.0])
    axis = np.cross(e, unit(tilt_axis))
    assume(np.linalg.norm(axis) > 0.2)  # a tilt away from the axis, not a turn about it
    axis = unit(axis)
    cone = sf.OrientationCone(e, e, math.radians(9.0), gamma=-12.0)
    filt = sf.SafetyFilter([cone], law=sf.make_law(law, dt=T), backend=sf.backend("qp:daqp"),
                           system=sf.CartesianSystem(dt=T))
    state = sf.CartesianState(np.zeros(3), quaternion=quat_about(axis, angle), angular_velocity=axis * spin)
    twist = unit(axis) * push  # an outward twist, held
    admissible_at = None
    for k in range(int(CONE_RECOVERY_TIME / T)):
        res = filt.step(state, np.concatenate([np.zeros(3), twist]))
        if admissible_at is None:
            assert res.status in (sf.Status.RECOVERING, sf.Status.FALLBACK, sf.Status.INACCURATE), res.status
            assert res.detail
        assert res.h[1] <= 1e-9  # the far side held
        filt.system.step(state, res.u, out=state)
        if admissible_at is None and cone.value(np.zeros(3), state.rotation)[0] <= 1e-9:
            admissible_at = (k + 1) * T
    assert admissible_at is not None, np.degrees(cone.angle(state.rotation))
