"""What every law shares: :class:`Law`, the kernel base, the invariance function (6) and the constants."""

from __future__ import annotations

import numpy as np

from .._fixed import FixedParameters
from .._validation import as_violation_tol, positive
from ..errors import ConfigurationError
from ..problem import VIOLATION_TOL, LawResult

_INF = np.inf
VARIANTS = ("corrected", "paper")


RECOVERY_STEPS = 100
"""The conventional law brakes a violated row back once it is deeper than ``RECOVERY_STEPS T^2 |gamma|`` (see
:class:`InvarianceLaw`)."""
RECOVERY_STALL_TIME = 2.0
"""Within that depth a violated row that returns slower than ``h / RECOVERY_STALL_TIME`` is braked back."""
# VIOLATION_TOL (safetyfilter.problem): a row with h above its tolerance (default this, 1e-9 in its own unit) is
# *violated*: the state is outside the set there


def invariance_function(h, hdot, gamma, relative_degree=2) -> np.ndarray:
    """The seed's invariance function (6), per row.

    ``r = 1``: ``Phi = h``. ``r = 2``: ``Phi = h`` if ``hdot <= 0``, else ``h - hdot^2 / (2 gamma)``: ``h`` plus
    the distance needed to stop when braking at ``gamma < 0``.

    Parameters
    ----------
    h, hdot : array_like
        The rows' values and rates.
    gamma : float or array_like
        The rows' braking (< 0), broadcast to ``h``.
    relative_degree : int or array_like of int
        1 or 2, broadcast to ``h``.

    Returns
    -------
    numpy.ndarray
        ``Phi``, the shape of ``h``.
    """
    h, hdot = np.asarray(h, float), np.asarray(hdot, float)
    gamma = np.broadcast_to(np.asarray(gamma, float), h.shape)
    rd2 = np.broadcast_to(np.asarray(relative_degree) == 2, h.shape)
    stop = np.where(rd2 & (hdot > 0), hdot * hdot / (-2.0 * gamma), 0.0)
    return h + stop


