"""A Cartesian nominal controller on a manipulator: desired frame acceleration -> joint accelerations."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..._validation import as_vector, nonnegative
from ...systems.manipulator import JointState, Manipulator, _frame_state_from
from ..nominal.base import Nominal

try:  # Eigen's SVD through eigenpy (Pinocchio's own bindings need it): half the cost of numpy's on a 6 x 7 J
    import eigenpy

    _FULL_UV = int(eigenpy.DecompositionOptions.ComputeFullU) | int(eigenpy.DecompositionOptions.ComputeFullV)
except (ImportError, AttributeError):  # pragma: no cover - eigenpy comes with pinocchio
    eigenpy = None


class _SVD:
    """``J = U diag(s) V^T`` as ``(U, s, V^T)`` with full ``U`` and ``V`` (numpy's convention), reusing one
    Eigen decomposition object; numpy's ``svd`` where eigenpy is missing."""

    def __init__(self, rows: int, cols: int):
        self.shape = (rows, cols)
        self._svd = None if eigenpy is None else eigenpy.BDCSVD(rows, cols, _FULL_UV)

    def __getstate__(self) -> dict:
        return {"shape": self.shape}  # Eigen's decomposition object does not pickle: a copy builds its own

    def __setstate__(self, state: dict) -> None:
        self.__init__(*state["shape"])

    def __call__(self, J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        svd = self._svd
        if svd is None:
            return np.linalg.svd(J)
        svd.compute(J)
        return svd.matrixU(), svd.singularValues(), svd.matrixV().T


class JointSpaceNominal(Nominal):
    """Resolved-acceleration control with a null-space posture term (a :class:`.Nominal` on ``q_dd``).

    ``task`` gives the desired frame acceleration ``xdd = [p_dd; w_dot]`` (world frame, at the controlled
    frame's origin), e.g. a Cartesian admittance: an object with ``command(t, frame_state, wrench, out)`` or a
    callable with that signature, where ``frame_state`` is the frame's :class:`~safetyfilter.CartesianState` (pose,
    world twist) and ``out`` a (6,) buffer it may fill (its return value is used when not ``None``). Then

        q_dd = J^#_lambda (xdd - Jdot v) + N (K_p diff(q, q_posture) - K_d v)

    - ``J^#_lambda = V diag(s_i / (s_i^2 + lambda^2)) U^T`` from the SVD ``J = U S V^T``: damped least
      squares (Nakamura and Hanafusa 1986), with the damping switched on only inside a singular region, as
      in Chiaverini (1997): ``lambda^2 = 0`` while the smallest singular value ``s_min >= singular_region``
      (then ``J q_dd + Jdot v = xdd`` exactly), else ``lambda^2 = (1 - (s_min / singular_region)^2)
      max_damping^2``, which grows continuously to ``max_damping^2`` at the singularity and bounds the joint
      acceleration there by ``|xdd - Jdot v| / (2 max_damping)``. ``s`` has the units of ``J`` (m/rad on the
      linear rows, 1 on the angular ones): the default 0.05 is small against the Panda's typical 0.1-0.3.
    - ``N = V_0 V_0^T``, ``V_0`` the right singular vectors beyond the first ``min(6, nv)``: the orthogonal
      projector onto the null space of ``J``, so ``J N = 0`` whatever the damping and the posture term never
      changes the frame acceleration. Only a redundant arm (``nv > 6``) has one.
    - the posture PD pulls towards ``q_posture`` (default ``robot.q_home``) with ``kp_posture`` (1/s^2) and
      ``kd_posture`` (1/s, default critically damped ``2 sqrt(kp_posture)``); ``diff`` is Pinocchio's
      ``difference`` (``q_posture - q`` on revolute and prismatic joints).

    :meth:`command` writes into ``out`` (nv,) when given. ``task_acceleration`` (the last ``xdd``) and
    ``damping`` (the last ``lambda^2``) are kept for logging. The robot's kinematics buffers are reused.
    :meth:`reset` passes the run's time grid on to ``task`` when it has a ``reset`` (a
    :class:`~safetyfilter.harness.CartesianAdmittance` precomputes its reference there).

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot (its kinematics and controlled frame).
    task : safetyfilter.harness.Nominal or callable
        What gives the desired frame acceleration (see above).
    q_posture : array_like, optional
        (nq,) the posture the null-space term pulls towards; default ``robot.q_home``.
    kp_posture : float
        Posture stiffness (1/s^2), >= 0.
    kd_posture : float, optional
        Posture damping (1/s), >= 0; default ``2 sqrt(kp_posture)``.
    singular_region : float
        ``s_min`` below which the damping switches on (units of ``J``), >= 0.
    max_damping : float
        ``lambda`` at the singularity, >= 0.

    Attributes
    ----------
    task_acceleration : numpy.ndarray
        (6,) the last ``xdd``.
    damping : float
        The last ``lambda^2``.

    Raises
    ------
    TypeError
        ``robot`` is not a :class:`~safetyfilter.Manipulator`; ``task`` has no callable ``command`` and is not
        callable; ``q_posture`` is not numeric.
    ValueError
        ``q_posture`` not (nq,) finite numbers; a gain, ``singular_region`` or ``max_damping`` not finite or
        < 0.
    """

    def __init__(self, robot: Manipulator, task, *, q_posture=None, kp_posture: float = 25.0,
                 kd_posture: float | None = None, singular_region: float = 0.05, max_damping: float = 0.05):
        if not isinstance(robot, Manipulator):
            raise TypeError(f"robot must be a Manipulator, got {type(robot).__name__}")
        fn = getattr(task, "command", task)
        if not callable(fn):
            raise TypeError("task must have command(t, frame_state, wrench, out) or be such a callable")
        self.robot, self.task, self._task_fn = robot, task, fn
        self.q_posture = robot.q_home.copy() if q_posture is None else as_vector(q_posture, "q_posture", robot.nq)
        self.kp_posture = nonnegative(kp_posture, "kp_posture")
        self.kd_posture = 2.0 * math.sqrt(self.kp_posture) if kd_posture is None else nonnegative(kd_posture,
                                                                                                "kd_posture")
        self.singular_region = nonnegative(singular_region, "singular_region")
        self.max_damping = nonnegative(max_damping, "max_damping")
        self.input_dim = robot.nv
        self._k = min(6, robot.nv)
        self._svd = _SVD(6, robot.nv)
        self.task_acceleration = np.zeros(6)
        self.damping = 0.0
        self._frame = robot.frame_state(robot.state())
        self._r, self._c, self._y = np.zeros(6), np.zeros(self._k), np.zeros(robot.nv)

    def reset(self, times) -> None:
        """Pass the run's time grid on to ``task`` when it has a ``reset``.

        Parameters
        ----------
        times : numpy.ndarray
            (N,) the run's sample times in seconds.
        """
        reset = getattr(self.task, "reset", None)
        if callable(reset):
            reset(times)

    def describe(self) -> dict:
        describe = getattr(self.task, "describe", None)
        task = describe() if callable(describe) else {"task": getattr(self._task_fn, "__name__", "callable")}
        return {"nominal": "joint-space", "task": task, "kp_posture": self.kp_posture,
                "kd_posture": self.kd_posture, "singular_region": self.singular_region,
                "max_damping": self.max_damping}

    def command(self, t: float, state: JointState, wrench=None, out: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations for the frame acceleration ``task`` asks for at ``t`` (see the class docstring).

        Parameters
        ----------
        t : float
            Time in seconds.
        state : safetyfilter.JointState
            The (desired) joint state.
        wrench : numpy.ndarray, optional
            (6,) the human wrench, passed on to ``task``.
        out : numpy.ndarray, optional
            (nv,) buffer; a new array when ``None``.

        Returns
        -------
        numpy.ndarray
            (nv,) ``q_dd``: ``out`` when given.

        Raises
        ------
        TypeError, ValueError
            ``state`` is not a valid state of the robot (``Manipulator.validate_state``).
        """
        robot = self.robot
        robot.validate_state(state)
        kin = robot.kinematics(state)
        # the frame's pose and twist from those kinematics (robot.frame_state(state, out, kinematics=kin) without
        # checking the state a second time)
        frame = _frame_state_from(kin, self._frame)
        xdd = self._task_fn(t, frame, wrench, self.task_acceleration)
        if xdd is not None and xdd is not self.task_acceleration:
            self.task_acceleration[:] = xdd
        r = self._r
        np.subtract(self.task_acceleration, kin.drift, out=r)
        U, s, Vt = self._svd(kin.jacobian)
        k = self._k
        s_min = float(s[k - 1])
        eps = self.singular_region
        lam2 = 0.0 if s_min >= eps else (1.0 - (s_min / eps) ** 2) * self.max_damping ** 2
        self.damping = lam2
        c = self._c
        np.dot(r, U[:, :k], out=c)  # U^T r
        if lam2 == 0.0:  # away from singularities (s_min >= singular_region > 0): the exact pseudo-inverse
            c /= s[:k]
        elif s_min > 0.0:
            c *= s[:k] / (s[:k] * s[:k] + lam2)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                c *= np.where(s[:k] > 0.0, s[:k] / (s[:k] * s[:k] + lam2), 0.0)
        out = np.empty(robot.nv) if out is None else out
        np.dot(c, Vt[:k], out=out)
        if k < robot.nv and (self.kp_posture or self.kd_posture):
            y = self._y
            if robot.euclidean:
                np.subtract(self.q_posture, state.q, out=y)
            else:
                y[:] = pin.difference(robot.model, state.q, self.q_posture)
            y *= self.kp_posture
            y -= self.kd_posture * state.v
            V0 = Vt[k:]
            out += np.dot(np.dot(V0, y), V0)  # (np.dot: matmul's wrapper costs more on these short views)
        return out

