"""The QP family of correction backends: the closed form (14) generalized (docs/backends.md)."""

from __future__ import annotations

import math

import numpy as np

from .._validation import broadcast_to_inputs, input_bound, real_number, strict_keywords, weight_matrix
from ..errors import ConfigurationError
from ..problem import LawResult
from .adapter import QPSolver, make_solver
from .analytic import MAX_ROUNDS, AnalyticBackend
from .base import Backend, BoundBackend, Problem, Status
from .solvers import SolverSpec, solver_spec

# the members as module constants: an Enum member lookup costs several times a plain name's
_OK, _CORRECTED, _RELAXED, _INACCURATE, _FALLBACK = (
    Status.OK, Status.CORRECTED, Status.RELAXED, Status.INACCURATE, Status.FALLBACK)

MODES = ("inequality", "equality")
COMPACT_ABOVE = 32
"""Constraint sets with more rows than this give the solver only the rows that have a bound (see _BoundQP)."""
CHECK_TOLERANCE = 1e-6
"""A returned command that violates its own rows or bounds by more than this is ``inaccurate``."""
INACCURATE_LIMIT = 1e-3
"""An inaccurate solution off by more than this is replaced by the fallback when that violates less."""
SLACK_COST_RTOL = 1e-3
"""A slack solution whose cost in the slack problem exceeds the fallback's by more than this (relative) is a
solver failure: the step falls back."""


