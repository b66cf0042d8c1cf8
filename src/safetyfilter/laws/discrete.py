"""The discrete invariance law: exact for the sampled system (the discrete viability kernel)."""

from __future__ import annotations

import math

import numpy as np

from .._validation import positive, real_number, strict_keywords
from ..errors import ConfigurationError
from .base import Law, _Kernel


@strict_keywords
class DiscreteInvarianceLaw(Law):
    """An invariance law that is exact for the sampled (explicit Euler) system; beyond the seed.

    A relative-degree-2 row that evolves as an Euler double integrator, ``h+ = h + T hdot``,
    ``hdot+ = hdot + T z`` (exactly so for rows linear in the position of the Cartesian system), and brakes at
    ``a = |gamma|``, travels ``T v, T (v - T a), ...`` until its rate is non-positive. Its exact discrete
    stopping distance is

        D(v) = T sum_{j >= 0} max(v - j T a, 0) = T (m v - T a m (m - 1) / 2),  m = ceil(v / (T a)),

    zero for ``v <= 0``, piecewise linear and increasing in ``v``; the viability kernel is ``h + D(hdot) <= 0``.
    From a state in the kernel, braking at ``gamma`` keeps it there (``D(v) = T v + D(v - T a)``), so the
    kernel is invariant and lies in ``h <= 0``: linear rows never penetrate, not even by the ``T hdot`` of the
    continuous laws.

    The law takes the largest ``z <= z_nom`` whose next state stays in the kernel,
    ``h + T hdot + D(hdot + T z) <= 0``, i.e. ``zhat = (D^-1(d) - hdot) / T`` with ``d = -(h + T hdot)``. ``D`` is
    inverted in closed form on its linear pieces: the piece ``m`` holding ``d`` is
    ``m = max(1, ceil((sqrt(1 + 8 d / (T^2 a)) - 1) / 2))`` (the breakpoints are ``D(m T a) = T^2 a m(m+1)/2``)
    and ``D^-1(d) = (d + T^2 a m (m - 1) / 2) / (T m)``. For ``d <= T^2 a`` this is ``d / T``, and the same
    formula serves ``d < 0`` (past the boundary after this step: come back to it on the next position
    update). That extension is the first piece continued, so the bound is continuous at ``d = 0``, where a
    row sliding along its boundary sits at round-off: no kick, no chatter. Then ``zhat = max(zhat, gamma_min)``;
    inside the kernel ``zhat >= gamma >= gamma_min``, so the clamp only limits recovery from outside it.

    Outputs: ``phi = h + D(hdot)`` (the kernel function of the current state); ``active`` = rows whose
    nominal next state would leave the kernel (``zhat <= z_nom``: the binding ones) and rows on or past their
    boundary (``h >= 0``), binding or not: an inactive row is no constraint for the correction (14) of the
    others, which could push a violated row further out step after step.
    Relative-degree-1 rows: ``zhat = max(-h / T, gamma_min)``, ``phi = h``. Nonlinear rows (cone, spheres, custom
    rows, a manipulator's task rows) are made Euler double integrators by the filter: the law asks for it
    (``needs_prediction``), and a :class:`~safetyfilter.SafetyFilter` on a system with ``predictor()`` hands it
    their sampled rate ``(h(x+) - h) / T`` and pseudo input ``(h(x++) - 2 h(x+) + h) / T^2``, predicted through
    the system's own integrator, and the backend their linearization (``docs/laws.md``, "Exact on every row").

    Parameters
    ----------
    dt : float
        The integrator step ``T`` (> 0, s); the filter's system must have the same.
    gamma_min : float
        The floor on ``zhat`` (finite, < 0): the most braking the law may ask.

    Raises
    ------
    ValueError
        ``dt`` not a finite number > 0.
    safetyfilter.ConfigurationError
        ``gamma_min`` not finite and < 0.
    """

    name = "discrete"
    needs_prediction = True

    def __init__(self, dt: float, gamma_min: float = -200.0):
        self.dt = positive(dt, "dt")
        gamma_min = real_number(gamma_min, "gamma_min", "a finite number < 0")
        if not math.isfinite(gamma_min) or gamma_min >= 0:
            raise ConfigurationError(f"gamma_min must be finite and < 0, got {gamma_min!r}")
        self.gamma_min = gamma_min

    def describe(self) -> dict:
        return {"law": self.name, "dt": self.dt, "gamma_min": self.gamma_min}

    def _kernel(self, gamma, rd, dt):
        return _DiscreteKernel(self, gamma, rd, dt)


def stopping_distance(v, dt: float, gamma) -> np.ndarray:
    """Exact discrete stopping distance ``D(v)`` of the Euler double integrator braking at ``|gamma|``.

    Parameters
    ----------
    v : array_like
        The rates ``hdot`` (<= 0 gives 0).
    dt : float
        The step ``T`` (> 0).
    gamma : float or array_like
        The braking (< 0).

    Returns
    -------
    numpy.ndarray
        ``D(v)``, the broadcast shape of ``v`` and ``gamma``.
    """
    v = np.asarray(v, dtype=float)
    Ta = dt * np.abs(np.asarray(gamma, dtype=float))
    m = np.ceil(np.maximum(v, 0.0) / Ta)
    return np.where(v > 0.0, dt * (m * v - Ta * m * (m - 1) / 2), 0.0)


