"""The closed-form correction of the seed, eq. (14)."""

from __future__ import annotations

import numpy as np

from .._validation import real_number, strict_keywords
from ..errors import ConfigurationError
from .base import Backend, BoundBackend, Problem, Status


def _lapack_posv():
    # scipy.linalg costs ~0.3 s to import: loaded when a filter binds this backend, not by ``import safetyfilter``
    from scipy.linalg.lapack import dposv

    return dposv

_PARALLEL_TOL = 1e-9
_OK, _CORRECTED, _OVERCONSTRAINED = Status.OK, Status.CORRECTED, Status.OVERCONSTRAINED  # (short names)
_BOUND_TOL = 1e-9
MAX_ROUNDS = 4
"""Rounds of the active-set loop: rows pushed past their bound by a correction are added and (14) solved again."""


@strict_keywords
class AnalyticBackend(Backend):
    """``u = u_nom + A_K^+ (z_K - A_K u_nom - b_K)`` over the active rows ``K``, ``A^+ = A^T (A A^T)^-1``.

    This sets the pseudo input of every active row to its target ``z_K`` (the law's ``min(z_nom, zhat)``)
    and leaves ``u_nom`` untouched in the directions no active row sees (seed eqs. (11)-(14)). It needs
    ``|K| <= dim u`` and ``A_K`` of full row rank. Otherwise the status is ``overconstrained`` and ``u`` is
    the least-squares correction ``u_nom + pinv(A_K) (z_K - z_nom_K)`` (minimum norm, SVD with relative
    cutoff ``rcond``): finite, but the rows are not all met. Use a :class:`QPBackend` there.

    Rank test: ``A_K A_K^T`` is factored by Cholesky (LAPACK ``posv``); a squared pivot below ``rcond`` times
    the largest diagonal entry counts as rank deficient.

    *Parallel rows.* A rank-deficient ``A_K`` is often only redundant: rows with the same direction, such as a
    joint's position and velocity limit (both ``+e_i``) or a box face and a plane with its normal. Such a set
    gets one more try before ``overconstrained``: of each group of parallel rows (same direction, cosine
    within ``1e-9`` of 1) only the tightest is kept, the one asking for the smallest change ``(z_i -
    z_nom_i) / |a_i|`` along the common direction; if the kept rows have full rank, (14) over them meets every
    dropped row as an inequality, ``a_j u + b_j <= z_j`` (checked), exactly as the QP's solution would, and
    the status is ``corrected``. This runs only where (14) alone fails, so it costs nothing otherwise.

    *Coupled rows* (an active-set loop). The correction of the active rows can push a row the nominal command
    left alone out of the law's kernel. After (14) every row is checked against its bound (the law's guard on
    inactive rows, see :class:`~safetyfilter.laws.LawResult`); the rows pushed past it join ``K``, pinned at their
    bound, and (14) is solved again, ``MAX_ROUNDS`` (4) rounds at most. If that needs more rows than inputs
    (or dependent ones) the status is ``overconstrained``.

    *Outside the set* (some row has ``h`` above its tolerance, ``Constraint.violation_tol``, default 1e-9): (14)
    over every active row first; if that cannot be met and its least-squares command pushes a held row (one with
    ``h`` at or below its tolerance) past its bound, strict priority: (14)
    over the violated rows, then (14) over the held rows from that command: the held rows are met (``detail`` says
    so); their correction may take back part of the violated rows' (the backend has no input bounds; for the
    violated rows brought back as far as the held rows allow, use a :class:`~safetyfilter.QPBackend`). The
    filter reports such steps as ``recovering``.

    Parameters
    ----------
    rcond : float
        The relative cutoff of the rank test and of the least-squares fallback, in (0, 1).

    Raises
    ------
    safetyfilter.ConfigurationError
        ``rcond`` outside (0, 1).
    """

    name = "analytic"
    _parameters = ("rcond",)

    def __init__(self, rcond: float = 1e-10):
        value = real_number(rcond, "rcond", "a number in (0, 1)")
        if not 0 < value < 1:
            raise ConfigurationError(f"rcond must be in (0, 1), got {rcond!r}")
        self.rcond = value

    def bind(self, m: int, nu: int) -> BoundBackend:
        return _BoundAnalytic(self, m, nu)

    def describe(self) -> dict:
        return {"backend": self.name, "rcond": self.rcond}


