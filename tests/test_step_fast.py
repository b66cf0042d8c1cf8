"""The compiled step's one-call path (``step_fast`` in src/core/bindings.cpp): the state's and ``u_nom``'s arrays
read in C++ and an ok/corrected/recovering step's ``out=`` filled there. It must give exactly what the general
path gives (the arrays any other way: lists, views, another byte order or dtype, a state subclass), and leave
nothing behind: no Python work on its steps, no reference cycle that keeps a dropped filter alive.
"""

from __future__ import annotations

import gc
import re
import sys
import weakref

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import safetyfilter as sf
from safetyfilter import engine as engines

pytestmark = pytest.mark.skipif(not engines.available(), reason="the compiled core is not built here")

T = 1e-3
LOWER, UPPER = np.array([0.57, 0.13, -0.5]), np.array([0.7, 0.4, -0.35])
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


class OwnState(sf.CartesianState):
    """A subclass: the one-call path does not take it (the general path does, with its checks)."""

    __slots__ = ()


def make_filter(backend: str) -> sf.SafetyFilter:
    box = sf.CartesianBox(lower=LOWER, upper=UPPER, gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    bounds = {"u_min": -40.0, "u_max": 40.0} if backend == "qp:daqp+bounds" else {}
    be = sf.QPBackend("daqp", **bounds) if backend.startswith("qp:daqp") else sf.AnalyticBackend()
    return sf.SafetyFilter([box, cone], sf.ChatteringReduction(dt=T), be, engine="compiled")


@st.composite
def cases(draw):
    """A state near (on, just outside) one or two faces and the cone's bound, moving at them, and u_nom."""
    f = st.floats(0.0, 1.0)
    p = LOWER + np.array([draw(f) for _ in range(3)]) * (UPPER - LOWER)
    v = np.array([draw(st.floats(-0.5, 0.5)) for _ in range(3)])
    for ax in draw(st.lists(st.integers(0, 2), max_size=2, unique=True)):
        upper, depth = draw(st.booleans()), draw(st.floats(-0.004, 0.002))
        p[ax] = UPPER[ax] + depth if upper else LOWER[ax] - depth
        v[ax] = draw(st.floats(0.05, 0.5)) * (1 if upper else -1)
    phi, angle = draw(st.floats(0.0, 2 * np.pi)), np.deg2rad(9.0) * draw(st.floats(0.0, 1.03))
    tilt = np.array([np.cos(phi), 0.0, np.sin(phi)])
    q = np.array([np.cos(angle / 2), *(np.sin(angle / 2) * tilt)])
    w = tilt * draw(st.floats(-0.5, 0.5))
    u = np.array([draw(st.floats(-5.0, 5.0)) for _ in range(6)])
    return p, q, v, w, u


def strided(a: np.ndarray) -> np.ndarray:
    """The same numbers in a view with a stride of two elements."""
    big = np.zeros(2 * a.size)
    big[::2] = a
    return big[::2]


def other_ways(p, q, v, w, u):
    """The same state and command given in ways the one-call path reads (views) or leaves to the general path."""
    state = sf.CartesianState(p, q, v, w)
    view = sf.CartesianState(p, q, v, w)
    view.position, view.quaternion, view.twist = strided(state.position), strided(state.quaternion), \
        strided(state.twist)  # (the constructor's arrays: its quaternion is renormalized)
    return [(view, strided(u)), (state, u.tolist()), (state, u.astype(">f8")), (state, u.astype(np.float32)),
            (OwnState(p, q, v, w), u)]


def same_result(a: sf.FilterResult, b: sf.FilterResult) -> None:
    assert a.status == b.status and a.detail == b.detail and a.violation == b.violation
    assert a._buf.tobytes() == b._buf.tobytes()  # every array, bit for bit


@pytest.mark.parametrize("backend", ["analytic", "qp:daqp", "qp:daqp+bounds"])
@SETTINGS
@given(case=cases())
def test_the_one_call_step_gives_what_the_general_path_gives(backend, case):
    p, q, v, w, u = case
    if np.float32(u).astype(float).tolist() != u.tolist():
        u = u.astype(np.float32).astype(float)  # (the float32 way must carry the same numbers)
    # every way on a fresh filter (one first step each: no solver warm start between them)
    ref_new = make_filter(backend).step(sf.CartesianState(p, q, v, w), u.copy())  # a new result
    filt = make_filter(backend)
    ref = filt.step(sf.CartesianState(p, q, v, w), u.copy(), out=filt.new_result())  # all in the one call
    same_result(ref_new, ref)
    for state, u_given in other_ways(p, q, v, w, u):
        filt = make_filter(backend)
        res = filt.step(state, u_given, out=filt.new_result())  # (one step on a fresh filter: no warm start)
        same_result(res, ref_new)


@pytest.mark.parametrize("status, position, velocity", [
    ("ok", [0.6, 0.2, -0.4], [0.0, 0.0, 0.0]),
    ("corrected", [0.699, 0.2, -0.4], [0.5, 0.0, 0.0]),
    ("recovering", [0.701, 0.2, -0.4], [0.5, 0.0, 0.0]),
])
def test_an_ok_corrected_or_recovering_step_with_out_runs_no_python_beyond_step(status, position, velocity):
    """The Python functions one step with ``out=`` runs: ``step`` and the compiled engine's entry, nothing else
    (no wrapper, no detail composed: a recovering step's detail is composed when first read)."""
    filt = make_filter("analytic")
    state, u, out = sf.CartesianState(position, velocity=velocity), np.zeros(6), filt.new_result()
    filt.step(state, u, out=out)
    calls = []

    def profile(frame, event, arg):
        if event == "call":
            calls.append(frame.f_code.co_name)

    sys.setprofile(profile)
    try:
        filt.step(state, u, out=out)
    finally:
        sys.setprofile(None)
    assert out.status == status
    assert calls == ["step", "_step_compiled"]
    assert (out.detail is None) == (status != "recovering")  # (composed now, from what the step kept)


def test_a_recovering_step_keeps_its_detail_and_law_flags_as_the_general_path():
    """The one-call path's recovering step: the same pending detail, and the filter's law flags (its
    LawResult) as the general path leaves them."""
    filt, other = make_filter("analytic"), make_filter("analytic")
    state, u = sf.CartesianState([0.701, 0.2, -0.4], velocity=[0.5, 0, 0]), np.ones(6)
    res, ref = filt.step(state, u, out=filt.new_result()), other.step(state, u.tolist(), out=other.new_result())
    assert res.status == "recovering" and res.detail == ref.detail and "outside the set on rows" in res.detail
    for name in ("any_violated", "any_binding", "_bound_ready"):
        assert getattr(filt._kernel.out, name) == getattr(other._kernel.out, name)
    np.testing.assert_array_equal(filt._kernel.out.fill_bound(), other._kernel.out.fill_bound())


def test_a_dropped_compiled_filter_is_freed():
    """The core holds Python objects that hold it (the law's filler): the garbage collector frees them all."""
    filt = make_filter("analytic")
    out = filt.new_result()
    filt.step(sf.CartesianState([0.701, 0.2, -0.4], velocity=[0.5, 0, 0]), np.zeros(6), out=out)
    assert out.status == "recovering"
    refs = weakref.ref(filt), weakref.ref(filt._kernel.out)  # (the core holds the latter: freed with it)
    del filt
    gc.collect()
    assert [r() for r in refs] == [None, None]
    assert out.status == "recovering" and out.u.shape == (6,)  # (the result outlives its filter)


def test_an_unknown_keyword_is_refused_with_the_valid_ones():
    filt = make_filter("analytic")
    with pytest.raises(sf.ConfigurationError, match=r"SafetyFilter\.step takes no option 'outt'; valid options: out, "
                                                   r"state, u_nom"):
        filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.zeros(6), outt=None)
    with pytest.raises(TypeError, match="takes from 3 to 4 positional arguments"):
        filt.step(sf.CartesianState([0.6, 0.2, -0.4]), np.zeros(6), None, None)