@strict_keywords
class QPBackend(Backend):
    """The command closest to the nominal one that meets every active row and the input bounds.

    Over the active rows ``K`` of the law (``mode="inequality"``, the default)::

        minimize    1/2 (u - u_nom)^T W (u - u_nom)
        subject to  A_K u + b_K <= zhat_K          (the law's bound on each row's pseudo input)
                    u_min <= u <= u_max              (optional, per input; +-inf: no bound)

    solved in the correction ``du = u - u_nom`` (``A_K du <= zhat_K - z_nom_K``, ``z_nom = A u_nom + b``), which
    keeps the cost's linear term zero and the numbers small. It handles more active rows than inputs and a
    rank-deficient ``A_K`` (what the closed form (14) cannot), and input limits.

    ``mode="equality"``: ``A_K u + b_K = z_K`` with the law's target ``z_K = min(z_nom_K, zhat_K)``. Without
    bounds and with ``W = I`` its solution is ``u_nom + A_K^+ (z_K - z_nom_K)``: exactly (14), the cross-check
    with :class:`AnalyticBackend`.

    **Slack** (``slack_penalty = rho``, inequality mode): when the hard problem is infeasible (input limits too
    tight to brake in time, contradictory rows), the rows are relaxed, ``A_K du - s <= zhat_K - z_nom_K`` with
    ``s >= 0`` and the cost ``+ rho/2 |s|^2``; the bounds stay hard. The result is the least-violating command
    (to ``O(|W| / rho)``), status ``relaxed``, and ``slack`` says by how much each row is violated. It is checked
    like the hard solution: outside the input bounds it is clipped into them (status ``inaccurate``); costing
    more in the slack problem than the fallback (by ``SLACK_COST_RTOL``), it is a solver failure
    (``fallback``). The soft
    problem is solved only after the hard one is found infeasible, so a feasible step is never softened. Its
    multipliers are ``rho`` times the slack: exact for the active-set and interior-point solvers; OSQP and
    ProxQP sometimes do not converge on it, and the step falls back. ``slack_penalty`` 1e4..1e6 is sensible.

    **Coupled rows**: every row with a bound is a row of the QP, not only the active ones: on inactive rows the
    law's guard (see :class:`~safetyfilter.laws.LawResult`), so that correcting one row never pushes another out of
    its kernel. With the discrete law, linear rows then never penetrate while the QP is feasible.

    **Outside the set** (some row has ``h`` above its tolerance, default 1e-9; status ``recovering``): when the hard
    problem is infeasible (e.g. the violated row's bound fights a held row's guard or is beyond the input bounds),
    strict priority, a lexicographic QP solved with the backend's own solver (inequality mode). Stage 1: the held
    rows and the input bounds hard, the least-squares excess of the violated rows over their bounds minimized (plus
    ``1e-6 |du|_W``, ``RECOVERY_WEIGHT``); with two or more violated rows and a bound below 0, first the excess over
    ``max(bound, 0)``, so that no violated row is left accelerating outward (``z > 0``) where some command avoids
    it, then the excess over the bound within that. Stage 2: this QP with each violated row's bound raised by its
    stage-1 excess (plus ``RECOVERY_MARGIN``, 1e-7 relative): the command closest to ``u_nom`` among those that
    bring the violated rows back as far as the held rows and the input bounds allow. The held rows are met;
    ``slack`` says how far each violated row misses its bound; ``detail`` says if a later stage found no solution
    (then the earlier stage's command; if stage 1 itself finds none, the step relaxes or falls back and ``detail``
    says what stage 1's solver said). On a first-order solver (OSQP, SCS: ``SolverSpec.first_order``) stage 2 is
    not run and stage 1's command is kept (``detail`` says so): stage 2's feasible set is a sliver, on which ADMM
    ran to its iteration limit (100-300 ms a step on the Panda) without a solution; stage 1's command differs from
    stage 2's only by its ``RECOVERY_WEIGHT`` trade-off. Only if the held rows cannot be met within the bounds does
    the step relax
    (``slack_penalty``) or fall back. In equality mode the priority is that of :class:`AnalyticBackend`: the
    violated rows' (14), clipped to the bounds, then the held rows' QP from that command.

    **Large sets**: with more than ``COMPACT_ABOVE`` (32) rows, the QP gets only the active rows (1000
    half-spaces of which 20 are near cost a 32-row QP); rows its solution pushes past their guard are added and
    the QP solved again, ``MAX_ROUNDS`` (4) rounds at most.

    **Rows out of reach**: a row whose bound no command within the input bounds meets (``min A_i du`` over the
    bounds above the row's bound by more than ``check_tol (1 + |A_i|_1)``) makes the problem infeasible for
    certain; every solver but daqp is not asked then (``QPSolver.out_of_reach`` in ``backends/adapter.py``):
    ProxQP, OSQP and the others took 100-300 ms to conclude it on the Panda's braking-limited steps, and their
    next warm start began from the failed iterates. daqp decides it itself in microseconds.

    **Every step is checked**: ``u`` is tested against the backend's own rows and bounds; a violation beyond
    ``check_tol`` (1e-6) gives status ``inaccurate`` (``u`` is still the solver's, clipped into the input bounds
    if it left them: a command outside them is never returned; ``violation`` says how far), unless it is beyond
    1e-3 and the fallback violates less: then the fallback. A malformed solution (a list, a wrong size, NaN)
    falls back.
    Statuses: ``ok`` (no active row binds and ``u_nom`` is within the bounds: ``u = u_nom`` is the optimum,
    returned without calling the solver), ``corrected``, ``relaxed``, ``inaccurate``, ``fallback``.

    **Fallback** (status ``fallback``; ``detail`` says why): on a solver error, a NaN solution, or an
    infeasible step without ``slack_penalty``, ``u`` is the closed-form correction (14) over the active rows
    (least squares if overconstrained, see :class:`AnalyticBackend`), clipped to the input bounds. It needs no
    solver, so it cannot fail the same way; clipped, it brakes as hard as the actuator allows in the direction
    (14) asks for. If that were not finite, the filter's last resort applies (:class:`~safetyfilter.SafetyFilter`).

    ``solver``: a name of :data:`~safetyfilter.backends.solvers.SOLVERS` (``daqp`` default; daqp, proxqp, osqp,
    clarabel, piqp and highs through their native persistent APIs, set up once and updated every step; quadprog
    and scs through qpsolvers). ``weight``: ``W`` as a scalar, a diagonal (nu,)
    or a symmetric positive-definite (nu, nu) matrix. ``settings``: overrides of the solver's settings (see
    the solver table; loosening them is how to *see* ``inaccurate``); a name the solver does not have is refused
    (ConfigurationError listing the valid ones, read from the solver's own settings object).

    The parameters (``u_min``, ``u_max``, ``weight`` as read-only arrays, ``mode``, ``check_tol``,
    ``slack_penalty``) are fixed at construction: rebinding one raises a :class:`~safetyfilter.ConfigurationError`.

    Parameters
    ----------
    solver : str
        The solver (``safetyfilter.backends.SOLVERS``: ``daqp``, ``proxqp``, ``osqp``, ...).
    mode : str
        ``"inequality"`` (default) or ``"equality"`` (see above).
    u_min, u_max : float or array_like, optional
        Input bounds, scalar or (nu,); ``-inf`` / ``+inf`` leave an input open on that side.
    weight : float or array_like, optional
        ``W``: a positive scalar or vector (diagonal) or a symmetric positive definite matrix; default ``I``.
    slack_penalty : float, optional
        ``rho`` (> 0) of the slack; ``None``: no slack (inequality mode only).
    settings : dict, optional
        Solver settings on top of the table's (unknown names are refused).
    check_tol : float
        The tolerance (> 0) of the check of every solution against its rows and bounds.

    Raises
    ------
    safetyfilter.ConfigurationError
        An unknown ``solver``, ``mode`` or setting; bounds with NaN, of different shapes, with ``u_min > u_max``
        or an infinity on the wrong side; a bad ``weight``; ``slack_penalty`` or ``check_tol`` not > 0; slack in
        equality mode.
    safetyfilter.SolverNotInstalledError
        A known solver whose package is not installed.
    TypeError
        ``settings`` not a dict; bounds or weight that are not numbers.
    """

    family = "qp"
    _parameters = ("spec", "mode", "u_min", "u_max", "weight", "slack_penalty", "user_settings", "settings",
                   "check_tol")

    def __init__(self, solver: str = "daqp", mode: str = "inequality", u_min=None, u_max=None, weight=None,
                 slack_penalty: float | None = None, settings: dict | None = None,
                 check_tol: float = CHECK_TOLERANCE):
        self.spec: SolverSpec = solver_spec(self.family, solver)
        self.spec.require()
        if mode not in MODES:
            raise ConfigurationError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.u_min = input_bound(u_min, "u_min", -1.0)
        self.u_max = input_bound(u_max, "u_max", 1.0)
        if self.u_min is not None and self.u_max is not None:
            try:
                bad = np.broadcast_arrays(self.u_min, self.u_max)
            except ValueError:
                raise ConfigurationError(f"u_min and u_max must have one shape, got {self.u_min.shape} and "
                                 f"{self.u_max.shape}") from None
            if (bad[0] > bad[1]).any():
                raise ConfigurationError(f"u_min must be <= u_max, got u_min={self.u_min.tolist()}, "
                                 f"u_max={self.u_max.tolist()}")
        self.weight = weight_matrix(weight)
        if slack_penalty is not None:
            slack_penalty = real_number(slack_penalty, "slack_penalty", "a finite number > 0 (or None: no slack)")
            if not math.isfinite(slack_penalty) or slack_penalty <= 0:
                raise ConfigurationError(f"slack_penalty must be a finite number > 0 (or None: no slack), got "
                                 f"{slack_penalty!r}")
            if mode == "equality":
                raise ConfigurationError("slack_penalty applies to mode='inequality' only; in equality mode the "
                                 "relaxation of (14) is its least-squares correction (the fallback)")
        self.slack_penalty = slack_penalty
        if settings is not None and not isinstance(settings, dict):
            raise TypeError(f"settings must be a dict of solver settings, got {type(settings).__name__}")
        self.spec.check_settings(settings or {})
        self.user_settings = dict(settings or {})
        self.settings = {**self.spec.settings, **self.user_settings}
        check_tol = real_number(check_tol, "check_tol", "a finite number > 0")
        if not math.isfinite(check_tol) or check_tol <= 0:
            raise ConfigurationError(f"check_tol must be a finite number > 0, got {check_tol!r}")
        self.check_tol = check_tol

    @property
    def name(self) -> str:
        return self.spec.label

    def bind(self, m: int, nu: int) -> BoundBackend:
        return _BoundQP(self, m, nu)

    def describe(self) -> dict:
        def arr(x):
            return None if x is None else x.tolist()

        out = {"backend": self.name, "mode": self.mode, "u_min": arr(self.u_min), "u_max": arr(self.u_max),
               "weight": arr(self.weight), "slack_penalty": self.slack_penalty, "settings": dict(self.settings),
               "check_tol": self.check_tol}
        if self.slack_penalty is not None:
            out["slack_settings"] = {**self.settings, **self.spec.soft_settings, **self.user_settings}
        return out

    def _sized(self, nu: int):
        """Bounds broadcast to (nu,) (``None`` if every entry is infinite) and the Hessian ``W`` (nu, nu)."""
        lo = hi = None
        if self.u_min is not None or self.u_max is not None:
            lo = broadcast_to_inputs(self.u_min, nu, "u_min", -np.inf)
            hi = broadcast_to_inputs(self.u_max, nu, "u_max", np.inf)
            if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
                lo = hi = None
        W = self.weight
        if W is None:
            H = np.eye(nu)
        elif W.ndim == 0:
            H = float(W) * np.eye(nu)
        elif W.ndim == 1:
            H = np.diag(broadcast_to_inputs(W, nu, "weight", 1.0))
        else:
            if W.shape != (nu, nu):
                raise ConfigurationError(f"weight must be a scalar, shape ({nu},) or ({nu}, {nu}), got {W.shape}")
            H = W.copy()
        return lo, hi, H


