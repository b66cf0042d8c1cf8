"""A stiff position-controlled Cartesian robot: it leaves the desired pose only while its actuators saturate.

The seed's experiment (section VI) ran on a stiff, position-controlled arm with a wrist force/torque sensor; its
actual pose left the desired one only when the drives saturated. :class:`~safetyfilter.harness.PDDoubleIntegrator`
instead yields to the person's push (its violations come from compliance). :class:`StiffCartesianPlant` is the
seed's kind of robot in Cartesian space, ``paper-exp`` (and the other Cartesian scenarios) with
``plant_kind="stiff"``.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import positive
from ..systems import CartesianSystem
from .plants.base import Plant


class StiffCartesianPlant(Plant):
    """Cartesian computed force/torque tracking with feedforward of the desired acceleration and of the measured
    human wrench, saturated actuators, and the desired trajectory's own integrator.

    Per step, with the desired state ``x_k`` at the start of the step as setpoint (kept from the previous call,
    from ``reset`` on the first), the step's desired acceleration ``u_k``, the actual state ``(p, q, v, w)``
    and the human wrench ``f_h = [f; tau]``::

        a_cmd = u_k + K e + D (twist_d - twist)           e = [p_d - p; 2 sign(eta) eps of q_d * conj(q)]
        F_cmd = M_c a_cmd + d_c twist - f_h                (M_c = diag(m, m, m, I, I, I): the controller's model)
        F     = clip(F_cmd, -limit, limit)                 (force_limit per axis, torque_limit per axis)
        a     = (F + f_h - d twist) / M                    (the robot's physics: M, d)

    and ``a`` drives the actual state by the :class:`~safetyfilter.CartesianSystem`'s explicit Euler step, the
    desired trajectory's own integrator. With the exact model (``M = M_c``, ``d = d_c``: the default) and no
    saturation ``a = a_cmd`` (used as such, so no round-off enters), and started on the desired state the actual
    state *equals* the desired one bit for bit until an actuator saturates. After a saturation the feedback
    (``K = omega^2``, ``D = 2 zeta omega``) brings it back. ``saturated`` is set on every step where ``F_cmd``
    exceeded a limit, ``max_torque_ratio`` is ``max_i |F_cmd_i| / limit_i`` (recorded as
    ``Trajectory.torque_ratio``). No gyroscopic term: the rotational inertia is a scalar.

    Parameters
    ----------
    dt
        Control period (s).
    mass, inertia
        Apparent Cartesian mass (kg) and rotational inertia (kg m^2) of the end effector: 5 kg and 0.1 kg m^2
        as the PD robot's.
    omega, damping_ratio
        Bandwidth (rad/s) and damping ratio of the error dynamics: 50 rad/s (8 Hz), critically damped.
    viscous, rotational_viscous
        Viscous friction (N s/m, N m s/rad), known to the controller: 10 and 0.2 as the PD robot's.
    force_limit, torque_limit
        Actuator limits per axis (N, N m): 80 N and 8 N m by default, so that holding the pose against the
        strongest pushes of ``paper-exp`` (80 N, 6 N m, plus what braking needs) saturates and weaker ones
        do not.
    compensate_wrench
        Feed the measured human wrench forward (True: a wrist force/torque sensor, as the seed's robot).

    Raises
    ------
    ValueError
        For a non-positive parameter, or gains the explicit Euler step does not represent
        (``omega * dt > 0.5``).
    """

    def __init__(self, dt: float, *, mass: float = 5.0, inertia: float = 0.1, omega: float = 50.0,
                 damping_ratio: float = 1.0, viscous: float = 10.0, rotational_viscous: float = 0.2,
                 force_limit: float = 150.0, torque_limit: float = 15.0, compensate_wrench: bool = True):
        super().__init__(positive(dt, "dt"))
        self.omega, self.damping_ratio = positive(omega, "omega"), positive(damping_ratio, "damping_ratio")
        if self.omega * self.dt > 0.5:
            raise ValueError(f"omega * dt = {self.omega * self.dt:.3g} > 0.5: lower omega or dt")
        self.kp, self.kd = self.omega ** 2, 2.0 * self.damping_ratio * self.omega
        self.force_limit, self.torque_limit = positive(force_limit, "force_limit"), positive(torque_limit,
                                                                                             "torque_limit")
        if not isinstance(compensate_wrench, bool):
            raise TypeError(f"compensate_wrench must be True or False, got {compensate_wrench!r}")
        self.compensate_wrench = compensate_wrench
        self.system = CartesianSystem(self.dt)
        # the controller's model, then the physics (equal unless with_physics changes the latter)
        self._model = (positive(mass, "mass"), positive(inertia, "inertia"), _nonneg(viscous, "viscous"),
                       _nonneg(rotational_viscous, "rotational_viscous"))
        self._set_physics(*self._model)
        self._limit = np.array([self.force_limit] * 3 + [self.torque_limit] * 3)
        self._inv_limit = 1.0 / self._limit
        m, i, d, dr = self._model
        self._M_c, self._d_c = np.array([m] * 3 + [i] * 3), np.array([d] * 3 + [dr] * 3)
        self._a, self._F, self._e = np.zeros(6), np.zeros(6), np.zeros(6)
        self.setpoint = None
        self._max_ratio = 0.0

    def _set_physics(self, mass: float, inertia: float, viscous: float, rotational_viscous: float) -> None:
        self.mass, self.inertia, self.viscous, self.rotational_viscous = mass, inertia, viscous, rotational_viscous
        self._M = np.array([mass] * 3 + [inertia] * 3)
        self._d = np.array([viscous] * 3 + [rotational_viscous] * 3)
        self.exact_model = (mass, inertia, viscous, rotational_viscous) == self._model

    def with_physics(self, *, mass: float, inertia: float, viscous: float,
                     rotational_viscous: float) -> StiffCartesianPlant:
        """A copy whose physical mass, inertia and friction are these while its controller keeps the present
        model (a model error: :func:`~safetyfilter.harness.perturbations.model_error_plant`).

        Parameters
        ----------
        mass, inertia
            The robot's physical Cartesian mass (kg) and rotational inertia (kg m^2), > 0.
        viscous, rotational_viscous
            Its physical viscous friction (N s/m, N m s/rad), >= 0.

        Returns
        -------
        safetyfilter.harness.tracking.StiffCartesianPlant
            The copy (this plant is unchanged).

        Raises
        ------
        ValueError
            For a non-positive mass or inertia or a negative friction.
        """
        m, i, d, dr = self._model
        out = StiffCartesianPlant(self.dt, mass=m, inertia=i, omega=self.omega, damping_ratio=self.damping_ratio,
                                  viscous=d, rotational_viscous=dr, force_limit=self.force_limit,
                                  torque_limit=self.torque_limit, compensate_wrench=self.compensate_wrench)
        out._set_physics(positive(mass, "mass"), positive(inertia, "inertia"), _nonneg(viscous, "viscous"),
                         _nonneg(rotational_viscous, "rotational_viscous"))
        return out

    @property
    def max_torque_ratio(self) -> float:
        """``max_i |F_cmd_i| / limit_i`` of the last step (> 1: saturated)."""
        return self._max_ratio

    def describe(self) -> dict:
        """The plant's parameters, for report headers.

        Returns
        -------
        dict
            ``plant`` (``"stiff"``), the controller's model and gains, the limits, and ``physics`` when the
            physical model differs from the controller's.
        """
        m, i, d, dr = self._model
        out = {"plant": "stiff", "mass": m, "inertia": i, "omega": self.omega, "damping_ratio": self.damping_ratio,
               "viscous": d, "rotational_viscous": dr, "force_limit": self.force_limit,
               "torque_limit": self.torque_limit, "compensate_wrench": self.compensate_wrench}
        if not self.exact_model:
            out["physics"] = {"mass": self.mass, "inertia": self.inertia, "viscous": self.viscous,
                              "rotational_viscous": self.rotational_viscous}
        return out

    def reset(self, desired_state) -> None:
        """Start the actual robot at (a copy of) ``desired_state``, unsaturated.

        Parameters
        ----------
        desired_state
            The run's initial :class:`~safetyfilter.CartesianState`; it is also the first step's setpoint.
        """
        super().reset(desired_state)
        self.setpoint = desired_state.copy()
        self._max_ratio = 0.0

    def step(self, desired_state, desired_accel, wrench) -> None:
        """Advance the actual state one step (see the class docstring), in place.

        Parameters
        ----------
        desired_state
            The desired state *after* this step: it becomes the next step's setpoint.
        desired_accel
            (6,) this step's desired acceleration ``u_k``.
        wrench
            (6,) the human wrench ``[f; tau]`` of this step.
        """
        s, sp, a, F, e = self.state, self.setpoint, self._a, self._F, self._e
        np.subtract(sp.position, s.position, out=e[:3])
        dw, dx, dy, dz = sp.quaternion.tolist()
        qw, qx, qy, qz = s.quaternion.tolist()
        if (dw, dx, dy, dz) == (qw, qx, qy, qz):  # exactly zero: the products below would leave round-off
            e[3:] = 0.0
        else:
            k = 2.0 if dw * qw + dx * qx + dy * qy + dz * qz >= 0.0 else -2.0  # the shortest way round
            e[3:] = (k * (-dw * qx + dx * qw - dy * qz + dz * qy), k * (-dw * qy + dx * qz + dy * qw - dz * qx),
                     k * (-dw * qz - dx * qy + dy * qx + dz * qw))
        e *= self.kp
        np.subtract(sp.twist, s.twist, out=a)
        a *= self.kd
        a += e
        a += desired_accel  # a_cmd
        np.multiply(self._M_c, a, out=F)
        np.multiply(self._d_c, s.twist, out=e)
        F += e
        if self.compensate_wrench:
            F -= wrench
        np.abs(F, out=e)
        e *= self._inv_limit
        self._max_ratio = float(e.max())
        self.saturated = self._max_ratio > 1.0
        if self.saturated or not self.exact_model:
            np.clip(F, -self._limit, self._limit, out=F)
            F += wrench
            np.multiply(self._d, s.twist, out=e)
            F -= e
            np.divide(F, self._M, out=a)
        self.system.step(s, a, out=s)
        sp.position[...] = desired_state.position  # the next step's setpoint
        sp.quaternion[...] = desired_state.quaternion
        sp.twist[...] = desired_state.twist


def _nonneg(value, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v
