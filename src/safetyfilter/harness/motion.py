"""Moving geometry for scenarios: seeded paths of a sphere's centre with bounded acceleration.

A :class:`SpherePath` is a chain of minimum-jerk moves between seeded waypoints: on a move of length ``D`` over
``T`` seconds the centre follows ``c(t) = c_0 + (c_1 - c_0) s(t / T)`` with ``s(x) = 10 x^3 - 15 x^4 + 6 x^5``, at
rest at every waypoint. The largest acceleration on such a move is ``(10 / sqrt(3)) D / T^2`` (where
``s''(x) = 60 x - 180 x^2 + 120 x^3`` peaks, at ``x = 1/2 -+ sqrt(3)/6``), so each move's duration is chosen as
``T = sqrt((10 / sqrt(3)) D / a_max)``: the path's acceleration never exceeds ``max_acceleration``, and the
velocity and acceleration it reports are the exact derivatives of its position.

An :class:`ObstacleMotion` ties a path to a :class:`~safetyfilter.Sphere` (its first centre): before every
step, :func:`~safetyfilter.harness.simulate` calls :meth:`ObstacleMotion.apply` with the step's time, which hands
the sphere its centre, velocity and acceleration through ``Sphere.update`` (every filter built on the sphere
sees them on that step).
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import as_vector
from ..errors import ConfigurationError

PEAK = 10.0 / math.sqrt(3.0)
"""The largest ``|s''|`` of the minimum-jerk profile ``s(x) = 10 x^3 - 15 x^4 + 6 x^5`` on ``[0, 1]``."""


def _profile(x: float) -> tuple[float, float, float]:
    """``s``, ``s'`` and ``s''`` of the minimum-jerk profile at ``x`` in [0, 1]."""
    x2 = x * x
    return (x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - 2.0 * x + x2),
            60.0 * x * (1.0 - 3.0 * x + 2.0 * x2))


