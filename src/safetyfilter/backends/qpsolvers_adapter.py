"""The solvers without a usable persistent API (quadprog; SCS, whose ``update`` cannot change the constraint
matrix) through ``qpsolvers.solve_problem``, with the accurate settings of the solver table.

qpsolvers builds the problem anew on every call, so this adapter passes only the rows that have a bound this
step (not every solver accepts infinite row bounds) and, for the solvers that take sparse matrices only, builds
the CSC matrices itself (cheaper than qpsolvers' conversion, and without its warning). Slack: explicit
variables ``[du, s_K]`` with ``A_K du - s_K <= up_K``, ``s_K >= 0``, cost ``rho/2 |s_K|^2``.

qpsolvers does not tell infeasibility from other failures for every solver: a solution not found is
reported as "no solution" and handled as a possibly infeasible step (slack, else fallback).
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, slack_problem


class QpsolversSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import qpsolvers

        self._solve_problem, self._Problem = qpsolvers.solve_problem, qpsolvers.Problem
        if spec.sparse:
            import scipy.sparse

            self._csc = scipy.sparse.csc_matrix
        self._finite = np.zeros(m, bool)
        self._inf = np.full(m, np.inf)
        self._q = np.zeros(nu)
        self._P = self._matrix(np.ascontiguousarray(H))

    def _matrix(self, M: np.ndarray):
        if not self.spec.sparse:
            return M
        k, n = M.shape
        # dense -> CSC directly from the column-major data (scipy's own conversion is ~3x slower)
        return self._csc((M.T.ravel(), np.tile(np.arange(k, dtype=np.int32), n),
                          np.arange(0, k * n + 1, k, dtype=np.int32)), shape=(k, n))

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        nb, nu = self.nb, self.nu
        up = self.upper[nb:]
        np.less(up, self._inf, out=self._finite)
        rows = np.flatnonzero(self._finite)
        k = rows.shape[0]
        lb = self.lower[:nb] if nb else None
        ub = self.upper[:nb] if nb else None
        P, q, G, h, Aeq, beq = self._P, self._q, None, None, None, None
        if k and self.equality:  # the active rows (both bounds equal) are equalities, the guards inequalities
            eq = self.lower[nb:][rows] == up[rows]
            if eq.any():
                Aeq, beq = self._matrix(A[rows[eq]]), up[rows[eq]]
            if not eq.all():
                G, h = self._matrix(A[rows[~eq]]), up[rows[~eq]]
        elif k and not self.soft:
            G, h = self._matrix(A[rows]), up[rows]
        elif k:
            # [du, s]: A_K du - s <= up_K, s >= 0, cost 1/2 du' H du + rho/2 |s|^2
            sp = slack_problem(self.H, k, self.slack_penalty, lb, ub)  # per step: only the rows with a bound
            sp.rows[:, :nu] = A[rows]
            P, q, G, h = self._matrix(sp.H), np.zeros(sp.n), self._matrix(sp.rows), up[rows]
            lb, ub = sp.lower, sp.upper
        problem = self._Problem(P, q, G, h, Aeq, beq, lb, ub)
        sol = self._solve_problem(problem, solver=self.spec.ident, **self.settings)
        if not sol.found or sol.x is None:
            self.reason = f"no solution found ({self.spec.ident} via qpsolvers)"
            return None
        return sol.x[:nu]
