"""The 6D Cartesian system of the seed: the desired pose is the state, the input its acceleration."""

from __future__ import annotations

import math

import numpy as np

from .._validation import QUATERNION_TOLERANCE, as_unit_quaternion, as_vector, positive
from ..errors import ConfigurationError, StateError
from ..rotations import quat_to_matrix
from .base import FrameKinematics


class CartesianState:
    """Desired pose and velocity of the controlled frame (all world frame).

    ``quaternion`` is ``(w, x, y, z)``, scalar first as in the seed; a norm within 1e-6 of 1 is renormalized,
    anything else is refused. Arrays are copied and validated at construction (shape, NaN, inf). ``velocity``
    and ``angular_velocity`` are views into one ``twist`` array ``[v, w]`` (assigning to them copies in).

    Parameters
    ----------
    position : array_like
        The frame position (3,), metres.
    quaternion : array_like
        The orientation ``(w, x, y, z)`` (4,), unit norm (within 1e-6).
    velocity, angular_velocity : array_like
        The linear (m/s) and angular (rad/s, world frame) velocity (3,).

    Raises
    ------
    ValueError
        A wrong shape, NaN or inf, or a quaternion whose norm is not 1 within 1e-6.
    """

    __slots__ = ("position", "quaternion", "twist")

    def __init__(self, position, quaternion=(1.0, 0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                 angular_velocity=(0.0, 0.0, 0.0)):
        self.position = as_vector(position, "position", 3, error=StateError)
        self.quaternion = as_unit_quaternion(quaternion, "quaternion", error=StateError)
        self.twist = np.concatenate([as_vector(velocity, "velocity", 3, error=StateError),
                                     as_vector(angular_velocity, "angular_velocity", 3, error=StateError)])

    @property
    def velocity(self) -> np.ndarray:
        """The linear velocity (3,) in m/s, world frame; a view of ``twist[:3]`` (assigning to it copies in)."""
        return self.twist[:3]

    @velocity.setter
    def velocity(self, value) -> None:
        self.twist[:3] = value

    @property
    def angular_velocity(self) -> np.ndarray:
        """The angular velocity (3,) in rad/s, world frame; a view of ``twist[3:]`` (assigning to it copies in)."""
        return self.twist[3:]

    @angular_velocity.setter
    def angular_velocity(self, value) -> None:
        self.twist[3:] = value

    def copy(self) -> CartesianState:
        """An independent copy (no validation: the arrays are this state's).

        Returns
        -------
        safetyfilter.CartesianState
        """
        new = CartesianState.__new__(CartesianState)
        new.position, new.quaternion, new.twist = self.position.copy(), self.quaternion.copy(), self.twist.copy()
        return new

    @property
    def rotation(self) -> np.ndarray:
        """The rotation matrix (3, 3) of ``quaternion`` (body to world), a new array each access."""
        return quat_to_matrix(self.quaternion)

    def __repr__(self) -> str:
        f = np.array2string
        return (f"CartesianState(position={f(self.position)}, quaternion={f(self.quaternion)}, "
                f"velocity={f(self.velocity)}, angular_velocity={f(self.angular_velocity)})")


_QUAT_TOL2 = (1.0 + QUATERNION_TOLERANCE) ** 2 - 1.0
"""Tolerance on ``|q|^2 - 1`` of a state's quaternion: ``|q|`` within QUATERNION_TOLERANCE of 1, as at construction."""


def _unit_quaternion(state) -> list[float]:
    """``state``'s quaternion as floats, after the checks of :meth:`CartesianSystem.validate_state`."""
    if not isinstance(state, CartesianState):
        raise TypeError(f"state must be a CartesianState, got {type(state).__name__}")
    q = state.quaternion
    if not isinstance(q, np.ndarray):  # replaced by something else
        raise StateError(f"state.quaternion must be a float array of 4 entries (w, x, y, z), got "
                         f"{type(q).__name__}")
    q = q.tolist()
    try:
        w, x, y, z = q
        n2 = w * w + x * x + y * y + z * z
    except (TypeError, ValueError):  # replaced by an array of another shape
        raise StateError(f"state.quaternion must be 4 floats (w, x, y, z), got {q!r}") from None
    # |q| within 1e-6 of 1, as CartesianState accepts; NaN fails the test too
    if not abs(n2 - 1.0) <= _QUAT_TOL2:
        raise StateError(f"state.quaternion must be a unit quaternion (w, x, y, z), got {q} with norm "
                         f"{math.sqrt(n2) if n2 >= 0 else n2!r}: it was changed in place; normalize it "
                         "(or build a new CartesianState)")
    return q


class CartesianKinematics:
    """One kinematics workspace of a :class:`~safetyfilter.CartesianSystem`.

    Made by :meth:`~safetyfilter.CartesianSystem.bind`: each filter has its own. Its :meth:`kinematics`
    validates the state as :meth:`~safetyfilter.CartesianSystem.validate_state` does (``validates``: the
    filter then does not call that too), and keeps the quaternion's floats for the rows that rotate a vector.
    """

    __slots__ = ("_kin",)
    validates = True

    def __init__(self):
        self._kin = FrameKinematics()

    def kinematics(self, state: CartesianState) -> FrameKinematics:
        """The pose and twist of ``state`` (views of its arrays), in this workspace's
        :class:`~safetyfilter.systems.FrameKinematics`.

        Parameters
        ----------
        state : safetyfilter.CartesianState
            The state of this step; its quaternion's norm is checked again (it may have been changed in place).

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's kinematics (the same object every call, valid until the next): ``position`` and
            ``twist`` are views of the state's arrays, ``rotation`` its quaternion's matrix (3, 3).

        Raises
        ------
        TypeError, ValueError
            As :meth:`~safetyfilter.CartesianSystem.validate_state`.
        """
        q = _unit_quaternion(state)
        kin = self._kin
        kin.set_pose(state.position, quaternion=state.quaternion)
        kin.quaternion_floats = q
        kin.twist = state.twist
        return kin


class CartesianSystem:
    """Input ``u = [linear acceleration, angular acceleration]`` (world frame), ``J = I``, no drift.

    Explicit Euler at ``dt`` (the seed's ``T_A``): ``p+ = p + T v``, ``v+ = v + T a``, ``w+ = w + T alpha``,
    and ``q+ = exp(T w / 2) * q`` on the unit sphere, renormalized. The position moves on the *old* velocity;
    this is what the sampled laws account for.

    Parameters
    ----------
    dt : float, optional
        The integrator step ``T_A`` (> 0, s); :meth:`step` needs it, here or per call.

    Attributes
    ----------
    input_dim : int
        6.
    identity_jacobian : bool
        True.
    input_groups : tuple of str
        ``("lin",) * 3 + ("rot",) * 3`` (:data:`~safetyfilter.systems.base.INPUT_GROUPS`): ``u[:3]`` in m/s^2,
        ``u[3:]`` in rad/s^2.

    Raises
    ------
    ValueError
        ``dt`` not a finite number > 0.
    """

    input_dim = 6
    identity_jacobian = True
    input_groups = ("lin",) * 3 + ("rot",) * 3

    def __init__(self, dt: float | None = None):
        self.dt = None if dt is None else positive(dt, "dt")
        self._own = self.bind()

    def __getstate__(self) -> dict:
        # the kinematics workspace refers to the last state it was given: each copy builds its own
        return {"dt": self.dt}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["dt"])

    def bind(self) -> CartesianKinematics:
        """A private kinematics workspace: a :class:`~safetyfilter.SafetyFilter` takes one at construction, so
        that filters (and threads) sharing this system never write into each other's kinematics.

        Returns
        -------
        CartesianKinematics
            Its ``kinematics(state)`` is :meth:`kinematics` on a :class:`~safetyfilter.systems.FrameKinematics`
            nobody else writes.
        """
        return CartesianKinematics()

    def validate_state(self, state) -> None:
        """Refuse anything but a :class:`~safetyfilter.CartesianState` with a unit quaternion.

        The state is validated at construction, but its arrays can be changed in place: the quaternion's
        norm is checked again here (a few float operations), as a non-unit one would be read as a rotation
        and scale every orientation row. NaN or inf elsewhere is caught by the filter's row checks.

        Raises
        ------
        TypeError
            ``state`` is not a :class:`~safetyfilter.CartesianState`.
        ValueError
            ``state.quaternion`` does not have 4 entries or its norm is not within 1e-6 of 1 (or is NaN).

        Parameters
        ----------
        state : safetyfilter.CartesianState
        """
        _unit_quaternion(state)

    def kinematics(self, state: CartesianState) -> FrameKinematics:
        """The frame kinematics of ``state`` (the system's own workspace, reused by the next call).

        Parameters
        ----------
        state : safetyfilter.CartesianState

        Returns
        -------
        safetyfilter.systems.FrameKinematics
        """
        return self._own.kinematics(state)

    def step(self, state: CartesianState, u, dt: float | None = None, out: CartesianState | None = None
             ) -> CartesianState:
        """One explicit Euler step of length ``dt`` (default: the system's) under input ``u``.

        Returns a new state, or writes into ``out`` (which may be ``state`` itself: an in-place step, the
        cheap one for a control loop: scalar float arithmetic, no temporaries).

        Parameters
        ----------
        state : safetyfilter.CartesianState
            The state at the start of the step.
        u : array_like
            The input (6,): linear and angular acceleration (world frame).
        dt : float, optional
            The step (> 0); default the system's.
        out : safetyfilter.CartesianState, optional
            Where to write the new state (may be ``state``).

        Returns
        -------
        safetyfilter.CartesianState

        Raises
        ------
        ValueError
            ``u`` not of shape (6,), or no ``dt`` here nor in the system.
        """
        T = self.dt if dt is None and self.dt is not None else self._step_size(dt)
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=float)
        if u.shape != (6,):
            raise StateError(f"u must have shape (6,), got {u.shape}")
        qw, qx, qy, qz = state.quaternion.tolist()
        vx, vy, vz, wx, wy, wz = state.twist.tolist()
        px, py, pz = state.position.tolist()
        # q+ = exp(T w / 2) * q (world-frame w), as rotations.integrate_world, in floats
        rx, ry, rz = T * wx, T * wy, T * wz
        angle = math.sqrt(rx * rx + ry * ry + rz * rz)
        k = math.sin(0.5 * angle) / angle if angle > 1e-4 else 0.5 - angle * angle / 48.0
        ew, ex, ey, ez = math.cos(0.5 * angle), k * rx, k * ry, k * rz
        nw = ew * qw - ex * qx - ey * qy - ez * qz
        nx = ew * qx + ex * qw + ey * qz - ez * qy
        ny = ew * qy - ex * qz + ey * qw + ez * qx
        nz = ew * qz + ex * qy - ey * qx + ez * qw
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        if out is None:
            out = state.copy()
        out.position[...] = (px + T * vx, py + T * vy, pz + T * vz)  # on the old velocity
        ux, uy, uz, ax, ay, az = u.tolist()
        out.twist[...] = (vx + T * ux, vy + T * uy, vz + T * uz, wx + T * ax, wy + T * ay, wz + T * az)
        out.quaternion[...] = (nw * inv, nx * inv, ny * inv, nz * inv)
        return out

    def brake(self, state: CartesianState, out: np.ndarray) -> np.ndarray:
        """The input that brings the frame to rest in one step: the fallback of last resort.

        Parameters
        ----------
        state : safetyfilter.CartesianState
        out : numpy.ndarray
            Where to write the input (6,).

        Returns
        -------
        numpy.ndarray
            ``out``.
        """
        T = self._step_size(None)
        np.multiply(state.twist, -1.0 / T, out=out)
        return out

    def _step_size(self, dt: float | None) -> float:
        T = self.dt if dt is None else positive(dt, "dt")
        if T is None:
            raise ConfigurationError("dt must be given (here or to CartesianSystem(dt=...)) and be > 0")
        return T
