import numpy as np
import pytest

import safetyfilter as sf


def paper_set():
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0)
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    return sf.ConstraintSet([box, cone])


def test_quickstart_corrects_a_fast_approach():
    filt = sf.SafetyFilter(paper_set(), law=sf.ChatteringReduction(dt=1e-3), backend=sf.AnalyticBackend())
    state = sf.CartesianState([0.69, 0.2, -0.4], [1, 0, 0, 0], [0.8, 0, 0], [0, 0, 0])
    res = filt.step(state, np.zeros(6))
    assert res.status == sf.Status.CORRECTED and res.ok
    np.testing.assert_array_equal(res.active, [False, True, False, False])  # x_min, x_max, cone.angle, cone.far
    assert res.u[0] < -18.0  # brakes at least as hard as gamma
    np.testing.assert_allclose(res.u[1:], 0.0)
    assert res.z_law[1] == pytest.approx(res.u[0]) and res.solve_time >= 0


def test_each_result_is_the_callers_and_copy_keeps_it():
    filt = sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw())
    s1 = sf.CartesianState([0.69, 0, 0], velocity=[0.8, 0, 0])
    s2 = sf.CartesianState([0.6, 0, 0])
    r1 = filt.step(s1, np.zeros(6))
    kept = r1.copy()
    r2 = filt.step(s2, np.zeros(6))
    assert r1 is not r2 and r1.status == kept.status == sf.Status.CORRECTED and r2.status == sf.Status.OK
    assert r1.u[0] == kept.u[0] < 0 and r2.u[0] == 0


def test_law_dt_must_match_the_system_step():
    with pytest.raises(ValueError, match="dt"):
        sf.SafetyFilter(paper_set(), law=sf.ChatteringReduction(dt=1e-3), system=sf.CartesianSystem(dt=2e-3))
    sf.SafetyFilter(paper_set(), law=sf.ChatteringReduction(dt=1e-3), system=sf.CartesianSystem(dt=1e-3))


def test_gamma_min_above_row_gamma_is_refused_at_construction():
    with pytest.raises(ValueError, match="gamma_min"):
        sf.SafetyFilter(paper_set(), law=sf.ChatteringReduction(dt=1e-3, gamma_min=-15.0))


@pytest.mark.parametrize("u_nom, match", [
    (np.zeros(5), "shape"), (np.zeros((6, 1)), "shape"), (0.0, "shape"),
    (np.array([0, 0, np.nan, 0, 0, 0]), "NaN"), (np.array([np.inf, 0, 0, 0, 0, 0]), "NaN or inf"),
])
@pytest.mark.filterwarnings("ignore:invalid value encountered")
def test_bad_nominal_commands_are_refused(u_nom, match):
    filt = sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw())
    with pytest.raises(ValueError, match=match):
        filt.step(sf.CartesianState([0.6, 0, 0]), u_nom)


def test_state_gone_bad_is_refused():
    filt = sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw())
    state = sf.CartesianState([0.6, 0, 0])
    state.position[0] = np.nan
    with pytest.raises(ValueError, match=r"NaN or inf on the rows \['box.x_min', 'box.x_max'\]"):
        filt.step(state, np.zeros(6))
    with pytest.raises(TypeError, match="CartesianState"):
        filt.step(np.zeros(13), np.zeros(6))


def test_wrong_law_or_backend_types():
    with pytest.raises(TypeError, match="law"):
        sf.SafetyFilter(paper_set(), law="reduced")
    with pytest.raises(TypeError, match="backend"):
        sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw(), backend="qp:daqp")


# --- the default: SafetyFilter(constraints, dt=T) -------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

periods = st.floats(1e-4, 1e-2)
states = st.tuples(st.floats(0.58, 0.70), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-20.0, 20.0))