class _BoundAnalytic(BoundBackend):
    """``violation``: the largest ``|A_K u + b_K - z_K|`` over the rows (14) pins (the active rows' targets and
    any crossed row's bound), on a dropped parallel row its excess over the target, and any excess of the other
    rows over their bound; ``detail`` says why a step is ``overconstrained`` or how it recovered.

    ``miss``: on the usual correction (inside the set, no row crossed), the largest excess of ``A u + b`` over
    ``zhat`` on the active rows, measured on the returned ``u`` itself (0 if none), which the filter takes
    instead of measuring it again; ``None`` on the other paths (the filter measures)."""

    def __init__(self, backend: AnalyticBackend, m: int, nu: int):
        super().__init__(backend, m, nu)
        self._K = np.zeros(m, bool)
        self._target = np.zeros(m)
        self._bound = np.zeros(m)
        self._held = np.zeros(m, bool)
        self._zeros = np.zeros(nu)
        self._posv = _lapack_posv()
        self.miss: float | None = None
        self._row: int | None = None  # the one row of the last (14), if it had one

    def solve(self, problem: Problem) -> Status:
        law = problem.law
        self.detail = None
        self.violation = 0.0
        self.miss = None
        if not law.any_binding:
            self.u[...] = problem.u_nom
            return _OK  # z_K = z_nom_K: the nominal command already meets every row
        if law.any_violated:
            self.u[...] = problem.u_nom
            return self._recover(problem)
        A, z_nom, active, u = problem.A, problem.z_nom, law.active, self.u
        bound = law.fill_bound()
        du, status = self._eq14(A, z_nom, active, law.z)
        np.add(problem.u_nom, du, out=u)
        # the returned command's own pseudo input: the test of the other rows, and the miss the filter reports
        zc = A.dot(u) + problem.b
        if (~active & (zc > bound)).any():  # some other row pushed past its bound: the active-set loop of correct()
            du, status = self.correct(A, z_nom, active, law.z, bound, first=(du, status))
            np.add(problem.u_nom, du, out=u)
            return status
        i = self._row
        if i is not None:  # one active row: its excess alone
            miss = float(zc[i]) - float(law.zhat[i])
        else:  # the largest excess over zhat of the active rows
            with np.errstate(invalid="ignore"):  # (an overflowed A u against the +inf of an inactive row)
                miss = float(np.max(zc - law.zhat, where=active, initial=0.0))
        self.miss = miss if miss > 0.0 else 0.0
        return status

    def correct(self, A: np.ndarray, z0: np.ndarray, K0: np.ndarray, target: np.ndarray, bound: np.ndarray,
                first: tuple[np.ndarray, Status] | None = None) -> tuple[np.ndarray, Status]:
        """(14) from the pseudo input ``z0``: ``A_K du = target_K - z0_K`` over ``K0``, then over the rows it
        pushes past their ``bound`` too, pinned there (an active-set loop, ``MAX_ROUNDS`` rounds at most).

        ``first``: (14) over ``K0`` already solved, ``(du, status)``.
        Returns the correction ``du`` and ``corrected`` (every row of ``K`` met and none past its bound) or
        ``overconstrained`` (``detail`` says why); sets ``violation``."""
        du, status = self._eq14(A, z0, K0, target) if first is None else first
        crossed = self._crossed(A, z0, du, K0, bound)
        if crossed is None:
            return du, status  # the usual step: no other row pushed out (K0 and target are not copied)
        K, tgt = self._K, self._target
        np.copyto(K, K0)
        np.copyto(tgt, target)
        for _ in range(MAX_ROUNDS):
            K |= crossed
            np.copyto(tgt, bound, where=crossed)
            self.detail = None  # each round's (14) says its own verdict (callers enter with None)
            du, status = self._eq14(A, z0, K, tgt)
            crossed = self._crossed(A, z0, du, K, bound)
            if crossed is None:
                return du, status
        excess = self._excess(A, z0, du, K, bound)
        if excess > 0.0:
            self.violation = max(self.violation, excess)
            if status is _CORRECTED:
                self.detail = (f"rows still pushed past their bound (by up to {excess:.3g}) after {MAX_ROUNDS} "
                               "rounds of the active-set loop")
                status = _OVERCONSTRAINED
        return du, status

    def _crossed(self, A, z0, du, K, bound):
        """Rows outside ``K`` that ``du`` pushes past their bound by more than the tolerance, or ``None``.

        The usual step has none: a first test without the tolerance decides it."""
        zc = A.dot(du) + z0
        outside = ~K & (zc > bound)
        if not outside.any():
            return None
        crossed = outside & (zc - bound > _BOUND_TOL * (1.0 + np.abs(bound)))
        return crossed if crossed.any() else None

    def _excess(self, A, z0, du, K, bound) -> float:
        """The largest excess of a row outside ``K`` over its bound under ``du`` (0 if none)."""
        excess = A.dot(du) + z0 - bound
        excess[K] = 0.0
        return max(0.0, float(excess.max()))

    def _eq14(self, A, z0, K, target) -> tuple[np.ndarray, Status]:
        """(14) over the rows ``K``: ``du`` and its status; sets ``violation`` (and ``detail`` if overconstrained)."""
        k = int(np.count_nonzero(K))
        self._row = None  # the row, when there is one
        if k == 0:
            self.violation = 0.0
            return self._zeros, _CORRECTED
        if k == 1:  # the usual correction: one row, no matrix to build
            self._row = i = int(np.flatnonzero(K)[0])
            a, r = A[i], float(target[i]) - float(z0[i])
            aa = float(a.dot(a))
            if aa > 1e-300:
                step = r / aa
                self.violation = abs(step * aa - r)
                return a * step, _CORRECTED
            self.detail = "the active row does not depend on the input (a zero row of A): u = u_nom"
            self.violation = abs(r)
            return self._zeros, _OVERCONSTRAINED
        A_K = A[K]
        r = (target - z0)[K]
        if k <= self.nu:
            du = self._min_norm(A_K, r)
            if du is not None:
                self.violation = _residual(A_K, du, r, equality=True)
                return du, _CORRECTED
        du = self._without_parallel_rows(A_K, r)
        if du is not None:
            self.violation = _residual(A_K, du, r, equality=False)
            return du, _CORRECTED
        du = np.linalg.pinv(A_K, rcond=self.backend.rcond) @ r
        self.violation = _residual(A_K, du, r, equality=True)
        why = f"{k} rows to meet with {self.nu} inputs" if k > self.nu else f"the {k} rows to meet are rank deficient"
        self.detail = (f"{why}: least-squares correction, the rows' targets missed by up to "
                       f"{self.violation:.3g}")
        return du, _OVERCONSTRAINED

    def _recover(self, problem: Problem) -> Status:
        """Outside the set: every row at once if (14) can; else, where its least squares pushes a held row past
        its bound, strict priority: the violated rows' correction first, then the held rows corrected from
        there (they win where the two conflict)."""
        law, A, u = problem.law, problem.A, self.u
        bound = law.fill_bound()
        du, status = self.correct(A, problem.z_nom, law.active, law.z, bound)
        violated = law.violated
        held = self._held
        np.logical_not(violated, held)
        if status is _CORRECTED or not self._breaks(A, problem.z_nom, du, held, bound):
            u += du  # every row met, or a least-squares command that still holds every held row
            return status
        du_v, _ = self._eq14(A, problem.z_nom, violated, law.z)
        z_rec = A.dot(du_v) + problem.z_nom
        held &= law.active
        np.copyto(self._bound, bound)
        self._bound[violated] = np.inf  # the held rows' bounds only
        self.detail = None
        du_h, status = self.correct(A, z_rec, held, law.z, self._bound)
        u += du_v
        u += du_h
        note = ("strict priority: the violated rows' correction (14) first, then the held rows met from that "
                "command (violation: the held rows')")
        self.detail = note if status is _CORRECTED else f"{note}; {self.detail}"
        return status

    def _breaks(self, A, z0, du, rows, bound) -> bool:
        """Does ``du`` push one of ``rows`` past its bound?"""
        zc = A.dot(du) + z0
        return bool((rows & (zc > bound + _BOUND_TOL * (1.0 + np.abs(bound)))).any())

    def _min_norm(self, A_K: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        """``A_K^T (A_K A_K^T)^-1 r``, or ``None`` when ``A_K`` is rank deficient."""
        M = A_K.dot(A_K.T)
        scale = float(M.diagonal().max())
        # LAPACK's Cholesky solve (posv): its pivots are the rank test (the class docstring)
        factor, y, info = self._posv(M, r)
        if info != 0 or float(factor.diagonal().min()) ** 2 <= self.backend.rcond * scale:
            return None
        return A_K.T.dot(y)

    def _without_parallel_rows(self, A_K: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        """(14) over the tightest row of each group of parallel rows, if that meets every row (class doc)."""
        norms = np.sqrt(np.einsum("ij,ij->i", A_K, A_K))
        if float(norms.min()) <= 1e-150:
            return None  # a zero row: no input moves it
        unit = A_K / norms[:, None]
        cos = unit @ unit.T
        kept: list[int] = []
        for i in np.argsort(r / norms, kind="stable").tolist():  # tightest first
            if all(cos[i, j] < 1.0 - _PARALLEL_TOL for j in kept):
                kept.append(i)
        if len(kept) == r.shape[0] or len(kept) > self.nu:
            return None
        kept.sort()
        du = self._min_norm(A_K[kept], r[kept])
        if du is None or (A_K @ du > r + 1e-9 * (1.0 + np.abs(r))).any():
            return None
        return du


def _residual(A_K: np.ndarray, du: np.ndarray, r: np.ndarray, equality: bool) -> float:
    """``max |A_K du - r|`` (or only the excess ``A_K du - r > 0`` on rows met as inequalities)."""
    res = A_K.dot(du) - r
    if equality:
        return float(np.abs(res).max())
    return max(0.0, float(res.max()))
