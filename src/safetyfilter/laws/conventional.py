"""The conventional invariance law, the seed's eq. (13)."""

from __future__ import annotations

import numpy as np

from .._validation import strict_keywords
from ..errors import ConfigurationError
from .base import RECOVERY_STALL_TIME, RECOVERY_STEPS, Law, _Kernel


@strict_keywords
class InvarianceLaw(Law):
    """The conventional invariance law, the seed paper's equation (13), as an upper bound on the pseudo input.

    Active rows ``K = {Phi >= 0}`` with ``Phi`` from (6). On an active row ``z = min(z_nom, zhat)`` with
    ``zhat = 0`` if ``hdot < 0`` (moving away: do not accelerate back) and ``zhat = gamma`` otherwise. This is
    (13) case by case: ``z_nom`` if ``Phi < 0``, or ``hdot < 0`` and ``z_nom <= 0``, or ``z_nom <= gamma``; ``0``
    if ``hdot < 0`` and ``z_nom > 0``; ``gamma`` otherwise. Relative-degree-1 rows: ``zhat = gamma``. No ``dt``:
    the law is continuous-time, and in discrete time it chatters along a boundary (seed section IV).

    *Far outside the set.* (13) lets a violated row that has turned back coast home at the rate it had when it
    turned (at most ``T |gamma|``): from a metre outside, under an outward push, that takes minutes. So, with
    ``recovery=True`` (the default), a row deeper than ``d = 100 T^2 |gamma|`` outside (1.8 mm for ``T`` = 1 ms
    and ``gamma`` = -18; ``T`` is the filter's step) is braked back at ``gamma`` until it returns at least at
    ``sqrt(2 |gamma| h)``: it comes back from depth ``h`` in about ``2 sqrt(2 h / |gamma|)`` seconds, whatever
    the nominal command does, and crosses the last ``d`` at ``sqrt(2 |gamma| d)`` or faster. Within ``d``
    (which holds the law's own penetration from contacts up to about 1 m/s) a violated row is braked back only
    if it returns slower than ``h / (2 s)``: (13) leaves a row that its last braking step left at
    ``hdot = -1e-17`` coasting there for ever; one more step at ``gamma`` sends it home in ``h / (T |gamma|)``.
    In sampled runs that rule fires rarely (after a braking step ``|hdot|`` is up to ``T |gamma|``, far above
    ``h / 2 s``): on ``paper-sim``, ``paper-exp``, ``corner`` and ``overconstrained`` the results are those of (13)
    to the last digit; inside the set this is (13) exactly. Without a step (no ``dt`` anywhere) ``d = 0``.
    ``recovery=False``: (13) as printed everywhere.

    Parameters
    ----------
    recovery : bool
        Brake violated rows back (see above); ``False``: (13) as printed.

    Raises
    ------
    ConfigurationError
        ``recovery`` not a bool (``True``/``False``, or a numpy bool).
    """

    name = "conventional"
    _parameters = ("recovery",)

    def __init__(self, recovery: bool = True):
        if not isinstance(recovery, (bool, np.bool_)):
            raise ConfigurationError(f"recovery must be True or False, got {recovery!r}")
        self.recovery = bool(recovery)

    def describe(self) -> dict:
        return {"law": self.name, "recovery": self.recovery}

    def _kernel(self, gamma, rd, dt):
        return _ConventionalKernel(self, gamma, rd, dt)


class _ConventionalKernel(_Kernel):
    def __init__(self, law: InvarianceLaw, gamma, rd, dt):
        super().__init__(law, gamma, rd, dt)
        # within this depth outside the set the law is (13) as printed (see InvarianceLaw)
        self.recovery_depth = np.full(self.m, 0.0) if dt is None else RECOVERY_STEPS * dt * dt * -gamma

    def _return_rate(self, h) -> np.ndarray:
        """The rate at which a violated row counts as returning (``recovery=True``): ``sqrt(2a h)`` deeper than
        the recovery depth, ``h / RECOVERY_STALL_TIME`` within it; 0 inside the set (``h <= 0``)."""
        depth = np.maximum(h, 0.0)
        deep = np.sqrt(depth * self.two_a)
        near = depth * (1.0 / RECOVERY_STALL_TIME)
        return np.where(h <= self.recovery_depth, near, deep)

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        self._phi_continuous(h, hdot)
        out.active[...] = out.phi >= 0.0  # the active set K of (13)
        if not out.active.any():
            return self._idle(z_nom)
        self._flag_violated(h)
        # "moving away" (zhat = 0) is hdot < 0 inside the set: (13). Outside it, with recovery, the row must
        # return at least at _return_rate: else it is braked back at gamma (a row that turned would coast home
        # at the rate it had, for minutes under an outward push, or stall at hdot = -1e-17)
        if self.law.recovery:
            moving_away = hdot < -self._return_rate(h)
        else:
            moving_away = hdot < 0.0
        if self.has_rd1:
            moving_away &= self.rd2  # a relative-degree-1 row: zhat = gamma
        out.zhat[...] = np.where(moving_away, 0.0, self.gamma)
        return self._finish_bound(z_nom)
