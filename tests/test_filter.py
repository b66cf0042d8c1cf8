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
