"""What a system gives the constraints: the controlled frame's kinematics, mapped to the input space.

A task-space row ``h(p, R)`` has the frame-space gradient ``g`` (``hdot = g . [v, w]``) and the curvature term
``c = d/dt(g) . [v, w]``. With the frame's acceleration ``[a, alpha] = J u + drift`` (``drift = Jdot v``), its
pseudo input (seed eqs. (8)-(9)) is ``z = hddot = (g J) u + (g . drift + c)``, i.e. ``A = g J`` and
``b = g . drift + c``. For the Cartesian system ``J = I`` and ``drift = 0``, so ``A = g`` and ``b = c``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..rotations import quat_to_matrix


class FrameKinematics:
    """Frame quantities one control step needs, computed once and shared by every row.

    ``position`` (3,), ``twist = [v, w]`` (6,, world frame; ``velocity`` and ``angular_velocity`` are views into
    it). The orientation is given by a unit quaternion ``(w, x, y, z)`` or a rotation matrix; ``rotation`` is
    computed from the quaternion on first use in a step, and :meth:`rotate` maps a body vector to the world.
    ``jacobian`` (6 x nu) maps the input to the frame acceleration, ``drift`` is the acceleration at zero
    input (``Jdot v``); ``None`` means identity and zero. ``q``/``qd`` are the joint position and velocity for
    joint-space rows (``None`` on systems without joints).

    Parameters
    ----------
    position : numpy.ndarray, optional
        (3,) frame position; zeros by default.
    rotation : numpy.ndarray, optional
        (3, 3) rotation matrix; the identity when neither it nor ``quaternion`` is given.
    twist : numpy.ndarray, optional
        (6,) ``[v, w]`` in the world frame; zeros by default.
    quaternion : numpy.ndarray, optional
        (4,) unit quaternion ``(w, x, y, z)``; ``rotation`` is computed from it when not given.
    jacobian : numpy.ndarray, optional
        (6, nu): input to frame acceleration; ``None``: the identity.
    drift : numpy.ndarray, optional
        (6,): the frame acceleration at zero input; ``None``: zero.
    q, qd : numpy.ndarray, optional
        (nv,) joint position and velocity; ``None`` on systems without joints.
    model, data : optional
        The ``pinocchio.Model`` and the ``pinocchio.Data`` of this step (joint placements, Jacobians and their
        time variation computed at ``q``, ``qd``); ``None`` on systems without one.
    ahead : float, optional
        How far after the step's time the pose is, in seconds: 0 for the step's own pose; a predictor's poses
        one and two steps ahead set ``T`` and ``2 T``, and rows of moving geometry evaluate the geometry there
        (``c + v t + a t^2 / 2``).

    Attributes
    ----------
    position : numpy.ndarray
        (3,) frame position.
    twist : numpy.ndarray
        (6,) ``[v, w]``.
    quaternion : numpy.ndarray or None
        (4,) orientation, or ``None`` when the pose was given as a matrix.
    quaternion_floats : list of float or None
        The quaternion's entries as floats, when the system has read them this step (``None``: read from
        ``quaternion``); :meth:`set_pose` clears it.
    jacobian : numpy.ndarray or None
        (6, nu), or ``None``: the identity.
    drift : numpy.ndarray or None
        (6,), or ``None``: zero.
    q : numpy.ndarray or None
        (nv,) joint position.
    qd : numpy.ndarray or None
        (nv,) joint velocity.
    model : pinocchio.Model or None
        The robot's model (a manipulator's; ``None`` on the Cartesian system).
    data : pinocchio.Data or None
        The Pinocchio data of this step, private to the workspace that computed it.
    ahead : float
        Seconds after the step's time (0, or ``T`` / ``2 T`` at a predicted pose).

    Notes
    -----
    The arrays are stored as given (not copied or validated): a system builds one per step on its own
    buffers, on the control loop.
    """

    __slots__ = ("_rotation", "ahead", "data", "drift", "jacobian", "model", "position", "q", "qd", "quaternion",
                 "quaternion_floats", "twist")

    def __init__(self, position=None, rotation=None, twist=None, quaternion=None, jacobian=None, drift=None,
                 q=None, qd=None, model=None, data=None, ahead: float = 0.0):
        self.position = np.zeros(3) if position is None else position
        self.twist = np.zeros(6) if twist is None else twist
        self.quaternion = quaternion
        self.quaternion_floats = None
        self._rotation = rotation if rotation is not None or quaternion is not None else np.eye(3)
        self.jacobian, self.drift, self.q, self.qd = jacobian, drift, q, qd
        self.model, self.data = model, data
        self.ahead = float(ahead)

    def set_pose(self, position, quaternion=None, rotation=None) -> None:
        """Set the pose for this step (the rotation matrix is recomputed lazily from a quaternion).

        Parameters
        ----------
        position : numpy.ndarray
            (3,) frame position.
        quaternion : numpy.ndarray, optional
            (4,) unit quaternion ``(w, x, y, z)``.
        rotation : numpy.ndarray, optional
            (3, 3) rotation matrix; give it or ``quaternion``.
        """
        self.position, self.quaternion, self._rotation = position, quaternion, rotation
        self.quaternion_floats = None

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation matrix of the frame (from the quaternion on first use in a step)."""
        if self._rotation is None:
            self._rotation = quat_to_matrix(self.quaternion)
        return self._rotation

    def rotate(self, e: tuple[float, float, float]) -> tuple[float, float, float]:
        """``R e`` as floats, from the quaternion when there is one (cheaper than forming ``R``).

        Parameters
        ----------
        e : tuple of float
            A body-frame vector ``(x, y, z)``.

        Returns
        -------
        tuple of float
            ``R e`` in the world frame.
        """
        ex, ey, ez = e
        if self.quaternion is not None and self._rotation is None:
            q = self.quaternion_floats
            w, x, y, z = self.quaternion.tolist() if q is None else q
            # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
            tx, ty, tz = 2 * (y * ez - z * ey), 2 * (z * ex - x * ez), 2 * (x * ey - y * ex)
            return (ex + w * tx + y * tz - z * ty, ey + w * ty + z * tx - x * tz, ez + w * tz + x * ty - y * tx)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self.rotation.tolist()
        return (r00 * ex + r01 * ey + r02 * ez, r10 * ex + r11 * ey + r12 * ez, r20 * ex + r21 * ey + r22 * ez)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) linear velocity ``v``, a view of ``twist[:3]``."""
        return self.twist[:3]

    @property
    def angular_velocity(self) -> np.ndarray:
        """(3,) angular velocity ``w`` (world frame), a view of ``twist[3:]``."""
        return self.twist[3:]


INPUT_GROUPS: dict[str, tuple[str, str]] = {
    "lin": ("m/s^2", "linear accelerations of the controlled frame"),
    "rot": ("rad/s^2", "angular accelerations of the controlled frame"),
    "joint": ("rad/s^2", "accelerations of revolute joints"),
    "prismatic": ("m/s^2", "accelerations of prismatic joints"),
    "other": ("", "inputs of a kind the system does not name, each in its own unit"),
}
"""Inputs grouped by their unit, so that no measure of the command adds metres and radians. Per group the SI
unit of its inputs and which inputs it holds. A system names the group of each of its inputs in its
``input_groups`` (:class:`~safetyfilter.systems.System`): the Cartesian system ``lin`` for ``u[:3]`` and
``rot`` for ``u[3:]``, a :class:`~safetyfilter.Manipulator` ``joint`` for a revolute joint and ``prismatic`` for
a prismatic one."""


class System(Protocol):
    """A controlled system: its input size, its Euler step, and the kinematics its constraints read.

    Optionally ``bind()``: a private workspace whose ``kinematics(state)`` is the system's on buffers nobody
    else writes. A :class:`~safetyfilter.SafetyFilter` takes one at construction when the system has it (the
    library's systems do), so filters sharing a system can run in different threads; a system without
    ``bind`` is called as is, and must then be safe to share itself.

    Attributes
    ----------
    input_dim : int
        Number of inputs ``nu``.
    dt : float or None
        The Euler step in seconds (``None``: the system has no step of its own).
    identity_jacobian : bool
        Whether the frame acceleration is the input itself (``J = I``, ``drift = 0``).
    input_groups : tuple of str, optional
        The group of each input, a key of :data:`~safetyfilter.systems.base.INPUT_GROUPS` (its unit),
        ``input_dim`` of them. The filter does not read it; the evaluation harness measures the command per group
        with it, so that no figure adds inputs of different units. A system without it has every input in
        ``other``.
    """

    input_dim: int
    dt: float | None
    identity_jacobian: bool

    def kinematics(self, state) -> FrameKinematics:
        """The frame kinematics at ``state`` (on the system's buffers: valid until the next call).

        Parameters
        ----------
        state
            A state of the system.

        Returns
        -------
        safetyfilter.systems.FrameKinematics
        """
        ...

    def validate_state(self, state) -> None:
        """Check that ``state`` is a state of this system (off the hot path).

        Parameters
        ----------
        state
            The state to check.

        Raises
        ------
        TypeError, ValueError
            If it is not one (the wrong type, or arrays of the wrong shape or values, as the system defines).
        """
        ...

    def brake(self, state, out: np.ndarray) -> np.ndarray:
        """A braking input at ``state``, written into ``out`` (the filter's last-resort command).

        Parameters
        ----------
        state
            A state of the system.
        out : numpy.ndarray
            (nu,) buffer.

        Returns
        -------
        numpy.ndarray
            ``out``.
        """
        ...
