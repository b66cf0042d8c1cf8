"""Every constraint evaluates itself along a trajectory (``Constraint.values_along``): the same ``h`` as one
``value`` call per pose, for random poses including the corners (the cone's axis and its antipode, a pose at a
sphere's centre), and a clear error for poses of the wrong shape."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import safetyfilter as sf
from safetyfilter.rotations import quat_to_matrix

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
unit3 = arrays(float, 3, elements=st.floats(-1.0, 1.0)).filter(lambda v: np.linalg.norm(v) > 0.1)


def quaternion_aligning(axis, target):
    """A unit quaternion turning ``axis`` onto ``target`` (both unit), antipodes included."""
    c = float(axis @ target)
    if c < -1.0 + 1e-12:  # half a turn about any axis orthogonal to ``axis``
        o = np.cross(axis, [1.0, 0.0, 0.0])
        o = o if np.linalg.norm(o) > 1e-6 else np.cross(axis, [0.0, 1.0, 0.0])
        return np.concatenate([[0.0], o / np.linalg.norm(o)])
    q = np.concatenate([[1.0 + c], np.cross(axis, target)])
    return q / np.linalg.norm(q)


@st.composite
def poses(draw, cone=None, centre=None):
    n = draw(st.integers(1, 12))
    P = draw(arrays(float, (n, 3), elements=finite))
    Q = draw(arrays(float, (n, 4), elements=st.floats(-1.0, 1.0))
             .filter(lambda a: (np.linalg.norm(a, axis=1) > 0.1).all()))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    if cone is not None:  # corners of the cone: its axis on the reference and on its antipode
        Q[0] = quaternion_aligning(cone.axis, cone.reference)
        if n > 1:
            Q[1] = quaternion_aligning(cone.axis, -cone.reference)
    if centre is not None:
        P[0] = centre
    return P, Q


def per_pose(con, P, Q):
    return np.array([con.value(p, quat_to_matrix(q)) for p, q in zip(P, Q, strict=True)])


@st.composite
def constraints(draw):
    kind = draw(st.sampled_from(["box", "halfspace", "sphere-in", "sphere-out", "cone", "cone-seed", "function"]))
    if kind == "box":
        lo = draw(arrays(float, 3, elements=st.floats(-2.0, 0.0)))
        return sf.CartesianBox(lo, lo + draw(arrays(float, 3, elements=st.floats(0.01, 2.0))), -18.0), None
    if kind == "halfspace":
        m = draw(st.integers(1, 4))
        N = draw(arrays(float, (m, 3), elements=finite).filter(lambda a: (np.linalg.norm(a, axis=1) > 0.1).all()))
        return sf.HalfSpace(N, draw(arrays(float, m, elements=finite)), -5.0), None
    if kind.startswith("sphere"):
        m = draw(st.integers(1, 3))
        C = draw(arrays(float, (m, 3), elements=finite))
        r = draw(arrays(float, m, elements=st.floats(0.05, 2.0)))
        return sf.Sphere(C, r, -10.0, keep=kind.split("-")[1]), C[0]
    if kind.startswith("cone"):
        cone = sf.OrientationCone(draw(unit3), draw(unit3), draw(st.floats(0.1, 3.0)), -12.0,
                                  through_axis=kind == "cone")
        return cone, None
    return sf.FunctionConstraint(lambda p, R: np.array([p[0] * p[1] - R[0, 0], p @ R[:, 2]]), -5.0, size=2,
                                 name="fn"), None


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_values_along_is_value_at_every_pose(data):
    con, centre = data.draw(constraints())
    P, Q = data.draw(poses(cone=con if isinstance(con, sf.OrientationCone) else None, centre=centre))
    h = con.values_along(P, Q)
    assert h.shape == (P.shape[0], con.size)
    np.testing.assert_allclose(h, per_pose(con, P, Q), atol=1e-9)


@pytest.mark.parametrize(("P", "Q", "match"), [
    (np.zeros((3, 2)), np.tile([1.0, 0, 0, 0], (3, 1)), "positions must have shape"),
    (np.zeros((3, 3)), np.zeros((3, 3)), "quaternions must have shape"),
    (np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), "one length"),
    (np.full((1, 3), np.nan), np.array([[1.0, 0, 0, 0]]), "positions contains NaN"),
])
@pytest.mark.parametrize("con", [sf.CartesianBox([-1, -1, -1], [1, 1, 1], -18.0),
                                 sf.Sphere([0, 0, 0], 1.0, -10.0),
                                 sf.OrientationCone([0, 0, 1], [0, 0, 1], 0.5, -12.0),
                                 sf.FunctionConstraint(lambda p, R: p[0], -5.0, name="fn")])
def test_values_along_refuses_poses_of_the_wrong_shape(con, P, Q, match):
    with pytest.raises(ValueError, match=match):
        con.values_along(P, Q)


def test_values_along_refuses_joint_rows():
    lim = sf.JointPositionLimits([-1.0, -1.0], [1.0, 1.0], -5.0)
    with pytest.raises(ValueError, match="joint state"):
        lim.values_along(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
