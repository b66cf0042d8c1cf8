"""Parameters that change (issue 20, item 4): parameters are fixed at construction, the ECBF's step check on a
system without ``dt``, and the discrete law's ``zhat = +inf`` on inactive rows."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safetyfilter as sf

T = 1e-3
COPIES = {"same": lambda obj: obj, "copy": copy.copy, "deepcopy": copy.deepcopy,
          "pickle": lambda obj: pickle.loads(pickle.dumps(obj))}


def _objects():
    """Every parameter-holding object of the core, with its parameter attributes."""
    box = sf.CartesianBox([-0.5, -0.5, -0.5], [0.5, 0.5, np.inf], gamma=-10.0)
    plane = sf.HalfSpace([[0, 0, 2.0], [1.0, 0, 0]], [0.4, 0.6], gamma=-8.0)
    ball = sf.Sphere([[0, 0, 0], [1, 1, 1]], [0.3, 0.2], gamma=-9.0, keep="out")
    cone = sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.4, gamma=-8.0)
    joints = sf.JointPositionLimits([-1.0, -2.0], [1.0, 2.0], gamma=-5.0)
    rates = sf.JointVelocityLimits([-1.0, -2.0], [1.0, 2.0], gamma=-5.0)
    fn = sf.FunctionConstraint(np.sin, gamma=-3.0, size=3, name="fn")  # a picklable function
    out = [
        (box, ["lower", "upper", "gamma", "relative_degree", "S", "d", "labels", "name", "size"]),
        (plane, ["normal", "offset", "gamma", "S", "d"]),
        (ball, ["center", "radius", "gamma", "keep"]),
        (cone, ["axis", "reference", "max_angle", "gamma", "through_axis", "axis_zone"]),
        (joints, ["lower", "upper", "indices", "label_indices", "gamma"]),
        (rates, ["lower", "upper", "gamma"]),
        (fn, ["function", "gradient", "curvature", "eps", "curvature_eps", "check_gradient", "gamma"]),
        (sf.ConstraintSet([box, plane, ball, cone]), ["gamma", "relative_degree", "labels", "constraints", "task",
                                                      "joint", "size", "task_size"]),
        (sf.InvarianceLaw(), ["recovery"]),
        (sf.ChatteringReduction(T), ["dt", "n", "g", "gamma_min", "variant"]),
        (sf.DiscreteInvarianceLaw(T), ["dt", "gamma_min"]),
        (sf.ExponentialCBF(), ["k0", "k1", "alpha", "p1", "p2"]),
        (sf.DiscreteCBF(T), ["dt", "gamma1", "gamma2"]),
        (sf.AnalyticBackend(), ["rcond"]),
        (sf.QPBackend("daqp", u_min=np.full(6, -5.0), u_max=5.0, weight=np.arange(1.0, 7.0)),
         ["u_min", "u_max", "weight", "mode", "check_tol", "slack_penalty"]),
    ]
    return out


CASES = [(i, name) for i, (_, names) in enumerate(_objects()) for name in names]


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize(("index", "name"), CASES)
def test_a_parameter_cannot_be_rebound_or_written_in_place(how, index, name):
    """Regression: box.upper[0] = 0.6, box.gamma[:] = -2 and constraints.gamma[...] = x were silently ignored."""
    obj = COPIES[how](_objects()[index][0])
    value = getattr(obj, name)
    with pytest.raises(sf.ConfigurationError, match=rf"{name}: parameters are fixed at construction.*new"):
        setattr(obj, name, value)
    with pytest.raises(sf.ConfigurationError, match="fixed at construction"):
        delattr(obj, name)
    if isinstance(value, np.ndarray):
        assert not value.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            value[...] = value
        with pytest.raises(ValueError, match="read-only"):
            value.flat[0] = 0
    assert getattr(obj, name) is value


def test_the_callers_arrays_stay_writeable():
    lower, upper = np.array([-1.0, -1, -1]), np.array([1.0, 1, 1])
    sf.CartesianBox(lower, upper, gamma=np.array([-1.0] * 6))
    lower[0] = -2.0  # the box took a copy; the caller's array is theirs
    assert lower.flags.writeable


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), law=st.sampled_from(sf.LAW_NAMES), how=st.sampled_from(["deepcopy",
                                                                                                  "pickle"]))
def test_copies_of_fixed_parts_behave_as_the_originals(seed, law, how):
    rng = np.random.default_rng(seed)
    parts = _objects()
    cset = sf.ConstraintSet([p for p, _ in parts[:4]])
    filt = sf.SafetyFilter(cset, sf.make_law(law, dt=T), sf.QPBackend("daqp", u_min=-50.0, u_max=50.0),
                           sf.CartesianSystem(dt=T), check_braking=False)
    twin = COPIES[how](filt)
    for con in twin.constraints:
        assert not con.gamma.flags.writeable
    assert not twin.constraints.gamma.flags.writeable and not twin.backend.u_min.flags.writeable
    for _ in range(5):
        state = sf.CartesianState(rng.uniform(-0.5, 0.5, 3), velocity=rng.normal(size=3),
                                  angular_velocity=rng.normal(size=3))
        u_nom = rng.normal(scale=5.0, size=6)
        a, b = filt.step(state, u_nom), twin.step(state, u_nom)
        assert a.status == b.status
        np.testing.assert_array_equal(a.u, b.u)


# --- the exponential CBF on a system without dt ------------------------------------------------------------

def test_an_ecbf_on_a_system_without_dt_is_refused():
    """Regression: poles of -3000 stepped at 1 ms penetrated 1 mm with ok/corrected (the check was skipped)."""
    wall = sf.HalfSpace([1, 0, 0], 0.7, gamma=-18.0)
    law = sf.ExponentialCBF(poles=(-3000.0, -3000.0))
    for system in (None, sf.CartesianSystem()):
        with pytest.raises(sf.ConfigurationError, match=r"'ecbf' law needs the integration step.*dt \* p1 <= 1"):
            sf.SafetyFilter([wall], law, system=system)
    with pytest.raises(sf.ConfigurationError, match=r"p1 = 3000 1/s is too fast for the step dt = 0.001"):
        sf.SafetyFilter([wall], law, system=sf.CartesianSystem(dt=T))
    sf.SafetyFilter([wall], sf.ExponentialCBF(), system=sf.CartesianSystem(dt=T))  # the default poles fit 1 ms
    sf.SafetyFilter([wall], sf.InvarianceLaw())  # the conventional law still runs without a dt


# --- the discrete law's zhat ---------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(0.8, 1.3), st.floats(0.0, 0.8), st.floats(-20.0, 20.0)),
                      min_size=1, max_size=6),
       gamma=st.floats(-30.0, -1.0), law=st.sampled_from(sf.LAW_NAMES), rd=st.sampled_from([[2], [2, 1]]))
def test_zhat_is_inf_on_every_inactive_row_on_every_step(steps, gamma, law, rd):
    """Regression: the discrete law left a finite zhat on an inactive row of an ok step after an idle step
    (h = -0.005, hdot = 0.3: zhat 1.61). States near the stopping distance: ``h = -s hdot^2 / (2 |gamma|)``."""
    m = len(rd)
    kernel = sf.make_law(law, dt=T).bind(np.full(m, gamma), rd, dt=T)
    for s, hdot, z_nom in [(1e6, 0.0, 0.0), *steps]:  # an idle step first
        h = -s * max(hdot * hdot / (-2.0 * gamma), 1e-6)
        res = kernel.evaluate(np.full(m, h), np.full(m, hdot), np.full(m, z_nom))
        assert (res.zhat[~res.active] == np.inf).all()


def test_zhat_is_inf_after_an_idle_step_in_a_filter():
    filt = sf.SafetyFilter([sf.HalfSpace([1, 0, 0], 0.0, gamma=-10.0)], sf.DiscreteInvarianceLaw(T),
                           system=sf.CartesianSystem(dt=T))
    assert filt.step(sf.CartesianState([-1.0, 0, 0]), np.zeros(6)).zhat[0] == np.inf
    res = filt.step(sf.CartesianState([-0.005, 0, 0], velocity=[0.3, 0, 0]), np.zeros(6))
    assert res.status == sf.Status.OK and not res.active[0]
    assert res.zhat[0] == np.inf
