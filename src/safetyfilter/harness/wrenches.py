"""Human wrench profiles ``[f, tau]`` (6,) over time: what the person applies to the end effector.

A profile is a callable ``wrench(t) -> (6,)`` with a vectorized :meth:`WrenchProfile.sample` that the
simulation calls once on its whole time grid. Forces in N, torques in N m, world frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validation import as_vector, positive
from .nominal.references import smoothstep


class WrenchProfile:
    """A wrench as a function of time; :meth:`~WrenchProfile.sample` gives (N, 6) on a time grid.

    A subclass overrides :meth:`sample` (vectorized) or ``__call__`` (one time); each default is written in
    terms of the other.
    """

    def sample(self, times) -> np.ndarray:
        """The wrench at every time of ``times`` (this default calls the profile once per time).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        numpy.ndarray
            (N, 6) ``[f, tau]`` per time (N, N m).
        """
        times = np.asarray(times, dtype=float)
        return np.array([self(t) for t in times.tolist()], dtype=float).reshape(times.shape[0], 6)

    def __call__(self, t: float) -> np.ndarray:
        return self.sample(np.array([float(t)]))[0]


class ZeroWrench(WrenchProfile):
    """Nobody touches the robot."""

    def sample(self, times):
        """Zeros, (N, 6).

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        numpy.ndarray
            (N, 6) zeros.
        """
        return np.zeros((np.asarray(times).shape[0], 6))


@dataclass(frozen=True)
class Push:
    """One push: ramps up (minimum jerk) over ``rise`` s from ``start``, holds ``hold`` s, ramps down over
    ``fall`` s. ``wrench`` (6,) is its peak ``[f, tau]``.

    A plain record: :class:`Pushes` validates it.

    Parameters
    ----------
    start : float
        Onset time (s).
    rise : float
        Ramp-up duration (s), > 0.
    hold : float
        Duration at the peak (s), >= 0.
    fall : float
        Ramp-down duration (s), > 0.
    wrench : tuple of float
        (6,) the peak ``[f, tau]`` (N, N m).
    """

    start: float
    rise: float
    hold: float
    fall: float
    wrench: tuple[float, float, float, float, float, float]

    @property
    def end(self) -> float:
        """The time the push is over, ``start + rise + hold + fall`` (s)."""
        return self.start + self.rise + self.hold + self.fall

    def envelope(self, times) -> np.ndarray:
        """The push's profile in [0, 1] (its fraction of the peak) at ``times``.

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        numpy.ndarray
            (N,) values in [0, 1].

        Raises
        ------
        ValueError
            ``rise`` or ``fall`` <= 0 (see :func:`~safetyfilter.harness.smoothstep`).
        """
        up = smoothstep(times, self.start, self.start + self.rise)
        down = smoothstep(times, self.end - self.fall, self.end)
        return up * (1.0 - down)


class Pushes(WrenchProfile):
    """The sum of :class:`Push` es: smooth (twice differentiable) onsets and releases, as a hand's.

    Parameters
    ----------
    pushes : sequence of safetyfilter.harness.Push
        The pushes (they may overlap: their wrenches add).

    Raises
    ------
    TypeError
        An element that is not a :class:`Push`, or a push's ``wrench`` that is not numeric.
    ValueError
        A push with ``rise`` or ``fall`` not finite and > 0, ``hold < 0``, or a ``wrench`` that is not 6 finite
        numbers.
    """

    def __init__(self, pushes: Sequence[Push]):
        self.pushes = tuple(pushes)
        for p in self.pushes:
            if not isinstance(p, Push):
                raise TypeError(f"pushes must be Push objects, got {type(p).__name__}")
            positive(p.rise, "rise")
            positive(p.fall, "fall")
            if p.hold < 0:
                raise ValueError(f"hold must be >= 0, got {p.hold!r}")
            as_vector(p.wrench, "wrench", 6)

    def sample(self, times):
        """The summed wrench at ``times``.

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        numpy.ndarray
            (N, 6) ``[f, tau]`` (N, N m).
        """
        times = np.asarray(times, dtype=float)
        out = np.zeros((times.shape[0], 6))
        for p in self.pushes:
            out += p.envelope(times)[:, None] * np.asarray(p.wrench, dtype=float)
        return out


def _random_direction(rng) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


class RandomPushes(Pushes):
    """Seeded random pushes and twists of random direction and magnitude, like a person's.

    Two independent streams (a hand pushes and twists at different moments), each a sequence of
    :class:`Push` es from ``start`` until ``duration``: direction uniform on the sphere, magnitude uniform in
    ``[0.25, 1] * max_force`` (``max_torque``), rise and fall uniform in ``ramp`` s, hold uniform in ``hold``
    s, and the next push after a gap uniform in ``gap`` s (a negative gap overlaps two pushes). The same seed
    gives the same profile.

    Parameters
    ----------
    seed : int
        Seed of the random generator (``numpy.random.default_rng``).
    duration : float
        No push starts at or after this time (s), > 0.
    max_force : float
        Largest force magnitude (N), >= 0 (0: no pushes).
    max_torque : float
        Largest torque magnitude (N m), >= 0 (0: no twists).
    start : float
        Earliest onset (s); the first push of each stream comes after a gap uniform in
        ``[0, max(gap[1], 0)]``.
    ramp, hold, gap : tuple of float
        ``(low, high)`` ranges (s) of the rise and fall, the hold and the gap between pushes; ``ramp`` must
        be > 0 and ``hold`` >= 0.

    Attributes
    ----------
    seed : int
        As given.
    max_force : float
        As given.
    max_torque : float
        As given.

    Raises
    ------
    ValueError
        ``duration`` not finite and > 0; ``max_force`` or ``max_torque`` < 0; ``ramp`` or ``hold`` ranges
        that draw a rise or fall <= 0 or a hold < 0.
    """

    def __init__(self, seed: int, duration: float, max_force: float, max_torque: float, *, start: float = 0.1,
                 ramp=(0.15, 0.4), hold=(0.1, 0.8), gap=(-0.2, 0.5)):
        duration = positive(duration, "duration")
        if max_force < 0 or max_torque < 0:
            raise ValueError(f"max_force and max_torque must be >= 0, got {max_force!r}, {max_torque!r}")
        rng = np.random.default_rng(seed)
        pushes = []
        for part, peak in ((slice(0, 3), float(max_force)), (slice(3, 6), float(max_torque))):
            t = start + rng.uniform(0.0, max(gap[1], 0.0))
            while t < duration and peak > 0:
                w = np.zeros(6)
                w[part] = _random_direction(rng) * rng.uniform(0.25, 1.0) * peak
                p = Push(t, rng.uniform(*ramp), rng.uniform(*hold), rng.uniform(*ramp), tuple(w.tolist()))
                pushes.append(p)
                t = p.end + rng.uniform(*gap)
        super().__init__(pushes)
        self.seed, self.max_force, self.max_torque = seed, float(max_force), float(max_torque)


class SampledWrench(WrenchProfile):
    """A recorded wrench: ``values`` (K, 6) at increasing ``times`` (K,), linearly interpolated, held at the
    ends.

    Parameters
    ----------
    times : array_like
        (K,) strictly increasing sample times (s).
    values : array_like
        (K, 6) the wrench ``[f, tau]`` at those times (N, N m).

    Raises
    ------
    TypeError
        ``times`` is not numeric.
    ValueError
        ``times`` not a finite 1-D array or not strictly increasing; ``values`` not finite or not (K, 6).
    """

    def __init__(self, times, values):
        self.times = as_vector(times, "times")
        v = np.asarray(values, dtype=float)
        if v.shape != (self.times.shape[0], 6) or not np.isfinite(v).all():
            raise ValueError(f"values must be finite with shape ({self.times.shape[0]}, 6), got {v.shape}")
        if (np.diff(self.times) <= 0).any():
            raise ValueError("times must be strictly increasing")
        self.values = v

    def sample(self, times):
        """The interpolated wrench at ``times``.

        Parameters
        ----------
        times : numpy.ndarray
            (N,) times in seconds.

        Returns
        -------
        numpy.ndarray
            (N, 6) ``[f, tau]`` (N, N m).
        """
        times = np.asarray(times, dtype=float)
        return np.stack([np.interp(times, self.times, self.values[:, j]) for j in range(6)], axis=1)