@settings(max_examples=40, deadline=None)
@given(dt=periods, state=states)
def test_a_period_builds_the_recommended_law_and_a_system_at_that_period(dt, state):
    x, v, w, u0 = state
    filt = sf.SafetyFilter(paper_set(), dt=dt)
    assert type(filt.law) is sf.DiscreteInvarianceLaw and filt.law.dt == dt
    assert type(filt.system) is sf.CartesianSystem and filt.system.dt == dt and filt.dt == dt
    assert type(filt.backend) is sf.AnalyticBackend
    s = sf.CartesianState([x, 0.2, -0.4], velocity=[v, 0, 0], angular_velocity=[0, 0, w])
    u_nom = np.array([u0, 0, 0, 0, 0, u0])
    res = filt.step(s, u_nom)
    ref = sf.SafetyFilter(paper_set(), law=sf.DiscreteInvarianceLaw(dt), system=sf.CartesianSystem(dt=dt))
    expected = ref.step(s, u_nom)
    np.testing.assert_array_equal(res.u, expected.u)
    assert res.status == expected.status
    nxt = filt.system.step(s, res.u)  # the system integrates at dt: no "dt must be given"
    np.testing.assert_allclose(nxt.position, s.position + dt * s.velocity, rtol=0, atol=1e-15)


@pytest.mark.parametrize("kwargs", [{}, {"system": sf.CartesianSystem()}, {"backend": sf.AnalyticBackend()}])
def test_without_a_period_construction_says_to_pass_dt(kwargs):
    with pytest.raises(sf.ConfigurationError, match=r"pass dt= \(the control period") as info:
        sf.SafetyFilter(paper_set(), **kwargs)
    assert "law=sf.InvarianceLaw()" in str(info.value)  # and how to get the seed's (13) instead


def test_the_seeds_law_needs_no_period_and_a_law_or_system_gives_one():
    assert sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw()).dt is None
    assert sf.SafetyFilter(paper_set(), law=sf.InvarianceLaw(), dt=2e-3).system.dt == 2e-3
    filt = sf.SafetyFilter(paper_set(), system=sf.CartesianSystem(dt=2e-3))
    assert type(filt.law) is sf.DiscreteInvarianceLaw and filt.law.dt == 2e-3
    assert sf.SafetyFilter(paper_set(), law=sf.ChatteringReduction(dt=2e-3)).system.dt == 2e-3


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"dt": 1e-3, "law": sf.DiscreteInvarianceLaw(2e-3)}, r"law's dt \(0.002 s\) differs from the dt given"),
    ({"dt": 1e-3, "system": sf.CartesianSystem(dt=2e-3)}, r"system's dt \(0.002 s\) differs from the dt given"),
    ({"dt": 1e-3, "system": sf.CartesianSystem()}, "the system has no dt"),
    ({"dt": 0.0}, "dt must be a finite number > 0"),
    ({"dt": True}, "dt must be a finite number > 0"),
])
def test_a_period_that_disagrees_is_refused(kwargs, match):
    with pytest.raises(sf.ConfigurationError, match=match):
        sf.SafetyFilter(paper_set(), **kwargs)


def test_a_filter_built_from_a_period_survives_copies():
    import copy
    import pickle

    filt = sf.SafetyFilter(paper_set(), dt=1e-3)
    s = sf.CartesianState([0.69, 0.2, -0.4], velocity=[0.8, 0, 0])
    for other in (copy.deepcopy(filt), pickle.loads(pickle.dumps(filt))):
        assert type(other.law) is sf.DiscreteInvarianceLaw and other.law.dt == 1e-3 and other.system.dt == 1e-3
        np.testing.assert_array_equal(other.step(s, np.zeros(6)).u, filt.step(s, np.zeros(6)).u)


# --- recovering: outside the set by more than the row's tolerance -----------------------------------------------

LAWS = [lambda: sf.DiscreteInvarianceLaw(1e-3), lambda: sf.ChatteringReduction(1e-3), lambda: sf.InvarianceLaw(),
        lambda: sf.ExponentialCBF(), lambda: sf.DiscreteCBF(1e-3)]
