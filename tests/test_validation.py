"""Bad input is refused with a message naming the parameter."""

import numpy as np
import pytest

import safetyfilter as sf


@pytest.mark.parametrize("make, match", [
    (lambda: sf.CartesianBox([0.8, 0, 0], [0.7, 1, 1], gamma=-1.0), "lower > upper on axis x"),
    (lambda: sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=0.0), "gamma must be < 0"),
    (lambda: sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=1.0), "gamma must be < 0"),
    (lambda: sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=np.nan), "gamma contains NaN"),
    (lambda: sf.CartesianBox([0, 0, np.nan], [1, 1, 1], gamma=-1.0), "lower contains NaN"),
    (lambda: sf.CartesianBox([0, 0], [1, 1, 1], gamma=-1.0), r"lower must have shape \(3,\)"),
    (lambda: sf.CartesianBox([-np.inf] * 3, [np.inf] * 3, gamma=-1.0), "no rows"),
    (lambda: sf.CartesianBox([0, 0, 0], [1, 1, 1], gamma=[-1.0, -2.0]), "gamma must be a scalar or have shape"),
    (lambda: sf.HalfSpace([0, 0, 0], 1.0, gamma=-1.0),
     r"normal rows \[0\] cannot be normalized: it is zero or too small"),
    (lambda: sf.HalfSpace([[1, 0, 0], [0, 1, 0]], [1.0, 2.0, 3.0], gamma=-1.0), "offset"),
    (lambda: sf.HalfSpace([1, 0, np.inf], 1.0, gamma=-1.0), "normal"),
    (lambda: sf.Sphere([0, 0, 0], -1.0, gamma=-1.0), "radius must be > 0"),
    (lambda: sf.Sphere([0, 0, 0], 1.0, gamma=-1.0, keep="inside"), "keep"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.0, gamma=-1.0), r"max_angle must be in \(0, pi\)"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], np.pi, gamma=-1.0), "max_angle"),
    (lambda: sf.OrientationCone([0, 0, 0], [0, 1, 0], 0.1, gamma=-1.0), "axis must be a non-zero"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=-0.0), "gamma"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=[-1.0, -2.0]), r"gamma must be a scalar or have "
                                                                                 r"shape \(1,\)"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=-1.0, through_axis="yes"), "through_axis must be"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=-1.0, axis_zone=0.06), r"axis_zone must be in \(0, "
                                                                                        r"max_angle / 2\]"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=-1.0, axis_zone=0.0), "axis_zone"),
    (lambda: sf.OrientationCone([0, 1, 0], [0, 1, 0], 0.1, gamma=-1.0, through_axis=False, axis_zone=0.02),
     "axis_zone applies to through_axis=True only"),
    (lambda: sf.CartesianState([0, 0, 0], [1, 0, 0, 0.01]), "unit quaternion"),
    (lambda: sf.CartesianState([0, 0, 0], [2, 0, 0, 0]), "unit quaternion"),
    (lambda: sf.CartesianState([0, 0, np.inf]), "position contains NaN or inf"),
    (lambda: sf.CartesianState([0, 0, 0], velocity=[0, 0]), "velocity must have shape"),
    (lambda: sf.CartesianState([0, 0, 0], angular_velocity=[0, np.nan, 0]), "angular_velocity"),
    (lambda: sf.CartesianSystem(dt=-1e-3), "dt"),
    (lambda: sf.DiscreteInvarianceLaw(dt=0.0), "dt"),
    (lambda: sf.DiscreteInvarianceLaw(dt=1e-3, gamma_min=1.0), "gamma_min"),
])
def test_refused_with_a_message_naming_the_parameter(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_quaternion_within_tolerance_is_renormalized():
    q = np.array([1.0 + 5e-7, 0, 0, 0])
    state = sf.CartesianState([0, 0, 0], q)
    assert np.linalg.norm(state.quaternion) == pytest.approx(1.0, abs=1e-15)