def stopping_distance_inverse(d, dt: float, gamma) -> np.ndarray:
    """The largest ``v`` with ``D(v) <= d``; continued as ``d / T`` for ``d < 0`` (see the law).

    Parameters
    ----------
    d : array_like
        The distances.
    dt : float
        The step ``T`` (> 0).
    gamma : float or array_like
        The braking (< 0).

    Returns
    -------
    numpy.ndarray
        ``D^-1(d)``, the broadcast shape of ``d`` and ``gamma``.
    """
    d = np.asarray(d, dtype=float)
    T2a = dt * dt * np.abs(np.asarray(gamma, dtype=float))
    m = np.maximum(1.0, np.ceil((np.sqrt(1.0 + 8.0 * np.maximum(d, 0.0) / T2a) - 1.0) / 2.0))
    return (d + T2a * m * (m - 1) / 2) / (dt * m)


class _DiscreteKernel(_Kernel):
    """The discrete law on whole arrays; the formulas are the class docstring's (``D`` and its inverse)."""

    def __init__(self, law: DiscreteInvarianceLaw, gamma, rd, dt):
        super().__init__(law, gamma, rd, dt)
        T = law.dt
        a = np.abs(gamma)
        self.T, self.gamma_min = T, law.gamma_min
        # the constants of D and D^-1, grouped as the core groups them (src/core/laws.hpp)
        self.inv_Ta = 1.0 / (T * a)
        self.half_Ta = 0.5 * T * a
        self.half_T2a = 0.5 * T * T * a
        self.eight_inv_T2a = 8.0 / (T * T * a)
        self.half_inv_a = 0.5 / a
        self._full: np.ndarray | None = None  # this step's kernel bound on every row, when the law computed it

    def _stopping_distance(self, hdot) -> np.ndarray:
        """``D(v) = T (m v - T a m (m - 1) / 2)``, ``m = ceil(v / (T a))``, ``v = max(hdot, 0)``."""
        v = np.maximum(hdot, 0.0)
        m = np.ceil(v * self.inv_Ta)
        return (m * v - m * (m - 1.0) * self.half_Ta) * self.T

    def _may_bind(self, h, hdot, z_nom, d) -> bool:
        """Whether some row may be active, by a sufficient test for "none is": ``D(v) <= T v + v^2 / (2a)`` for
        ``v >= 0``, so a nominal next state with ``h+ + T v+ + v+^2 / (2a) < 0`` is inside the kernel; and no row
        has ``h >= 0``. A relative-degree-1 row is active exactly when ``max(h + T z_nom, h) >= 0``.

        Not only for speed: the compiled core makes the same test (``laws.hpp``), and an idle step of either
        engine is then idle on the other too, also where the exact test is at round-off."""
        T = self.T
        vp = np.maximum(z_nom * T + hdot, 0.0)  # the nominal next rate, its positive part
        test = np.maximum((vp * self.half_inv_a + T) * vp - d, h)
        if self.has_rd1:
            test = np.where(self.rd1, np.maximum(z_nom * T + h, h), test)
        return bool((test >= 0.0).any())

    def _kernel_bound(self, h, hdot, d) -> np.ndarray:
        """``zhat = max((D^-1(d) - hdot) / T, gamma_min)`` on every row (``-h / T`` on rd-1 rows): the piece ``m``
        of ``D`` that holds ``d``, then ``D^-1(d) = (d + T^2 a m (m - 1) / 2) / (T m)``."""
        T = self.T
        m = np.ceil((np.sqrt(np.maximum(d, 0.0) * self.eight_inv_T2a + 1.0) - 1.0) * 0.5)
        m = np.maximum(m, 1.0)
        v_max = ((m - 1.0) * m * self.half_T2a + d) / (m * T)  # D^-1(d)
        zhat = (v_max - hdot) * (1.0 / T)
        if self.has_rd1:
            zhat = np.where(self.rd1, h * (-1.0 / T), zhat)
        return np.maximum(zhat, self.gamma_min)

    def _fill_bound(self) -> None:
        """The discrete law's guard is its own bound: the kernel bound on every row, ``max(., z_nom)`` where
        inactive (there it is above ``z_nom`` already, unless ``gamma_min`` clamps it)."""
        out = self.out
        h, hdot, z_nom = self._last
        full = self._full if self._full is not None else self._kernel_bound(h, hdot, hdot * -self.T - h)
        np.maximum(full, z_nom, out=out.bound)
        out.bound[out.active] = out.zhat[out.active]

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        self._full = None
        out.phi[...] = np.where(self.rd2, self._stopping_distance(hdot), 0.0) + h  # phi = h + D(hdot)
        d = hdot * -self.T - h  # d = -(h + T hdot): the room left after this step's position update
        if not self._may_bind(h, hdot, z_nom, d):
            out.active.fill(False)
            return self._idle(z_nom)
        full = self._full = self._kernel_bound(h, hdot, d)
        # active: the nominal next state would leave the kernel, or the row is on or past its boundary (held,
        # binding or not)
        out.active[...] = (full <= z_nom) | (h >= 0.0)
        if not out.active.any():
            return self._idle(z_nom)  # (zhat stays +inf on every row)
        out.zhat[...] = full
        self._flag_violated(h)
        return self._finish_bound(z_nom)