class SpherePath:
    """A seeded path of a point through waypoints, minimum-jerk moves with bounded acceleration.

    From ``start`` the point waits ``delay`` s, then moves through ``waypoints`` (each move timed so that its
    acceleration peaks at ``max_acceleration``), pausing ``dwell`` s at each; after the last it stays there.
    :meth:`random` draws the waypoints from a box with a seed.

    Parameters
    ----------
    start : array_like
        (3,) the first position (m).
    waypoints : array_like
        (k, 3) the positions to move through, in order (k >= 1).
    max_acceleration : float
        The largest acceleration of any move (m/s^2), > 0.
    delay : float
        Seconds at ``start`` before the first move, >= 0.
    dwell : float
        Seconds at rest at each waypoint, >= 0.

    Attributes
    ----------
    start : numpy.ndarray
        (3,).
    waypoints : numpy.ndarray
        (k, 3).
    max_acceleration : float
    times : numpy.ndarray
        (k,) the time each move starts.
    durations : numpy.ndarray
        (k,) each move's duration (0 for a move of length 0).

    Raises
    ------
    ValueError
        Non-finite positions, ``waypoints`` not of shape (k, 3) with k >= 1, ``max_acceleration`` not > 0, or a
        negative ``delay`` or ``dwell``.
    """

    def __init__(self, start, waypoints, max_acceleration: float, delay: float = 0.0, dwell: float = 0.0):
        self.start = as_vector(start, "start", 3)
        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1 or not np.isfinite(pts).all():
            raise ConfigurationError(f"waypoints must be a finite (k, 3) array with k >= 1, got shape {pts.shape}")
        a = float(max_acceleration)
        if not (math.isfinite(a) and a > 0):
            raise ConfigurationError(f"max_acceleration must be finite and > 0, got {max_acceleration!r}")
        for name, value in (("delay", delay), ("dwell", dwell)):
            if not (math.isfinite(float(value)) and float(value) >= 0):
                raise ConfigurationError(f"{name} must be finite and >= 0, got {value!r}")
        self.waypoints, self.max_acceleration = pts.copy(), a
        self._from = np.vstack([self.start, pts[:-1]])
        lengths = np.linalg.norm(pts - self._from, axis=1)
        self.durations = np.sqrt(PEAK * lengths / a)
        t, times = float(delay), []
        for T in self.durations:
            times.append(t)
            t += float(T) + float(dwell)
        self.times = np.array(times)

    @classmethod
    def random(cls, seed: int, start, low, high, count: int, max_acceleration: float, delay: float = 0.0,
               dwell: float = 0.0) -> SpherePath:
        """Waypoints drawn uniformly in the box ``[low, high]`` with ``numpy.random.default_rng(seed)``.

        Parameters
        ----------
        seed : int
            The seed.
        start : array_like
            (3,) the first position.
        low, high : array_like
            (3,) the box the waypoints are drawn from (``low <= high``).
        count : int
            Number of waypoints, >= 1.
        max_acceleration, delay, dwell
            As for the constructor.

        Returns
        -------
        SpherePath

        Raises
        ------
        ValueError
            ``low > high`` on some axis, ``count < 1``, or a bad constructor argument.
        """
        lo, hi = as_vector(low, "low", 3), as_vector(high, "high", 3)
        if (lo > hi).any():
            raise ConfigurationError(f"low must be <= high on every axis, got low={lo.tolist()}, high={hi.tolist()}")
        if int(count) < 1:
            raise ConfigurationError(f"count must be >= 1, got {count!r}")
        rng = np.random.default_rng(seed)
        return cls(start, rng.uniform(lo, hi, size=(int(count), 3)), max_acceleration, delay, dwell)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at time ``t`` (s).

        Parameters
        ----------
        t : float
            The time.

        Returns
        -------
        tuple of numpy.ndarray
            ``(c, v, a)``, each (3,), new arrays.
        """
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        if k < 0:
            return self.start.copy(), np.zeros(3), np.zeros(3)
        T = float(self.durations[k])
        x = 1.0 if T == 0.0 else (t - self.times[k]) / T
        if x >= 1.0:
            return self.waypoints[k].copy(), np.zeros(3), np.zeros(3)
        s, ds, dds = _profile(x)
        delta = self.waypoints[k] - self._from[k]
        return self._from[k] + s * delta, (ds / T) * delta, (dds / (T * T)) * delta

    def describe(self) -> dict:
        """The path's parameters for a report header.

        Returns
        -------
        dict
        """
        return {"start": self.start.tolist(), "waypoints": self.waypoints.round(6).tolist(),
                "max_acceleration": self.max_acceleration, "move_times": self.times.round(6).tolist(),
                "move_durations": self.durations.round(6).tolist()}


class ObstacleMotion:
    """A :class:`SpherePath` driving a :class:`~safetyfilter.Sphere`'s (first) centre.

    Parameters
    ----------
    sphere : safetyfilter.Sphere
        The moving sphere (its constraint object, shared with the filters built on it).
    path : SpherePath
        Its centre's path.
    known : bool
        Hand the filter the path's velocity and acceleration (default); ``False`` gives only the centre, as a
        vision system that measures positions would (the rows then take the sphere as still at each step).

    Raises
    ------
    TypeError
        ``sphere`` without ``update``, or ``path`` not a :class:`SpherePath`.
    """

    def __init__(self, sphere, path: SpherePath, known: bool = True):
        if not callable(getattr(sphere, "update", None)):
            raise TypeError(f"sphere must be a Sphere constraint (with update()), got {type(sphere).__name__}")
        if not isinstance(path, SpherePath):
            raise TypeError(f"path must be a SpherePath, got {type(path).__name__}")
        self.sphere, self.path, self.known = sphere, path, bool(known)

    def apply(self, t: float) -> None:
        """Move the sphere to the path's state at ``t``.

        Parameters
        ----------
        t : float
            The step's time (s).
        """
        c, v, a = self.path.at(t)
        if self.known:
            self.sphere.update(center=c, velocity=v, acceleration=a)
        else:
            self.sphere.update(center=c)

    def describe(self) -> dict:
        """The motion's parameters for a report header.

        Returns
        -------
        dict
        """
        return {"sphere": self.sphere.name, "known": self.known, **self.path.describe()}
