"""The seed's simulated robot: a PD-controlled, damped double integrator (section V)."""

from __future__ import annotations

import math

import numpy as np

from ..._validation import nonnegative, positive
from ..plants.base import Plant


class PDDoubleIntegrator(Plant):
    """The end effector as a damped double integrator, position-controlled by a PD law with saturation.

    Per translational axis (and likewise for rotation, with ``e = 2 sign(eta) eps`` of ``q_d * q^-1 = (eta, eps)``,
    the rotation vector to first order, as the orientation error, and the world-frame angular velocity)::

        m a = sat(K (p_d - p) + D (v_d - v)) - d v + f_human

    ``sat`` clips each component at ``force_limit`` (``torque_limit``): the actuators' limit; ``saturated``
    says whether it clipped in the last step. There is no acceleration feedforward: the robot lags the
    desired trajectory (a constant velocity ``v`` leaves an error ``d v / K``, a sudden stop an overshoot of
    order ``v / omega_n``), and the person's push deflects it by ``f / K``, so ``overshoot_actual`` can exceed
    ``overshoot``, as the seed's experiment shows (Fig. 11).

    The seed gives none of these numbers. Defaults: the apparent Cartesian mass of a light arm at its wrist,
    ``m = 5`` kg and ``I = 0.1`` kg m^2 (radius of gyration 0.14 m); a closed loop of ``omega_n = 50`` rad/s
    (8 Hz, a stiff position-controlled arm with harmonic drives) with damping ratio 0.7 including the
    plant's own viscous friction: ``K = m omega_n^2 = 12500`` N/m, ``D = 2 * 0.7 m omega_n - d = 340`` Ns/m
    with ``d = 10`` Ns/m; ``K_r = I omega_n^2 = 250`` Nm/rad, ``D_r = 6.8`` Nms/rad with ``d_r = 0.2``
    Nms/rad; limits 150 N and 15 N m per axis, above what the scenarios' people apply, so that only a hard
    push saturates. A push of 30 N deflects it by 2.4 mm, a twist of 3.5 N m by 0.8 deg.

    Integration: semi-implicit Euler at ``dt`` (velocity first, then the pose on the new velocity; the
    quaternion to first order, renormalized), stable for these gains at 1 kHz. It is the simulated physics,
    not the filter's model.

    Parameters
    ----------
    dt : float
        The step in seconds, > 0.
    mass : float
        ``m`` (kg), > 0.
    inertia : float
        ``I`` (kg m^2), > 0.
    stiffness : float
        ``K`` (N/m), > 0.
    damping : float
        ``D`` (Ns/m), >= 0.
    viscous : float
        The plant's viscous friction ``d`` (Ns/m), >= 0.
    rotational_stiffness : float
        ``K_r`` (Nm/rad), > 0.
    rotational_damping : float
        ``D_r`` (Nms/rad), >= 0.
    rotational_viscous : float
        ``d_r`` (Nms/rad), >= 0.
    force_limit : float
        Saturation of each force component (N), > 0.
    torque_limit : float
        Saturation of each torque component (N m), > 0.

    Raises
    ------
    ValueError
        A parameter that is not finite or out of its range (named in the message), or gains for which
        ``omega_n * dt > 0.5`` (translation ``sqrt(K / m)``, rotation ``sqrt(K_r / I)``): the Euler step would
        not represent the closed loop.
    """

    def __init__(self, dt: float, *, mass=5.0, inertia=0.1, stiffness=12500.0, damping=340.0, viscous=10.0,
                 rotational_stiffness=250.0, rotational_damping=6.8, rotational_viscous=0.2,
                 force_limit=150.0, torque_limit=15.0):
        super().__init__(positive(dt, "dt"))
        self.mass, self.inertia = positive(mass, "mass"), positive(inertia, "inertia")
        self.stiffness, self.damping = positive(stiffness, "stiffness"), nonnegative(damping, "damping")
        self.viscous = nonnegative(viscous, "viscous")
        self.rotational_stiffness = positive(rotational_stiffness, "rotational_stiffness")
        self.rotational_damping = nonnegative(rotational_damping, "rotational_damping")
        self.rotational_viscous = nonnegative(rotational_viscous, "rotational_viscous")
        self.force_limit = positive(force_limit, "force_limit")
        self.torque_limit = positive(torque_limit, "torque_limit")
        for name, k, m in (("translation", self.stiffness, self.mass),
                           ("rotation", self.rotational_stiffness, self.inertia)):
            if math.sqrt(k / m) * self.dt > 0.5:
                raise ValueError(f"PD {name}: omega_n * dt = {math.sqrt(k / m) * self.dt:.3g} > 0.5; the Euler "
                                 "integration would not represent the closed loop: lower the gain or dt")

    def describe(self) -> dict:
        return {"plant": "pd", "mass": self.mass, "inertia": self.inertia, "K": self.stiffness, "D": self.damping,
                "d": self.viscous, "K_r": self.rotational_stiffness, "D_r": self.rotational_damping,
                "d_r": self.rotational_viscous, "force_limit": self.force_limit, "torque_limit": self.torque_limit}

    def step(self, desired_state, desired_accel, wrench) -> None:
        """Advance the actual pose and twist by one ``dt`` under the PD law and the wrench (in place).

        Parameters
        ----------
        desired_state : safetyfilter.CartesianState
            The desired state at the end of the step (the PD setpoint).
        desired_accel : numpy.ndarray
            Unused: the PD law has no acceleration feedforward.
        wrench : numpy.ndarray
            (6,) the human wrench ``[f, tau]`` on the robot (N, N m).
        """
        s = self.state
        p, q, v, self.saturated = self._advance(s.position.tolist(), s.quaternion.tolist(), s.twist.tolist(),
                                                desired_state.position.tolist(), desired_state.quaternion.tolist(),
                                                desired_state.twist.tolist(), wrench.tolist())
        s.position[...] = p
        s.twist[...] = v
        s.quaternion[...] = q

    def _track(self, desired: dict, desired_accel, wrench) -> tuple[dict, np.ndarray, None]:
        """:meth:`step` after step along a whole desired trajectory, on floats (the simulation's path when no row
        needs the actual state during the run): ``desired`` holds the desired state at the end of each step
        (``position`` (N, 3), ``quaternion`` (N, 4), ``twist`` (N, 6)), ``wrench`` (N, 6) the wrench of each
        step. Returns the actual state at the start of each step (the same fields, (N, ...)), ``saturated``
        (N,) (of the step that led to it; the first: the state before the first step) and ``None`` (no torque
        ratio); the plant ends as after the N steps."""
        s, advance = self.state, self._advance
        p, q, v, sat = s.position.tolist(), s.quaternion.tolist(), s.twist.tolist(), self.saturated
        P, Q, V, sats = [], [], [], []
        for dp, dq, dv, w in zip(desired["position"].tolist(), desired["quaternion"].tolist(),
                                 desired["twist"].tolist(), wrench.tolist(), strict=True):
            P.append(p)
            Q.append(q)
            V.append(v)
            sats.append(sat)
            p, q, v, sat = advance(p, q, v, dp, dq, dv, w)
        s.position[...] = p
        s.twist[...] = v
        s.quaternion[...] = q
        self.saturated = sat
        n = len(P)
        actual = {"position": np.array(P, dtype=float).reshape(n, 3),
                  "quaternion": np.array(Q, dtype=float).reshape(n, 4),
                  "twist": np.array(V, dtype=float).reshape(n, 6)}
        return actual, np.array(sats, dtype=bool), None

    _track.step = step  # the step it replays: a subclass that overrides step is stepped step by step

    def _advance(self, position, quaternion, twist, d_position, d_quaternion, d_twist, wrench
                 ) -> tuple[tuple, tuple, tuple, bool]:
        """One step on floats: the actual (``position``, ``quaternion``, ``twist``) towards the desired one under
        ``wrench``; returns the new ``(position, quaternion, twist, saturated)`` (the one place of this
        arithmetic: :meth:`step` and :meth:`_track` call it)."""
        T = self.dt
        px, py, pz = position
        qw, qx, qy, qz = quaternion
        vx, vy, vz, wx, wy, wz = twist
        dpx, dpy, dpz = d_position
        dw, dx, dy, dz = d_quaternion
        dvx, dvy, dvz, dwx, dwy, dwz = d_twist
        fx, fy, fz, tx, ty, tz = wrench
        K, D, lim = self.stiffness, self.damping, self.force_limit
        Fx, Fy, Fz = K * (dpx - px) + D * (dvx - vx), K * (dpy - py) + D * (dvy - vy), K * (dpz - pz) + D * (dvz - vz)
        # orientation error 2 sign(eta) eps of q_d * conj(q) = (eta, eps): 2 sin(theta/2) about the error axis,
        # the rotation vector to first order, the shortest way round
        ew = dw * qw + dx * qx + dy * qy + dz * qz
        k = 2.0 if ew >= 0.0 else -2.0
        ex = k * (-dw * qx + dx * qw - dy * qz + dz * qy)
        ey = k * (-dw * qy + dx * qz + dy * qw - dz * qx)
        ez = k * (-dw * qz - dx * qy + dy * qx + dz * qw)
        Kr, Dr, tlim = self.rotational_stiffness, self.rotational_damping, self.torque_limit
        Cx, Cy, Cz = Kr * ex + Dr * (dwx - wx), Kr * ey + Dr * (dwy - wy), Kr * ez + Dr * (dwz - wz)
        sat = not (-lim <= Fx <= lim and -lim <= Fy <= lim and -lim <= Fz <= lim
                   and -tlim <= Cx <= tlim and -tlim <= Cy <= tlim and -tlim <= Cz <= tlim)
        if sat:
            Fx, Fy, Fz = (min(max(F, -lim), lim) for F in (Fx, Fy, Fz))
            Cx, Cy, Cz = (min(max(C, -tlim), tlim) for C in (Cx, Cy, Cz))
        # semi-implicit Euler: velocities first, then the pose on the new velocities
        c, d, dr = T / self.mass, self.viscous, self.rotational_viscous
        vx, vy, vz = vx + c * (Fx - d * vx + fx), vy + c * (Fy - d * vy + fy), vz + c * (Fz - d * vz + fz)
        c = T / self.inertia
        wx, wy, wz = wx + c * (Cx - dr * wx + tx), wy + c * (Cy - dr * wy + ty), wz + c * (Cz - dr * wz + tz)
        # q+ = q + T/2 [0, w] * q, renormalized (the exponential map to first order: the robot's physics,
        # not the filter's model)
        h = 0.5 * T
        nw = qw - h * (wx * qx + wy * qy + wz * qz)
        nx = qx + h * (wx * qw + wy * qz - wz * qy)
        ny = qy + h * (wy * qw + wz * qx - wx * qz)
        nz = qz + h * (wz * qw + wx * qy - wy * qx)
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        return ((px + T * vx, py + T * vy, pz + T * vz), (nw * inv, nx * inv, ny * inv, nz * inv),
                (vx, vy, vz, wx, wy, wz), sat)
