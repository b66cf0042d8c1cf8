"""What a law hands a backend and what a step reports: :class:`LawResult`, :class:`Problem`, :class:`Status`.

A neutral module: laws produce a :class:`LawResult`, the filter fills a :class:`Problem` with it, backends read
the problem and answer with a :class:`Status`. Neither laws nor backends import each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

_INF = np.inf

VIOLATION_TOL = 1e-9
"""The default violation tolerance of a row (:attr:`safetyfilter.Constraint.violation_tol`), in the row's own
unit: 1e-9 m for position rows (box faces, half-spaces, spheres), 1e-9 rad for the cone and revolute joint
position rows, 1e-9 rad/s for joint velocity rows (relative degree 1, ``h`` is a velocity). A row whose ``h``
exceeds its tolerance is *violated*: the state is outside the set there (status ``recovering``, and the
harness's ``violation_time`` and overshoot columns count it); at or below it, ``h`` is the round-off of a
state sliding along the boundary and counts as inside."""


@dataclass(eq=False)
class LawResult:
    """Per-row output of a law (see :mod:`safetyfilter.laws`). Arrays of the kernel, reused every step.

    Besides the law's own outputs it carries, for the backends:

    - ``violated`` (``h`` above the row's tolerance, default ``VIOLATION_TOL``) and ``any_violated``: rows the
      state is already outside of;
    - ``bound``, via :meth:`fill_bound`: an upper bound on the pseudo input of *every* row, for the rows that a
      correction of other rows could push out (coupled rows). On active rows it is ``zhat``; on the others it
      is ``max(guard, z_nom)``, with ``guard`` the largest ``z`` that keeps the row inside the law's own kernel
      at the next Euler step (``+inf`` for a law that has no step model): a correction may push an inactive
      row no further than the nominal command would, and never out of its kernel.

    Parameters
    ----------
    phi : numpy.ndarray
        (m,): the rows' invariance function (the law's activation measure).
    active : numpy.ndarray
        (m,) bool: rows whose bound ``z_i <= zhat_i`` the backend must meet.
    binding : numpy.ndarray
        (m,) bool: active rows that the nominal command would violate (``z_nom_i > zhat_i``).
    zhat : numpy.ndarray
        (m,): the bound on each row's pseudo input (``+inf`` on rows without one).
    z : numpy.ndarray
        (m,): the law's target pseudo input (``FilterResult.z_law``).
    any_binding : bool
        Whether some row binds (``binding.any()``).
    violated : numpy.ndarray
        (m,) bool: rows whose ``h`` exceeds their tolerance (``violation_tol`` of :meth:`Law.bind
        <safetyfilter.laws.Law.bind>`, the constraints' :attr:`~safetyfilter.Constraint.violation_tol`; default
        1e-9, ``safetyfilter.laws.VIOLATION_TOL``, in the row's unit): the state is outside them.
    any_violated : bool
        Whether some row is violated.
    bound : numpy.ndarray
        (m,): the bound on every row's pseudo input, valid after :meth:`fill_bound` (``+inf`` if not given).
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
        """A result for ``m`` rows: nothing active, ``zhat = +inf``.

        Parameters
        ----------
        m : int
            Number of rows.

        Returns
        -------
        safetyfilter.laws.LawResult
        """
        return cls(np.zeros(m), np.zeros(m, bool), np.zeros(m, bool), np.full(m, _INF), np.zeros(m))

    def fill_bound(self) -> np.ndarray:
        """``bound`` for this step (computed on first use: steps where nothing binds never need it).

        A result built by hand (no law behind it) has no guards: its bound is ``zhat``.

        Returns
        -------
        numpy.ndarray
            ``bound`` (m,).
        """
        if self._filler is None:
            return self.bound if self._bound_ready else self.zhat
        if not self._bound_ready:
            self._filler()
            self._bound_ready = True
        return self.bound

    def copy(self) -> LawResult:
        """An independent copy, with this step's ``bound`` computed.

        Returns
        -------
        safetyfilter.laws.LawResult
        """
        bound = self.fill_bound().copy()
        return LawResult(self.phi.copy(), self.active.copy(), self.binding.copy(), self.zhat.copy(),
                         self.z.copy(), self.any_binding, self.violated.copy(), self.any_violated, bound,
                         _bound_ready=True)


class Status(str, Enum):
    """What a filter step did. Every :class:`~safetyfilter.FilterResult` carries one.

    - ``ok``: no row binds, ``u = u_nom``;
    - ``corrected``: ``u`` corrected and every constraint of the backend met;
    - ``overconstrained``: analytic backend with more active rows than inputs or a rank-deficient ``A_K``:
      ``u`` is the least-squares correction, the rows are not all met;
    - ``relaxed``: QP infeasible as posed, solved with slack on the rows (``slack`` says by how much), within
      the input bounds and violating the rows no more than the fallback would;
    - ``inaccurate``: the solver returned, but its solution violates its own rows or bounds by more than 1e-6
      (a solution outside the input bounds is clipped into them: a command outside them is never returned);
      also any step a backend called ``ok`` or ``corrected`` (or ``recovering`` inside the set, or ``relaxed``
      counting its slack) whose returned ``u`` the filter measures missing the law's bounds (``A u + b <=
      zhat`` on the active rows, the held ones outside the set) or the input bounds by more than 1e-6 (or the
      QP backend's ``check_tol``): a user backend's mistake, or a ``u_nom`` so large that ``u_nom + du``
      rounds the correction away;
    - ``fallback``: the solver failed (error, NaN or inf, a malformed solution, infeasible without slack, or a
      solution worse than the fallback); ``u`` is the documented fallback of the backend, or the filter's last
      resort when the backend itself fails (:class:`~safetyfilter.SafetyFilter`);
    - ``recovering``: the state is outside the set: some row has ``h`` above its tolerance
      (:attr:`~safetyfilter.Constraint.violation_tol`, default 1e-9 in the row's unit: m, rad, or rad/s for
      joint velocity rows; at or below it ``h > 0`` is round-off on the boundary); ``u`` holds every row that
      holds and brings the violated rows back with their law's bound where it can. Where both cannot be had,
      strict priority: the held rows win and ``detail`` says so. A QP backend (inequality mode) then brings the
      violated rows back as fast as the held rows and the input bounds allow (a lexicographic QP: no violated
      row left accelerating outward where some command avoids it); the analytic backend and equality mode
      correct the violated rows by (14) first and then the held rows from that command, which may take back
      part of it. It replaces ``ok`` and ``corrected`` until the state is admissible again; a failed step is
      still ``fallback``.

    Every status but ``ok`` and ``corrected`` comes with ``FilterResult.detail`` saying why.

    A ``str`` enum: ``Status.OK == "ok"`` and ``str(Status.OK) == "ok"``.

    Attributes
    ----------
    OK : str
        ``"ok"``.
    CORRECTED : str
        ``"corrected"``.
    OVERCONSTRAINED : str
        ``"overconstrained"``.
    RELAXED : str
        ``"relaxed"``.
    INACCURATE : str
        ``"inaccurate"``.
    FALLBACK : str
        ``"fallback"``.
    RECOVERING : str
        ``"recovering"``.
    """

    OK = "ok"
    CORRECTED = "corrected"
    OVERCONSTRAINED = "overconstrained"
    RELAXED = "relaxed"
    INACCURATE = "inaccurate"
    FALLBACK = "fallback"
    RECOVERING = "recovering"

    def __str__(self) -> str:
        return self.value


@dataclass(eq=False)
class Problem:
    """One step's data, filled in place by the filter and read by the backend.

    ``A`` (m, nu), ``b`` (m,) of ``z = A u + b`` over all rows; ``law`` holds ``active``, ``zhat``, ``z`` (the
    law's target, ``FilterResult.z_law``), ``binding``. Backends must not modify these arrays.

    Parameters
    ----------
    u_nom : numpy.ndarray
        (nu,): the nominal command.
    A : numpy.ndarray
        (m, nu): the rows' input matrix of ``z = A u + b``.
    b : numpy.ndarray
        (m,): their offset (drift and curvature terms).
    z_nom : numpy.ndarray
        (m,): the pseudo input of the nominal command, ``A u_nom + b``.
    law : safetyfilter.laws.LawResult
        The law's output for this step.
    """

    u_nom: np.ndarray
    A: np.ndarray
    b: np.ndarray
    z_nom: np.ndarray
    law: LawResult
