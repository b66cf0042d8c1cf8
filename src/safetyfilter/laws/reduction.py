"""The chattering reduction, the seed's eqs. (19)-(24): as printed and with the derivation redone."""

from __future__ import annotations

import math

import numpy as np

from .._validation import positive, real_number, strict_keywords
from ..errors import ConfigurationError
from .base import _INF, VARIANTS, Law, _Kernel


@strict_keywords
class ChatteringReduction(Law):
    """Invariance control with chattering reduction, the seed paper's section IV, equations (19)-(24).

    The law looks one explicit Euler step ahead (``h+ = h + T hdot``, ``hdot+ = hdot + T z``). On an active
    relative-degree-2 row (``Phi >= 0`` from (6)):

    ``variant="corrected"`` (default), the derivation redone (docs/laws.md):

    - ``h <= 0``, ``hdot > 0``, ``h^2 - T^2 hdot^2 >= 0``: ``zhat = (h + sqrt(h^2 - T^2 hdot^2)) / T^2``, the
      root of ``Phi_{k+1} = 0`` of smaller magnitude (about ``-hdot^2 / (2|h|)``: brake to stop at the
      boundary). The printed (19) has ``4 T^2 hdot^2`` under the root, which does not solve ``Phi_{k+1} = 0``;
    - ``h <= 0``, ``hdot > 0`` with a negative discriminant (close to the boundary), or ``h > 0`` whatever
      ``hdot`` (violated): ``zhat = g gamma_vel + (1 - g) gamma_pos`` (22) with ``gamma_vel = -hdot / (n T)``
      (20) and ``gamma_pos = -(h + n T hdot) / ((n - 1) T^2)`` (21). The printed (23) misses the first of
      these (it falls through to ``z_nom``) and uses (22) on violated rows only while ``hdot > 0``;
    - ``hdot <= 0`` on the boundary (``h = 0``): ``zhat = 0``, as (13);
    - then ``zhat = max(zhat, gamma_min)`` (24) and ``z = min(z_nom, zhat)``: never less braking than nominal.

    ``variant="paper"``: (23)-(24) as printed, with one exception: the root of (19) is taken with ``+`` (the
    smaller magnitude, which is what the text's "less conservative" means; the printed ``-`` is a bang of about
    ``2h/T^2``). As printed, (23) *replaces* ``z`` on its cases (``z = z_corr`` even where ``z_nom`` brakes
    harder), applies (19) only for ``Phi > 0`` and (22) only for ``hdot > 0``, and leaves ``z_nom`` elsewhere.

    Relative-degree-1 rows (not treated by the seed; both variants): the exact one-step bound
    ``zhat = max(-h / T, gamma_min)`` (reach the boundary at the next step, never cross it), acting whenever
    the nominal would reach it (``h + T z_nom >= 0``) and whenever the row is on or past it (``h >= 0``, even if
    the nominal returns: an active row keeps other rows' corrections from pushing it out further).

    Parameters the seed leaves open, defaults chosen on ``paper-sim`` (docs/scenarios.md): ``n = 10`` steps to
    return, ``g = 0.5``, ``gamma_min = -200`` (the strongest braking the law may ask for).

    Parameters
    ----------
    dt : float
        The integrator step ``T`` (> 0, s) the law looks ahead; the filter's system must have the same.
    n : int
        Steps to return to the boundary in (20)-(21), an integer >= 2.
    g : float
        The weight of ``gamma_vel`` in (22), in [0, 1].
    gamma_min : float
        The floor (24) on ``zhat`` (finite, < 0): the most braking the law may ask.
    variant : str
        ``"corrected"`` (default) or ``"paper"`` (see above).

    Raises
    ------
    ValueError
        ``dt`` not a finite number > 0.
    safetyfilter.ConfigurationError
        ``n`` not an integer >= 2, ``g`` outside [0, 1], ``gamma_min`` not finite and < 0, or an unknown
        ``variant``.
    """

    name = "reduced"
    _parameters = ("n", "g", "variant")

    def __init__(self, dt: float, n: int = 10, g: float = 0.5, gamma_min: float = -200.0,
                 variant: str = "corrected"):
        self.dt = positive(dt, "dt")
        if isinstance(n, bool) or not real_number(n, "n", "an integer >= 2").is_integer() or n < 2:
            raise ConfigurationError(f"n must be an integer >= 2 (steps to return to the boundary), got {n!r}")
        self.n = int(n)
        g = real_number(g, "g", "a number in [0, 1]")
        if not 0.0 <= g <= 1.0:
            raise ConfigurationError(f"g must be in [0, 1] (weight of gamma_vel in (22)), got {g!r}")
        self.g = g
        gamma_min = real_number(gamma_min, "gamma_min", "a finite number < 0")
        if not math.isfinite(gamma_min) or gamma_min >= 0:
            raise ConfigurationError(f"gamma_min must be finite and < 0, got {gamma_min!r}")
        self.gamma_min = gamma_min
        if variant not in VARIANTS:
            raise ConfigurationError(f"variant must be one of {VARIANTS}, got {variant!r}")
        self.variant = variant
        if variant == "paper":
            self.name = "reduced-paper"

    def describe(self) -> dict:
        return {"law": self.name, "dt": self.dt, "n": self.n, "g": self.g, "gamma_min": self.gamma_min,
                "variant": self.variant}

    def _kernel(self, gamma, rd, dt):
        return _ReductionKernel(self, gamma, rd, dt)


