"""OSQP through its native persistent API (``osqp.OSQP``): ``setup`` once, ``update`` + ``solve`` per step.

OSQP solves ``min 1/2 x'Px + q'x`` s.t. ``l <= C x <= u``. The problem is set up once with a fixed sparsity
pattern, and every step only the values change:

- ``C = [I; A]`` (the identity block for the input bounds, present only with bounds, then the ``m`` rows as a
  dense block, its zeros stored explicitly: scipy drops zeros when it converts from dense, and a box row
  ``[1, 0, 0, ...]`` would then fix a pattern the next step's row does not fit). ``l``/``u`` are the backend's
  ``lower``/``upper`` in the same layout, infinite entries clipped to OSQP's infinity (1e30, what OSQP's own
  Python wrapper does): a row without a bound this step is a "loose" row for OSQP, and OSQP re-classifies rows
  (loose / inequality / equality, each with its own ``rho``) and refactors whenever that changes.
- Soft rows: variables ``[du, s]``, rows ``[I 0; A -I; 0 I]`` with ``A du - s <= up`` and ``s >= 0``, cost
  ``rho/2 |s|^2``: slack variables for all ``m`` rows, so the pattern stays fixed; on a row without a bound
  the slack's optimum is 0.
- Warm start (OSQP's default): ADMM starts from the previous step's primal and dual iterates. Polishing (an
  exact solve on the active set OSQP identified) makes the result exact rather than ``eps``-accurate.

Statuses: ``solved`` returns ``du``; anything else is first confirmed by one cold solve (iterates reset to
zero: a warm start from an unrelated step is a bad start for ADMM); then ``primal infeasible`` returns None
(the backend relaxes or falls back), ``max_iter``/``solved inaccurate``/``time limit`` return None too
("no solution found", possibly infeasible: ADMM often ends there on infeasible problems), and the statuses
that mean a broken problem (non-convex, unsolved, ...) raise :class:`SolverError`. After a failure the iterates
are reset to zero, so the next step does not start from the diverged ones.

Speed: the calls go to the compiled solver object (``OSQP._solver``) when it has the methods the public
``update``/``solve`` wrap; those wrappers cost ~35 us per step on the development machine (``solve`` copies
every info field into a new namespace, ``update`` clips the bounds into new arrays and keeps a cache for
derivatives), more than the solve itself. Without that object (another osqp version), the public API.

Zero correction: when ``du = 0`` meets every row (``l <= 0 <= u``) it is the exact optimum (the cost has no
linear term and ``P`` is positive semidefinite), returned without a solve. This happens on a step where a row
binds but the nominal command already meets its bound. OSQP would print "Polishing not needed - no active set
detected" from C on such a step, ignoring ``verbose`` (1056 solves of the ``saturation`` scenario with the
``reduced`` law printed it 286 times, once for each such step); with the shortcut nothing reaches stdout.
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, csc_pattern, slack_problem

_OSQP_INF = 1e30
_NOT_A_SETTING = ("raise_error",)  # qpsolvers-level keyword, not an OSQP setting


class OsqpSolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import osqp
        import scipy.sparse

        soft = self.soft
        sp = slack_problem(H, m, slack_penalty)
        n = sp.n
        k = nb + m + (m if soft else 0)  # rows: bounds of du, the m rows, s >= 0
        pattern, values = np.zeros((k, n), bool), np.zeros((k, n))
        if nb:
            pattern[:nb, :nu] = np.eye(nu, dtype=bool)
            values[:nb, :nu] = np.eye(nu)
        pattern[nb:nb + m, :nu] = True
        if soft:
            pattern[nb:nb + m, nu:] = sp.rows[:, nu:] != 0
            values[nb:nb + m, nu:] = sp.rows[:, nu:]
            pattern[nb + m:, nu:] = np.eye(m, dtype=bool)  # s's bounds as rows: OSQP has no simple bounds
            values[nb + m:, nu:] = np.eye(m)
        C, pos = csc_pattern(values, pattern)
        self._Ax = C.data.copy()
        self._A_pos = np.ascontiguousarray(pos[nb:nb + m, :nu])
        P = scipy.sparse.triu(scipy.sparse.csc_matrix(sp.H), format="csc")
        self._l, self._u = np.full(k, -_OSQP_INF), np.full(k, _OSQP_INF)
        if soft:
            self._l[nb + m:] = sp.lower[nu:]  # s >= 0
        self._head = slice(0, nb + m)  # the part of l/u that comes from the backend's lower/upper
        np.maximum(lower, -_OSQP_INF, out=self._l[self._head])
        np.minimum(upper, _OSQP_INF, out=self._u[self._head])
        self._two_sided = equality or nb > 0  # otherwise lower is all -inf and never changes

        options = {key: value for key, value in self.settings.items() if key not in _NOT_A_SETTING}
        options.setdefault("verbose", False)
        model = osqp.OSQP()
        model.setup(P, np.zeros(n), C, self._l.copy(), self._u.copy(), **options)
        self._model, self._n, self._k = model, n, k
        status = osqp.SolverStatus
        self._solved = int(status.OSQP_SOLVED)
        self._infeasible = (int(status.OSQP_PRIMAL_INFEASIBLE), int(status.OSQP_PRIMAL_INFEASIBLE_INACCURATE))
        self._no_solution = (int(status.OSQP_MAX_ITER_REACHED), int(status.OSQP_SOLVED_INACCURATE),
                             int(status.OSQP_TIME_LIMIT_REACHED))
        self._names = {int(s): s.name for s in status}
        self._zx, self._zy = np.zeros(n), np.zeros(k)
        self._zero = np.zeros(nu)
        ext = getattr(model, "_solver", None)
        self._ext = ext if all(hasattr(ext, a) for a in ("update_data_vec", "update_data_mat", "solve", "info",
                                                         "solution")) else None

    def _run(self) -> tuple[int, np.ndarray]:
        """Pass this step's data and solve; (status value, x)."""
        ext = self._ext
        if ext is not None:
            if ext.update_data_vec(q=None, l=self._l if self._two_sided else None, u=self._u):
                raise SolverError("osqp rejected the bounds (osqp_update_data_vec)")
            if ext.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None):
                raise SolverError("osqp rejected the rows (osqp_update_data_mat)")
            ext.solve()
            return int(ext.info.status_val), ext.solution.x
        model = self._model
        if self._two_sided:
            model.update(l=self._l, u=self._u, Ax=self._Ax)
        else:
            model.update(u=self._u, Ax=self._Ax)
        res = model.solve(raise_error=False)
        return int(res.info.status_val), res.x

    def _cold(self) -> None:
        self._model.warm_start(x=self._zx, y=self._zy)

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        self._Ax.put(self._A_pos, A)
        head = self._head
        np.minimum(self.upper, _OSQP_INF, out=self._u[head])
        if self._two_sided:
            np.maximum(self.lower, -_OSQP_INF, out=self._l[head])
        if self._u.min() >= 0.0 and (not self._two_sided or self._l.max() <= 0.0):
            return self._zero  # du = 0 is feasible: the optimum, exactly (and OSQP would print about it)
        status, x = self._run()
        if status != self._solved:
            self._cold()
            status, x = self._run()
        if status == self._solved:
            return x[: self.nu]
        self._cold()  # the next step must not start from this step's (diverged) iterates
        name = self._names.get(status, str(status))
        if status in self._infeasible:
            self.reason = f"infeasible (osqp: {name})"
            return None
        if status in self._no_solution:
            self.reason = f"no solution found (osqp: {name}" + (")" if self.soft else "; likely infeasible)")
            return None
        raise SolverError(f"osqp status {name}")
