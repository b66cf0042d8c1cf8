"""The closed-form correction of the seed, eq. (14)."""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv as _posv

from ..errors import ConfigurationError
from .base import Backend, BoundBackend, Problem, Status

_PARALLEL_TOL = 1e-9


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
    """

    name = "analytic"

    def __init__(self, rcond: float = 1e-10):
        if not 0 < rcond < 1:
            raise ConfigurationError(f"rcond must be in (0, 1), got {rcond!r}")
        self.rcond = float(rcond)

    def bind(self, m: int, nu: int) -> BoundBackend:
        return _BoundAnalytic(self, m, nu)

    def describe(self) -> dict:
        return {"backend": self.name, "rcond": self.rcond}


class _BoundAnalytic(BoundBackend):
    """``violation``: the largest ``|A_K u + b_K - z_K|`` over the active rows (the targets (14) sets), on a
    dropped parallel row its excess over the target; ``detail`` says why a step is ``overconstrained``."""

    def solve(self, problem: Problem) -> Status:
        law, u = problem.law, self.u
        u[:] = problem.u_nom
        self.detail = None
        self.violation = 0.0
        if not law.any_binding:
            return Status.OK  # z_K = z_nom_K: the nominal command already meets every active row
        active = law.active
        A_K = problem.A.compress(active, 0)  # half the cost of A[active] on small matrices
        r = np.subtract(law.z, problem.z_nom)[active]
        k = r.shape[0]
        if k == 1:
            a = A_K[0]
            aa = float(a @ a)
            if aa > 1e-300:
                step = r[0] / aa
                u += step * a
                self.violation = abs(step * aa - float(r[0]))
                return Status.CORRECTED
            self.detail = "the active row does not depend on the input (a zero row of A): u = u_nom"
            self.violation = abs(float(r[0]))
            return Status.OVERCONSTRAINED
        if k <= self.nu:
            du = self._min_norm(A_K, r)
            if du is not None:
                u += du
                self.violation = _residual(A_K, du, r, equality=True)
                return Status.CORRECTED
        du = self._without_parallel_rows(A_K, r)
        if du is not None:
            u += du
            self.violation = _residual(A_K, du, r, equality=False)
            return Status.CORRECTED
        du = np.linalg.pinv(A_K, rcond=self.backend.rcond) @ r
        u += du
        self.violation = _residual(A_K, du, r, equality=True)
        why = f"{k} active rows for {self.nu} inputs" if k > self.nu else f"the {k} active rows are rank deficient"
        self.detail = (f"{why}: least-squares correction, the active rows' targets missed by up to "
                       f"{self.violation:.3g}")
        return Status.OVERCONSTRAINED

    def _min_norm(self, A_K: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        """``A_K^T (A_K A_K^T)^-1 r``, or ``None`` when ``A_K`` is rank deficient."""
        M = A_K.dot(A_K.T)
        scale = max(M.diagonal().tolist())
        # LAPACK's Cholesky solve in one call (numpy.linalg costs ~10x more on small matrices)
        factor, y, info = _posv(M, r)
        if info != 0 or min(factor.diagonal().tolist()) ** 2 <= self.backend.rcond * scale:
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
    res = A_K.dot(du)
    res -= r
    if equality:
        return max(map(abs, res.tolist()))  # lists: ~3x cheaper than ndarray reductions on a few rows
    return max(0.0, *res.tolist())
