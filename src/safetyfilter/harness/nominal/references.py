"""Reference poses for the nominal controller: fixed or moving in time, vectorized over a time grid."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..._validation import as_unit_quaternion, as_vector


def smoothstep(t, start: float, end: float) -> np.ndarray:
    """Minimum-jerk transition from 0 (``t <= start``) to 1 (``t >= end``): ``10 s^3 - 15 s^4 + 6 s^5``.

    Continuous up to the second derivative, so a reference or a push built from it never kicks the
    admittance with a jump in acceleration.

    Parameters
    ----------
    t : float or array_like
        Time(s).
    start, end : float
        The transition's start and end, ``end > start``.

    Returns
    -------
    numpy.ndarray
        The transition at ``t``, of ``t``'s shape, in [0, 1].

    Raises
    ------
    ValueError
        ``end <= start``.
    """
    if not end > start:
        raise ValueError(f"smoothstep needs end > start, got start={start!r}, end={end!r}")
    s = np.clip((np.asarray(t, dtype=float) - start) / (end - start), 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def quat_from_rotvec(rotvec) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` of rotation vectors, (3,) -> (4,) or (N, 3) -> (N, 4).

    Parameters
    ----------
    rotvec : array_like
        Rotation vectors (axis times angle in radians), (3,) or (N, 3).

    Returns
    -------
    numpy.ndarray
        (4,) or (N, 4) unit quaternions.
    """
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
        """Positions (N, 3) and unit quaternions ``(w, x, y, z)`` (N, 4) at ``times`` (N,).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        tuple of numpy.ndarray
            ``(P, Q)``: positions (N, 3) and unit quaternions (N, 4).

        Raises
        ------
        NotImplementedError
            On the base class: every reference implements it.
        """
        raise NotImplementedError

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The pose at one time (through :meth:`sample`).

        Parameters
        ----------
        t : float
            Time in seconds.

        Returns
        -------
        tuple of numpy.ndarray
            ``(p, q)``: position (3,) and unit quaternion (4,).
        """
        P, Q = self.sample(np.array([float(t)]))
        return P[0], Q[0]


class FixedPose(Reference):
    """A reference that does not move.

    Parameters
    ----------
    position : array_like
        (3,) the reference position (m).
    quaternion : array_like
        (4,) the reference orientation ``(w, x, y, z)``, norm within 1e-6 of 1 (renormalized).

    Raises
    ------
    TypeError
        ``position`` or ``quaternion`` is not numeric.
    ValueError
        ``position`` not 3 finite numbers; ``quaternion`` not 4 finite numbers of unit norm.
    """

    def __init__(self, position, quaternion=(1.0, 0.0, 0.0, 0.0)):
        self.position = as_vector(position, "position", 3)
        self.quaternion = as_unit_quaternion(quaternion, "quaternion")

    def sample(self, times):
        """The fixed pose, repeated for every time.

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        tuple of numpy.ndarray
            ``(P, Q)``: positions (N, 3) and unit quaternions (N, 4).
        """
        n = np.asarray(times).shape[0]
        return np.tile(self.position, (n, 1)), np.tile(self.quaternion, (n, 1))


class PoseTrajectory(Reference):
    """A moving reference from vectorized functions of time.

    ``position(times) -> (N, 3)``; ``rotation(times) -> (N, 3)`` world-frame rotation vectors (the reference
    orientation is ``exp(rotation(t))``), or ``None`` for the identity. The returned quaternions are
    normalized.

    Parameters
    ----------
    position : callable
        ``position(times) -> (N, 3)`` positions (m) at a time array (N,).
    rotation : callable, optional
        ``rotation(times) -> (N, 3)`` world-frame rotation vectors (rad); ``None``: the identity.

    Raises
    ------
    TypeError
        ``position`` or ``rotation`` is not callable.
    """

    def __init__(self, position: Callable[[np.ndarray], np.ndarray],
                 rotation: Callable[[np.ndarray], np.ndarray] | None = None):
        if not callable(position) or (rotation is not None and not callable(rotation)):
            raise TypeError("position and rotation must be callables of a time array")
        self.position, self.rotation = position, rotation

    def sample(self, times):
        """Positions (N, 3) and unit quaternions (N, 4) from the functions at ``times`` (N,).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        tuple of numpy.ndarray
            ``(P, Q)``: positions (N, 3) and unit quaternions (N, 4).

        Raises
        ------
        ValueError
            A function returns an array that is not (N, 3) or not finite.
        """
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
