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
        self.T, self.gamma_min = T, law.gamma_min
        # (22) = a_h h + a_v hdot, expanding (20) and (21)
        self.a_h = -(1 - g) / ((n - 1) * T * T)
        self.a_v = -g / (n * T) - (1 - g) * n / ((n - 1) * T)
        self.paper = law.variant == "paper"
        # the discriminant of (19) is h^2 - c T^2 hdot^2: c = 4 as printed, 1 corrected
        self.minus_disc_factor = -4.0 * T * T if self.paper else -T * T

    def _rd1_active(self, h, z_nom) -> None:
        """One-step prediction for rd-1 rows: active where the nominal reaches the boundary this step, and on
        or past it (``Phi = h >= 0``) whatever the nominal: else the correction of other rows could push a
        violated row further out, step after step (an inactive row is no constraint for (14))."""
        reaches = (np.maximum(z_nom * self.T + h, h) >= 0.0) & self.rd1
        out = self.out
        out.active[...] = (out.active & self.rd2) | reaches

    def _root(self, h, disc) -> np.ndarray:
        """The root of (19) of smaller magnitude, ``(h + sqrt(disc)) / T^2`` (``disc`` clipped at 0)."""
        return (np.sqrt(np.maximum(disc, 0.0)) + h) * (1.0 / (self.T * self.T))

    def _eq22(self, h, hdot) -> np.ndarray:
        """(22), ``a_h h + a_v hdot``, on every row."""
        return h * self.a_h + hdot * self.a_v

    def _rd1_bound(self, h, zhat) -> np.ndarray:
        """Relative-degree-1 rows: the exact one-step bound ``-h / T``."""
        if not self.has_rd1:
            return zhat
        return np.where(self.rd1, h * (-1.0 / self.T), zhat)

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        v2 = self._phi_continuous(h, hdot)  # max(hdot, 0)^2
        out.active[...] = out.phi >= 0.0
        if self.has_rd1:
            self._rd1_active(h, z_nom)
        if not out.active.any():
            return self._idle(z_nom)
        self._flag_violated(h)
        if self.paper:  # (19) as printed, its root, and (22) everywhere
            disc = hdot * hdot * self.minus_disc_factor + h * h
            return self._paper(h, hdot, z_nom, disc, self._root(h, disc), self._eq22(h, hdot))
        # the discriminant of (19) with max(hdot, 0)^2 in place of hdot^2: where hdot <= 0 it is h^2 and the
        # root (h + |h|) / T^2 is 0 for h <= 0, the law's value there (moving along or away: 0, as (13)), so one
        # case covers both (an active row of that case has Phi = h = 0: its root is exactly 0)
        disc = v2 * self.minus_disc_factor + h * h
        rooted = (h <= 0.0) & (disc >= 0.0)  # the rows of (19)
        zhat = self._root(h, disc)
        zhat = np.where(out.active & ~rooted, self._eq22(h, hdot), zhat)  # near or past the boundary: (22)
        out.zhat[...] = np.maximum(self._rd1_bound(h, zhat), self.gamma_min)  # (24)
        return self._finish_bound(z_nom)

    def _paper(self, h, hdot, z_nom, disc, root, eq22):
        """Eqs. (23)-(24) as printed (root with +): z = z_corr on cases 1-2, 0 on case 3, else z_nom."""
        out = self.out
        case12 = (hdot > 0.0) & (out.phi > 0.0)
        case1 = case12 & (h <= 0.0) & (disc >= 0.0)
        case2 = case12 & (h > 0.0)
        zhat = np.where(case1, root, eq22)
        zhat = np.maximum(zhat, self.gamma_min)  # (24) on the corrective cases
        corrective = case1 | case2
        case3 = (hdot < 0.0) & (z_nom > 0.0) & ~corrective
        zhat[case3] = 0.0
        replaced = (corrective | case3) & self.rd2 & out.active  # the rows (23) replaces z on
        if self.has_rd1:
            zhat = np.maximum(self._rd1_bound(h, zhat), self.gamma_min)
            replaced |= out.active & self.rd1
        zhat[~replaced] = _INF  # "z_nom otherwise": unconstrained
        out.zhat[...] = zhat
        z = out.z
        z[...] = z_nom
        np.copyto(z, zhat, where=replaced & self.rd2)  # (23) replaces z, even above z_nom
        if self.has_rd1:
            np.minimum(z, zhat, out=z, where=self.rd1)
        np.not_equal(z, z_nom, out=out.binding)
        out.any_binding = bool(out.binding.any())
        return out
