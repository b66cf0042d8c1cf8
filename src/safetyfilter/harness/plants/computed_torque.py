"""The actual manipulator: rigid-body dynamics under computed-torque tracking, torque limits, a human wrench."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..._validation import as_vector, positive
from ...systems.manipulator import JointState, Manipulator
from ..plants.base import Plant

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
INTEGRATORS = ("explicit", "semi-implicit")


_max = np.maximum.reduce  # ndarray.max is this reduction behind a Python wrapper

class ComputedTorquePlant(Plant):
    """The robot that tracks the filtered desired joint trajectory, as in the seed's experiment (its Figure 11).

    A :class:`~safetyfilter.harness.Plant`: :meth:`step` gets the desired state at the *end* of the step,
    ``x_{k+1}``, with the step's desired acceleration ``qdd_d = u_k`` (the filter's output) and the human wrench
    ``w_k`` (``simulate`` integrates the desired state first). The controller's setpoint during the step is
    the desired state at its *start*, ``x_k = (q_d, v_d)``: kept from the previous call (from :meth:`reset` on
    the first), and replaced by ``x_{k+1}`` after the step. With the actual state ``(q, v)`` and the wrench
    ``f = [force; torque]`` (N, Nm; world axes, applied at the controlled frame's origin):

        tau_ext = J(q)^T f                                                  (J: LOCAL_WORLD_ALIGNED frame Jacobian)
        tau_cmd = RNEA(q, v, qdd_d + K_d (v_d - v) + K_p diff(q, q_d)) - tau_ext     (computed torque)
        tau     = clip(tau_cmd, -tau_max, tau_max)                          (the URDF's effort limits)
        qdd     = ABA(q, v, tau + tau_ext)                                  (forward dynamics)

    ``RNEA(q, v, a) = M(q) a + C(q, v) v + g(q)``. The controller feeds the measured wrench forward
    (``compensate_wrench=True``, as the seed's robot measured it with a wrist force/torque sensor), so while
    no torque saturates ``qdd = qdd_d + K_d (v_d - v) + K_p (q_d - q)`` exactly, and the actual robot leaves
    the desired trajectory only when ``tau_cmd`` exceeds the limits. With ``compensate_wrench=False`` the
    feedback alone resists the wrench.

    Integration at ``dt`` (default the robot's): ``integrator="explicit"`` (default) is the desired
    trajectory's own explicit Euler, ``q+ = integrate(q, T v)``, ``v+ = v + T qdd``: started on the desired
    state and unsaturated, the actual state then *equals* the desired one to round-off (``x_{k+1}`` is that
    same Euler step from ``x_k`` under ``qdd_d``; feeding back on ``x_{k+1}`` instead would act on a setpoint
    one step ahead and leave an error of ``T v``). ``"semi-implicit"`` (``v`` first, then ``q`` on the new
    ``v``) is the more stable choice for stiff gains; it lags by ``O(T^2 qdd)`` per step, corrected by the
    feedback. Gains: ``kp`` (1/s^2) and ``kd`` (1/s), scalars or per
    joint; default ``omega = 30 rad/s`` critically damped, ``kp = 900``, ``kd = 60`` (explicit Euler at 1 kHz:
    error eigenvalues of modulus 0.97). Not modelled: friction, joint stops, motor dynamics.

    ``physics_model``: a Pinocchio model of the same joints for the forward dynamics only (default: the
    robot's): the robot's true inertias when they differ from the controller's (a model error, see
    :mod:`safetyfilter.harness.perturbations`); the computed torque keeps ``robot.model``.

    After a step: ``state`` (the actual :class:`~safetyfilter.JointState`), ``setpoint`` (the desired state the next
    step
    tracks: the last ``x_{k+1}``), ``saturated`` (any joint at its limit this step), ``last_torque``
    (``tau_cmd``), ``applied_torque`` (``tau``), ``external_torque`` (``tau_ext``), ``torque_ratio``
    (``|tau_cmd| / tau_max`` per joint: above 1 means saturated) and its maximum ``max_torque_ratio``.

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot model (its dynamics, frame and default effort limits and ``dt``).
    kp : float or array_like
        Position gain (1/s^2), a scalar or (nv,), >= 0.
    kd : float or array_like
        Velocity gain (1/s), a scalar or (nv,), >= 0.
    torque_limit : float or array_like, optional
        ``tau_max`` (N m), a scalar or (nv,), > 0 (``inf`` allowed: no limit); default the robot's.
    dt : float, optional
        The step in seconds, > 0; default ``robot.dt``.
    compensate_wrench : bool
        Feed the measured wrench forward (``tau_cmd -= tau_ext``).
    integrator : str
        ``"explicit"`` or ``"semi-implicit"``.
    physics_model : pinocchio.Model, optional
        The model of the robot's forward dynamics, with the robot's ``nq`` and ``nv`` (see above); default
        ``robot.model``.

    Raises
    ------
    TypeError
        ``robot`` is not a :class:`~safetyfilter.Manipulator`, or a gain or limit given per joint that is not
        numbers (a scalar that is not a number raises ValueError).
    ValueError
        An unknown ``integrator``; gains of the wrong shape, NaN or < 0; a ``torque_limit`` of the wrong shape
        or <= 0 on some joint; no ``dt`` here or on the robot, or ``dt`` <= 0; a ``physics_model`` whose
        ``nq`` or ``nv`` differs from the robot's.
    """

    def __init__(self, robot: Manipulator, *, kp=900.0, kd=60.0, torque_limit=None, dt: float | None = None,
                 compensate_wrench: bool = True, integrator: str = "explicit", physics_model=None):
        if not isinstance(robot, Manipulator):
            raise TypeError(f"robot must be a Manipulator, got {type(robot).__name__}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        nv = robot.nv
        self.robot, self.model, self.data = robot, robot.model, robot.model.createData()
        # the robot's physics (forward dynamics): the controller's model unless a model error is simulated
        if physics_model is not None and (physics_model.nq, physics_model.nv) != (robot.nq, robot.nv):
            raise ValueError(f"physics_model must have nq = {robot.nq}, nv = {robot.nv}, got "
                             f"{physics_model.nq}, {physics_model.nv}")
        self.physics_model = robot.model if physics_model is None else physics_model
        self.physics_data = self.data if physics_model is None else physics_model.createData()
        self.kp, self.kd = _gain(kp, "kp", nv), _gain(kd, "kd", nv)
        limit = robot.torque_limit if torque_limit is None else torque_limit
        self.torque_limit = as_vector(np.broadcast_to(limit, (nv,)), "torque_limit", nv, allow_inf=True)
        if (self.torque_limit <= 0).any():
            raise ValueError(f"torque_limit must be > 0 on every joint, got {self.torque_limit.tolist()}")
        dt = robot.dt if dt is None else dt
        if dt is None:
            raise ValueError("dt must be given (here or to the robot) and be > 0")
        super().__init__(positive(dt, "dt"))
        self.compensate_wrench = bool(compensate_wrench)
        self.integrator = integrator
        self.state = robot.state()
        self.setpoint = robot.state()
        self.last_torque, self.applied_torque = np.zeros(nv), np.zeros(nv)
        self.external_torque, self.torque_ratio = np.zeros(nv), np.zeros(nv)
        self._a, self._e = np.zeros(nv), np.zeros(nv)
        self._inv_limit, self._minus_limit = 1.0 / self.torque_limit, -self.torque_limit
        self._max_ratio = 0.0

    @property
    def max_torque_ratio(self) -> float:
        """``max_i |tau_cmd_i| / tau_max_i`` of the last step; above 1 means some joint saturated."""
        return self._max_ratio

    def describe(self) -> dict:
        return {"plant": "computed-torque", "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "torque_limit": self.torque_limit.tolist(), "compensate_wrench": self.compensate_wrench,
                "integrator": self.integrator}

    def reset(self, desired_state: JointState) -> JointState:
        """Start the actual robot on the desired state (also the first step's setpoint), at rest torques.

        Parameters
        ----------
        desired_state : safetyfilter.JointState
            The desired state at the start of the run.

        Returns
        -------
        safetyfilter.JointState
            ``state``: a copy of ``desired_state``.

        Raises
        ------
        TypeError, ValueError
            ``desired_state`` is not a valid state of the robot (``Manipulator.validate_state``).
        """
        self.robot.validate_state(desired_state)
        self.state = desired_state.copy()
        self.setpoint = desired_state.copy()
        self.saturated = False
        for arr in (self.last_torque, self.applied_torque, self.external_torque, self.torque_ratio):
            arr[:] = 0.0
        self._max_ratio = 0.0
        return self.state

    def step(self, desired_state: JointState, desired_accel, wrench=None) -> JointState:
        """Advance the actual robot by one ``dt``: ``desired_state`` is the desired state at the *end* of the step
        (see the class docstring); returns ``state``.

        Parameters
        ----------
        desired_state : safetyfilter.JointState
            The desired state at the end of the step (the next step's setpoint).
        desired_accel : numpy.ndarray
            (nv,) the step's desired joint acceleration ``qdd_d`` (the filtered command).
        wrench : numpy.ndarray, optional
            (6,) the human wrench ``[force; torque]`` (N, N m; world axes, at the frame's origin); ``None``:
            no wrench.

        Returns
        -------
        safetyfilter.JointState
            ``state``, advanced in place.

        Raises
        ------
        TypeError, ValueError
            ``desired_state`` is not a valid state of the robot.
        ValueError
            ``desired_accel`` not of shape (nv,); ``wrench`` not 6 finite numbers.
        """
        self.robot.validate_state(desired_state)
        if np.shape(desired_accel) != self._a.shape:
            raise ValueError(f"desired_accel must have shape {self._a.shape}, got {np.shape(desired_accel)}")
        if wrench is not None:
            wrench = np.asarray(wrench, dtype=float)
            if wrench.shape != (6,) or not math.isfinite(float(wrench @ wrench)):
                raise ValueError(f"wrench must be 6 finite numbers [force; torque], got {wrench!r}")
        self._advance(desired_state.q, desired_state.v, desired_accel, wrench)
        return self.state

    def _track(self, desired: dict, desired_accel: np.ndarray, wrench: np.ndarray
               ) -> tuple[dict, np.ndarray, np.ndarray]:
        """:meth:`step` after step along a whole desired trajectory (the simulation's path when no row needs the
        actual state during the run): ``desired`` holds the desired state at the end of each step (``q``
        (N, nq), ``v`` (N, nv), states the filter checked), ``desired_accel`` (N, nv) and ``wrench`` (N, 6)
        (finite) those of each step. Returns the actual state at the start of each step (``q``, ``v``),
        ``saturated`` and ``max_torque_ratio`` (N,) of the step that led to it (the first: the state before the
        first step); the plant ends as after the N steps."""
        Qd, Vd = desired["q"], desired["v"]
        n, st, advance = len(Qd), self.state, self._advance
        Q, V = np.empty((n, st.q.size)), np.empty((n, st.v.size))
        sats, ratios = [], []
        for k in range(n):
            Q[k] = st.q
            V[k] = st.v
            sats.append(self.saturated)
            ratios.append(self._max_ratio)
            advance(Qd[k], Vd[k], desired_accel[k], wrench[k])
        return {"q": Q, "v": V}, np.array(sats, dtype=bool), np.array(ratios, dtype=float)

    _track.step = step  # the step it replays: a subclass that overrides step is stepped step by step

    def _advance(self, desired_q, desired_v, desired_accel, wrench) -> None:
        """One step after :meth:`step`'s checks (``wrench`` a finite float array (6,) or ``None``): the one place
        of its arithmetic (:meth:`step` and :meth:`_track` call it)."""
        model, data, robot, st, sp = self.model, self.data, self.robot, self.state, self.setpoint
        q, v = st.q, st.v
        a, e = self._a, self._e
        # a = qdd_d + K_d (v_d - v) + K_p diff(q, q_d), in preallocated buffers (short arrays: calls dominate)
        np.subtract(sp.v, v, out=e)
        np.multiply(self.kd, e, out=a)
        a += desired_accel
        if robot.euclidean:
            np.subtract(sp.q, q, out=e)
        else:
            e[:] = pin.difference(model, q, sp.q)
        e *= self.kp
        a += e
        tau = self.last_torque
        tau[:] = pin.rnea(model, data, q, v, a)
        ext = self.external_torque
        if wrench is None:
            ext[:] = 0.0
        else:
            J = pin.computeFrameJacobian(model, data, q, robot.frame_id, _LWA)
            np.dot(wrench, J, out=ext)
            if self.compensate_wrench:
                tau -= ext
        ratio, applied = self.torque_ratio, self.applied_torque
        np.abs(tau, out=ratio)
        ratio *= self._inv_limit
        self._max_ratio = float(_max(ratio))  # ndarray.max without its Python wrapper
        self.saturated = self._max_ratio > 1.0
        if self.saturated:
            np.minimum(tau, self.torque_limit, out=applied)
            np.maximum(applied, self._minus_limit, out=applied)
        else:
            applied[:] = tau
        np.add(applied, ext, out=e)
        qdd = pin.aba(self.physics_model, self.physics_data, q, v, e)
        T = self.dt
        if self.integrator == "explicit":  # q on the old v: the desired trajectory's own Euler step
            np.multiply(v, T, out=e)
            qdd *= T
            v += qdd
        else:
            qdd *= T
            v += qdd
            np.multiply(v, T, out=e)
        if robot.euclidean:
            q += e
        else:
            q[:] = pin.integrate(model, q, e)
        sp.q[:] = desired_q  # the next step's setpoint
        sp.v[:] = desired_v

    def frame_state(self, out=None):
        """The actual controlled frame as a :class:`~safetyfilter.CartesianState` (see ``Manipulator.frame_state``).

        Parameters
        ----------
        out : safetyfilter.CartesianState, optional
            Written in place and returned.

        Returns
        -------
        safetyfilter.CartesianState
        """
        return self.robot.frame_state(self.state, out=out)


def _gain(value, name: str, n: int) -> np.ndarray:
    g = as_vector(np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 else value, name, n)
    if (g < 0).any():
        raise ValueError(f"{name} must be >= 0, got {g.tolist()}")
    return g