class Law(FixedParameters):
    """Base class of the laws: parameters, validation, and binding to a constraint set.

    A law's parameters (``dt``, ``gamma_min``, its gains) are fixed at construction: rebinding one raises a
    :class:`~safetyfilter.ConfigurationError` (a filter compiled them when it bound the law); build a new law."""

    name = "law"
    _parameters = ("dt", "gamma_min")
    needs_step = False
    """True for a continuous-time law whose sampled-time guarantee depends on the step (the exponential CBF's
    ``dt * p1 <= 1``): a :class:`~safetyfilter.SafetyFilter` refuses it on a system without ``dt``."""
    dt: float | None = None
    gamma_min: float | None = None
    needs_prediction = False
    """True for a law whose kernel is exact in sampled time on rows the Euler double integrator does not model
    exactly (the discrete law): a :class:`~safetyfilter.SafetyFilter` then hands it those rows' sampled rates
    and pseudo inputs, predicted through the system's own integrator (``docs/laws.md``); other laws never pay
    for the prediction."""

    def bind(self, gamma, relative_degree, dt: float | None = None, out: LawResult | None = None, *,
             violation_tol=None) -> _Kernel:
        """Compile for rows with these ``gamma`` (< 0) and relative degrees (1 or 2).

        ``dt``: the integrator's step, for a law that has none of its own (the conventional law): with it the
        kernel also guards inactive rows one Euler step ahead (see :class:`LawResult`). A law's own ``dt``
        wins (the filter refuses a mismatch). ``out`` (optional, e.g. views of a caller's block) receives every
        evaluation in place (``zhat`` must start at ``+inf``).

        Parameters
        ----------
        gamma : array_like
            Each row's braking (m,), finite and < 0.
        relative_degree : array_like of int
            Each row's relative degree (m,), 1 or 2.
        dt : float, optional
            The integrator step (> 0), for a law without its own.
        out : safetyfilter.laws.LawResult, optional
            Arrays of shape (m,) to write every evaluation into.
        violation_tol : float or array_like, optional
            Each row's violation tolerance (m,) or one for all, finite and >= 0, in the row's unit: a row with
            ``h`` above it is flagged ``violated`` (the filter passes
            ``ConstraintSet.violation_tol``). Default ``VIOLATION_TOL`` (1e-9) on every row.

        Returns
        -------
        object
            The kernel; its ``evaluate(h, hdot, z_nom)`` returns the :class:`~safetyfilter.laws.LawResult`.

        Raises
        ------
        safetyfilter.ConfigurationError
            ``gamma`` and ``relative_degree`` not 1-D of one length, ``gamma`` not finite and < 0, a relative degree
            other than 1 or 2, a row's ``gamma`` below the law's ``gamma_min``, ``out`` arrays of another shape,
            or a ``violation_tol`` that is not finite and >= 0 (a scalar or one per row).
        ValueError
            ``dt`` not a finite number > 0.
        """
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
        tol = as_violation_tol(VIOLATION_TOL if violation_tol is None else violation_tol, "violation_tol",
                               gamma.shape[0])
        kernel = self._kernel(gamma, rd, self.dt if self.dt is not None else dt)
        kernel.set_violation_tol(tol)
        if out is not None:
            m = gamma.shape[0]
            for name in ("phi", "active", "binding", "zhat", "z"):
                arr = getattr(out, name)
                if not isinstance(arr, np.ndarray) or arr.shape != (m,):
                    raise ConfigurationError(f"out.{name} must be an array of shape ({m},)")
            kernel.adopt(out)
        return kernel

    def evaluate(self, h, hdot, z_nom, gamma, relative_degree=2, *, violation_tol=None) -> LawResult:
        """Pure-function form: bind, evaluate once, return a copy.

        Parameters
        ----------
        h, hdot, z_nom : array_like
            Per row: the constraint value, its rate and the nominal pseudo input (scalars broadcast to ``h``).
        gamma : float or array_like
            Each row's braking (< 0).
        relative_degree : int or array_like of int
            1 or 2, per row or for all.
        violation_tol : float or array_like, optional
            Each row's violation tolerance, as :meth:`bind` (default 1e-9).

        Returns
        -------
        safetyfilter.laws.LawResult
            A copy that belongs to the caller.

        Raises
        ------
        safetyfilter.ConfigurationError
            As :meth:`bind`.
        """
        h = np.atleast_1d(np.asarray(h, dtype=float))
        gamma = np.broadcast_to(np.asarray(gamma, dtype=float), h.shape)
        rd = np.broadcast_to(np.asarray(relative_degree, dtype=int), h.shape)
        kernel = self.bind(gamma, rd, violation_tol=violation_tol)
        hdot = np.broadcast_to(np.asarray(hdot, dtype=float), h.shape)
        z_nom = np.broadcast_to(np.asarray(z_nom, dtype=float), h.shape)
        return kernel.evaluate(h, hdot, z_nom).copy()

    def _kernel(self, gamma, rd, dt) -> _Kernel:
        raise NotImplementedError

    def describe(self) -> dict:
        """Parameters, for report headers.

        Returns
        -------
        dict
            ``{"law": name}`` and the law's parameters.
        """
        return {"law": self.name}


