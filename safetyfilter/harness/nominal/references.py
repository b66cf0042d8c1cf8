"""Reference poses for the nominal controller: fixed or moving in time, vectorized over a time grid."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..._validation import as_unit_quaternion, as_vector


def smoothstep(t, start: float, end: float) -> np.ndarray:
    """Minimum-jerk transition from 0 (``t <= start``) to 1 (``t >= end``): ``10 s^3 - 15 s^4 + 6 s^5``.

    Continuous up to the second derivative, so a reference or a push built from it never kicks the
    admittance with a jump in acceleration.
    """
    if not end > start:
        raise ValueError(f"smoothstep needs end > start, got start={start!r}, end={end!r}")
    s = np.clip((np.asarray(t, dtype=float) - start) / (end - start), 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def quat_from_rotvec(rotvec) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` of rotation vectors, (3,) -> (4,) or (N, 3) -> (N, 4)."""
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle -> 1/2 as angle -> 0; the series keeps it accurate there
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(angle > 1e-4, np.sin(half) / angle, 0.5 - angle * angle / 48.0)
    return np.concatenate([np.cos(half), k * rv], axis=-1)


class Reference:
    """A reference pose ``(p_ref, q_ref)`` as a function of time.

    :meth:`sample` evaluates it on a whole time grid at once (the simulation does that before its loop);
    :meth:`pose` at one time.
    """

    def sample(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and unit quaternions ``(w, x, y, z)`` (N, 4) at ``times`` (N,)."""
        raise NotImplementedError

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        P, Q = self.sample(np.array([float(t)]))
        return P[0], Q[0]


class FixedPose(Reference):
    """A reference that does not move."""

    def __init__(self, position, quaternion=(1.0, 0.0, 0.0, 0.0)):
        self.position = as_vector(position, "position", 3)
        self.quaternion = as_unit_quaternion(quaternion, "quaternion")

    def sample(self, times):
        n = np.asarray(times).shape[0]
        return np.tile(self.position, (n, 1)), np.tile(self.quaternion, (n, 1))


class PoseTrajectory(Reference):
    """A moving reference from vectorized functions of time.

    ``position(times) -> (N, 3)``; ``rotation(times) -> (N, 3)`` world-frame rotation vectors (the reference
    orientation is ``exp(rotation(t))``), or ``None`` for the identity. The returned quaternions are
    normalized.
    """

    def __init__(self, position: Callable[[np.ndarray], np.ndarray],
                 rotation: Callable[[np.ndarray], np.ndarray] | None = None):
        if not callable(position) or (rotation is not None and not callable(rotation)):
            raise TypeError("position and rotation must be callables of a time array")
        self.position, self.rotation = position, rotation

    def sample(self, times):
        times = np.asarray(times, dtype=float)
        n = times.shape[0]
        P = np.asarray(self.position(times), dtype=float)
        if P.shape != (n, 3) or not np.isfinite(P).all():
            raise ValueError(f"the reference position function must return finite (N, 3), got {P.shape}")
        if self.rotation is None:
            return P, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        R = np.asarray(self.rotation(times), dtype=float)
        if R.shape != (n, 3) or not np.isfinite(R).all():
            raise ValueError(f"the reference rotation function must return finite (N, 3), got {R.shape}")
        return P, quat_from_rotvec(R)