class _BoundQP(BoundBackend):
    """The workspace of one QP backend: bound arrays in the adapter's layout, check buffers, the fallback.

    ``upper``/``lower`` (nb + rows): the bounds of ``du`` first (``nb = nu`` with input bounds), then the QP's
    rows. With up to :data:`COMPACT_ABOVE` constraint rows the QP has all of them (those without a bound this
    step get infinite bounds); with more, the rows that have a bound this step are gathered into a block of
    fixed capacity (32, doubled and the solver rebuilt if ever exceeded), so that a set of 1000 half-spaces
    of which 20 are near costs a 32-row QP, not a 1000-row one.
    ``violation``: max violation of the last ``u`` against the rows and bounds (``slack`` included when
    relaxed); ``detail``: why the last step was not ``ok``/``corrected`` (``None`` otherwise). ``miss``: on a
    ``corrected`` step of the plain QP (every row, inequality mode, no input bounds) the violation measured on
    the returned ``u`` itself, ``A u + b - bound`` (the filter takes it instead of measuring again); ``None``
    otherwise (the filter measures).
    """

    def __init__(self, backend: QPBackend, m: int, nu: int):
        # the compiled core's step (qp.hpp) writes these: its check passed (detail None), and its violation
        self._fresh, self._core_violation = np.zeros(1, np.uint8), np.zeros(1)
        self._detail: str | None = None
        self._violation: float | None = 0.0
        super().__init__(backend, m, nu)
        self.u_min, self.u_max, self.H = backend._sized(nu)
        self.has_bounds = self.u_min is not None
        self.nb = nu if self.has_bounds else 0
        self.equality, self.tol = backend.mode == "equality", backend.check_tol
        if self.has_bounds:
            self._hi_list, self._lo_list = self.u_max.tolist(), self.u_min.tolist()
        self.compact = m > COMPACT_ABOVE
        if self.compact:
            self._rows_full, self._lows_full, self._zc_full = np.zeros(m), np.zeros(m), np.zeros(m)
            self._tol_full = np.full(m, backend.check_tol)
            self._select, self._crossed = np.zeros(m, bool), np.zeros(m, bool)
            self._idx = np.zeros(0, dtype=np.intp)
            self._k = 0
        self._rec: _RecoveryQP | None = None  # strict priority outside the set: built on first use
        if self.equality:  # equality mode: the held rows' problem, shifted to the violated rows' correction (14)
            self._u_rec = np.zeros(nu)
            self._held_law = LawResult.empty(m)
            self._held_law._bound_ready = True  # no law behind it: its bound is what _priority_equality writes
            self._held_law.any_binding = True
            self._shifted = Problem(self._u_rec, np.zeros((m, nu)), np.zeros(m), np.zeros(m), self._held_law)
        self._analytic = AnalyticBackend().bind(m, nu)
        self._inactive = np.zeros(m, bool)
        self._x = np.zeros(nu)
        self._keep = np.zeros(nu)
        self._two_sided = self.has_bounds or self.equality
        self._slack_set = False
        self.violation = 0.0
        self.detail: str | None = None
        # every row, inequalities, no input bounds: the check is on u itself and the filter takes it (miss)
        self._plain = not (self.compact or self.equality or self.has_bounds)
        self._bound: np.ndarray | None = None  # the law's bound of this step (_fill_bounds)
        self.miss: float | None = None
        self._build(COMPACT_ABOVE if self.compact else m)

    @property
    def detail(self) -> str | None:
        """Why the last step was not ``ok``/``corrected`` (``None`` otherwise)."""
        return None if self._fresh[0] else self._detail

    @detail.setter
    def detail(self, value: str | None) -> None:
        self._detail = value
        self._fresh[0] = 0

    @property
    def violation(self) -> float | None:
        """The largest violation of the last ``u`` against the backend's rows and bounds."""
        return float(self._core_violation[0]) if self._fresh[0] else self._violation

    @violation.setter
    def violation(self, value: float | None) -> None:
        self._violation = value

    def core_arrays(self) -> tuple[dict, dict] | None:
        """The arrays and the layout of this step's QP for the compiled core (``qp.hpp``), which builds it in
        place and checks its solution; ``None`` for what the core leaves to this class (equality mode)."""
        if self.equality:
            return None
        arrays = {"upper": self.upper, "lower": self.lower, "fresh": self._fresh, "violation": self._core_violation}
        if self.compact:
            arrays.update(Ac=self._Ac, rows_full=self._rows_full, select=self._select.view(np.uint8))
        config = {"rows": self.rows, "nb": self.nb, "compact": self.compact, "two_sided": self._two_sided,
                  "solver_two_sided": False, "tol": float(self.tol), "solver_inf": math.inf,
                  "max_rounds": MAX_ROUNDS}
        layout = self.solver.core_layout()
        if layout is not None:
            arrays.update(solver_upper=layout["solver_upper"], solver_lower=layout["solver_lower"],
                          written=layout["written"])
            config.update(solver_two_sided=bool(layout["solver_two_sided"]), solver_inf=float(layout["solver_inf"]))
        return arrays, config

    def _build(self, rows: int) -> None:
        """Allocate the bound arrays, the solver adapters and the check buffers for a QP with ``rows`` rows."""
        backend, nu, nb = self.backend, self.nu, self.nb
        self.rows = rows
        self.upper, self.lower = np.full(nb + rows, np.inf), np.full(nb + rows, -np.inf)
        self.ub, self.up = self.upper[:nb], self.upper[nb:]
        self.lb, self.lo = self.lower[:nb], self.lower[nb:]
        if self.has_bounds:
            self.ub[:], self.lb[:] = self.u_max, self.u_min  # the pattern adapters may read (adapter.py)
        args = (self.H, rows, nu, nb, self.equality)
        self.solver: QPSolver = make_solver(backend.spec, *args, None, backend.settings, self.upper, self.lower)
        self.solver.margin = self.tol  # its test of rows out of reach refuses only what the check would
        self.soft: QPSolver | None = None
        if backend.slack_penalty is not None:
            soft_settings = {**backend.settings, **backend.spec.soft_settings, **backend.user_settings}
            self.soft = make_solver(backend.spec, *args, backend.slack_penalty, soft_settings, self.upper, self.lower)
        self._written = None if (layout := self.solver.core_layout()) is None else layout["written"]
        if self.compact:
            self._Ac = np.zeros((rows, nu))
            self._k = 0
        self._zeros = np.zeros(rows)
        # check: t = S du with S = [I; A] (bounds) or A; residuals S du - upper and lower - S du
        self._S = np.zeros((nb + rows, nu)) if self.has_bounds else None
        if self._S is not None:
            self._S[:nb] = np.eye(nu)
        self._t = np.zeros(nb + rows)
        self._res = np.zeros(2 * (nb + rows) if self._two_sided else nb + rows)
        self._res_up = self._res[: nb + rows]
        self._res_lo = self._res[nb + rows:]
        self._res_rows = self._res_up[nb:]
        self._small = self._res.shape[0] <= 64

    def solve(self, problem: Problem) -> Status:
        law, u, u_nom = problem.law, self.u, problem.u_nom
        self.detail = None
        self.miss = None
        if self._slack_set:
            self.slack.fill(0.0)
            self._slack_set = False
        if not law.any_binding and self._nominal_within_bounds(u_nom):
            u[...] = u_nom  # du = 0 meets every row and bound: it is the optimum
            self.violation = 0.0
            return _OK
        if self._written is not None:
            self._written[0] = 0  # the adapter converts upper/lower itself (the core did not write them)
        return self._hard(problem, None)

    def resume(self, problem: Problem, x, error: Exception | None, rounds: int) -> Status:
        """:meth:`solve` from where the compiled core left it (``qp.hpp``): it built this step's QP into
        ``upper``/``lower`` (and the compacted block, ``rounds`` rounds of added rows), and the solver returned
        ``x`` or raised ``error``; the core did not take the solution as met. The same rules as ``solve`` from
        there on."""
        self.detail = None
        self.miss = None
        if self._slack_set:
            self.slack.fill(0.0)
            self._slack_set = False
        if self._written is not None:
            self._written[0] = 0
        self._bound = problem.law.fill_bound()
        if self.compact:
            self._idx = self._select.nonzero()[0]
            self._k = self._idx.shape[0]
        return self._hard(problem, (x, error, rounds))

    def _hard(self, problem: Problem, first) -> Status:
        """The hard QP, then the relaxation, the strict priority or the fallback (``first``: the core's solve)."""
        u, u_nom = self.u, problem.u_nom
        try:
            A, x = self._solve_hard(problem, first)
            if x is None:
                return self._no_solution(problem)
        except Exception as exc:  # any solver failure: the fallback is there for exactly this
            return self._fallback(problem, f"solver error: {type(exc).__name__}: {exc}")
        try:  # a malformed x (a list, a wrong size, (nu, 1)) fails here, at no cost to a well-formed one
            if self._plain:
                v = self._check_command(problem, x)
            else:
                v = self._check(A, x)
                np.add(u_nom, x, out=u)
        except Exception:
            return self._fallback(problem, _not_a_solution(x, self.nu))
        self.violation = v
        if v <= self.tol:
            if self._plain:
                self.miss = v if v > 0.0 else 0.0
            if v > 0.0 and self.has_bounds:  # within tolerance, but input bounds are hard: never a command outside
                np.clip(u, self.u_min, self.u_max, out=u)
            return _CORRECTED
        if not self.solver.certifies and self.solver.out_of_reach(A):
            # a solver that does not test for rows out of reach (daqp) returned a solution that misses them: the
            # problem is infeasible, decided as the others decide it before solving
            try:
                return self._no_solution(problem)
            except Exception as exc:
                return self._fallback(problem, f"solver error: {type(exc).__name__}: {exc}")
        if math.isfinite(v):
            return self._inaccurate(problem, v, A)
        return self._fallback(problem, "the solver returned NaN or inf")

    def _no_solution(self, problem: Problem) -> Status:
        """The hard QP has no solution: outside the set the strict priority, else (or if the held rows cannot be
        met) the relaxation, or the fallback without ``slack_penalty``."""
        why = self.solver.reason
        if problem.law.any_violated:
            priority = self._priority_equality(problem) if self.equality else self._priority(problem)
            if priority is not None:
                return priority
            self._fill_bounds(problem)  # the relaxed path and the fallback read this step's bounds
            if self._rec is not None and self._rec.failed:  # (inequality mode: stage 1 was tried this step)
                why = f"{why}; the strict priority's stage 1 found no solution either ({self._rec.failed})"
        if self.soft is None:
            return self._fallback(problem, why + " and no slack_penalty")
        return self._relaxed(problem)

    def _clip_to_bounds(self, problem: Problem, A: np.ndarray) -> tuple[float, float]:
        """Input bounds are hard: clip ``u`` into them. Returns (how far ``u`` was outside, the violation of
        the clipped ``u``)."""
        u = self.u
        outside = max(max((u - self.u_max).tolist()), max((self.u_min - u).tolist()))
        np.clip(u, self.u_min, self.u_max, out=u)
        np.subtract(u, problem.u_nom, out=self._x)
        return outside, self._check(A, self._x)

    def _inaccurate(self, problem: Problem, v: float, A: np.ndarray) -> Status:
        """Keep a slightly inaccurate solution (switching to another law for a 1e-5 miss would chatter), but
        not one off by more than INACCURATE_LIMIT if the fallback violates the rows less. A solution outside
        the input bounds is clipped into them first (a command outside them is never returned)."""
        detail = f"the solution violates its own constraints by {v:.3g}"
        if self.has_bounds:
            outside, v_clipped = self._clip_to_bounds(problem, A)
            if outside > self.tol:
                detail = (f"{detail}, the input bounds by {outside:.3g}: clipped to the bounds, which leaves "
                          f"{v_clipped:.3g}")
                v = v_clipped
                self.violation = v
            if v <= self.tol:
                self.detail = detail
                return _INACCURATE
        if v > INACCURATE_LIMIT:
            self._keep[:] = self.u
            self._fallback(problem, "")
            if self.violation < v:
                self.detail = f"{detail}; the fallback by {self.violation:.3g}"
                return _FALLBACK
            self.u[:] = self._keep
            self.violation = v
        self.detail = detail
        return _INACCURATE

    def _nominal_within_bounds(self, u_nom: np.ndarray) -> bool:
        if not self.has_bounds:
            return True
        for x, lo, hi in zip(u_nom.tolist(), self._lo_list, self._hi_list, strict=True):  # ~1 us for 6 inputs
            if not lo <= x <= hi:
                return False
        return True

    def _solve_hard(self, problem: Problem, first=None) -> tuple[np.ndarray, np.ndarray | None]:
        """The hard QP of this step: its row matrix and ``du`` (``None``: infeasible or no solution found).

        Every row with a bound is in it: the law's bound on active rows, the guard on the others (coupled rows).
        A compacted QP holds the active rows first; rows the solution pushes past their guard are added and the
        QP solved again (:data:`MAX_ROUNDS` rounds at most)."""
        if first is None:
            A = self._fill_bounds(problem)
            x = self.solver.solve(A)
            rounds = 0
        else:  # the compiled core filled the bounds (and gathered the block) and the solver ran
            x, error, rounds = first
            A = self._Ac if self.compact else problem.A
            if error is not None:
                raise error
        if not self.compact:
            return A, x
        for _ in range(rounds, MAX_ROUNDS):
            if x is None or not self._add_crossed(problem, x):
                return A, x
            A = self._gather(problem.A)
            if self.has_bounds:
                np.subtract(self.u_max, problem.u_nom, out=self.ub)
                np.subtract(self.u_min, problem.u_nom, out=self.lb)
            x = self.solver.solve(A)
        if x is not None and self._add_crossed(problem, x):
            self.detail = f"rows still pushed past their guard after {MAX_ROUNDS} rounds"
        return A, x

    def _add_crossed(self, problem: Problem, x: np.ndarray) -> bool:
        """Select the rows outside the compacted QP that ``du = x`` pushes past their bound; any?"""
        zc = self._zc_full
        problem.A.dot(x, out=zc)
        zc -= self._rows_full  # z - bound in du terms: A du - (bound - z_nom)
        np.greater(zc, self._tol_full, out=self._crossed)
        self._crossed &= ~self._select
        if not self._crossed.any():
            return False
        self._select |= self._crossed
        return True

    def _fill_bounds(self, problem: Problem) -> np.ndarray:
        """This step's rows and bounds in ``du``, written in place into ``upper``/``lower``; returns the QP's
        row matrix (``problem.A`` itself, or the compacted block).

        Inequality mode: ``A du <= bound - z_nom`` on every row (the law's ``zhat`` on active rows, the guard
        elsewhere, ``+inf`` without one). Equality mode: ``A_K du = z_K - z_nom_K`` on the active rows, and the
        guard as an inequality on the others."""
        law, z_nom = problem.law, problem.z_nom
        rows = self._rows_full if self.compact else self.up
        self._bound = bound = law.fill_bound()
        np.subtract(bound, z_nom, rows)
        if self.equality:
            lows = self._lows_full if self.compact else self.lo
            np.subtract(law.z, z_nom, out=lows)
            np.copyto(rows, lows, where=law.active)
            np.copyto(lows, -np.inf, where=~law.active)
        A = problem.A
        if self.compact:
            self._select[...] = law.active
            A = self._gather(A)  # may rebuild the arrays: the input bounds go in after it
        if self.has_bounds:
            np.subtract(self.u_max, problem.u_nom, out=self.ub)
            np.subtract(self.u_min, problem.u_nom, out=self.lb)
        return A

    def _gather(self, A: np.ndarray) -> np.ndarray:
        """Compact the selected rows into ``_Ac``/``up`` (and ``lo``); the slots left free get infinite bounds."""
        idx = self._select.nonzero()[0]  # (methods, not np.take/np.flatnonzero: half the call overhead)
        k = idx.shape[0]
        if k > self.rows:
            self._build(min(self.m, 2 * k))  # more rows with a bound than ever: a bigger QP (allocates, rarely)
        A.take(idx, 0, self._Ac[:k])
        self._rows_full.take(idx, None, self.up[:k])
        if self.equality:
            self._lows_full.take(idx, None, self.lo[:k])
        if k < self._k:
            self.up[k:self._k] = np.inf  # stale rows in _Ac[k:] are harmless with no bound
            if self.equality:
                self.lo[k:self._k] = -np.inf
        self._idx, self._k = idx, k
        return self._Ac

    def _priority(self, problem: Problem) -> Status | None:
        """Outside the set and infeasible as posed: strict priority, a lexicographic QP (see QPBackend).

        Stage 1 (:class:`_RecoveryQP`): the held rows and the input bounds hard, the violated rows' excess over
        their bound the cost (least squares, a 1e-6-weighted ``|du|_W`` on top to make it strictly convex); with
        two or more violated rows, first the excess over ``max(bound, 0)`` (no violated row accelerates outward
        where some command avoids it), then the excess over the bound within that. Stage 2: the hard QP of this
        step with each violated row's bound raised by its stage-1 excess: the command closest to ``u_nom`` that
        brings the violated rows back as far as stage 1 found possible. ``None`` if the held rows cannot be met
        (the caller relaxes or falls back)."""
        law = problem.law
        rec = self._rec
        if rec is None or rec.rows != self.rows:
            rec = self._rec = _RecoveryQP(self)
        for _ in range(MAX_ROUNDS + 1):
            A = self._Ac if self.compact else problem.A
            if self.compact:
                V, zn, k = rec.violated, rec.z_nom, self._k
                V.fill(False)
                zn.fill(0.0)
                law.violated.take(self._idx, None, V[:k])
                problem.z_nom.take(self._idx, None, zn[:k])
            else:
                V, zn = law.violated, problem.z_nom
            x = rec.solve(A, V, zn)
            if x is None:
                return None
            if not self.compact or not self._add_crossed(problem, x):
                break
            self._gather(problem.A)  # rows the command pushes past their guard join the QP, and again
        else:
            self.detail = f"rows still pushed past their guard after {MAX_ROUNDS} rounds"
        v = self._check(A, x)  # against the held rows, the bounds and the violated rows' raised bounds
        if not math.isfinite(v) or v > INACCURATE_LIMIT:
            return None
        np.add(problem.u_nom, x, out=self.u)
        if self.has_bounds:  # input bounds are hard: never return a command outside them
            np.clip(self.u, self.u_min, self.u_max, out=self.u)
            np.subtract(self.u, problem.u_nom, out=self._x)
            v = self._check(A, self._x)
        self.violation = v
        # the slack says how far each violated row misses its bound (held rows: none)
        np.subtract(self.u, problem.u_nom, out=self._x)
        A = problem.A
        A.dot(self._x, out=self.slack)
        self.slack += problem.z_nom
        self.slack -= law.fill_bound()
        np.maximum(self.slack, 0.0, out=self.slack)
        self.slack[~law.violated] = 0.0
        self._slack_set = True
        if rec.partial:
            note = ("strict priority: the held rows met, the violated rows kept from accelerating outward as far as "
                    "the held rows and the input bounds allow, not brought back further")
        else:
            note = ("strict priority: the held rows met, the violated rows brought back as far as the held rows and "
                    "the input bounds allow")
        if rec.note:
            note = f"{note} ({rec.note})"
        self.detail = note if self.detail is None else f"{note}; {self.detail}"
        if v <= self.tol:
            return _CORRECTED
        self.detail += f"; the solution violates its own constraints by {v:.3g}"
        return _INACCURATE

    def _priority_equality(self, problem: Problem) -> Status | None:
        """Equality mode, outside the set and infeasible as posed: strict priority as (14) does it (the
        cross-check with AnalyticBackend; the held rows' correction may take back part of the violated rows').
        The violated rows' correction (14) first
        (clipped to the input bounds), then the hard QP over the held rows from that command. ``None`` if the
        held rows cannot be met either (the caller relaxes or falls back)."""
        law, A = problem.law, problem.A
        V = law.violated
        du_v = np.linalg.lstsq(A[V], law.z[V] - problem.z_nom[V], rcond=None)[0]
        u_rec = self._u_rec
        np.add(problem.u_nom, du_v, out=u_rec)
        if self.has_bounds:
            np.clip(u_rec, self.u_min, self.u_max, out=u_rec)
        held = self._held_law
        np.logical_not(V, out=held.active)
        held.active &= law.active
        np.copyto(held.bound, law.fill_bound())
        held.bound[V] = np.inf
        np.copyto(held.z, law.z)
        shifted = self._shifted
        np.subtract(u_rec, problem.u_nom, out=self._x)
        A.dot(self._x, out=shifted.z_nom)
        shifted.z_nom += problem.z_nom
        shifted.A, shifted.b = A, problem.b
        held.z[V] = shifted.z_nom[V]
        Ah, x = self._solve_hard(shifted)
        if x is None:
            return None
        v = self._check(Ah, x)
        if not math.isfinite(v):
            return None
        if v > INACCURATE_LIMIT:
            return None
        np.add(u_rec, x, out=self.u)
        if self.has_bounds:  # input bounds are hard: never return a command outside them
            np.clip(self.u, self.u_min, self.u_max, out=self.u)
            np.subtract(self.u, u_rec, out=self._x)
            v = self._check(Ah, self._x)
        self.violation = v
        # the slack says how far each violated row misses its bound (held rows: none)
        np.subtract(self.u, problem.u_nom, out=self._x)
        A.dot(self._x, out=self.slack)
        self.slack += problem.z_nom
        self.slack -= law.fill_bound()
        np.maximum(self.slack, 0.0, out=self.slack)
        self.slack[~V] = 0.0
        self._slack_set = True
        self.detail = ("strict priority: the violated rows' correction (14) first, clipped to the input bounds, then "
                       "the held rows met from that command")
        if v <= self.tol:
            return _CORRECTED
        self.detail += f"; the solution violates its own constraints by {v:.3g}"
        return _INACCURATE

    def _check_command(self, problem: Problem, x: np.ndarray) -> float:
        """The plain QP (every row, inequalities, no input bounds): ``u = u_nom + x`` into ``self.u`` and the
        largest ``A u + b - bound`` over the rows, measured on the command itself; NaN if ``x`` has NaN."""
        sx = sum(x.tolist())  # (a malformed x fails here; NaN or inf in x shows in the sum)
        u, t = self.u, self._t
        if x.shape != u.shape:  # (np.add would stretch an x of shape (1,) over every input)
            raise ValueError("not a solution of this size")
        np.add(problem.u_nom, x, u)
        if sx - sx != 0.0:
            return math.nan
        problem.A.dot(u, t)
        t += problem.b
        t -= self._bound  # this step's (from _fill_bounds)
        return max(t.tolist()) if self._small else float(t.max())

    def _check(self, A: np.ndarray, x: np.ndarray) -> float:
        """Max violation of ``du = x`` against ``lower <= [du; A du] <= upper``; NaN if ``x`` has NaN."""
        t = self._t
        if self._S is not None:
            self._S[self.nb:] = A
            self._S.dot(x, out=t)
        else:
            A.dot(x, out=t)
        np.subtract(t, self.upper, out=self._res_up)
        if self._two_sided:
            np.subtract(self.lower, t, out=self._res_lo)
        if self._small:
            # ndarray.max costs ~2 us, the list route ~0.7 us; it may miss a NaN, which the sum of x catches
            sx = sum(x.tolist())
            if sx - sx != 0.0:  # NaN or inf in x
                return math.nan
            return max(self._res.tolist())
        if not math.isfinite(x.dot(x)):
            return math.nan
        return float(self._res.max())

    def _relaxed(self, problem: Problem) -> Status:
        A, u = (self._Ac if self.compact else problem.A), self.u
        try:
            x = self.soft.solve(A)
        except Exception as exc:
            return self._fallback(problem, f"infeasible, and the slack problem failed: {type(exc).__name__}: {exc}")
        if x is None:
            return self._fallback(problem, f"infeasible, and the slack problem found no solution: {self.soft.reason}")
        try:
            v = self._check(A, x)
            np.add(problem.u_nom, x, out=u)
        except Exception:
            return self._fallback(problem, "infeasible, and the slack problem failed: " + _not_a_solution(x, self.nu))
        if not math.isfinite(v):
            return self._fallback(problem, "the slack problem returned NaN or inf")
        self.violation = v
        if v <= self.tol:
            return _CORRECTED  # the hard problem was feasible after all (to the check's tolerance)
        clipped = ""
        if self.has_bounds:  # the bounds stay hard in the slack problem: a solution outside them is clipped
            outside, v_clipped = self._clip_to_bounds(problem, A)
            if outside > self.tol:
                clipped = f"; the slack solution violated the input bounds by {outside:.3g} and was clipped to them"
                v = self.violation = v_clipped
        # checked like the hard path: the slack problem's optimum costs no more than any other command within
        # the bounds, the fallback included; a solution that costs more is a solver failure, not kept
        cost = self._soft_cost(problem, A)
        self._keep[:] = u
        self._fallback(problem, "")
        fallback_cost = self._soft_cost(problem, A)
        if fallback_cost < cost * (1.0 - SLACK_COST_RTOL):
            self.detail = (f"infeasible as posed; the slack solution (rows violated by up to {v:.3g}{clipped}) costs "
                           f"{cost:.6g} in the slack problem, more than the fallback ({fallback_cost:.6g})")
            return _FALLBACK
        u[:] = self._keep
        self.violation = v
        np.subtract(u, problem.u_nom, out=self._x)
        self._check(A, self._x)  # residuals of the returned command: its slack
        if self.compact:
            self.slack[self._idx] = np.maximum(self._res_rows[: self._k], 0.0)
        else:
            np.maximum(self._res_rows, self._zeros, out=self.slack)
        self._slack_set = True
        if clipped:
            self.detail = f"infeasible as posed; rows violated by up to {v:.3g}{clipped}"
            return _INACCURATE
        self.detail = f"infeasible as posed; rows relaxed by up to {float(self.slack.max()):.3g}"
        return _RELAXED

    def _soft_cost(self, problem: Problem, A: np.ndarray) -> float:
        """The slack problem's cost ``1/2 du^T W du + rho/2 |s|^2`` of ``u`` (``s``: its excess over the rows)."""
        du = self._x
        np.subtract(self.u, problem.u_nom, out=du)
        self._check(A, du)
        s = np.maximum(self._res_rows, 0.0)
        return 0.5 * float(du @ self.H @ du) + 0.5 * self.backend.slack_penalty * float(s @ s)

    def _fallback(self, problem: Problem, reason: str) -> Status:
        """The closed form (14) over the active rows, clipped to the input bounds (see QPBackend)."""
        self.detail = reason
        u = self.u
        self._analytic.solve(problem)
        u[:] = self._analytic.u
        if self.has_bounds:
            np.clip(u, self.u_min, self.u_max, out=u)
        # upper/lower hold this step's bounds (filled before the solver ran): report how far the fallback is off
        np.subtract(u, problem.u_nom, out=self._x)
        self.violation = self._check(self._Ac if self.compact else problem.A, self._x)
        return _FALLBACK


