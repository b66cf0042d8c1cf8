"""proxsuite's dense ProxQP through its native API (``proxqp.dense.QP``): init once, ``update`` + ``solve`` per step.

Fixed row count as for daqp (rows without a bound get infinite bounds). Warm start from the previous step's
primal and dual solution. Two things make it exact rather than merely converged:

- tolerances 1e-9 with ``eps_rel = 0`` and the duality-gap check on (off by default in proxsuite);
- the preconditioner is recomputed on every update: with the rows changing every step, a stale one lets the
  warm-started solver stop at a point whose residuals look converged but where a row multiplier has the wrong
  sign (seen on random problems: 1e-3 to 3e-2 from the optimum, reported ``PROXQP_SOLVED``). As a guard, a
  negative multiplier on an upper-bounded row still triggers one cold re-solve.

A warm start from an unrelated previous step can also stop after a few iterations with a false
``PROXQP_PRIMAL_INFEASIBLE`` (seen on about a tenth of the binding steps of the half-space scaling benchmark),
and at its default threshold ``eps_primal_inf = 1e-4`` ProxQP calls some feasible problems with near-parallel
rows infeasible. So any status but solved is confirmed by one cold re-solve before it counts, with the strict
threshold 1e-8 and at most 100 iterations: a feasible problem is solved well within them (tens), a truly
infeasible one then ends at the cap (about 4 ms here) instead of detecting infeasibility at 1e-8 (about 1e4
iterations, 60 ms).
Cold means a new solver object: re-initializing the old one (``init``, no initial guess) still gave the false
verdict on some of those steps.

Soft rows: explicit slack variables ``[du, s]``, ``A du - s <= up``, ``s >= 0`` as box constraints, cost
``rho/2 |s|^2``.
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, slack_problem

_DUAL_SIGN_TOL = 1e-6
_CONFIRM_PRIMAL_INF = 1e-8
_CONFIRM_MAX_ITER = 100


class ProxqpSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        from proxsuite import proxqp

        self._proxqp = proxqp
        n = nu + m if self.soft else nu
        self._box = nb > 0 or self.soft
        self._n = n
        self._qp = self._new_qp()
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self._infeasible = proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE
        self._max_iter = proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED
        self._lo, self._up = lower[nb:], upper[nb:]
        if self.soft:
            sp = slack_problem(H, m, slack_penalty, lower[:nb] if nb else None, upper[:nb] if nb else None)
            self._H, self._C = sp.H, sp.rows
            self._l_box, self._u_box = sp.lower, sp.upper
        else:
            self._H = np.ascontiguousarray(H)
            self._C = None
            self._l_box, self._u_box = lower[:nb], upper[:nb]
        self._initialized = False

    def _new_qp(self):
        proxqp = self._proxqp
        qp = proxqp.dense.QP(self._n, 0, self.m, self._box)
        for key, value in self.settings.items():
            setattr(qp.settings, key, value)
        qp.settings.verbose = False
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def _box_args(self) -> dict:
        if not self._box:
            return {}
        if self.soft and self.nb:
            self._l_box[: self.nu] = self.lower[: self.nb]
            self._u_box[: self.nu] = self.upper[: self.nb]
        return {"l_box": self._l_box, "u_box": self._u_box}

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        qp = self._qp
        if self.soft:
            self._C[:, : self.nu] = A
            C = self._C
        else:
            C = A
        box = self._box_args()
        if not self._initialized:
            # init with the first real rows: a preconditioner computed on all-zero rows is meaningless
            self._init(C, box)
        else:
            qp.update(C=C, l=self._lo, u=self._up, update_preconditioner=True, **box)
        qp.solve()
        status = qp.results.info.status
        if status != self._solved or (not self.equality and qp.results.z[: self.m].min() < -_DUAL_SIGN_TOL):
            status = self._cold_solve(C, box)
        if status == self._solved:
            return self._qp.results.x[: self.nu]
        if status == self._infeasible:
            self.reason = "infeasible (proxqp)"
            return None
        if status == self._max_iter:  # how proxqp often ends on an infeasible problem (no certificate)
            # (the slack problem is always feasible: a limit reached there is only that)
            self.reason = "no solution within max_iter (proxqp" + (")" if self.soft else "; likely infeasible)")
            return None
        raise SolverError(f"proxqp status {status.name}")

    def _init(self, C, box) -> None:
        self._qp.init(self._H, np.zeros(self._n), None, None, C, self._lo, self._up, **box)
        self._initialized = True

    def _cold_solve(self, C, box):
        """A new solver object, solved from scratch with the strict infeasibility threshold (module docstring):
        re-initializing the old one is not enough (after a failed warm solve it can still report a false
        "infeasible"). Allocates; only after a warm solve failed. The next step's warm solve keeps the table's
        settings."""
        self._qp = qp = self._new_qp()
        warm_inf, warm_iter = qp.settings.eps_primal_inf, qp.settings.max_iter
        qp.settings.eps_primal_inf = _CONFIRM_PRIMAL_INF
        qp.settings.max_iter = min(warm_iter, _CONFIRM_MAX_ITER)
        self._init(C, box)
        qp.solve()
        qp.settings.eps_primal_inf, qp.settings.max_iter = warm_inf, warm_iter
        return qp.results.info.status