depths = st.one_of(st.floats(0.0, 0.9e-9), st.floats(1.1e-9, 1e-3), st.sampled_from([5e-10, 2e-9]))


@settings(max_examples=60, deadline=None)
@given(depth=depths, law=st.sampled_from(LAWS), backend=st.sampled_from(["analytic", "qp:daqp"]),
       v=st.floats(-0.5, 0.0))
def test_recovering_means_outside_by_more_than_the_default_tolerance(depth, law, backend, v):
    """1e-9 m on a box face: 5e-10 m past it is on the boundary (round-off), 2e-9 m is outside."""
    filt = sf.SafetyFilter(paper_set(), law=law(), backend=sf.backend(backend), system=sf.CartesianSystem(1e-3))
    s = sf.CartesianState([0.70 + depth, 0.2, -0.4], velocity=[v, 0, 0])
    res = filt.step(s, np.zeros(6))
    outside = res.h[1] > 1e-9
    assert outside == (depth > 1e-9)
    assert (res.status == sf.Status.RECOVERING) == outside, (res.status, res.h[1])
    if outside:
        assert "box.x_max" in res.detail


@settings(max_examples=40, deadline=None)
@given(tol=st.floats(1e-8, 1e-3), frac=st.one_of(st.floats(0.0, 0.9), st.floats(1.1, 10.0)),
       law=st.sampled_from(LAWS[:3]))
def test_a_rows_own_tolerance_decides_recovering(tol, frac, law):
    """``Constraint.violation_tol`` per row: the x_max face at ``tol``, every other row at the default."""
    box = sf.CartesianBox(lower=[0.57, -np.inf, -np.inf], upper=[0.70, np.inf, np.inf], gamma=-18.0,
                          violation_tol=np.array([1e-9, tol]))  # rows x_min, x_max
    cone = sf.OrientationCone(axis=[0, 1, 0], reference=[0, 1, 0], max_angle=np.deg2rad(9.0), gamma=-12.0)
    filt = sf.SafetyFilter([box, cone], law=law(), system=sf.CartesianSystem(1e-3))
    np.testing.assert_array_equal(filt.constraints.violation_tol, [1e-9, tol, 1e-9, 1e-9])
    res = filt.step(sf.CartesianState([0.70 + frac * tol, 0.2, -0.4]), np.zeros(6))
    assert (res.status == sf.Status.RECOVERING) == (res.h[1] > tol), (res.status, res.h[1], tol)


def test_a_function_row_states_its_tolerance_and_bad_ones_are_refused():
    row = sf.FunctionConstraint(lambda p, R: p[0] - 1.0, gamma=-5.0, name="wall", violation_tol=1e-4)
    filt = sf.SafetyFilter(row, dt=1e-3)
    assert filt.step(sf.CartesianState([1.0 + 5e-5, 0, 0]), np.zeros(6)).status != sf.Status.RECOVERING
    assert filt.step(sf.CartesianState([1.0 + 2e-4, 0, 0]), np.zeros(6)).status == sf.Status.RECOVERING
    for bad in (-1e-9, np.nan, np.inf, [1e-9, 1e-9], "1e-9", True):
        with pytest.raises(sf.ConfigurationError, match="violation_tol"):
            sf.FunctionConstraint(lambda p, R: p[0] - 1.0, gamma=-5.0, violation_tol=bad)
    with pytest.raises(sf.ConfigurationError, match=r"box: violation_tol must be a scalar or have shape \(6,\)"):
        sf.CartesianBox(lower=[0.0, 0, 0], upper=[1.0, 1, 1], gamma=-1.0, violation_tol=[1e-9, 1e-9])  # 6 rows
    box = sf.CartesianBox(lower=[0.0, 0, 0], upper=[1.0, 1, 1], gamma=-1.0)
    with pytest.raises(sf.ConfigurationError, match="fixed at construction"):
        box.violation_tol = 1e-6  # a filter built on it has read it already
