"""The QP as a cvxpy problem, built once with parameters (DPP) and re-solved every step.

The reference formulation, readable and solver-agnostic, and slow: every solve re-canonicalizes through
cvxpy's parameter maps and the solver's Python interface (about 1-3 ms a step here, against ~10 us for the
native daqp adapter). That is why it is not the default; it is the cross-check and the place to try a solver
the native adapters do not cover.
"""

from __future__ import annotations

import warnings

import numpy as np

from .adapter import QPSolver, SolverError
from .qp import QPBackend

_OK = ("optimal", "optimal_inaccurate")  # "inaccurate" is judged by the backend's own check, not cvxpy's flag
_INFEASIBLE = ("infeasible", "infeasible_inaccurate")


class CvxpyBackend(QPBackend):
    """:class:`~safetyfilter.QPBackend` with the problem stated in cvxpy and solved by ``cvxpy:<solver>``.

    Same problem, options, checks, statuses and fallback as :class:`~safetyfilter.QPBackend`. Parameters: ``A`` (m,
    nu) and
    the row bounds (m,), plus the finite input bounds; rows without a bound this step are zeroed (``0 <= 1``)
    so the problem keeps its shape and stays DPP (built once, canonicalized once). ``W = L L^T`` enters as
    ``1/2 |L^T du|^2``. Slack as an extra variable ``s >= 0`` with ``rho/2 |s|^2``.

    Parameters
    ----------
    solver : str
        The solver cvxpy calls: a name of the ``cvxpy`` family of ``safetyfilter.backends.SOLVERS``
        (``daqp`` default, ``clarabel``, ``osqp``, ``piqp``, ``highs``, ``scs``).
    mode : str
        ``"inequality"`` (default) or ``"equality"``, as for :class:`~safetyfilter.QPBackend`.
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
        cvxpy or the solver's package is not installed.
    TypeError
        ``settings`` not a dict; bounds or weight that are not numbers.
    """

    family = "cvxpy"


class CvxpySolver(QPSolver):
    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import cvxpy as cp

        du = cp.Variable(nu, name="du")
        self._A = cp.Parameter((m, nu), name="A")
        self._r = cp.Parameter(m, name="r")
        L = np.linalg.cholesky(H)
        cost = 0.5 * cp.sum_squares(L.T @ du)
        if equality:
            cons = [self._A @ du == self._r]
        elif self.soft:
            s = cp.Variable(m, name="s", nonneg=True)
            cost = cost + 0.5 * slack_penalty * cp.sum_squares(s)
            cons = [self._A @ du - s <= self._r]
        else:
            cons = [self._A @ du <= self._r]
        self._bounds = []
        if nb:
            # only the finite bounds become constraints (their pattern is fixed: adapter.py)
            for side, arr in ((1.0, upper[:nb]), (-1.0, lower[:nb])):
                idx = np.flatnonzero(np.isfinite(arr))
                if idx.size:
                    p = cp.Parameter(idx.size)
                    cons.append(side * du[idx] <= p)
                    self._bounds.append((p, arr, idx, side))
        self._problem = cp.Problem(cp.Minimize(cost), cons)
        if not self._problem.is_dpp():  # pragma: no cover - the construction above is DPP by design
            raise SolverError("the cvxpy problem is not DPP")
        self._du = du
        self._finite = np.zeros(m, bool)
        self._inf = np.full(m, np.inf)
        self._Am = np.zeros((m, nu))
        self._rm = np.zeros(m)
        self._fill = 0.0 if equality else 1.0  # a zeroed row reads 0 = 0 (equality) or 0 <= 1

    def solve(self, A):
        if self.out_of_reach(A):  # a certificate of infeasibility: the solver would take long to find it
            return None
        up = self.upper[self.nb:]
        np.less(up, self._inf, out=self._finite)
        np.multiply(A, self._finite[:, None], out=self._Am)
        self._rm.fill(self._fill)
        np.copyto(self._rm, up, where=self._finite)
        self._A.value = self._Am
        self._r.value = self._rm
        for p, arr, idx, side in self._bounds:
            p.value = side * arr[idx]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cvxpy warns on inaccurate solutions; the backend checks them itself
            try:
                self._problem.solve(solver=self.spec.ident, warm_start=True, **self.settings)
            except Exception as exc:  # cvxpy.SolverError and friends
                raise SolverError(f"cvxpy/{self.spec.ident}: {exc}") from exc
        status = self._problem.status
        if status in _OK and self._du.value is not None:
            return self._du.value
        if status in _INFEASIBLE:
            self.reason = f"infeasible (cvxpy/{self.spec.ident})"
            return None
        raise SolverError(f"cvxpy/{self.spec.ident} status {status}")
