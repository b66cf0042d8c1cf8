"""Control barrier function (CBF) laws in the law interface: the exponential CBF and the discrete-time CBF.

Convention of this project: a row is safe where ``h <= 0`` (a CBF text's barrier is ``b = -h >= 0``). Every
row carries its pseudo input ``z = A u + b`` (``z = hddot`` on relative-degree-2 rows, ``z = hdot`` on
relative-degree-1 rows). Both laws bound ``z`` on *every* row at *every* step by a linear function of the
state, ``zhat = -k1 hdot - k0 h`` (relative degree 2) or ``zhat = -alpha h`` (relative degree 1): unlike the
invariance laws, which leave a row alone until its stopping distance reaches the boundary, a CBF shapes the
approach all the time (it binds once ``zhat <= z_nom``, a few millimetres out at contact speeds).

**Why the set holds in sampled time.** Write ``p1 >= p2 > 0`` for the rates with ``k1 = p1 + p2`` and
``k0 = p1 p2`` (the roots of ``s^2 + k1 s + k0`` are ``-p1, -p2``) and ``psi = hdot + p1 h``. On the explicit
Euler model of a row (``h+ = h + T hdot``, ``hdot+ = hdot + T z``; exact for rows linear in the position of
the Cartesian system), ``z <= zhat`` gives ``z + p1 hdot <= -p2 psi``, hence

    psi+ = psi + T (z + p1 hdot) <= (1 - T p2) psi,      h+ = (1 - T p1) h + T psi.

So if ``T p1 <= 1``, a state with ``h <= 0`` and ``psi <= 0`` keeps both: the set
``{h <= 0, hdot + p1 h <= 0}`` is invariant for the sampled system, not only in continuous time, and such
rows never penetrate. Both laws report ``phi = h + max(hdot, 0) / p1`` (``phi <= 0`` is exactly that set; the
analogue of the invariance function's ``h + hdot^2 / (2|gamma|)``). Relative-degree-1 rows:
``h+ = h + T z <= (1 - T alpha) h``, invariant for ``T alpha <= 1``, ``phi = h``. Nonlinear rows (cone,
sphere) and manipulator rows follow the Euler model to first order only: their penetration is measured, not
promised.

Outputs per step (:class:`~safetyfilter.laws.LawResult`): ``active`` = rows whose bound binds (``zhat <= z_nom``)
and rows on or past their boundary (``h >= 0``, held whether binding or not, so that a correction of other
rows cannot push them further out); ``zhat`` the CBF bound on active rows (``+inf`` elsewhere); ``bound`` the
CBF bound on every row (``max(., z_nom)`` on inactive rows, where it is above ``z_nom`` anyway): the QP
backends enforce the CBF condition on every row. The rows' ``gamma`` is not used by these laws: their
braking follows from the gains and the state, and far outside the set it grows without limit
(``k0 h + k1 hdot``): with input bounds the backend relaxes or falls back and says so in ``detail``.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import strict_keywords
from ..errors import ConfigurationError
from .base import Law, _Kernel

ECBF_POLE = 100.0
"""Default rate (1/s) of both poles of the exponential CBF (``k1 = 200``, ``k0 = 1e4``) and of its
relative-degree-1 rows (``alpha = 100``); see :class:`ExponentialCBF` for how it was chosen."""
DCBF_RATE = 0.1
"""Default per-step decay of both stages of the discrete CBF (``gamma1 = gamma2 = 0.1``)."""
_TOL = 1e-9  # relative slack on "T p <= 1" and on the real-roots test, for values given in round decimals


def _positive(value, name: str) -> float:
    if isinstance(value, bool):
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}") from exc
    if not math.isfinite(v) or v <= 0:
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _rates(k0: float, k1: float) -> tuple[float, float]:
    """The rates ``p1 >= p2 > 0`` with ``k1 = p1 + p2``, ``k0 = p1 p2``; refuses complex roots."""
    disc = k1 * k1 - 4.0 * k0
    if disc < -_TOL * k1 * k1:
        raise ConfigurationError(
            f"k1^2 must be >= 4 k0 (the roots of s^2 + k1 s + k0 real and negative), got k0={k0:g}, k1={k1:g} "
            f"(k1^2 - 4 k0 = {disc:g}): with complex roots the barrier oscillates and the set is not invariant")
    root = math.sqrt(max(disc, 0.0))
    p1 = 0.5 * (k1 + root)
    return p1, k0 / p1


class _CBFKernel(_Kernel):
    """``zhat = c_h h + c_v hdot`` on every row, ``phi = h + max(hdot, 0) / p1`` (see the module docstring)."""

    def __init__(self, law: Law, gamma, rd, dt, k0: float, k1: float, alpha: float, p1: float):
        super().__init__(law, gamma, rd, dt)
        self.c_h = np.where(self.rd2, -k0, -alpha)
        self.c_v = np.where(self.rd2, -k1, 0.0)
        self.inv_p1 = np.where(self.rd2, 1.0 / p1, 0.0)
        self._full = np.zeros(self.m)  # this step's CBF bound on every row (evaluate)

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        out.phi[...] = h + np.maximum(hdot, 0.0) * self.inv_p1
        self._full = full = h * self.c_h + hdot * self.c_v  # the CBF bound on every row
        # active: the bound binds, or the row is on or past its boundary (held, binding or not)
        out.active[...] = (full <= z_nom) | (h >= 0.0)
        if not out.active.any():
            return self._idle(z_nom)
        self._flag_violated(h)
        out.zhat[...] = full
        return self._finish_bound(z_nom)

    def _fill_bound(self) -> None:
        """The CBF condition on every row; ``max(., z_nom)`` on inactive rows (a no-op: there it is above)."""
        out = self.out
        np.maximum(self._full, self._last[2], out=out.bound)
        out.bound[out.active] = out.zhat[out.active]


def _check_step(dt: float | None, rates: dict[str, float], law: str) -> None:
    """Refuse a step on which the Euler model of a row would overshoot: ``dt * rate <= 1`` for every rate."""
    if dt is None:
        return
    for name, rate in rates.items():
        if dt * rate > 1.0 + _TOL:
            raise ConfigurationError(
                f"the {law} law's {name} = {rate:g} 1/s is too fast for the step dt = {dt:g} s: dt * {name} must be "
                f"<= 1 (else one Euler step crosses the boundary: h+ = (1 - dt {name}) h + ...)")


@strict_keywords
class ExponentialCBF(Law):
    """The exponential (high-order) CBF for relative degree 2 (Nguyen and Sreenath 2016; Xiao and Belta 2019).

    With ``b = -h`` the ECBF condition ``bddot + k1 bdot + k0 b >= 0`` reads, per row,

        z <= zhat = -k1 hdot - k0 h          (relative degree 2),
        z <= zhat = -alpha h                 (relative degree 1: hdot <= -alpha h, the first-order CBF).

    As a cascade (the high-order CBF form): ``psi1 = hdot + p1 h``, ``psi1dot + p2 psi1 <= 0`` with
    ``k1 = p1 + p2``, ``k0 = p1 p2``. The ECBF is valid only if the roots ``-p1, -p2`` of ``s^2 + k1 s + k0`` are
    real and negative, so this law requires ``k0 > 0``, ``k1 > 0`` and ``k1^2 >= 4 k0`` (complex roots, still
    with negative real parts, make the comparison system oscillate through ``h = 0``). ``phi`` is
    ``h + max(hdot, 0) / p1`` with ``p1`` the larger rate: ``phi <= 0`` is the set ``{h <= 0, hdot + p1 h <= 0}``,
    which the condition keeps invariant (the larger of the two invariant sets the two factorizations give).
    On the Euler model it is invariant in sampled time too when ``T p1 <= 1`` and ``T alpha <= 1`` (module
    docstring); binding it with a ``dt`` that breaks this is refused. The law has no ``dt`` of its own: it takes
    the system's when a :class:`~safetyfilter.SafetyFilter` binds it, and a filter on a system without ``dt``
    refuses it (a :class:`~safetyfilter.ConfigurationError`: the check could not be made, and poles too fast for
    the step would let linear rows penetrate on steps reported ``ok``). :meth:`~safetyfilter.laws.Law.evaluate`
    (one evaluation, no step) checks nothing.

    Defaults, chosen on the seed's experiment (``paper-exp``: box rows ``gamma`` = -18 m/s^2, cone rows -12
    rad/s^2, ``T`` = 1 ms). On a row coasting (``z_nom = 0``) towards its boundary, the law binds at
    ``h = -2 hdot / p`` and its braking peaks at ``p hdot / e``: measured on the Euler row at ``T`` = 1 ms with
    ``p = 100``, 11.6, 15.5 and 19.4 m/s^2 for contacts at 0.3, 0.4 and 0.5 m/s (the invariance laws brake at
    18), binding 6, 8 and 10 mm before the boundary (the invariance laws at the stopping distance, 2.5-6.9 mm).
    ``T p = 0.1``: well inside the sampled-time condition.

    Parameters
    ----------
    k0 : float, optional
        Position gain (1/s^2), default ``1e4``.
    k1 : float, optional
        Rate gain (1/s), default ``200`` (with ``k0``: a double pole at -100/s, critically damped).
    alpha : float, optional
        Rate (1/s) of the first-order CBF on relative-degree-1 rows, default 100.
    poles : (float, float), optional
        The roots of ``s^2 + k1 s + k0`` instead of ``k0``, ``k1``: real and negative, e.g. ``(-100, -100)``
        (``k1 = -(s1 + s2)``, ``k0 = s1 s2``). Not together with ``k0`` or ``k1``.

    Raises
    ------
    ConfigurationError
        a gain that is not a finite number > 0, complex roots (``k1^2 < 4 k0``), or ``poles`` with ``k0``/``k1``,
        not two real negative numbers.
    """

    name = "ecbf"
    _parameters = ("k0", "k1", "alpha", "p1", "p2")
    needs_step = True

    def __init__(self, k0: float | None = None, k1: float | None = None, alpha: float = ECBF_POLE, *,
                 poles: tuple[float, float] | None = None):
        if poles is not None:
            if k0 is not None or k1 is not None:
                raise ConfigurationError("give either poles or k0 and k1, not both")
            try:
                s1, s2 = (float(s) for s in poles)
            except (TypeError, ValueError) as exc:
                raise ConfigurationError(f"poles must be two real numbers < 0, got {poles!r}") from exc
            if not (math.isfinite(s1) and math.isfinite(s2)) or s1 >= 0 or s2 >= 0:
                raise ConfigurationError(f"poles must be two real numbers < 0 (the roots of s^2 + k1 s + k0), "
                                         f"got {poles!r}")
            k0, k1 = s1 * s2, -(s1 + s2)
        self.k0 = _positive(ECBF_POLE ** 2 if k0 is None else k0, "k0")
        self.k1 = _positive(2.0 * ECBF_POLE if k1 is None else k1, "k1")
        self.alpha = _positive(alpha, "alpha")
        self.p1, self.p2 = _rates(self.k0, self.k1)

    def describe(self) -> dict:
        return {"law": self.name, "k0": self.k0, "k1": self.k1, "alpha": self.alpha,
                "poles": (-self.p1, -self.p2)}

    def _kernel(self, gamma, rd, dt):
        _check_step(dt, {"p1": self.p1, "alpha": self.alpha}, self.name)
        return _CBFKernel(self, gamma, rd, dt, self.k0, self.k1, self.alpha, self.p1)


@strict_keywords
class DiscreteCBF(Law):
    """A discrete-time CBF on the sampled system (Agrawal and Sreenath 2017), high-order form for relative
    degree 2.

    The discrete CBF condition with ``b = -h`` (``b_{k+1} - b_k >= -gamma b_k``) reads ``h_{k+1} <= (1 - gamma)
    h_k``, ``0 < gamma <= 1``: ``h`` decays towards the boundary by at most the fraction ``gamma`` per step and
    so never crosses it. For relative degree 2 ``h_{k+1}`` does not depend on ``u_k``, so the condition is
    stacked (the discrete high-order CBF):

    1. ``psi0_k = h_k``;
    2. ``psi1_k = psi0_{k+1} - (1 - gamma1) psi0_k``; on the Euler model ``h_{k+1} = h + T hdot``:
       ``psi1 = gamma1 h + T hdot``;
    3. the condition ``psi1_{k+1} <= (1 - gamma2) psi1_k``, with ``h_{k+1} = h + T hdot`` and
       ``hdot_{k+1} = hdot + T z``: ``gamma1 (h + T hdot) + T (hdot + T z) <= (1 - gamma2)(gamma1 h + T hdot)``;
    4. solved for ``z``: ``T^2 z <= -gamma1 gamma2 h - (gamma1 + gamma2) T hdot``, so

        zhat = -(gamma1 gamma2 / T^2) h - ((gamma1 + gamma2) / T) hdot     (relative degree 2),
        zhat = -(gamma1 / T) h                                             (relative degree 1),

    the last from ``h + T z <= (1 - gamma1) h``.

    Whenever ``psi1 <= 0`` and ``h <= 0``: ``h_{k+1} = (1 - gamma1) h + psi1 <= 0`` and ``psi1`` stays ``<= 0``, so
    the set is invariant and linear rows never penetrate. The bound is symmetric in ``gamma1``, ``gamma2``,
    so the larger of the two may serve as the first stage: ``phi = h + max(hdot, 0) T / max(gamma1, gamma2)``,
    ``phi <= 0`` the larger invariant set. On the Euler model this law *is* the exponential CBF
    (:class:`ExponentialCBF`) with poles ``-gamma1 / T``, ``-gamma2 / T`` and ``alpha = gamma1 / T``; what it adds
    is the parametrization per step, which stays valid (``gamma <= 1``) at any ``T``.

    Defaults: at ``T`` = 1 ms, 0.1 each is the :class:`ExponentialCBF` default (a double pole at -100/s: the
    braking figures there), the same law to rounding on ``paper-exp``; at another ``T`` they differ (the
    per-step rates scale with ``1/T``: at 2 ms, poles at -50/s).

    Parameters
    ----------
    dt : float
        The sampling step ``T`` (s) the condition is stated on; must equal the system's.
    gamma1 : float, optional
        Per-step decay of the first stage, in ``(0, 1]``; default 0.1.
    gamma2 : float, optional
        Per-step decay of the second stage, in ``(0, 1]``; default 0.1.

    Raises
    ------
    ConfigurationError
        ``dt`` not > 0, or a ``gamma`` outside ``(0, 1]``.
    """

    name = "dcbf"
    _parameters = ("gamma1", "gamma2")

    def __init__(self, dt: float, gamma1: float = DCBF_RATE, gamma2: float = DCBF_RATE):
        self.dt = _positive(dt, "dt")
        for name, value in (("gamma1", gamma1), ("gamma2", gamma2)):
            v = _positive(value, name)
            if v > 1.0:
                raise ConfigurationError(f"{name} must be in (0, 1] (the per-step decay of the discrete CBF; above 1 "
                                         f"h_(k+1) <= (1 - {name}) h_k crosses the boundary), got {value!r}")
            setattr(self, name, v)

    def describe(self) -> dict:
        return {"law": self.name, "dt": self.dt, "gamma1": self.gamma1, "gamma2": self.gamma2}

    def _kernel(self, gamma, rd, dt):
        T, g1, g2 = self.dt, self.gamma1, self.gamma2
        return _CBFKernel(self, gamma, rd, dt, g1 * g2 / (T * T), (g1 + g2) / T, g1 / T, max(g1, g2) / T)