class OwnJointState(sf.JointState):
    """A subclass: the general path takes it (the system's validation, then the core)."""

    __slots__ = ()


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from((0.0, 5.0, 40.0)),
       backend=st.sampled_from(("analytic", "qp:daqp")))
def test_the_one_call_step_on_a_manipulator_gives_what_the_general_path_gives(seed, scale, backend):
    """The Panda (the kinematics in the core): a joint state read from its fields, or the general path's ways."""
    robot = sf.Manipulator.panda(dt=T)
    p0, _ = robot.frame_pose(robot.q_home)
    rng = np.random.default_rng(seed)
    q, v = robot.random_configuration(rng, margin=0.05), rng.normal(size=robot.nv)
    u = rng.normal(size=robot.nv) * scale

    def make() -> sf.SafetyFilter:
        box = sf.CartesianBox(p0 + np.array([-0.05, -0.05, -0.05]), p0 + np.array([0.05, 0.05, 0.05]), gamma=-5.0)
        be = sf.QPBackend("daqp") if backend == "qp:daqp" else sf.AnalyticBackend()
        return sf.SafetyFilter([box, *sf.joint_limits(robot)], sf.ChatteringReduction(dt=T), be, system=robot,
                               engine="compiled", check_braking=False)

    filt = make()
    ref = filt.step(robot.state(q=q, v=v), u.copy(), out=filt.new_result())
    view = robot.state(q=q, v=v)
    view.q, view.v = strided(view.q), strided(view.v)
    for state, u_given in ((view, strided(u)), (robot.state(q=q, v=v), u.tolist()), (OwnJointState(q, v), u)):
        other = make()
        same_result(other.step(state, u_given, out=other.new_result()), ref)


