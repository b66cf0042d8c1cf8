"""Cartesian admittance control, seed eqs. (15)-(16): the human pushes, the desired pose yields."""

from __future__ import annotations

import numpy as np

from ..._validation import as_diagonal
from ..nominal.base import Nominal
from ..nominal.references import FixedPose, Reference


class CartesianAdmittance(Nominal):
    """Translational and rotational admittance towards a reference pose, the seed paper's equations (15) and (16).

    Translation, (15) with the spring towards the reference ``p_ref(t)``::

        p_dd = M_p^-1 (f - D_p v - K_p (p - p_ref))

    Rotation, (16) with ``w`` the *world-frame* angular velocity (as :class:`~safetyfilter.CartesianSystem`
    integrates it, ``q+ = exp(T w / 2) * q``)::

        w_d = M_o^-1 (tau - D_o w - 2 Q K_o eps),   Q = eta I + [eps]x,

    where ``(eta, eps)`` is the error quaternion ``q_e = q * q_ref^-1`` (the rotation from the reference to
    the pose, in the world frame). Why this error: with ``q_dot = 1/2 [0, w] * q`` and a fixed reference,
    ``q_e_dot = 1/2 [0, w] * q_e``, so ``eps_dot = 1/2 (eta w + w x eps) = 1/2 Q^T w``. The potential
    ``U = 2 eps^T K_o eps`` then has ``U_dot = 2 eps^T K_o Q^T w = (2 Q K_o eps)^T w``: the seed's term is
    exactly the gradient of ``U`` with respect to world-frame rotations, so (16) is a spring-damper whose
    energy ``w^T M_o w / 2 + U`` decays at the rate ``w^T D_o w`` (plus the human's power ``tau . w``): a
    restoring torque. With ``q_ref^-1 * q`` (the reference-frame error) the same formula would need the
    angular velocity in the reference frame. For small angles ``q_e ~ (1, theta / 2)`` (``theta`` the rotation
    vector) and ``2 Q K_o eps ~ K_o theta``: a rotational spring of stiffness ``K_o``. For ``K_o = k I`` the
    torque is ``k sin(theta)`` about the error axis, the same for ``q_e`` and ``-q_e`` (no double-cover
    ambiguity); it vanishes again at 180 deg, an unstable equilibrium.

    The damper acts on the absolute velocity, as in (15)-(16): the person feels viscous damping with respect
    to the world; a moving reference enters through the springs only. Gains are scalars or three diagonal
    entries (the seed uses multiples of ``I_3``): stiffness and damping ``>= 0``, inertia ``> 0``.

    Parameters
    ----------
    reference : safetyfilter.harness.Reference, optional
        The pose the springs pull towards; default a :class:`~safetyfilter.harness.FixedPose` at the origin
        with the identity orientation.
    stiffness : float or array_like
        ``K_p`` (N/m), a scalar or 3 diagonal entries, >= 0.
    damping : float or array_like
        ``D_p`` (Ns/m), >= 0.
    inertia : float or array_like
        ``M_p`` (kg), > 0.
    rotational_stiffness : float or array_like
        ``K_o`` (Nm/rad), >= 0.
    rotational_damping : float or array_like
        ``D_o`` (Nms/rad), >= 0.
    rotational_inertia : float or array_like
        ``M_o`` (kg m^2), > 0.

    Raises
    ------
    TypeError
        ``reference`` is not a :class:`~safetyfilter.harness.Reference`, or a gain given as 3 entries that are
        not numbers.
    ValueError
        A gain that is not a scalar or 3 entries, not a number, not finite, or out of its range.
    """

    def __init__(self, reference: Reference | None = None, *, stiffness=600.0, damping=80.0, inertia=10.0,
                 rotational_stiffness=20.0, rotational_damping=7.0, rotational_inertia=1.0 / 3.0):
        if reference is None:
            reference = FixedPose([0.0, 0.0, 0.0])
        if not isinstance(reference, Reference):
            raise TypeError(f"reference must be a Reference (e.g. FixedPose), got {type(reference).__name__}")
        self.reference = reference
        self.stiffness = as_diagonal(stiffness, "stiffness", strict=False)
        self.damping = as_diagonal(damping, "damping", strict=False)
        self.inertia = as_diagonal(inertia, "inertia", strict=True)
        self.rotational_stiffness = as_diagonal(rotational_stiffness, "rotational_stiffness", strict=False)
        self.rotational_damping = as_diagonal(rotational_damping, "rotational_damping", strict=False)
        self.rotational_inertia = as_diagonal(rotational_inertia, "rotational_inertia", strict=True)
        self._times: list[float] = []
        self._refs: list[tuple] = []
        self._next = 0

    def describe(self) -> dict:
        return {"nominal": "admittance", "K_p": self.stiffness, "D_p": self.damping, "M_p": self.inertia,
                "K_o": self.rotational_stiffness, "D_o": self.rotational_damping, "M_o": self.rotational_inertia}

    def reset(self, times) -> None:
        """Sample the reference on the run's time grid once (a step at one of these times reads it from there).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) the run's sample times in seconds.

        Raises
        ------
        ValueError
            The reference's functions return arrays of the wrong shape or not finite
            (:meth:`~safetyfilter.harness.PoseTrajectory.sample`).
        """
        times = np.asarray(times, dtype=float)
        P, Q = self.reference.sample(times)
        self._times = times.tolist()
        self._refs = [tuple(r) for r in np.hstack([P, Q]).tolist()]
        self._next = 0

    def _reference_at(self, t: float) -> tuple:
        k = self._next
        if k < len(self._times) and self._times[k] == t:  # the run's next step: precomputed
            self._next = k + 1
            return self._refs[k]
        p, q = self.reference.pose(t)
        return (*p.tolist(), *q.tolist())

    def command(self, t, state, wrench, out):
        """The admittance's acceleration ``[p_dd, w_d]`` at time ``t``, written into ``out``.

        Parameters
        ----------
        t : float
            Time in seconds (the reference is read there).
        state : safetyfilter.CartesianState
            The desired state.
        wrench : numpy.ndarray
            (6,) the human wrench ``[f, tau]`` (N, N m).
        out : numpy.ndarray
            (6,) buffer.

        Returns
        -------
        numpy.ndarray
            ``out``.
        """
        # scalar arithmetic: for 3-vectors and quaternions floats are several times faster than numpy calls
        rpx, rpy, rpz, rw, rx, ry, rz = self._reference_at(t)
        px, py, pz = state.position.tolist()
        qw, qx, qy, qz = state.quaternion.tolist()
        vx, vy, vz, wx, wy, wz = state.twist.tolist()
        fx, fy, fz, tx, ty, tz = wrench.tolist()
        (kx, ky, kz), (dx, dy, dz), (mx, my, mz) = self.stiffness, self.damping, self.inertia
        ax = (fx - dx * vx - kx * (px - rpx)) / mx
        ay = (fy - dy * vy - ky * (py - rpy)) / my
        az = (fz - dz * vz - kz * (pz - rpz)) / mz
        # q_e = q * conj(q_ref) = (eta, e)
        eta = qw * rw + qx * rx + qy * ry + qz * rz
        ex = -qw * rx + qx * rw - qy * rz + qz * ry
        ey = -qw * ry + qx * rz + qy * rw - qz * rx
        ez = -qw * rz - qx * ry + qy * rx + qz * rw
        (kx, ky, kz), (dx, dy, dz), (mx, my, mz) = (self.rotational_stiffness, self.rotational_damping,
                                                    self.rotational_inertia)
        sx, sy, sz = kx * ex, ky * ey, kz * ez
        # 2 Q K_o eps = 2 (eta s + eps x s), s = K_o eps
        cx = 2.0 * (eta * sx + ey * sz - ez * sy)
        cy = 2.0 * (eta * sy + ez * sx - ex * sz)
        cz = 2.0 * (eta * sz + ex * sy - ey * sx)
        out[...] = (ax, ay, az, (tx - dx * wx - cx) / mx, (ty - dy * wy - cy) / my, (tz - dz * wz - cz) / mz)
        return out
