"""Invariance laws: from the rows ``(h, hdot)`` and the nominal pseudo input ``z_nom`` to the correction.

Every law returns, per row (:class:`LawResult`):

- ``phi``: its invariance function of the current state;
- ``active``: the rows it constrains this step (the seed's set ``K``);
- ``zhat``: an upper bound on the pseudo input of each active row (``+inf`` elsewhere), used by inequality
  backends as ``A_K u + b_K <= zhat_K``;
- ``z``: the target pseudo input, ``z_nom`` on inactive rows, used by equality backends (eq. (14));
- ``binding``: rows whose target differs from the nominal (``z != z_nom``); ``switches`` counts its flips;
  ``any_binding`` says whether there is one.

For the conventional law and the corrected reduction ``z = min(z_nom, zhat)`` on active rows. A law is a
parameters object; :meth:`Law.bind` compiles it for one constraint set (its ``gamma`` and relative degrees)
into a kernel with preallocated arrays, whose ``evaluate`` is vectorized over rows (no Python loop per
row). :meth:`Law.evaluate` is the same as a pure function that allocates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._validation import positive
from .errors import ConfigurationError, check_options

_INF = np.inf
VARIANTS = ("corrected", "paper")


RECOVERY_STEPS = 100
"""The conventional law brakes a violated row back once it is deeper than ``RECOVERY_STEPS T^2 |gamma|`` (see
:class:`InvarianceLaw`)."""
RECOVERY_STALL_TIME = 2.0
"""Within that depth a violated row that returns slower than ``h / RECOVERY_STALL_TIME`` is braked back."""
VIOLATION_TOL = 1e-9
"""A row with ``h`` above this (in its own unit, m or rad) is *violated*: the state is outside the set there."""


@dataclass(eq=False)
class LawResult:
    """Per-row output of a law (see the module docstring). Arrays of the kernel, reused every step.

    Besides the law's own outputs it carries, for the backends:

    - ``violated`` (``h > VIOLATION_TOL``) and ``any_violated``: rows the state is already outside of;
    - ``bound``, via :meth:`fill_bound`: an upper bound on the pseudo input of *every* row, for the rows that a
      correction of other rows could push out (coupled rows). On active rows it is ``zhat``; on the others it
      is ``max(guard, z_nom)``, with ``guard`` the largest ``z`` that keeps the row inside the law's own kernel
      at the next Euler step (``+inf`` for a law that has no step model): a correction may push an inactive
      row no further than the nominal command would, and never out of its kernel.
    """

    phi: np.ndarray
    active: np.ndarray
    binding: np.ndarray
    zhat: np.ndarray
    z: np.ndarray
    any_binding: bool = False
    violated: np.ndarray | None = None
    any_violated: bool = False
    bound: np.ndarray | None = None
    _filler: object = field(default=None, repr=False)
    _bound_ready: bool = field(default=False, repr=False)

    def __post_init__(self):
        m = self.phi.shape[0]
        if self.violated is None:
            self.violated = np.zeros(m, bool)
        if self.bound is None:
            self.bound = np.full(m, _INF)

    @classmethod
    def empty(cls, m: int) -> LawResult:
        return cls(np.zeros(m), np.zeros(m, bool), np.zeros(m, bool), np.full(m, _INF), np.zeros(m))

    def fill_bound(self) -> np.ndarray:
        """``bound`` for this step (computed on first use: steps where nothing binds never need it).

        A result built by hand (no law behind it) has no guards: its bound is ``zhat``."""
        if self._filler is None:
            return self.bound if self._bound_ready else self.zhat
        if not self._bound_ready:
            self._filler()
            self._bound_ready = True
        return self.bound

    def copy(self) -> LawResult:
        bound = self.fill_bound().copy()
        return LawResult(self.phi.copy(), self.active.copy(), self.binding.copy(), self.zhat.copy(),
                         self.z.copy(), self.any_binding, self.violated.copy(), self.any_violated, bound,
                         _bound_ready=True)


def invariance_function(h, hdot, gamma, relative_degree=2) -> np.ndarray:
    """The seed's invariance function (6), per row.

    ``r = 1``: ``Phi = h``. ``r = 2``: ``Phi = h`` if ``hdot <= 0``, else ``h - hdot^2 / (2 gamma)``: ``h`` plus
    the distance needed to stop when braking at ``gamma < 0``.
    """
    h, hdot = np.asarray(h, float), np.asarray(hdot, float)
    gamma = np.broadcast_to(np.asarray(gamma, float), h.shape)
    rd2 = np.broadcast_to(np.asarray(relative_degree) == 2, h.shape)
    stop = np.where(rd2 & (hdot > 0), hdot * hdot / (-2.0 * gamma), 0.0)
    return h + stop


class Law:
    """Base class of the laws: parameters, validation, and binding to a constraint set."""

    name = "law"
    dt: float | None = None
    gamma_min: float | None = None

    def bind(self, gamma, relative_degree, dt: float | None = None, out: LawResult | None = None) -> _Kernel:
        """Compile for rows with these ``gamma`` (< 0) and relative degrees (1 or 2).

        ``dt``: the integrator's step, for a law that has none of its own (the conventional law): with it the
        kernel also guards inactive rows one Euler step ahead (see :class:`LawResult`). A law's own ``dt``
        wins (the filter refuses a mismatch). ``out`` (optional, e.g. views of a caller's block) receives every
        evaluation in place (``zhat`` must start at ``+inf``)."""
        gamma = np.asarray(gamma, dtype=float).copy()
        rd = np.asarray(relative_degree, dtype=int)
        if gamma.ndim != 1 or rd.shape != gamma.shape:
            raise ConfigurationError(f"gamma and relative_degree must be 1-D of one length, got {gamma.shape}, "
                                     f"{rd.shape}")
        if not np.isfinite(gamma).all() or (gamma >= 0).any():
            raise ConfigurationError(f"gamma must be finite and < 0 on every row, got {gamma.tolist()}")
        if not np.isin(rd, (1, 2)).all():
            raise ConfigurationError(f"relative_degree must be 1 or 2, got {rd.tolist()}")
        if self.gamma_min is not None and (self.gamma_min > gamma).any():
            worst = float(gamma.min())
            raise ConfigurationError(f"gamma_min ({self.gamma_min:g}) must be <= every row's gamma (the most negative "
                             f"is {worst:g}): the law may not ask less braking than a row counts on")
        if dt is not None:
            dt = positive(dt, "dt")
        kernel = self._kernel(gamma, rd, self.dt if self.dt is not None else dt)
        if out is not None:
            m = gamma.shape[0]
            for name in ("phi", "active", "binding", "zhat", "z"):
                arr = getattr(out, name)
                if not isinstance(arr, np.ndarray) or arr.shape != (m,):
                    raise ConfigurationError(f"out.{name} must be an array of shape ({m},)")
            kernel.adopt(out)
        return kernel

    def evaluate(self, h, hdot, z_nom, gamma, relative_degree=2) -> LawResult:
        """Pure-function form: bind, evaluate once, return a copy."""
        h = np.atleast_1d(np.asarray(h, dtype=float))
        gamma = np.broadcast_to(np.asarray(gamma, dtype=float), h.shape)
        rd = np.broadcast_to(np.asarray(relative_degree, dtype=int), h.shape)
        kernel = self.bind(gamma, rd)
        hdot = np.broadcast_to(np.asarray(hdot, dtype=float), h.shape)
        z_nom = np.broadcast_to(np.asarray(z_nom, dtype=float), h.shape)
        return kernel.evaluate(h, hdot, z_nom).copy()

    def _kernel(self, gamma, rd, dt) -> _Kernel:
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers."""
        return {"law": self.name}


def _any_small(mask: np.ndarray) -> bool:
    return True in mask.tolist()  # cheaper than a numpy reduction below ~100 elements


def _any_large(mask: np.ndarray) -> bool:
    return np.count_nonzero(mask) > 0


class _Kernel:
    """A law bound to rows: constants precomputed, outputs preallocated.

    The hot path uses in-place operations with array operands: on small arrays a Python-scalar operand costs
    as much as the operation itself. ``dt`` is the step the guards of inactive rows look ahead (``None``: no
    guards).
    """

    def __init__(self, law: Law, gamma: np.ndarray, rd: np.ndarray, dt: float | None):
        m = gamma.shape[0]
        self.law, self.gamma, self.m, self.dt = law, gamma, m, dt
        self.rd2 = rd == 2
        self.rd1 = ~self.rd2
        self.has_rd1 = bool(self.rd1.any())
        # Phi = h + k max(hdot, 0)^2 with k = -1/(2 gamma) on rd-2 rows, 0 on rd-1 rows
        self.k_stop = np.where(self.rd2, -0.5 / gamma, 0.0)
        self.two_a = -2.0 * gamma
        self.out = LawResult.empty(m)
        self.out._filler = self._fill_bound
        self.any = _any_small if m <= 96 else _any_large
        self._zeros = np.zeros(m)
        self._inf = np.full(m, _INF)
        self._tol = np.full(m, VIOLATION_TOL)
        self._t = np.zeros(m)
        self._g = np.zeros(m)
        self._mask = np.zeros(m, bool)
        self._inactive = np.zeros(m, bool)
        self._idle_last = False
        self._last = (self._zeros, self._zeros, self._zeros)

    def adopt(self, out: LawResult) -> None:
        """Evaluate into ``out`` (the caller's arrays, e.g. views of a filter's result block) from now on."""
        out._filler = self._fill_bound
        out._bound_ready = False
        self.out = out
        self._idle_last = False  # out's arrays hold whatever they held: write them all on the next step

    def _start(self, h, hdot, z_nom) -> None:
        """Every evaluate begins here: the step's inputs for the lazy bound."""
        self._last = (h, hdot, z_nom)
        self.out._bound_ready = False

    def _phi_continuous(self, h, hdot) -> np.ndarray:
        t, phi = self._t, self.out.phi
        np.maximum(hdot, self._zeros, out=t)
        t *= t
        t *= self.k_stop
        np.add(h, t, out=phi)
        return phi

    def _flag_violated(self, h) -> None:
        out = self.out
        np.greater(h, self._tol, out=out.violated)
        out.any_violated = self.any(out.violated)

    def _finish_bound(self, z_nom) -> LawResult:
        """Given ``zhat`` on active rows: ``+inf`` elsewhere, ``z = min(z_nom, zhat)``, binding."""
        out = self.out
        np.logical_not(out.active, out=self._inactive)
        np.copyto(out.zhat, self._inf, where=self._inactive)
        np.minimum(z_nom, out.zhat, out=out.z)
        np.less(out.zhat, z_nom, out=out.binding)
        out.any_binding = self.any(out.binding)
        self._idle_last = False
        return out

    def _idle(self, z_nom) -> LawResult:
        out = self.out
        if not self._idle_last:  # after an idle step these already hold their idle values
            out.zhat.fill(_INF)
            out.binding.fill(False)
            out.violated.fill(False)  # idle: Phi < 0 (or h < 0) on every row
            out.any_binding = out.any_violated = False
            self._idle_last = True
        out.z[:] = z_nom
        return out

    def _guard(self, h, hdot, g) -> None:
        """The largest ``z`` per row that keeps the row in the law's kernel one Euler step ahead, into ``g``.

        Continuous-time kernel ``Phi <= 0`` of (6) (conventional law, reduction): relative degree 2,
        ``h1 = h + T hdot``, ``Phi_{k+1} = h1 + max(hdot + T z, 0)^2 / (2a) <= 0`` gives
        ``z <= (sqrt(2a max(-h1, 0)) - hdot) / T`` (where ``h1 > 0`` no ``z`` keeps it: stop, ``-hdot / T``);
        relative degree 1, ``h + T z <= 0``: ``z <= -h / T``."""
        T = self.dt
        t = self._t
        np.multiply(hdot, T, out=t)
        t += h
        np.negative(t, out=t)
        np.maximum(t, self._zeros, out=t)
        t *= self.two_a
        np.sqrt(t, out=t)
        np.subtract(t, hdot, out=g)
        g *= 1.0 / T
        if self.has_rd1:
            np.copyto(g, h * (-1.0 / T), where=self.rd1)

    def _fill_bound(self) -> None:
        """``bound``: ``zhat`` on active rows, ``max(guard, z_nom)`` on the others (see :class:`LawResult`)."""
        out, bound = self.out, self.out.bound
        h, hdot, z_nom = self._last
        if self.dt is None:
            np.copyto(bound, out.zhat)  # no step model: no guard (zhat is +inf on inactive rows)
            return
        self._guard(h, hdot, bound)
        np.maximum(bound, z_nom, out=bound)
        np.copyto(bound, out.zhat, where=out.active)

    def evaluate(self, h, hdot, z_nom) -> LawResult:
        raise NotImplementedError


class InvarianceLaw(Law):
    """The conventional invariance law, seed eq. (13), as an upper bound on the pseudo input.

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
    """

    name = "conventional"

    def __init__(self, recovery: bool = True):
        if not isinstance(recovery, bool):
            raise TypeError(f"recovery must be True or False, got {recovery!r}")
        self.recovery = recovery

    def describe(self) -> dict:
        return {"law": self.name, "recovery": self.recovery}

    def _kernel(self, gamma, rd, dt):
        return _ConventionalKernel(self, gamma, rd, dt)


class _ConventionalKernel(_Kernel):
    def __init__(self, law: InvarianceLaw, gamma, rd, dt):
        super().__init__(law, gamma, rd, dt)
        # within this depth outside the set the law is (13) as printed (see InvarianceLaw)
        self.recovery_depth = np.full(self.m, 0.0) if dt is None else RECOVERY_STEPS * dt * dt * -gamma
        self.inv_stall = np.full(self.m, 1.0 / RECOVERY_STALL_TIME)

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        self._phi_continuous(h, hdot)
        np.greater_equal(out.phi, self._zeros, out=out.active)
        if not self.any(out.active):
            return self._idle(z_nom)
        self._flag_violated(h)
        out.zhat[:] = self.gamma
        # "moving away" (zhat = 0) is hdot < -sqrt(2a h) deeper than the depth (else brake back at gamma: a row
        # that turned would coast home at the rate it had, for minutes under an outward push), hdot < -h / 2 s
        # within it (so a row cannot stall outside at hdot = -1e-17), and hdot < 0 inside the set: (13)
        t = self._t
        if self.law.recovery:
            g = self._g
            np.maximum(h, self._zeros, out=t)
            np.multiply(t, self.inv_stall, out=g)  # within the depth: h / RECOVERY_STALL_TIME
            t *= self.two_a
            np.sqrt(t, out=t)  # deeper: sqrt(2a h)
            np.less_equal(h, self.recovery_depth, out=self._mask)
            np.copyto(t, g, where=self._mask)
            np.negative(t, out=t)
        else:
            t.fill(0.0)
        np.less(hdot, t, out=self._mask)
        self._mask &= self.rd2
        np.copyto(out.zhat, self._zeros, where=self._mask)
        return self._finish_bound(z_nom)


class ChatteringReduction(Law):
    """Invariance control with chattering reduction, seed section IV, eqs. (19)-(24).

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
    """

    name = "reduced"

    def __init__(self, dt: float, n: int = 10, g: float = 0.5, gamma_min: float = -200.0,
                 variant: str = "corrected"):
        self.dt = positive(dt, "dt")
        if isinstance(n, bool) or not float(n).is_integer() or n < 2:
            raise ConfigurationError(f"n must be an integer >= 2 (steps to return to the boundary), got {n!r}")
        self.n = int(n)
        g = float(g)
        if not 0.0 <= g <= 1.0:
            raise ConfigurationError(f"g must be in [0, 1] (weight of gamma_vel in (22)), got {g!r}")
        self.g = g
        gamma_min = float(gamma_min)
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
        t = self._t
        np.multiply(z_nom, self.T, out=t)
        t += h
        np.maximum(t, h, out=t)
        np.greater_equal(t, self._zeros, out=self._mask)
        self._mask &= self.rd1
        active &= self.rd2
        active |= self._mask

    def evaluate(self, h, hdot, z_nom):
        out = self.out
        self._start(h, hdot, z_nom)
        self._phi_continuous(h, hdot)
        np.greater_equal(out.phi, self._zeros, out=out.active)
        if self.has_rd1:
            self._rd1_active(h, z_nom, out.active)
        if not self.any(out.active):
            return self._idle(z_nom)
        self._flag_violated(h)
        disc, root, zhat, t = self._disc, self._root, out.zhat, self._t
        # discriminant of (19) and its smaller-magnitude root
        np.multiply(hdot, hdot, out=disc)
        disc *= self.minus_disc_factor
        np.multiply(h, h, out=t)
        disc += t
        np.maximum(disc, self._zeros, out=root)
        np.sqrt(root, out=root)
        root += h
        root *= self.inv_T2
        # (22) everywhere, then the cases that use something else
        np.multiply(h, self.a_h, out=zhat)
        np.multiply(hdot, self.a_v, out=t)
        zhat += t
        if self.paper:
            return self._paper(h, hdot, z_nom, disc, root)
        m2, hneg = self._m2, self._hneg
        # h <= 0 and hdot > 0 and disc >= 0: the root of (19)
        np.less_equal(h, self._zeros, out=hneg)
        np.greater(hdot, self._zeros, out=m2)
        m2 &= hneg
        np.greater_equal(disc, self._zeros, out=self._mask)
        m2 &= self._mask
        np.copyto(zhat, root, where=m2)
        # h <= 0 and hdot <= 0 (on the boundary, moving along or away): 0, as (13)
        np.less_equal(hdot, self._zeros, out=m2)
        m2 &= hneg
        np.copyto(zhat, self._zeros, where=m2)
        self._rd1_bound(h, zhat)
        np.maximum(zhat, self.gamma_min, out=zhat)
        return self._finish_bound(z_nom)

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
        np.logical_or(case1, case2, out=m2)
        np.less(hdot, 0.0, out=mask)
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
        z[:] = z_nom
        np.copyto(z, zhat, where=m2 & self.rd2)  # (23) replaces z, even above z_nom
        if self.has_rd1:
            np.minimum(z, zhat, out=z, where=self.rd1)
        np.not_equal(z, z_nom, out=out.binding)
        out.any_binding = self.any(out.binding)
        self._idle_last = False
        return out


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
    Relative-degree-1 rows: ``zhat = max(-h / T, gamma_min)``, ``phi = h``. For nonlinear rows (cone, sphere)
    and manipulator rows the Euler model of ``h`` holds to first order only: measure the penetration.
    """

    name = "discrete"

    def __init__(self, dt: float, gamma_min: float = -200.0):
        self.dt = positive(dt, "dt")
        gamma_min = float(gamma_min)
        if not math.isfinite(gamma_min) or gamma_min >= 0:
            raise ConfigurationError(f"gamma_min must be finite and < 0, got {gamma_min!r}")
        self.gamma_min = gamma_min

    def describe(self) -> dict:
        return {"law": self.name, "dt": self.dt, "gamma_min": self.gamma_min}

    def _kernel(self, gamma, rd, dt):
        return _DiscreteKernel(self, gamma, rd, dt)


def stopping_distance(v, dt: float, gamma) -> np.ndarray:
    """Exact discrete stopping distance ``D(v)`` of the Euler double integrator braking at ``|gamma|``."""
    v = np.asarray(v, dtype=float)
    Ta = dt * np.abs(np.asarray(gamma, dtype=float))
    m = np.ceil(np.maximum(v, 0.0) / Ta)
    return np.where(v > 0.0, dt * (m * v - Ta * m * (m - 1) / 2), 0.0)


def stopping_distance_inverse(d, dt: float, gamma) -> np.ndarray:
    """The largest ``v`` with ``D(v) <= d``; continued as ``d / T`` for ``d < 0`` (see the law)."""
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
        np.multiply(z_nom, self.T, out=t)
        t += hdot
        np.maximum(t, self._zeros, out=t)  # v+ (its positive part)
        np.multiply(t, self.half_inv_a, out=mv)
        mv += self.T
        mv *= t
        mv -= d
        np.maximum(mv, h, out=mv)
        if self.has_rd1:
            np.multiply(z_nom, self.T, out=t)
            t += h
            np.maximum(t, h, out=t)
            np.copyto(mv, t, where=self.rd1)
        np.greater_equal(mv, self._zeros, out=self._mask)
        return self.any(self._mask)

    def _kernel_bound(self, h, hdot, d, zhat) -> None:
        """``zhat = max((D^-1(d) - hdot) / T, gamma_min)`` on every row (``-h / T`` on rd-1 rows), into ``zhat``."""
        t, mv, one = self._t, self._mv, self._ones
        np.maximum(d, self._zeros, out=t)
        t *= self.eight_inv_T2a
        t += one
        np.sqrt(t, out=t)
        t -= one
        t *= self._half
        np.ceil(t, out=t)
        np.maximum(t, one, out=t)  # the piece m holding d
        np.subtract(t, one, out=mv)
        mv *= t
        mv *= self.half_T2a
        mv += d
        t *= self.T
        mv /= t  # D^-1(d)
        np.subtract(mv, hdot, out=zhat)
        zhat *= self.inv_T
        if self.has_rd1:
            np.copyto(zhat, h * self.minus_inv_T, where=self.rd1)
        np.maximum(zhat, self.gamma_min, out=zhat)

    def _fill_bound(self) -> None:
        """The discrete law's guard is its own bound: the kernel bound on every row, ``max(., z_nom)`` where
        inactive (there it is above ``z_nom`` already, unless ``gamma_min`` clamps it)."""
        out, bound = self.out, self.out.bound
        if self._full_valid:
            np.copyto(bound, self._full)
        else:  # an idle step: the bound was not needed by the law itself
            h, hdot, _ = self._last
            d = self._d
            np.multiply(hdot, self.minus_T, out=d)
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
        np.multiply(t, self.inv_Ta, out=mv)
        np.ceil(mv, out=mv)
        np.multiply(mv, t, out=out.phi)  # m v
        np.subtract(mv, one, out=t)
        mv *= t  # m (m - 1)
        mv *= self.half_Ta
        out.phi -= mv
        out.phi *= self.T
        if self.has_rd1:
            np.copyto(out.phi, self._zeros, where=self.rd1)
        out.phi += h
        np.multiply(hdot, self.minus_T, out=d)
        d -= h  # d = -(h + T hdot)
        if not self._may_bind(h, hdot, z_nom, d):
            out.active.fill(False)
            return self._idle(z_nom)
        zhat = out.zhat
        self._kernel_bound(h, hdot, d, zhat)
        np.copyto(self._full, zhat)
        self._full_valid = True
        np.less_equal(zhat, z_nom, out=out.active)
        np.greater_equal(h, self._zeros, out=self._mask)  # on or past the boundary: held, binding or not
        out.active |= self._mask
        if not self.any(out.active):
            return self._idle(z_nom)
        self._flag_violated(h)
        return self._finish_bound(z_nom)


LAW_NAMES = ("conventional", "reduced-paper", "reduced", "discrete", "ecbf", "dcbf")
"""Names used on the command line and by :func:`make_law`."""

LAW_DESCRIPTIONS = {
    "conventional": "seed eq. (13): z <= gamma (or 0 moving away) once Phi >= 0; continuous time",
    "reduced-paper": "seed eqs. (19)-(24) as printed (root taken with +), for comparison",
    "reduced": "chattering reduction, derivation redone: lands on Phi = 0 one Euler step ahead",
    "discrete": "exact for the sampled system: the next state stays in the discrete viability kernel",
    "ecbf": "exponential CBF: z <= -k1 hdot - k0 h on every row, every step (-alpha h on rate rows)",
    "dcbf": "discrete-time CBF on the Euler model: h_(k+1) <= (1 - gamma) h_k, high-order form",
}
"""One line per law, for ``safetyfilter list`` and reports."""


LAW_OPTIONS: dict[str, tuple[str, ...]] = {
    "conventional": (),
    "reduced-paper": ("n", "g", "gamma_min"),
    "reduced": ("n", "g", "gamma_min"),
    "discrete": ("gamma_min",),
    "ecbf": ("k0", "k1", "alpha", "poles"),
    "dcbf": ("gamma1", "gamma2"),
}
"""The options each law name takes in :func:`make_law` (besides ``dt``)."""


def make_law(name: str, dt: float | None = None, **params) -> Law:
    """Build a law from its command-line name.

    Parameters
    ----------
    name : ``conventional``, ``reduced`` (corrected), ``reduced-paper``, ``discrete``, ``ecbf`` or ``dcbf``
        (``LAW_NAMES``; the last two are the control barrier functions of ``safetyfilter.cbf``).
    dt : the integrator step; required by all but ``conventional`` and ``ecbf`` (continuous time: they ignore
        it here, and the filter passes its own step when it binds them).
    params : the law's options, ``LAW_OPTIONS`` (``n``, ``g``, ``gamma_min`` for the reductions,
        ``gamma_min`` for ``discrete``, ``k0``, ``k1``, ``alpha`` or ``poles`` for ``ecbf``, ``gamma1``,
        ``gamma2`` for ``dcbf``, none for ``conventional``).

    Returns
    -------
    Law

    Raises
    ------
    ConfigurationError
        an unknown name, a missing ``dt``, or an option the law does not take (named, with the valid ones).
    """
    if name not in LAW_NAMES:
        raise ConfigurationError(f"unknown law {name!r}; choose one of {', '.join(LAW_NAMES)}")
    check_options(params, LAW_OPTIONS[name], f"the {name!r} law")
    if name == "conventional":
        return InvarianceLaw()
    if name == "ecbf":
        from .cbf import ExponentialCBF  # here: cbf.py builds on this module

        return ExponentialCBF(**params)
    if dt is None:
        raise ConfigurationError(f"the {name!r} law needs dt (the integrator step)")
    if name == "discrete":
        return DiscreteInvarianceLaw(dt, **params)
    if name == "dcbf":
        from .cbf import DiscreteCBF

        return DiscreteCBF(dt, **params)
    return ChatteringReduction(dt, variant="paper" if name == "reduced-paper" else "corrected", **params)
