"""``h`` of a constraint set along a whole recorded Cartesian trajectory, vectorized over time.

The simulation evaluates the rows on the *desired* state inside its loop (the filter needs them); on the
*actual* state it needs only ``h``, after the run. Each constraint evaluates itself over all poses
(:meth:`~safetyfilter.Constraint.values_along`): the rows the library defines on the Cartesian system in a few array
operations, other rows with one :meth:`Constraint.value` call per pose.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigurationError

if TYPE_CHECKING:
    from .set import ConstraintSet


def rotate_batch(quaternions: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``R(q_k) e`` for unit quaternions ``(w, x, y, z)`` (N, 4): (N, 3)."""
    w, u = quaternions[:, :1], quaternions[:, 1:]
    t = 2.0 * np.cross(u, np.broadcast_to(e, u.shape))
    return e + w * t + np.cross(u, t)


def h_along(constraints: ConstraintSet, positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """``h`` (N, m) of every row of a task-space set at the poses ``positions`` (N, 3), ``quaternions`` (N, 4)."""
    if constraints.joint:
        raise ConfigurationError("joint-space rows need the joint state; evaluate them with the system's kinematics")
    out = np.empty((np.shape(positions)[0], constraints.size))
    for con in constraints:
        out[:, constraints.rows_of(con)] = con.values_along(positions, quaternions)
    return out
