"""``h`` of a constraint set along a whole recorded Cartesian trajectory, vectorized over time.

The simulation evaluates the rows on the *desired* state inside its loop (the filter needs them); on the
*actual* state it needs only ``h``, after the run. Each constraint evaluates itself over all poses
(:meth:`~safetyfilter.Constraint.values_along`): the rows the library defines on the Cartesian system in a few array
operations, other rows with one :meth:`Constraint.value` call per pose. On a manipulator
(:func:`h_along_joint_states`) the frame's poses and the body spheres' centres come from one forward-kinematics
pass per state, and the joint-limit rows read the recorded ``q`` and ``v`` directly.
"""

from __future__ import annotations

from collections.abc import Callable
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


def joint_rows_along(constraints: ConstraintSet) -> bool:
    """Whether :func:`h_along_joint_states` takes this set: its joint-space constraints are the library's joint
    limits and body rows (:class:`~safetyfilter.ArmClearance`, :class:`~safetyfilter.SelfClearance`: functions
    of ``q`` and the obstacles), and each task-space one has its own vectorized ``values_along`` (a function of
    the frame pose alone). Any other constraint may read more of a manipulator's kinematics (``q``, the twist):
    such a set is evaluated state by state."""
    from .base import Constraint
    from .body import _BodyRows
    from .joint import JointBounds

    return (all(isinstance(con, (JointBounds, _BodyRows)) for con in constraints.joint)
            and all(type(con).values_along is not Constraint.values_along for con in constraints.task))


def h_along_joint_states(constraints: ConstraintSet, robot, q: np.ndarray, v: np.ndarray,
                         before_state: Callable[[int], object] | None = None) -> np.ndarray:
    """``h`` (N, m) of every row at the joint states ``q`` (N, nq), ``v`` (N, nv) of a manipulator (a set that
    :func:`joint_rows_along` takes).

    Task-space rows: at the controlled frame's pose from Pinocchio's forward kinematics (placement only: ``h``
    needs no Jacobian), through :meth:`~safetyfilter.Constraint.values_along`; joint limits: ``+-q_i`` or ``+-v_i``
    minus the bound, as at one state; body rows: at the sphere centres of one forward-kinematics pass per state
    and body (:meth:`~safetyfilter.BodySpheres.positions`), bit for bit the numpy engine's ``h`` of a step at
    that state (:meth:`~safetyfilter.ArmClearance.value_at`).

    ``before_state(k)``, if given, moves the geometry to state ``k``'s (e.g. a simulation's moving obstacles,
    at the step's time): the rows that read geometry (task-space and body rows) are then evaluated state by
    state after it (kinematics still computed for all states at once), the joint limits along all states.
    """
    n = q.shape[0]
    out = np.empty((n, constraints.size))
    task = _frame_poses(robot, q) if constraints.task else None
    body = _body_positions(constraints, q)
    geometric = [(con, constraints.rows_of(con)) for con in (*constraints.task, *body)]
    if before_state is None:
        for con, rows in geometric:
            out[:, rows] = _values(con, task, body, slice(None))
    else:
        for k in range(n):
            before_state(k)
            for con, rows in geometric:
                out[k, rows] = _values(con, task, body, slice(k, k + 1))[0]
    for con in constraints.joint:
        if con not in body:
            out[:, constraints.rows_of(con)] = con._values_along(q if con.symbol == "q" else v)
    return out


def _frame_poses(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controlled frame's positions (N, 3) and quaternions ``(w, x, y, z)`` (N, 4) at the configurations."""
    import pinocchio as pin

    model, fid = robot.model, robot.frame_id
    data = model.createData()
    xyzq = np.empty((q.shape[0], 7))  # x, y, z, qx, qy, qz, qw (Pinocchio's order)
    for k in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[k])
        xyzq[k] = pin.SE3ToXYZQUAT(pin.updateFramePlacement(model, data, fid))
    return xyzq[:, :3], xyzq[:, [6, 3, 4, 5]]


def _body_positions(constraints: ConstraintSet, q: np.ndarray) -> dict:
    """Per body row constraint, the sphere centres (N, n, 3) of its body: one pass per distinct body."""
    from .body import _BodyRows

    by_body: dict[int, np.ndarray] = {}
    out = {}
    for con in constraints.joint:
        if isinstance(con, _BodyRows):
            key = id(con.body)
            if key not in by_body:
                by_body[key] = con.body.positions(q)
            out[con] = by_body[key]
    return out


def _values(con, task, body: dict, at: slice) -> np.ndarray:
    if con in body:
        return con._values(body[con][at])
    positions, quaternions = task
    return con.values_along(positions[at], quaternions[at])
