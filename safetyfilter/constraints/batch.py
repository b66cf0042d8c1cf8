"""``h`` of a constraint set along a whole recorded Cartesian trajectory, vectorized over time.

The simulation evaluates the rows on the *desired* state inside its loop (the filter needs them); on the
*actual* state it needs only ``h``, after the run. For the rows the library defines on the Cartesian system
that is a few array operations over all steps at once; other rows fall back to one :meth:`Constraint.value`
call per step.
"""

from __future__ import annotations

import numpy as np

from ..rotations import quat_to_matrix
from .cartesian import LinearPositionConstraint, Sphere
from .orientation import OrientationCone
from .set import ConstraintSet


def rotate_batch(quaternions: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``R(q_k) e`` for unit quaternions ``(w, x, y, z)`` (N, 4): (N, 3)."""
    w, u = quaternions[:, :1], quaternions[:, 1:]
    t = 2.0 * np.cross(u, np.broadcast_to(e, u.shape))
    return e + w * t + np.cross(u, t)


def h_along(constraints: ConstraintSet, positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """``h`` (N, m) of every row of a task-space set at the poses ``positions`` (N, 3), ``quaternions`` (N, 4)."""
    if constraints.joint:
        raise ValueError("joint-space rows need the joint state; evaluate them with the system's kinematics")
    n = positions.shape[0]
    out = np.empty((n, constraints.size))
    for con in constraints:
        sl = constraints.rows_of(con)
        if isinstance(con, LinearPositionConstraint):
            out[:, sl] = positions @ con.S.T - con.d
        elif isinstance(con, OrientationCone):
            y = rotate_batch(quaternions, con.axis)
            s = np.linalg.norm(np.cross(con.reference, y), axis=1)
            f = con.regularized(np.arctan2(s, y @ con.reference))
            out[:, sl.start] = f - con.max_angle
            if con.through_axis:  # the far row (see OrientationCone)
                out[:, sl.start + 1] = -f - con.max_angle + 2.0 * con.axis_zone
        elif isinstance(con, Sphere):
            rho = np.linalg.norm(positions[:, None, :] - con.center[None], axis=2)
            out[:, sl] = con._sign * (rho - con.radius)
        else:
            out[:, sl] = np.array([con.value(p, quat_to_matrix(q)) for p, q in zip(positions, quaternions,
                                                                                   strict=True)])
    return out
