"""daqp through its persistent native API (``daqp.Model``): set up once, ``update`` + ``solve`` per step.

The model is set up with the full, fixed row count; rows without a bound this step carry infinite bounds, so
the problem never changes shape and daqp keeps its workspace and its working set from one step to the next
(a warm start for free along a trajectory). The only allocation left per step is the solution the Python
binding returns.

Infinite bounds are passed as +-1e30 (daqp's own infinity, ``DAQP_INF``), not as ``inf``: with ``inf``, a row
that was in the working set last step and has no bound now makes the warm-started solve return NaN, a wrong
point, or a false "infeasible", all with exit flags that look fine (daqp 0.11; on random sequences about a
third of the solves). With 1e30, warm and cold solves agree to 1e-11.

Soft rows: explicit slack variables ``[du, s]`` (simple bounds ``s >= 0``), rows ``A du - s <= up``, cost
``rho/2 |s|^2``. Not daqp's native soft constraints (sense flag 8): together with hard simple bounds they
return a point that is not the minimizer of the soft problem (on random infeasible problems, objective up to
3x the optimum that quadprog, clarabel and daqp itself on the explicit form agree on).
"""

from __future__ import annotations

import numpy as np

from .adapter import QPSolver, SolverError, slack_problem

_DAQP_INF = 1e30
_OPTIMAL, _INFEASIBLE = 1, -1


class DaqpSolver(QPSolver):
    certifies = False  # daqp decides infeasibility in microseconds: no pre-test on the hot path

    def __init__(self, spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower):
        super().__init__(spec, H, m, nu, nb, equality, slack_penalty, settings, upper, lower)
        import daqp

        sp = slack_problem(H, m, slack_penalty)
        # variables [du, s] if soft; simple bounds on all of them (du: the input bounds or none; s >= 0), then rows
        n = sp.n
        ns = n if self.soft else nb
        H, A0 = sp.H, sp.rows
        self._Aw = sp.rows if self.soft else None
        self._bu, self._bl = np.full(ns + m, _DAQP_INF), np.full(ns + m, -_DAQP_INF)
        if self.soft:
            np.maximum(sp.lower, -_DAQP_INF, out=self._bl[:ns])  # s >= 0 (du's bounds are refilled per step)
        self._big, self._minus_big = np.full(nb + m, _DAQP_INF), np.full(nb + m, -_DAQP_INF)
        # where upper/lower (layout [bounds of du (nb); rows (m)]) go in daqp's arrays
        self._rows = slice(ns, ns + m)
        self._whole = n == nu  # the solution is du itself (no slack variables): returned without a slice
        model = daqp.Model()
        flag, _ = model.setup(np.ascontiguousarray(H), np.zeros(n), A0, self._bu, self._bl,
                              np.zeros(ns + m, dtype=np.int32))
        if flag < 0:
            raise SolverError(f"daqp setup failed (exit flag {flag})")
        model.settings = self.settings
        self._model = model
        self._two_sided = equality or nb > 0  # otherwise lower is all -inf and never changes
        # set by the compiled core when it wrote this step's bounds into _bu/_bl itself (qp.hpp); solve clears it
        self._written_buf = bytearray(1)
        self._written = np.frombuffer(self._written_buf, np.uint8)

    def core_layout(self) -> dict | None:
        """The arrays the compiled core writes for a hard solve (the bounds clipped to daqp's infinity), or
        ``None`` (the soft problem: the core does not build it)."""
        if self.soft:
            return None
        return {"solver_upper": self._bu, "solver_lower": self._bl, "written": self._written,
                "solver_two_sided": self._two_sided, "solver_inf": _DAQP_INF}

    def solve(self, A):
        model, nb, nu = self._model, self.nb, self.nu
        if self.soft:
            self._Aw[:, :nu] = A
            np.minimum(self.upper[nb:], self._big[nb:], out=self._bu[self._rows])
            if nb:
                np.minimum(self.upper[:nb], self._big[:nb], out=self._bu[:nb])
                np.maximum(self.lower[:nb], self._minus_big[:nb], out=self._bl[:nb])
            model.update(A=self._Aw, bupper=self._bu, blower=self._bl)
        else:
            written = self._written_buf
            if written[0]:  # the core wrote _bu/_bl from this step's upper/lower
                written[0] = 0
            else:
                np.minimum(self.upper, self._big, out=self._bu)
                if self._two_sided:
                    np.maximum(self.lower, self._minus_big, out=self._bl)
            if self._two_sided:
                model.update(A=A, bupper=self._bu, blower=self._bl)
            else:
                model.update(A=A, bupper=self._bu)
        x, _, flag, _ = model.solve()
        if flag == _OPTIMAL:
            return x if self._whole else x[:nu]
        if flag == _INFEASIBLE:
            self.reason = "infeasible (daqp)"
            return None
        raise SolverError(f"daqp exit flag {flag}")
