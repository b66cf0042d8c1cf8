"""The 6D Cartesian system of the seed: the desired pose is the state, the input its acceleration."""

from __future__ import annotations

import math

import numpy as np

from .._validation import (
    QUATERNION_TOLERANCE,
    as_unit_quaternion,
    as_vector,
    positive,
    state_array_problem,
    strict_keywords,
)
from ..errors import ConfigurationError, StateError
from ..rotations import quat_to_matrix
from .base import FrameKinematics


@strict_keywords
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
    for name, size in (("position", 3), ("twist", 6)):  # replaced in place by another size or kind: refused
        problem = state_array_problem(getattr(state, name), size)
        if problem is not None:
            raise StateError(f"state.{name} must be {size} real numbers (shape ({size},)), got {problem}: it was "
                             f"replaced in place; assign into it (state.{name}[:] = ...) or build a new "
                             "CartesianState")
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


def advance_pose(position, quaternion, twist, T: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The pose update of :meth:`CartesianSystem.step`, in floats: ``p+ = p + T v`` (on the old velocity) and
    ``q+ = exp(T w / 2) * q`` (world-frame ``w``, as ``rotations.integrate_world``), renormalized.

    The one place of this arithmetic: the step and the discrete law's prediction (:class:`CartesianPredictor`)
    both call it, so a predicted pose is the integrator's next pose to the last bit.

    Parameters
    ----------
    position : sequence of float
        ``p`` (3).
    quaternion : sequence of float
        ``q`` ``(w, x, y, z)`` (4), unit.
    twist : sequence of float
        ``[v, w]`` (6), world frame.
    T : float
        The step (s).

    Returns
    -------
    tuple
        ``(p+, q+)`` as tuples of floats.
    """
    qw, qx, qy, qz = quaternion
    vx, vy, vz, wx, wy, wz = twist
    px, py, pz = position
    rx, ry, rz = T * wx, T * wy, T * wz
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    k = math.sin(0.5 * angle) / angle if angle > 1e-4 else 0.5 - angle * angle / 48.0
    ew, ex, ey, ez = math.cos(0.5 * angle), k * rx, k * ry, k * rz
    nw = ew * qw - ex * qx - ey * qy - ez * qz
    nx = ew * qx + ex * qw + ey * qz - ez * qy
    ny = ew * qy - ex * qz + ey * qw + ez * qx
    nz = ew * qz + ex * qy - ey * qx + ez * qw
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (px + T * vx, py + T * vy, pz + T * vz), (nw * inv, nx * inv, ny * inv, nz * inv)


def _left_jacobian(phi, out: np.ndarray) -> None:
    """The left Jacobian of SO(3) at the rotation vector ``phi`` into ``out`` (3, 3): ``Exp(phi + d) =
    Exp(J_l d) Exp(phi)`` to first order in ``d``, i.e. how :func:`advance_pose`'s orientation moves (as a
    world-frame rotation) when the angular velocity it integrates changes."""
    x, y, z = phi
    t2 = x * x + y * y + z * z
    if t2 > 1e-8:
        t = math.sqrt(t2)
        a, c = (1.0 - math.cos(t)) / t2, (t - math.sin(t)) / (t2 * t)
    else:  # the series: a = 1/2 - t^2/24, c = 1/6 - t^2/120
        a, c = 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    # J_l = I + a [phi]x + c [phi]x^2, [phi]x^2 = phi phi^T - t2 I
    out[...] = ((1.0 + c * (x * x - t2), -a * z + c * x * y, a * y + c * x * z),
                (a * z + c * x * y, 1.0 + c * (y * y - t2), -a * x + c * y * z),
                (-a * y + c * x * z, a * x + c * y * z, 1.0 + c * (z * z - t2)))


class CartesianPredictor:
    """The poses one and two steps ahead under explicit Euler, from ``advance_pose`` (the step's own math).

    Made by :meth:`safetyfilter.CartesianSystem.predictor`; a :class:`~safetyfilter.SafetyFilter` with a law that
    asks for predictions (``needs_prediction``, the discrete law) holds one. :meth:`next_pose` gives the pose after
    this step (it does not depend on the input); :meth:`pose_after` the pose after the next one under the input
    ``u`` of this step, with ``jacobian`` the derivative of that pose by ``u`` over ``T^2`` (``[I, 0; 0, J_l(T
    w+)]`` in world twist coordinates), so that a row's ``G`` there times it is its ``d h / d u`` over ``T^2``. Not
    picklable state: each filter builds its own.

    Parameters
    ----------
    dt : float
        The step ``T`` (> 0, s).
    """

    def __init__(self, dt: float):
        self.dt = dt
        self._p1, self._q1 = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        self._p2, self._q2 = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        self._zero_twist = np.zeros(6)
        self._jac = np.eye(6)
        self._state = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0,) * 6)
        # ahead: moving geometry is evaluated where it is at the predicted times
        self.kin1 = FrameKinematics(position=self._p1, quaternion=self._q1, twist=self._zero_twist, ahead=dt)
        self.kin2 = FrameKinematics(position=self._p2, quaternion=self._q2, twist=self._zero_twist,
                                    jacobian=self._jac, ahead=2.0 * dt)

    def next_pose(self, state: CartesianState) -> FrameKinematics:
        """The pose after this step (``step``'s, whatever the input): a kinematics for the rows' ``h``.

        Parameters
        ----------
        state : safetyfilter.CartesianState
            The state of this step (validated by the filter).

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's (valid until the next call); its twist is zero (only the pose is predicted).
        """
        twist = state.twist.tolist()
        p, q = advance_pose(state.position.tolist(), state.quaternion.tolist(), twist, self.dt)
        self._state = (p, q, twist)
        self._p1[...] = p
        self._q1[...] = q
        kin = self.kin1
        kin.set_pose(self._p1, quaternion=self._q1)
        kin.quaternion_floats = list(q)
        return kin

    def pose_after(self, u: np.ndarray) -> FrameKinematics:
        """The pose after the next step when this step's input is ``u`` (after :meth:`next_pose`).

        Parameters
        ----------
        u : numpy.ndarray
            This step's input (6,).

        Returns
        -------
        safetyfilter.systems.FrameKinematics
            This workspace's, with ``jacobian`` the derivative of the pose by ``u`` over ``T^2``.
        """
        T = self.dt
        p, q, (vx, vy, vz, wx, wy, wz) = self._state
        ux, uy, uz, ax, ay, az = u.tolist()
        w = (wx + T * ax, wy + T * ay, wz + T * az)
        p2, q2 = advance_pose(p, q, (vx + T * ux, vy + T * uy, vz + T * uz, *w), T)
        self._p2[...] = p2
        self._q2[...] = q2
        _left_jacobian((T * w[0], T * w[1], T * w[2]), self._jac[3:, 3:])
        kin = self.kin2
        kin.set_pose(self._p2, quaternion=self._q2)
        kin.quaternion_floats = list(q2)
        return kin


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


@strict_keywords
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
        TypeError, ValueError
            ``state`` as :meth:`validate_state` refuses it; ``u`` not of shape (6,), or no ``dt`` here nor in
            the system.
        """
        _unit_quaternion(state)  # (a state whose arrays were replaced in place: refused, naming them)
        T = self.dt if dt is None and self.dt is not None else self._step_size(dt)
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=float)
        if u.shape != (6,):
            raise StateError(f"u must have shape (6,), got {u.shape}")
        return self._advance(state, u, T, out)

    def _advance(self, state: CartesianState, u: np.ndarray, T: float, out: CartesianState | None = None
                 ) -> CartesianState:
        """:meth:`step` after its checks: ``state`` valid, ``u`` a float64 array (6,), ``T`` the step (the
        simulation's loop calls it on the state the filter has just validated)."""
        twist = state.twist.tolist()
        position, quaternion = advance_pose(state.position.tolist(), state.quaternion.tolist(), twist, T)
        if out is None:
            out = state.copy()
        out.position[...] = position  # on the old velocity
        vx, vy, vz, wx, wy, wz = twist
        ux, uy, uz, ax, ay, az = u.tolist()
        out.twist[...] = (vx + T * ux, vy + T * uy, vz + T * uz, wx + T * ax, wy + T * ay, wz + T * az)
        out.quaternion[...] = quaternion
        return out

    def predictor(self) -> CartesianPredictor:
        """A private workspace that predicts the next poses through :meth:`step`'s own pose update (what
        :class:`~safetyfilter.DiscreteInvarianceLaw` asks the filter for, see ``docs/laws.md``).

        Returns
        -------
        safetyfilter.systems.CartesianPredictor

        Raises
        ------
        safetyfilter.ConfigurationError
            The system has no ``dt``.
        """
        return CartesianPredictor(self._step_size(None))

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