class _ReductionKernel(_Kernel):
    def __init__(self, law: ChatteringReduction, gamma, rd, dt):
        super().__init__(law, gamma, rd, dt)
        T, n, g = law.dt, law.n, law.g
        m = self.m
        full = lambda x: np.full(m, float(x))  # noqa: E731
        # (22) = a_h h + a_v hdot, expanding (20) and (21)
        self.a_h = full(-(1 - g) / ((n - 1) * T * T))
        self.a_v = full(-g / (n * T) - (1 - g) * n / ((n - 1) * T))
        self.T, self.inv_T2, self.minus_inv_T = full(T), full(1.0 / (T * T)), full(-1.0 / T)
        self.gamma_min = full(law.gamma_min)
        self.paper = law.variant == "paper"
        self.minus_disc_factor = full(-4.0 * T * T if self.paper else -T * T)
        self._disc = np.zeros(m)
        self._root = np.zeros(m)
        self._m2 = np.zeros(m, bool)
        self._hneg = np.zeros(m, bool)

    def _rd1_active(self, h, z_nom, active):
        # one-step prediction for rd-1 rows: active where the nominal reaches the boundary this step, and on
        # or past it (Phi = h >= 0) whatever the nominal: else the correction of other rows could push a
        # violated row further out, step after step (an inactive row is no constraint for (14))
        t = self._g  # (self._t holds max(hdot, 0)^2 for evaluate)
        np.multiply(z_nom, self.T, t)
        t += h
        np.maximum(t, h, out=t)
        np.greater_equal(t, self._zeros, self._mask)
        self._mask &= self.rd1
        active &= self.rd2
        active |= self._mask

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        self._phi_continuous(h, hdot)
        np.greater_equal(out.phi, self._zeros, out.active)
        if self.has_rd1:
            self._rd1_active(h, z_nom, out.active)
        if not self.any(out.active):
            return self._idle(z_nom)
        self._flag_violated(h)
        disc, root, zhat, t = self._disc, self._root, out.zhat, self._t
        if self.paper:
            np.multiply(hdot, hdot, disc)  # discriminant of (19) as printed, its root, and (22) everywhere
            disc *= self.minus_disc_factor
            np.square(h, t)
            disc += t
            np.maximum(disc, self._zeros, out=root)
            np.sqrt(root, root)
            root += h
            root *= self.inv_T2
            self._eq22(h, hdot, zhat)
            return self._paper(h, hdot, z_nom, disc, root)
        # discriminant of (19) and its smaller-magnitude root; t = max(hdot, 0)^2 (from Phi) in place of hdot^2:
        # where hdot <= 0 the discriminant is h^2 and the root (h + |h|) / T^2 is 0 for h <= 0, the law's value
        # there (moving along or away: 0, as (13)), so one case covers both (an active row of that case has
        # Phi = h = 0: its root is exactly 0)
        np.multiply(t, self.minus_disc_factor, disc)
        np.square(h, root)
        disc += root
        # the rows of (19): h <= 0 and disc >= 0 (hdot > 0 with a real root, or hdot <= 0)
        rooted, other = self._hneg, self._mask
        np.less_equal(h, self._zeros, rooted)
        np.greater_equal(disc, self._zeros, other)
        rooted &= other
        np.maximum(disc, self._zeros, out=zhat)  # the root, on every row
        np.sqrt(zhat, zhat)
        zhat += h
        zhat *= self.inv_T2
        np.greater(out.active, rooted, other)  # active rows outside (19)'s case: (22) there (usually none)
        if self.any(other):
            self._eq22(h, hdot, root)
            np.putmask(zhat, other, root)
        self._rd1_bound(h, zhat)
        np.maximum(zhat, self.gamma_min, out=zhat)
        return self._finish_bound(z_nom)

    def _eq22(self, h, hdot, into):
        """(22), ``a_h h + a_v hdot``, on every row."""
        np.multiply(h, self.a_h, into)
        np.multiply(hdot, self.a_v, self._t)
        into += self._t

    def _rd1_bound(self, h, zhat):
        if self.has_rd1:
            np.copyto(zhat, h * self.minus_inv_T, where=self.rd1)

    def _paper(self, h, hdot, z_nom, disc, root):
        """Eqs. (23)-(24) as printed (root with +): z = z_corr on cases 1-2, 0 on case 3, else z_nom."""
        out, zhat, m2, mask = self.out, self.out.zhat, self._m2, self._mask
        case12 = (hdot > 0.0) & (out.phi > 0.0)
        case1 = case12 & (h <= 0.0) & (disc >= 0.0)
        case2 = case12 & (h > 0.0)
        np.copyto(zhat, root, where=case1)
        np.maximum(zhat, self.gamma_min, out=zhat)  # (24) on the corrective cases
        np.logical_or(case1, case2, m2)
        np.less(hdot, 0.0, mask)
        mask &= z_nom > 0.0
        mask &= ~m2
        np.copyto(zhat, 0.0, where=mask)  # case 3
        m2 |= mask
        m2 &= self.rd2
        m2 &= out.active
        if self.has_rd1:
            self._rd1_bound(h, zhat)
            np.maximum(zhat, self.gamma_min, out=zhat)
            m2 |= out.active & self.rd1
        np.copyto(zhat, _INF, where=~m2)  # "z_nom otherwise": unconstrained
        z = out.z
        z[...] = z_nom
        np.copyto(z, zhat, where=m2 & self.rd2)  # (23) replaces z, even above z_nom
        if self.has_rd1:
            np.minimum(z, zhat, out=z, where=self.rd1)
        np.not_equal(z, z_nom, out.binding)
        out.any_binding = self.any(out.binding)
        self._idle_last = False
        return out
