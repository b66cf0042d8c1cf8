"""HiGHS through its native API (``highspy``): one ``Highs`` object, the QP passed once, updated per step.

The model (columns ``du`` with the input bounds as column bounds, ``m`` rows ``lo <= A du <= up`` with HiGHS's own
infinite bounds where a row has none, the Hessian ``W``) is passed once. Every step: the column bounds change
through ``changeColsBounds`` and the rows are replaced in one batch, ``deleteRows`` + ``addRows`` (HiGHS has no
batched coefficient update: ``changeCoeff`` per entry costs ~2 us a call, 80-100 us for a 7 x 6 block, against
~14 us for the two batched calls). Then ``run``.

``run`` itself costs ~500 us on these problems however little changes (on the development machine; an LP of the
same size ~90 us): HiGHS's QP solver sets up a fresh internal solver, options and timers on every call, and
reads the CPU layout from ``/sys`` each time (seen with ``perf``). Neither ``presolve = off``, one thread nor
``qp_allow_hot_start`` changes that; it is the floor of this solver here.

Silence: the ``Highs`` class of highspy registers a callback in its constructor, and with output on, HiGHS writes
its banner to stdout (from C++) at that first call, before any option can be set. The adapter builds the
binding's base class ``highspy._Highs`` (no callbacks, which it does not use) and sets ``output_flag = False``
first, so nothing reaches stdout; with a highspy that has no such class, ``Highs``, silenced right after.

Soft rows: variables ``[du, s]``, rows ``A du - s <= up``, column bounds ``s >= 0``, Hessian ``diag(W, rho I)``.
A solve error, retried: with ``qp_regularization_value = 0`` and feasibility tolerances of 1e-10 (the accurate
settings, :mod:`.solvers`), HiGHS's QP solver sometimes stops with ``kSolveError`` on degenerate problems it
solves with its own defaults (found by the recovery tests: copies of one plane, a nearly flat Hessian, the strict
priority's stage 1; the primal tolerance 1e-10 was the trigger in the cases examined). Such a ``run`` is
repeated once with HiGHS's defaults for those three options (1e-7 each: the solution is checked against the rows
as every solution is, within 1e-6), and the settings are put back for the next step. Only a second failure
raises.

Statuses: ``kOptimal`` returns ``du``; ``kInfeasible`` returns None (the backend relaxes or falls back), as do the
iteration and time limits ("no solution found"); the others (solve error, model error, ...) and a ``run`` that
returns ``kError`` raise :class:`SolverError`.
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, slack_problem

RETRY_SETTINGS = {"qp_regularization_value": 1e-7, "primal_feasibility_tolerance": 1e-7,
                  "dual_feasibility_tolerance": 1e-7}
"""HiGHS's own defaults for these options: the retry of a ``run`` that stopped with a solve error."""


class HighsSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import highspy

        soft = self.soft
        sp = slack_problem(H, m, slack_penalty, lower[:nb] if nb else None, upper[:nb] if nb else None)
        n = sp.n
        cls = getattr(highspy, "_Highs", None) or highspy.Highs
        h = cls()
        h.setOptionValue("output_flag", False)
        self._hs = highspy
        for key, value in self.settings.items():
            if h.setOptionValue(key, value) != highspy.HighsStatus.kOk:
                raise SolverError(f"highs refused the option {key}={value!r}")
        inf = highspy.kHighsInf
        self._inf = inf
        col_lo, col_hi = np.maximum(sp.lower, -inf), np.minimum(sp.upper, inf)  # du's bounds, s >= 0
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n, 0
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = np.zeros(n), col_lo, col_hi
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.zeros(n + 1, dtype=np.int32)
        self._check(h.passModel(lp), "passModel")
        Hfull = sp.H
        tri = np.tril(np.ones((n, n), bool)) & (Hfull != 0)  # HiGHS: lower triangle, column-wise
        cols = [np.flatnonzero(tri[:, j]) for j in range(n)]
        start = np.concatenate([[0], np.cumsum([c.shape[0] for c in cols])]).astype(np.int32)
        index = np.concatenate(cols).astype(np.int32)
        value = np.concatenate([Hfull[c, j] for j, c in enumerate(cols)])
        self._check(h.passHessian(n, int(start[-1]), highspy.HessianFormat.kTriangular, start, index, value),
                    "passHessian")
        # the rows, row-wise: [A_i, (-1 at column nu + i)]
        per_row = nu + 1 if soft else nu
        self._values = np.zeros((m, per_row))
        if soft:
            self._values[:, nu] = np.diagonal(sp.rows[:, nu:])  # the -1 of row i's slack
        idx = np.tile(np.arange(per_row, dtype=np.int32), (m, 1))
        if soft:
            idx[:, nu] = nu + np.arange(m, dtype=np.int32)
        self._index = idx.ravel()
        self._starts = np.arange(0, m * per_row, per_row, dtype=np.int32)
        self._rows = np.arange(m, dtype=np.int32)
        self._cols = np.arange(nu, dtype=np.int32)
        self._nnz = m * per_row
        self._lo_rows = np.full(m, -inf)  # inequality mode: the rows' lower bounds are all -inf
        self._have_rows = False
        self._h = h
        M = highspy.HighsModelStatus
        self._optimal = M.kOptimal
        self._none = {M.kInfeasible: "infeasible (highs)",
                      M.kIterationLimit: "no solution within the iteration limit (highs)",
                      M.kTimeLimit: "no solution within the time limit (highs)"}
        self._error = highspy.HighsStatus.kError

    def _run_with_defaults(self) -> bool:
        """``run`` again with HiGHS's defaults for the accurate options (:data:`RETRY_SETTINGS`, module doc), the
        settings restored after. ``True`` if that run did not fail."""
        h, ok = self._h, self._hs.HighsStatus.kOk
        if h.getModelStatus() != self._hs.HighsModelStatus.kSolveError:
            return False
        kept = {}
        for key, value in RETRY_SETTINGS.items():
            status, current = h.getOptionValue(key)
            if status == ok and current < value:
                kept[key] = current
        if not kept:
            return False  # already at (or looser than) the defaults: nothing else to try
        for key in kept:
            h.setOptionValue(key, RETRY_SETTINGS[key])
        try:
            return h.run() != self._error
        finally:
            for key, value in kept.items():
                h.setOptionValue(key, value)

    def _check(self, status, what: str) -> None:
        if status == self._hs.HighsStatus.kError:
            raise SolverError(f"highs {what} failed")

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        h, m, nb, nu = self._h, self.m, self.nb, self.nu
        if nb:
            h.changeColsBounds(nu, self._cols, self.lower[:nb], self.upper[:nb])
        if self.soft:
            self._values[:, :nu] = A
            values = self._values.ravel()
        else:
            values = np.ascontiguousarray(A).ravel()
        if self._have_rows:
            h.deleteRows(m, self._rows)
        lo = self.lower[nb:] if self.equality else self._lo_rows
        self._check(h.addRows(m, lo, self.upper[nb:], self._nnz, self._starts, self._index, values), "addRows")
        self._have_rows = True
        if h.run() == self._error and not self._run_with_defaults():
            raise SolverError(f"highs run failed (model status {h.getModelStatus()}), and again with its default "
                              "QP regularization and tolerances")
        status = h.getModelStatus()
        if status == self._optimal:
            return np.array(h.getSolution().col_value[:nu])
        reason = self._none.get(status)
        if reason is not None:
            self.reason = reason
            return None
        raise SolverError(f"highs model status {status}")