class _Kernel:
    """A law bound to rows: its constants computed once, its outputs written in place into ``out`` (the
    arrays a filter hands it: views of its result block), every evaluation.

    Each law's ``evaluate`` states the law as docs/laws.md does, on whole arrays (no Python loop per row). The
    arithmetic is grouped as the compiled core's (``src/core/laws.hpp``) groups it, so that both engines round
    alike: a row at a tie of its law goes the same way on both. ``dt`` is the step the guards of inactive rows
    look ahead (``None``: no guards).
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
        self._tol = np.full(m, VIOLATION_TOL)
        zeros = np.zeros(m)
        self._last = (zeros, zeros, zeros)

    def set_violation_tol(self, tol: np.ndarray) -> None:
        """Each row's violation tolerance (m,), checked by :meth:`Law.bind`: ``h`` above it flags the row."""
        self._tol = np.array(tol, dtype=float)

    def adopt(self, out: LawResult) -> None:
        """Evaluate into ``out`` (the caller's arrays, e.g. views of a filter's result block) from now on."""
        out._filler = self._fill_bound
        out._bound_ready = False
        self.out = out

    def _start(self, h, hdot, z_nom) -> None:
        """Every evaluate begins here: the step's inputs, kept for the bound (computed when a backend asks)."""
        self._last = (h, hdot, z_nom)
        self.out._bound_ready = False

    def _phi_continuous(self, h, hdot) -> np.ndarray:
        """The invariance function (6), ``Phi = h + max(hdot, 0)^2 / (2a)`` (``h`` on rd-1 rows), into
        ``out.phi``; returns ``max(hdot, 0)^2`` (the reduction's discriminant uses it)."""
        v = np.maximum(hdot, 0.0)
        v2 = v * v
        self.out.phi[...] = v2 * self.k_stop + h
        return v2

    def _flag_violated(self, h) -> None:
        """``violated``: the rows whose ``h`` is above their tolerance (the state is outside them)."""
        out = self.out
        np.greater(h, self._tol, out=out.violated)
        out.any_violated = bool(out.violated.any())

    def _finish_bound(self, z_nom) -> LawResult:
        """Given ``zhat`` on the active rows: ``+inf`` on the others, the target ``z = min(z_nom, zhat)`` and
        ``binding`` (the rows where the nominal exceeds the bound)."""
        out = self.out
        out.zhat[~out.active] = np.inf
        np.minimum(z_nom, out.zhat, out=out.z)
        np.less(out.zhat, z_nom, out=out.binding)
        out.any_binding = bool(out.binding.any())
        return out

    def _idle(self, z_nom) -> LawResult:
        """No active row: no bound, nothing binds, nothing violated (an idle row has ``Phi < 0`` or ``h < 0``),
        and the target is the nominal."""
        out = self.out
        out.zhat.fill(np.inf)
        out.binding.fill(False)
        out.violated.fill(False)
        out.any_binding = out.any_violated = False
        out.z[...] = z_nom
        return out

    def _guard(self, h, hdot) -> np.ndarray:
        """The largest ``z`` per row that keeps the row in the law's kernel one Euler step ahead.

        Continuous-time kernel ``Phi <= 0`` of (6) (conventional law, reduction): relative degree 2,
        ``h1 = h + T hdot``, ``Phi_{k+1} = h1 + max(hdot + T z, 0)^2 / (2a) <= 0`` gives
        ``z <= (sqrt(2a max(-h1, 0)) - hdot) / T`` (where ``h1 > 0`` no ``z`` keeps it: stop, ``-hdot / T``);
        relative degree 1, ``h + T z <= 0``: ``z <= -h / T``."""
        T = self.dt
        h1 = hdot * T + h
        room = np.sqrt(np.maximum(h1 * (2.0 * self.gamma), 0.0))  # sqrt(2a max(-h1, 0))
        guard = (room - hdot) * (1.0 / T)
        if self.has_rd1:
            guard = np.where(self.rd1, h * (-1.0 / T), guard)
        return guard

    def _fill_bound(self) -> None:
        """``bound``: ``zhat`` on active rows, ``max(guard, z_nom)`` on the others (see :class:`LawResult`)."""
        out = self.out
        h, hdot, z_nom = self._last
        if self.dt is None:
            out.bound[...] = out.zhat  # no step model: no guard (zhat is +inf on inactive rows)
            return
        np.maximum(self._guard(h, hdot), z_nom, out=out.bound)
        out.bound[out.active] = out.zhat[out.active]

    def evaluate(self, h, hdot, z_nom) -> LawResult:
        raise NotImplementedError
