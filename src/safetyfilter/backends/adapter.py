"""The interface between :class:`~safetyfilter.QPBackend` and one solver library (native: daqp, proxsuite, osqp,
clarabel, piqp, highspy; or qpsolvers, cvxpy).

An adapter is a solver compiled for one problem shape. It solves, in the correction ``du = u - u_nom``,

    minimize    1/2 du^T H du                    [+ rho/2 |s|^2]
    subject to  lower[nb:] <= A du [- s] <= upper[nb:]      m rows, +-inf where a row has no bound
                lower[:nb] <= du <= upper[:nb]               nb = nu with input bounds, 0 without
                                                 [s >= 0]

The bracketed slack terms are there only for a *soft* adapter (``slack_penalty = rho``, inequality rows only);
:func:`slack_problem` writes that ``[du, s]`` problem once for every native adapter (cvxpy states the same
problem in its own modelling language).
``upper`` and ``lower`` belong to the backend, which refills them in place before every :meth:`solve`; the layout
(simple bounds first, then the rows) is daqp's, so the daqp adapter passes them through untouched. At
construction the bound entries hold ``u_max`` and ``u_min`` themselves, so an adapter can see which are finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solvers import SolverSpec


class SolverError(RuntimeError):
    """The solver returned an error status (not infeasibility): the backend falls back."""


class QPSolver:
    """A solver compiled for ``m`` rows and ``nu`` inputs; see the module docstring for the problem.

    ``certifies`` (a class attribute): whether :meth:`solve` first asks :meth:`out_of_reach` and returns no
    solution without calling the solver when a row is out of reach of the column bounds. It is on for the
    solvers that take long to conclude "infeasible" on such a problem (ProxQP, OSQP, PIQP, Clarabel, HiGHS, and
    the solvers behind qpsolvers and cvxpy: 1 to 200 ms, as many iterations as their limits allow), off for daqp
    (the hot path: the test costs a few microseconds in numpy); the backend asks it after a daqp solution that
    misses its rows (daqp sometimes returns one on such a problem), so the outcome is the same. ``margin`` is the
    backend's ``check_tol``: the test declares a row out of reach only where no solution could pass the backend's check.
    """

    certifies = True
    margin = 1e-6

    def __init__(self, spec: SolverSpec, H: np.ndarray, m: int, nu: int, nb: int, equality: bool,
                 slack_penalty: float | None, settings: dict, upper: np.ndarray, lower: np.ndarray):
        self.spec, self.H, self.m, self.nu, self.nb = spec, H, m, nu, nb
        self.equality, self.slack_penalty, self.settings = equality, slack_penalty, dict(settings)
        self.upper, self.lower = upper, lower
        self.soft = slack_penalty is not None
        self.reason = ""

    def core_layout(self) -> dict | None:
        """The adapter's own arrays that the compiled core fills before :meth:`solve` (its bounds in the solver's
        layout, and a flag that says they are this step's), or ``None``: the adapter converts ``upper`` and
        ``lower`` itself on every solve."""
        return None

    def solve(self, A: np.ndarray) -> np.ndarray | None:
        """``du`` (nu,), or ``None`` when there is no solution (infeasible, or none found: :attr:`reason` says
        which). Raises on a solver error. The returned array may be reused by the next call."""
        raise NotImplementedError

    def out_of_reach(self, A: np.ndarray) -> bool:
        """Whether some row's bound is out of reach of every ``x`` within the column bounds: a certificate that
        the problem is infeasible, found without the solver. Sets :attr:`reason` when it is.

        Row ``i`` is out of reach when ``min A_i x`` over the box ``lower[:nb] <= x <= upper[:nb]`` (the sum of
        ``min(A_ij lower_j, A_ij upper_j)``) exceeds ``upper_i`` by more than ``margin (1 + |A_i|_1)`` (or, on
        two-sided rows, the maximum falls short of ``lower_i`` by as much): then every ``x`` within the box
        (and within ``margin`` of it) misses the row by more than ``margin``, which the backend's check would
        refuse. Only boxed problems without slack are tested (a slack variable reaches any bound). Several rows
        jointly out of reach are not detected: those the solver decides.
        """
        nb = self.nb
        if self.soft or nb == 0 or A.shape[1] != nb:
            return False
        lo, hi = self.lower[:nb], self.upper[:nb]
        with np.errstate(invalid="ignore"):  # 0 * inf (a zero entry, an unbounded column): NaN, then ignored
            low = np.nansum(np.fmin(A * lo, A * hi), axis=1)
            scale = np.abs(A).sum(axis=1)
            scale += 1.0
            scale *= self.margin
            out = bool(((low - self.upper[nb:]) > scale).any())
            what = "a row's bound is out of reach within the input bounds"
            if not out and self.equality:
                high = np.nansum(np.fmax(A * lo, A * hi), axis=1)
                out = bool(((self.lower[nb:] - high) > scale).any())
                what = "an equality row's target is above what the input bounds reach"
        if out:
            when = f"found before calling {self.spec.name}" if self.certifies else (
                f"found after {self.spec.name} returned a solution that misses it")
            self.reason = f"infeasible: {what} ({when})"
        return out


@dataclass(frozen=True, eq=False)
class SlackProblem:
    """The problem in the variables ``x = [du, s]`` (``n = nu + m``; without slack ``x = du``, ``n = nu``).

    ``H`` (n, n) is the cost ``[H 0; 0 rho I]``; ``rows`` (m, n) is the row block ``[A, -I]`` (``A du - s``),
    with its first ``nu`` columns zero: the adapter writes each step's ``A`` there; ``lower`` and ``upper``
    (n,) bound the variables: the input bounds (or +-inf) on ``du`` and ``s >= 0``. Adapters copy or convert
    these arrays (Fortran order, sparse patterns, rows per solver) but never re-derive them.
    """

    H: np.ndarray
    rows: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    nu: int
    soft: bool
    """Whether the rows are soft (one slack variable per row; none if ``m = 0``)."""

    @property
    def n(self) -> int:
        """Number of variables: ``nu`` plus one slack per row if soft."""
        return self.H.shape[0]


def slack_problem(H: np.ndarray, m: int, slack_penalty: float | None, input_lower: np.ndarray | None = None,
                  input_upper: np.ndarray | None = None, order: str = "C") -> SlackProblem:
    """The augmented ``[du, s]`` problem of the module docstring, written once for every adapter.

    Parameters
    ----------
    H : numpy.ndarray
        The cost on ``du``, (nu, nu), symmetric positive definite.
    m : int
        Number of rows (one slack variable each).
    slack_penalty : float or None
        ``rho`` of the slack cost; ``None``: no slack (``x = du``, ``rows`` zeros (m, nu)).
    input_lower, input_upper : numpy.ndarray, optional
        Bounds (nu,) of ``du``; ``None``: unbounded.
    order : str
        Memory order of ``H`` and ``rows`` (``"F"`` for solvers whose bindings want column-major arrays).

    Returns
    -------
    SlackProblem
    """
    nu = H.shape[0]
    soft = slack_penalty is not None
    n = nu + m if soft else nu
    Hs = np.zeros((n, n), order=order)
    Hs[:nu, :nu] = H
    rows = np.zeros((m, n), order=order)
    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    if input_lower is not None:
        lower[:nu] = input_lower
    if input_upper is not None:
        upper[:nu] = input_upper
    if soft:
        Hs[nu:, nu:] = slack_penalty * np.eye(m)
        rows[:, nu:] = -np.eye(m)  # A du - s <= up
        lower[nu:] = 0.0  # s >= 0
    return SlackProblem(Hs, rows, lower, upper, nu, soft)


def csc_pattern(values: np.ndarray, pattern: np.ndarray):
    """``values`` as a scipy CSC matrix holding an entry at every ``True`` of ``pattern``, explicit zeros included,
    and the (k, n) array of the position of each entry in the matrix's ``data`` (-1 outside the pattern).

    Persistent sparse solvers (OSQP, Clarabel) fix the sparsity pattern at setup and later take new values for
    exactly those entries; scipy's conversions from dense drop zeros (a box row ``[1, 0, 0, ...]`` would lose
    its zeros, and the next step's row could not be written), so the pattern is built here explicitly.
    """
    import scipy.sparse

    pattern = np.asarray(pattern, bool)
    k, n = pattern.shape
    cols = pattern.T  # column-major order of the entries, as CSC stores them
    flat = np.flatnonzero(cols.ravel())
    rows = (flat % k).astype(np.int32)
    indptr = np.concatenate([[0], np.cumsum(cols.sum(axis=1))]).astype(np.int32)
    data = values.T.ravel()[flat].astype(float)
    pos_t = np.full(n * k, -1, dtype=np.intp)
    pos_t[flat] = np.arange(flat.shape[0])
    pos = np.ascontiguousarray(pos_t.reshape(n, k).T)
    return scipy.sparse.csc_matrix((data, rows, indptr), shape=(k, n)), pos


def make_solver(spec: SolverSpec, *args, **kwargs) -> QPSolver:
    """The adapter for ``spec`` (imports its library only now)."""
    if spec.adapter == "daqp":
        from .daqp_adapter import DaqpSolver as cls
    elif spec.adapter == "proxqp":
        from .proxqp_adapter import ProxqpSolver as cls
    elif spec.adapter == "osqp":
        from .osqp_adapter import OsqpSolver as cls
    elif spec.adapter == "clarabel":
        from .clarabel_adapter import ClarabelSolver as cls
    elif spec.adapter == "piqp":
        from .piqp_adapter import PiqpSolver as cls
    elif spec.adapter == "highs":
        from .highs_adapter import HighsSolver as cls
    elif spec.adapter == "qpsolvers":
        from .qpsolvers_adapter import QpsolversSolver as cls
    elif spec.adapter == "cvxpy":
        from .cvxpy_backend import CvxpySolver as cls
    else:  # pragma: no cover - the table in solvers.py only holds the ones above
        raise ValueError(f"no adapter {spec.adapter!r}")
    return cls(spec, *args, **kwargs)
