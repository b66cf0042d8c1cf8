"""PIQP through its native API (``piqp.DenseSolver``): ``setup`` once, ``update`` + ``solve`` per step.

PIQP solves ``min 1/2 x'Px + c'x`` s.t. ``h_l <= G x <= h_u``, ``x_l <= x <= x_u`` (and equalities, not used
here). The dense backend is the right one for these problems (a few inputs, tens of rows): no sparse
factorization to set up, and ``update`` takes the dense ``G`` directly. Fixed row count: ``G`` has all ``m``
rows; the input bounds are PIQP's box constraints ``x_l``/``x_u``. Equality mode passes ``h_l = h_u`` on the
active rows.

A row without a bound this step is **not** given infinite bounds: it becomes ``0 <= 1`` (its row of ``G`` set to
zero, ``h_u = 1``, and ``h_l = -1`` in equality mode). With infinite bounds (piqp 0.7), a solver updated from a
step where a row had a bound to one where it has none (or back) returns wrong points (1e-3 off) and false
``PRIMAL_INFEASIBLE`` verdicts on feasible problems, and ``setup`` prints a warning from C++ for every such row
("PIQP is setting the corresponding rows in G to zero"). With the zero rows, 2000 random updates agree with
fresh solves to 4e-8.

An interior-point method: no warm start (every solve starts from PIQP's own initial point); the setup saves
the allocations and the problem checks of a new solver per step.

Soft rows: variables ``[du, s]``, ``G = [A, -I]`` (``A du - s <= up``), ``s >= 0`` as box constraints, cost
``rho/2 |s|^2``.

Statuses: ``PIQP_SOLVED`` returns ``du``; ``PIQP_PRIMAL_INFEASIBLE`` and ``PIQP_MAX_ITER_REACHED`` return None
(the backend relaxes or falls back); the others (numerics, dual infeasible, invalid settings, unsolved) raise
:class:`SolverError`.
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, slack_problem


class PiqpSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import piqp

        soft = self.soft
        sp = slack_problem(H, m, slack_penalty, order="F")  # F-ordered, as PIQP's binding requires
        n, P, self._G = sp.n, sp.H, sp.rows
        self._up, self._lo = upper[nb:], lower[nb:]
        self._h_u, self._h_l = np.ones(m), np.full(m, -1.0)  # what PIQP gets: 0 <= 1 on a row without a bound
        self._finite = np.zeros(m, bool)
        self._keep = np.zeros((m, 1))  # 1.0 on the rows with a bound, 0.0 elsewhere
        self._inf = np.full(m, np.inf)
        self._x_l = self._x_u = None
        if soft:
            self._x_l, self._x_u = sp.lower, sp.upper
            self._bl, self._bu = self._x_l[:nb], self._x_u[:nb]
        elif nb:
            self._x_l, self._x_u = lower[:nb], upper[:nb]
        if soft and nb:
            self._bl[:], self._bu[:] = lower[:nb], upper[:nb]
        solver = piqp.DenseSolver()
        for key, value in self.settings.items():
            setattr(solver.settings, key, value)
        solver.settings.verbose = False
        h_l = self._h_l if equality else None
        solver.setup(P, np.zeros(n), None, None, self._G, h_l, self._h_u, self._x_l, self._x_u)
        self._solver = solver
        self._solved = piqp.PIQP_SOLVED
        self._none = {piqp.PIQP_PRIMAL_INFEASIBLE: "infeasible (piqp)",
                      piqp.PIQP_MAX_ITER_REACHED: "no solution within max_iter (piqp"
                                                  + (")" if soft else "; likely infeasible)")}
        self._two_sided = equality  # in inequality mode the rows' lower bounds are all -inf, always

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        nu, nb = self.nu, self.nb
        finite, h_u = self._finite, self._h_u
        np.less(self._up, self._inf, out=finite)
        np.copyto(self._keep[:, 0], finite)
        G = self._G  # F-ordered, as PIQP's binding requires
        np.multiply(A, self._keep, out=G[:, :nu])
        h_u.fill(1.0)
        np.copyto(h_u, self._up, where=finite)
        h_l = None
        if self._two_sided:
            h_l = self._h_l
            h_l.fill(-1.0)
            np.copyto(h_l, self._lo, where=finite)
        if self.soft and nb:
            self._bl[:] = self.lower[:nb]
            self._bu[:] = self.upper[:nb]
        if nb:
            self._solver.update(G=G, h_l=h_l, h_u=h_u, x_l=self._x_l, x_u=self._x_u)
        else:
            self._solver.update(G=G, h_l=h_l, h_u=h_u)
        status = self._solver.solve()
        if status == self._solved:
            return self._solver.result.x[:nu]
        reason = self._none.get(status)
        if reason is not None:
            self.reason = reason
            return None
        raise SolverError(f"piqp status {status.name}")