RECOVERY_WEIGHT = 1e-6
"""The weight of ``|du|_W`` (relative to W's largest diagonal entry) in stage 1 of the strict priority, against
the violated rows' excess (weight 1): it makes the stage-1 QP strictly convex; stage 2 then finds the command
closest to ``u_nom`` among those that bring the violated rows back as far."""
RECOVERY_MARGIN = 1e-7
"""Stage 2 raises each violated row's bound by its stage-1 excess plus this, relative (``1 + |bound - z_nom|``):
the raised bound is met at stage 1's optimum, so stage 2 is feasible to the solvers' tolerance."""


class _RecoveryQP:
    """Stage 1 of the strict priority outside the set, in ``x = [du, s]`` (``s``: one excess per row)::

        minimize    1/2 RECOVERY_WEIGHT du^T W du / max(diag W) + 1/2 |s|^2
        subject to  A_i du - s_i <= bound_i - z_nom_i   on every row (s_i in the row only if row i is violated)
                    A_i du <= cap_i                     (violated rows, when capped; +inf otherwise)
                    u_min - u_nom <= du <= u_max - u_nom

    On a held row ``s_i`` is not in its row: its cost keeps it 0, and the row is hard. ``s >= 0`` needs no
    constraint (a negative ``s_i`` only tightens its row and costs). The problem has a fixed shape (``nu + rows``
    variables, ``2 rows`` rows), built once with the solver of the backend (a hard QP to every adapter), only
    its bounds and the slack columns change per step. With two or more violated rows and some bound below 0,
    stage 1 runs twice: first to ``max(bound, 0)`` (which rows must accelerate outward, and by how little),
    then to the bound with each row capped at what the first found; so no violated row is left accelerating
    outward while some command within the bounds and the held rows avoids it. Stage 2 (the backend's own QP,
    the violated rows' bounds raised by their stage-1 excess) returns the command closest to ``u_nom``.
    """

    def __init__(self, bound: _BoundQP):
        backend, nu, rows = bound.backend, bound.nu, bound.rows
        self.bound, self.nu, self.rows = bound, nu, rows
        n = nu + rows
        nb = n if bound.has_bounds else 0
        self.upper, self.lower = np.full(nb + 2 * rows, np.inf), np.full(nb + 2 * rows, -np.inf)
        if bound.has_bounds:  # the pattern the adapters read at construction: du's bounds; s has none
            self.upper[:nu], self.lower[:nu] = bound.u_max, bound.u_min
        self.ub, self.lb = self.upper[:nu], self.lower[:nu]
        self.soft_up, self.cap_up = self.upper[nb:nb + rows], self.upper[nb + rows:]
        H = np.zeros((n, n))
        H[:nu, :nu] = bound.H * (RECOVERY_WEIGHT / float(np.max(np.diag(bound.H))))
        H[nu:, nu:] = np.eye(rows)
        self.M = np.zeros((2 * rows, n))
        self._diag = (np.arange(rows), nu + np.arange(rows))
        self.solver = make_solver(backend.spec, H, 2 * rows, n, nb, False, None, backend.settings, self.upper,
                                  self.lower)
        self.solver.margin = bound.tol
        self.violated, self.z_nom = np.zeros(rows, bool), np.zeros(rows)
        self._up_o, self._e, self._du = np.zeros(rows), np.zeros(rows), np.zeros(nu)
        self.note = ""
        self.partial = False  # only the first pass of stage 1 (no row accelerating outward) was solved
        self.failed = ""  # why stage 1 found no solution (the held rows and the bounds: infeasible, or none found)

    def _excess(self, A: np.ndarray, du: np.ndarray, up: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``max(A du - up, 0)`` on the rows ``V``, 0 elsewhere."""
        e = self._e
        A.dot(du, out=e)
        e -= up
        np.maximum(e, 0.0, out=e)
        e[~V] = 0.0
        return e

    def solve(self, A: np.ndarray, V: np.ndarray, z_nom: np.ndarray) -> np.ndarray | None:
        """``du`` of the strict priority (module doc), or ``None`` if the held rows and the bounds cannot be
        met. Leaves the violated rows' raised bounds in the backend's ``upper`` (its check reads them)."""
        b, nu, rows, M = self.bound, self.nu, self.rows, self.M
        self.note, self.partial, self.failed = "", False, ""
        M[:rows, :nu] = A
        M[rows:, :nu] = A
        M[self._diag] = V
        M[self._diag] *= -1.0
        if b.has_bounds:
            self.ub[:] = b.ub
            self.lb[:] = b.lb
        up = b.up  # bound - z_nom on every row of the QP (+inf without a bound)
        np.copyto(self.soft_up, up)
        self.cap_up.fill(np.inf)
        k = int(np.count_nonzero(V))
        up_o = self._up_o
        np.negative(z_nom, out=up_o)
        np.maximum(up_o, up, out=up_o)  # max(bound, 0) - z_nom: not accelerating outward (beyond the bound)
        first = None
        if k > 1 and bool((up_o[V] > up[V]).any()):
            np.copyto(self.soft_up, up_o, where=V)
            x = self.solver.solve(M)
            if x is None:
                self.failed = self.solver.reason
                return None  # the held rows and the bounds alone: infeasible (or no solution found)
            first = self._du
            first[:] = x[:nu]
            e = self._excess(A, first, up_o, V)
            e += RECOVERY_MARGIN * (1.0 + np.abs(up_o))
            np.add(up_o, e, out=self.cap_up, where=V)
            np.copyto(self.soft_up, up)
        if first is None:
            x = self.solver.solve(M)  # (a solver error here: the step falls back, detail says so)
            if x is None:
                self.failed = self.solver.reason
                return None  # the held rows and the bounds alone: infeasible (or no solution found)
        else:  # the first pass has a command: a failure of the second keeps it
            x, why = _attempt(self.solver, M)
            if x is None:
                self.note = f"stage 1 to the rows' bounds found no solution ({why}): its first pass's command"
                self.partial = True
        du1 = self._du if x is None else x[:nu].copy()
        # stage 2: the backend's QP, each violated row's bound raised by its stage-1 excess
        e = self._excess(A, du1, up, V)
        e += RECOVERY_MARGIN * (1.0 + np.abs(np.where(V, up, 0.0)))
        np.add(up, e, out=up, where=V)
        if b.backend.spec.first_order:  # (SolverSpec.first_order: ADMM stalls on stage 2's sliver)
            self.note = (f"{self.note}; " if self.note else "") + (
                "the command of stage 1: stage 2, the closest to u_nom, is not run on a first-order solver")
            return du1
        x, why = _attempt(b.solver, A)
        if x is not None:
            try:
                if b._check(A, x) <= b.tol:
                    return x
                why = "its solution violates its rows"
            except Exception:
                why = _not_a_solution(x, nu)
        self.note = (f"{self.note}; " if self.note else "") + (
            f"the command of stage 1: stage 2, the closest to u_nom, found none ({why})")
        return du1


def _attempt(solver: QPSolver, A: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``solver.solve(A)`` and why there is no solution (its reason, or the error it raised)."""
    try:
        x = solver.solve(A)
    except Exception as exc:  # a solver error on a later stage: the caller keeps the earlier stage's command
        return None, f"solver error: {type(exc).__name__}: {exc}"
    return x, "" if x is not None else solver.reason


def _not_a_solution(x, nu: int) -> str:
    shape = getattr(x, "shape", None)
    dtype = getattr(x, "dtype", None)
    what = type(x).__name__ + ("" if shape is None else f" of shape {shape}, dtype {dtype}")
    return f"the solver returned a {what}, not a float64 array of shape ({nu},)"

