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
    """

    __slots__ = ("_rotation", "drift", "jacobian", "position", "q", "qd", "quaternion", "twist")

    def __init__(self, position=None, rotation=None, twist=None, quaternion=None, jacobian=None, drift=None,
                 q=None, qd=None):
        self.position = np.zeros(3) if position is None else position
        self.twist = np.zeros(6) if twist is None else twist
        self.quaternion = quaternion
        self._rotation = rotation if rotation is not None or quaternion is not None else np.eye(3)
        self.jacobian, self.drift, self.q, self.qd = jacobian, drift, q, qd

    def set_pose(self, position, quaternion=None, rotation=None) -> None:
        """Set the pose for this step (the rotation matrix is recomputed lazily from a quaternion)."""
        self.position, self.quaternion, self._rotation = position, quaternion, rotation

    @property
    def rotation(self) -> np.ndarray:
        if self._rotation is None:
            self._rotation = quat_to_matrix(self.quaternion)
        return self._rotation

    def rotate(self, e: tuple[float, float, float]) -> tuple[float, float, float]:
        """``R e`` as floats, from the quaternion when there is one (cheaper than forming ``R``)."""
        ex, ey, ez = e
        if self.quaternion is not None and self._rotation is None:
            w, x, y, z = self.quaternion.tolist()
            # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
            tx, ty, tz = 2 * (y * ez - z * ey), 2 * (z * ex - x * ez), 2 * (x * ey - y * ex)
            return (ex + w * tx + y * tz - z * ty, ey + w * ty + z * tx - x * tz, ez + w * tz + x * ty - y * tx)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self.rotation.tolist()
        return (r00 * ex + r01 * ey + r02 * ez, r10 * ex + r11 * ey + r12 * ez, r20 * ex + r21 * ey + r22 * ez)

    @property
    def velocity(self) -> np.ndarray:
        return self.twist[:3]

    @property
    def angular_velocity(self) -> np.ndarray:
        return self.twist[3:]


class System(Protocol):
    """A controlled system: its input size, its Euler step, and the kinematics its constraints read.

    Optionally ``bind()``: a private workspace whose ``kinematics(state)`` is the system's on buffers nobody
    else writes. A :class:`~safetyfilter.SafetyFilter` takes one at construction when the system has it (the
    library's systems do), so filters sharing a system can run in different threads; a system without
    ``bind`` is called as is, and must then be safe to share itself.
    """

    input_dim: int
    dt: float | None
    identity_jacobian: bool

    def kinematics(self, state) -> FrameKinematics: ...

    def validate_state(self, state) -> None: ...

    def brake(self, state, out: np.ndarray) -> np.ndarray: ...
