"""Clarabel through its native API (``clarabel.DefaultSolver``): built once, its data updated per step.

Clarabel solves ``min 1/2 x'Px + q'x`` s.t. ``A x + s = b``, ``s`` in a product of cones. The solver is built
once with a fixed sparsity pattern (the rows as a dense block, zeros stored explicitly; see
:func:`~safetyfilter.backends.adapter.csc_pattern`), and every step ``update(A=..., b=...)`` overwrites the
values: Clarabel keeps its KKT structure and symbolic factorization. Data updates need ``presolve_enable =
False`` (set here; the presolver would drop rows and make the update impossible).

Rows, top to bottom: the ``m`` rows (``NonnegativeCone``: ``A du <= up``; in equality mode the rows whose two
bounds are equal, the active rows, first, in a ``ZeroCone`` (``A du = z``), then the others, the guards, in a
``NonnegativeCone``: the cones are fixed when a solver is built, so a step whose number of equality rows differs
from the solver's builds a new one (allocates; the active set changed), and the rows are written in that
order), then ``du_j <= ub_j`` and ``-du_j <= -lb_j`` for the input bounds that are finite (which ones is
fixed at construction), then for the soft problem ``-s <= 0``. A row without a bound this step is **not**
given an infinite right-hand side: its coefficients are set to zero and ``b = 1`` (``0 <= 1``; ``0 = 0`` in the
zero cone). Clarabel takes no infinite ``b`` in a data update (1e30 gives ``InsufficientProgress``), and an
interior-point method is happiest with a constraint that is simply slack.

Equilibration (Clarabel's scaling of rows and columns) is computed once, when the solver is built, from the data
it is built with, and reused by every data update. The solver is built with the rows all zero: a scaling that
fits the fixed parts (``P``, the bound and slack rows) and does not depend on any one step's rows. Updated, it fails
now and then (``InsufficientProgress``, ``AlmostSolved``, ``MaxIterations``: 14 of 10000 steps of random sequences): a
failure, which carries no infeasibility certificate, is confirmed by a new solver built on that step's data
(equilibrated for it; the persistent one keeps its scaling), which solved every one of them: 0 failures in those
10000 steps, against 5 for a new solver per step with only the rows that have a bound (the qpsolvers route).
Without equilibration, the slack problem (``rho = 1e6`` in ``P``) fails on a quarter of the relaxed steps.

An interior-point method: no warm start; what the persistent solver saves is the allocation, the checks and the
symbolic analysis of a new solver per step. Statuses (after that confirmation): ``Solved`` returns ``du``;
``PrimalInfeasible`` and ``AlmostPrimalInfeasible`` return None (the backend relaxes or falls back), as do
``MaxIterations``, ``MaxTime``, ``InsufficientProgress`` and ``AlmostSolved`` ("no solution found": qpsolvers
treated everything but ``Solved`` so too); the others (``NumericalError``, ``DualInfeasible``, ...) raise
:class:`SolverError`.
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, csc_pattern, slack_problem

_FORCED = {"verbose": False, "presolve_enable": False, "input_sparse_dropzeros": False}


class ClarabelSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import clarabel
        import scipy.sparse

        soft = self.soft
        sp = slack_problem(H, m, slack_penalty)
        n = sp.n
        self._ub_idx = np.flatnonzero(np.isfinite(upper[:nb]))
        self._lb_idx = np.flatnonzero(np.isfinite(lower[:nb]))
        nub, nlb = self._ub_idx.shape[0], self._lb_idx.shape[0]
        k = m + nub + nlb + (m if soft else 0)
        pattern, values = np.zeros((k, n), bool), np.zeros((k, n))
        pattern[:m, :nu] = True
        r = m
        pattern[r + np.arange(nub), self._ub_idx] = True
        values[r + np.arange(nub), self._ub_idx] = 1.0
        r += nub
        pattern[r + np.arange(nlb), self._lb_idx] = True
        values[r + np.arange(nlb), self._lb_idx] = -1.0
        r += nlb
        if soft:
            pattern[:m, nu:] = sp.rows[:, nu:] != 0
            values[:m, nu:] = sp.rows[:, nu:]  # A du - s <= up
            pattern[r:, nu:] = np.eye(m, dtype=bool)
            values[r:, nu:] = -np.eye(m)  # s >= 0 as the cone row -s <= -lower_s = 0
        Acl, pos = csc_pattern(values, pattern)
        self._data = Acl.data.copy()
        self._pos = np.ascontiguousarray(pos[:m, :nu])
        self._b = np.zeros(k)
        self._b_rows, self._b_ub, self._b_lb = self._b[:m], self._b[m:m + nub], self._b[m + nub:m + nub + nlb]
        self._free = 1.0  # b of a row without a bound: 0 <= 1 (in equality mode such a row is a guard's slot)
        self._b_rows.fill(self._free)
        self._fill_bounds()
        self._up = upper[nb:]
        self._finite = np.zeros(m, bool)
        self._keep = np.zeros((m, 1))
        self._Ak = np.zeros((m, nu))
        self._inf = np.full(m, np.inf)
        self._P = scipy.sparse.triu(scipy.sparse.csc_matrix(sp.H), format="csc")
        self._q = np.zeros(n)
        self._Acl = Acl
        self._clarabel = clarabel
        self._k_rest = k - m
        self._lo_rows = lower[nb:]
        self._order = np.arange(m)
        self._n_eq = 0  # equality rows of the current cones (equality mode: the first rows)
        self._cones = self._cones_for(0)
        self._options = clarabel.DefaultSettings()
        for key, value in {**self.settings, **_FORCED}.items():
            setattr(self._options, key, value)
        self._solver = self._new_solver()  # on the rows all zero: a neutral equilibration (module docstring)
        S = clarabel.SolverStatus
        self._solved, self._infeasible = S.Solved, S.PrimalInfeasible
        self._none = {S.PrimalInfeasible: "infeasible (clarabel)", S.AlmostPrimalInfeasible: "infeasible (clarabel)"}
        for status in (S.MaxIterations, S.MaxTime, S.InsufficientProgress, S.AlmostSolved):
            self._none[status] = f"no solution found (clarabel: {status}" + (")" if soft else "; possibly infeasible)")

    def _cones_for(self, n_eq: int) -> list:
        """The cones with ``n_eq`` equality rows first (equality mode), the other rows and the bounds after."""
        cl, m = self._clarabel, self.m
        cones = [cl.ZeroConeT(n_eq)] if n_eq else []
        if m - n_eq + self._k_rest:
            cones.append(cl.NonnegativeConeT(m - n_eq + self._k_rest))
        return cones

    def _order_rows(self, finite: np.ndarray) -> bool:
        """Equality mode: this step's equality rows (both bounds equal) first in ``_order``; ``True`` if their
        number differs from the current solver's (new cones, a new solver)."""
        eq = finite & (self._lo_rows == self._up)
        n_eq = int(np.count_nonzero(eq))
        self._order[:n_eq] = np.flatnonzero(eq)
        self._order[n_eq:] = np.flatnonzero(~eq)
        if n_eq == self._n_eq:
            return False
        self._n_eq = n_eq
        self._cones = self._cones_for(n_eq)
        return True

    def _new_solver(self):
        """A solver built on the current data (its equilibration computed from it). Allocates."""
        self._Acl.data[:] = self._data
        solver = self._clarabel.DefaultSolver(self._P, self._q, self._Acl, self._b, self._cones, self._options)
        if not solver.is_data_update_allowed():  # pragma: no cover - _FORCED allows it
            raise SolverError("clarabel does not allow data updates with these settings")
        return solver

    def _fill_bounds(self) -> None:
        if self._ub_idx.shape[0]:
            self.upper.take(self._ub_idx, out=self._b_ub)
        if self._lb_idx.shape[0]:
            self.lower.take(self._lb_idx, out=self._b_lb)
            np.negative(self._b_lb, out=self._b_lb)

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        finite = self._finite
        np.less(self._up, self._inf, out=finite)
        np.copyto(self._keep[:, 0], finite)
        np.multiply(A, self._keep, out=self._Ak)
        b_rows = self._b_rows
        b_rows.fill(self._free)
        np.copyto(b_rows, self._up, where=finite)
        rebuild = False
        if self.equality:  # the rows in cone order: the equalities first
            rebuild = self._order_rows(finite)
            self._Ak[:] = self._Ak[self._order]
            b_rows[:] = b_rows[self._order]
        self._data.put(self._pos, self._Ak)
        self._fill_bounds()
        if rebuild:
            self._solver = self._new_solver()
        else:
            self._solver.update(A=self._data, b=self._b)
        sol = self._solver.solve()
        status = sol.status
        if status != self._solved and status != self._infeasible:
            # a failure without a certificate: confirmed by a solver equilibrated on this step's data (the
            # persistent one keeps its neutral scaling)
            sol = self._new_solver().solve()
            status = sol.status
        if status == self._solved:
            return np.array(sol.x[: self.nu])
        reason = self._none.get(status)
        if reason is not None:
            self.reason = reason
            return None
        raise SolverError(f"clarabel status {status}")
