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
    def __init__(self, law: DiscreteInvarianceLaw, gamma, rd, dt):
        super().__init__(law, gamma, rd, dt)
        T, m = law.dt, self.m
        a = np.abs(gamma)
        self.T, self.inv_T, self.minus_T = np.full(m, T), np.full(m, 1.0 / T), np.full(m, -T)
        self.minus_inv_T = np.full(m, -1.0 / T)
        self.gamma_min = np.full(m, law.gamma_min)
        self.inv_Ta = 1.0 / (T * a)
        self.half_Ta = 0.5 * T * a
        self.half_T2a = 0.5 * T * T * a
        self.eight_inv_T2a = 8.0 / (T * T * a)
        self._ones = np.ones(m)
        self._half = np.full(m, 0.5)
        self._mv = np.zeros(m)
        self._d = np.zeros(m)
        self.half_inv_a = 0.5 / a
        self._full = np.zeros(m)  # this step's kernel bound on every row, when computed
        self._full_valid = False

    def _may_bind(self, h, hdot, z_nom, d) -> bool:
        """A cheap sufficient test for "no row is active": ``D(v) <= T v + v^2 / (2a)`` for ``v >= 0``, so a
        nominal next state with ``h+ + T v+ + v+^2 / (2a) < 0`` is inside the kernel; and no row has ``h >= 0``.
        A relative-degree-1 row is active exactly when ``max(h + T z_nom, h) >= 0`` (``zhat = -h / T <= z_nom``
        or on the boundary), so joint velocity rows keep the shortcut too."""
        t, mv = self._t, self._mv
        np.multiply(z_nom, self.T, t)
        t += hdot
        np.maximum(t, self._zeros, out=t)  # v+ (its positive part)
        np.multiply(t, self.half_inv_a, mv)
        mv += self.T
        mv *= t
        mv -= d
        np.maximum(mv, h, out=mv)
        if self.has_rd1:
            np.multiply(z_nom, self.T, t)
            t += h
            np.maximum(t, h, out=t)
            np.copyto(mv, t, where=self.rd1)
        np.greater_equal(mv, self._zeros, self._mask)
        return self.any(self._mask)

    def _kernel_bound(self, h, hdot, d, zhat) -> None:
        """``zhat = max((D^-1(d) - hdot) / T, gamma_min)`` on every row (``-h / T`` on rd-1 rows), into ``zhat``."""
        t, mv, one = self._t, self._mv, self._ones
        np.maximum(d, self._zeros, out=t)
        t *= self.eight_inv_T2a
        t += one
        np.sqrt(t, t)
        t -= one
        t *= self._half
        np.ceil(t, out=t)
        np.maximum(t, one, out=t)  # the piece m holding d
        np.subtract(t, one, mv)
        mv *= t
        mv *= self.half_T2a
        mv += d
        t *= self.T
        mv /= t  # D^-1(d)
        np.subtract(mv, hdot, zhat)
        zhat *= self.inv_T
        if self.has_rd1:
            np.copyto(zhat, h * self.minus_inv_T, where=self.rd1)
        np.maximum(zhat, self.gamma_min, out=zhat)

    def _fill_bound(self) -> None:
        """The discrete law's guard is its own bound: the kernel bound on every row, ``max(., z_nom)`` where
        inactive (there it is above ``z_nom`` already, unless ``gamma_min`` clamps it)."""
        out, bound = self.out, self.out.bound
        if self._full_valid:
            bound[...] = self._full
        else:  # an idle step: the bound was not needed by the law itself
            h, hdot, _ = self._last
            d = self._d
            np.multiply(hdot, self.minus_T, d)
            d -= h
            self._kernel_bound(h, hdot, d, bound)
        np.maximum(bound, self._last[2], out=bound)
        np.copyto(bound, out.zhat, where=out.active)

    def evaluate(self, h, hdot, z_nom):
        out, t, mv, d, one = self.out, self._t, self._mv, self._d, self._ones
        self._start(h, hdot, z_nom)
        self._full_valid = False
        # phi = h + D(hdot) = h + T (m v - T a m (m - 1) / 2), m = ceil(v / (T a)), v = max(hdot, 0)
        np.maximum(hdot, self._zeros, out=t)
        np.multiply(t, self.inv_Ta, mv)
        np.ceil(mv, out=mv)
        np.multiply(mv, t, out.phi)  # m v
        np.subtract(mv, one, t)
        mv *= t  # m (m - 1)
        mv *= self.half_Ta
        out.phi -= mv
        out.phi *= self.T
        if self.has_rd1:
            np.copyto(out.phi, self._zeros, where=self.rd1)
        out.phi += h
        np.multiply(hdot, self.minus_T, d)
        d -= h  # d = -(h + T hdot)
        if not self._may_bind(h, hdot, z_nom, d):
            out.active.fill(False)
            return self._idle(z_nom)
        full = self._full  # the bound on every row; out.zhat gets it only on a step with an active row
        self._kernel_bound(h, hdot, d, full)
        self._full_valid = True
        np.less_equal(full, z_nom, out.active)
        np.greater_equal(h, self._zeros, self._mask)  # on or past the boundary: held, binding or not
        out.active |= self._mask
        if not self.any(out.active):
            return self._idle(z_nom)  # (zhat stays +inf on every row: never written with the bound)
        out.zhat[...] = full
        self._flag_violated(h)
        return self._finish_bound(z_nom)