NAMED = r"(?:\[|, )([^\s(\[,]+) \(bound"  # the rows a "cannot brake rows [...]" detail names


def bounded_filter(bound: float, engine: str) -> sf.SafetyFilter:
    """The box and cone of ``make_filter`` on ``qp:daqp`` with input bounds ``|u| <= bound`` (below the rows'
    braking at tight bounds: the braking check at construction is off, each step's detail names them)."""
    box = sf.CartesianBox(lower=LOWER, upper=UPPER, gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    return sf.SafetyFilter([box, cone], sf.ChatteringReduction(dt=T), sf.QPBackend("daqp", u_min=-bound, u_max=bound),
                           engine=engine, check_braking=False)


@pytest.mark.parametrize("bound", [2.0, 12.0, 40.0])
@SETTINGS
@given(case=cases())
def test_a_bounded_recovering_step_names_the_rows_out_of_reach_on_every_path(bound, case):
    """With input bounds a recovering step's detail names the rows whose bound is out of their reach (the core
    decides only that none is, ``reach_clear``: then the detail is left pending); with ``out=``, without it, and on
    the numpy engine: the same status and the same detail."""
    p, q, v, w, u = case
    filt = bounded_filter(bound, "compiled")
    res = filt.step(sf.CartesianState(p, q, v, w), u.copy(), out=filt.new_result())
    new = bounded_filter(bound, "compiled").step(sf.CartesianState(p, q, v, w), u.copy())
    ref = bounded_filter(bound, "numpy").step(sf.CartesianState(p, q, v, w), u.copy())
    assert res.status == new.status == ref.status
    assert res.detail == new.detail
    assert (res.detail is None) == (ref.detail is None)
    if ref.detail is not None:
        assert ("cannot brake rows" in res.detail) == ("cannot brake rows" in ref.detail), (res.detail, ref.detail)
        assert re.findall(NAMED, res.detail) == re.findall(NAMED, ref.detail)


@pytest.mark.parametrize("bound, out_of_reach", [(2.0, True), (400.0, False)])
def test_a_bounded_recovering_step_leaves_its_detail_pending_only_with_every_row_in_reach(bound, out_of_reach):
    """Past the box's upper x face, moving out: with bounds of 400 every row can brake (the detail names the rows
    outside, composed when read); with bounds of 2 the x face cannot (its bound, -200, below -2: named)."""
    filt = bounded_filter(bound, "compiled")
    state, out = sf.CartesianState([0.701, 0.2, -0.4], velocity=[0.5, 0.0, 0.0]), filt.new_result()
    res = filt.step(state, np.zeros(6), out=out)
    assert res.status == "recovering"
    assert (res._pending is None) == out_of_reach  # (the core left it pending: nothing composed on the step)
    assert "recovering: outside the set on rows" in res.detail
    assert ("cannot brake rows [box.x_max (bound" in res.detail) == out_of_reach, res.detail
    ref = bounded_filter(bound, "numpy").step(state, np.zeros(6))
    assert res.detail == ref.detail
