"""The exact one-step prediction of the rows the Euler double integrator does not model exactly.

For a law that asks for it (``Law.needs_prediction``: the discrete law), a :class:`~safetyfilter.SafetyFilter`
hands the law, on the rows that are not exact under explicit Euler (every task row but the linear ones on the
Cartesian system: spheres, the cone, custom rows, and every task row of a manipulator), their *sampled* rate
and pseudo input instead of the continuous ones:

    hdot_s = (h1 - h) / T,    z_s(u) = (h2(u) - 2 h1 + h) / T^2,

with ``h1 = h(x_{k+1})`` (the pose after this step, which does not depend on this step's input under explicit
Euler) and ``h2(u) = h(x_{k+2}(u))`` (after the next one, through the velocity ``nu + T u``), both through the
system's own integrator (its ``predictor()``) and each constraint's own ``evaluate``; moving geometry is
evaluated where it is at those times (``FrameKinematics.ahead`` = ``T``, ``2 T``: a centre at
``c + v t + a t^2 / 2``, an offset at ``d + t d_velocity + t^2 / 2 d_acceleration``). Then
``h1 = h + T hdot_s`` and ``h2 = h1 + T (hdot_s + T z_s)`` hold exactly: the row *is* an Euler double
integrator in these variables, and the discrete law's condition ``h + T hdot + D(hdot + T z) <= 0`` becomes
``h1 + D((h2 - h1) / T) <= 0``, which keeps ``h2 <= 0``. ``z_s`` is nonlinear in ``u``; the backend gets it
linearized, ``z_s ~ A_s u + b_s`` with ``A_s = d z_s / d u`` at the predicted pose (the row's gradient there,
through the integrator's derivative), and the filter iterates (Newton): after a solve it predicts again at the
command and solves once more if the true ``h2`` exceeds the linear model's by more than ``PREDICTION_TOL``.

Far from every boundary nothing is predicted (a cheap window test, ``Prediction.near``): the law then
sees the continuous rows, whose first-order error cannot reach a boundary within the window.
"""

from __future__ import annotations

import numpy as np

PREDICTION_TOL = 1e-13
"""How far (in the row's unit, m or rad) the true ``h`` two steps ahead may exceed the linear model the
backend solved, before the filter solves again on the model at its command."""
NEWTON_SOLVES = 3
"""The most backend solves in one step of the prediction's iteration; a command that still misses the model
by more than ``PREDICTION_TOL`` after them makes the step ``inaccurate``."""
WINDOW = 4.0
"""The safety factor of the window test (``Prediction.near``) over the first-order estimate of how far the
sampled rows differ from the continuous ones."""


class PredictedRowError(Exception):
    """A constraint raised while the prediction evaluated it at a predicted pose (the filter reports the step as
    ``fallback`` naming it, as for a row that raises at the step's own pose).

    Parameters
    ----------
    constraint : safetyfilter.Constraint
        The constraint that raised.
    error : Exception
        What it raised.
    """

    def __init__(self, constraint, error: Exception):
        super().__init__(f"the constraint {constraint.name!r} raised {type(error).__name__}: {error} (at a predicted "
                         "pose)")
        self.constraint, self.error = constraint, error


def _evaluate(constraints, kin, rows, inputs: bool) -> None:
    """``constraints.evaluate(kin, rows, inputs)``, naming the constraint that raises (:class:`PredictedRowError`)."""
    for con, h, hdot, X, y in rows.jobs:
        try:
            con.evaluate(kin, h, hdot, X, y)
        except Exception as exc:
            raise PredictedRowError(con, exc) from exc
    if inputs:
        constraints._to_inputs(kin, rows)


def prediction_constraints(constraints, system) -> list:
    """The constraints of ``constraints`` whose rows explicit Euler does not move as a double integrator.

    Every task-space constraint, except the ones with a constant gradient (half-spaces, boxes) on a system whose
    Jacobian is the identity (the Cartesian system): those rows are linear in the position, and the position
    moves by ``T v``. Linear rows built :attr:`~safetyfilter.constraints.cartesian.LinearPositionConstraint.moving`
    are predicted too: their offset moves by ``T d_velocity + T^2 / 2 d_acceleration`` in a step, which explicit
    Euler's ``h + T hdot`` misses by ``T^2 / 2 d_acceleration``. Joint rows linear in ``q`` or ``v`` (joint
    limits) move exactly so; joint rows nonlinear in ``q`` (``exact_prediction = True``:
    :class:`~safetyfilter.ArmClearance`, :class:`~safetyfilter.SelfClearance`) are predicted too: their
    ``A = dh/dq`` at ``q++`` times ``d q++ / d u = T^2 I`` is ``d h2 / d u``, so they need no mapping through a
    frame Jacobian.

    Parameters
    ----------
    constraints : safetyfilter.ConstraintSet
    system : safetyfilter.CartesianSystem or safetyfilter.Manipulator

    Returns
    -------
    list of safetyfilter.Constraint
    """
    identity = bool(getattr(system, "identity_jacobian", False))
    task = [con for con in constraints.task if not (identity and con.constant_gradient
                                                    and not getattr(con, "moving", False))]
    joint = [con for con in constraints.joint if getattr(con, "exact_prediction", False)]
    return [con for con in task + joint if bool((con.relative_degree == 2).any())]


class Prediction:
    """The buffers and the steps of the prediction for one filter (built by the filter, not by hand).

    ``A`` and ``b`` are the rows the backend enforces (the filter's ``z = A u + b``): a copy of the rows of
    this step, with the predicted rows' ``A_s``, ``b_s`` where the step predicts; ``hdot`` the rates the law
    gets (``hdot_s`` there).

    Parameters
    ----------
    constraints : safetyfilter.ConstraintSet
    system : a system with ``predictor()`` and ``dt``
    rows : safetyfilter.constraints.Rows
        The filter's rows (their ``A`` and ``b`` are copied each step).
    cons : list of safetyfilter.Constraint
        :func:`prediction_constraints`, non-empty.
    """

    def __init__(self, constraints, system, rows, cons: list):
        m, nu = rows.A.shape
        self.constraints, self.rows = constraints, rows
        self.predictor = system.predictor()
        self.T = float(self.predictor.dt)
        mask = np.zeros(m, bool)
        for con in cons:
            sl = constraints.rows_of(con)
            mask[sl] = con.relative_degree == 2
        self.idx = idx = np.flatnonzero(mask)
        # a slice where the rows are contiguous (the usual case): views, no gathers
        contiguous = idx.size and idx[-1] - idx[0] + 1 == idx.size
        self.sel = slice(int(idx[0]), int(idx[-1]) + 1) if contiguous else idx
        self._few = idx.size <= 8
        self.rows1 = constraints.allocate(nu, False, only=cons)
        self.rows2 = constraints.allocate(nu, False, only=cons)
        self.A, self.b, self.hdot = rows.A.copy(), rows.b.copy(), np.zeros(m)
        self.u_at = np.zeros(nu)
        a = -constraints.gamma[self.idx]
        T = self.T
        self._a, self._inv_2a, self._inv_aT = a, 0.5 / a, 1.0 / (a * T)
        self._a_f, self._inv_2a_f, self._inv_aT_f = a.tolist(), (0.5 / a).tolist(), (1.0 / (a * T)).tolist()
        self._w = WINDOW * T * T
        self._h0 = np.zeros(self.idx.size)
        self._h1 = np.zeros(self.idx.size)

    def near(self, rows, z_nom) -> bool:
        """Whether a predicted row may be near its kernel's boundary on this step's nominal input.

        ``U = h + T hdot + T v+ + v+^2 / (2a)`` (``v+ = max(hdot + T z_nom, 0)``) bounds the continuous
        kernel function of the nominal next state from above; the sampled rows differ from the continuous ones
        by second-order terms, estimated as ``T^2 (|z_nom| + |b| + a) (2 + v / (a T))`` with
        ``v = |hdot| + T |z_nom|``. A row is near if ``U`` or ``h`` is within ``WINDOW`` times that of 0.
        """
        i, T = self.sel, self.T
        h, hd, zn = rows.h[i], rows.hdot[i], z_nom[i]
        if self._few:  # floats: cheaper than a dozen numpy calls on a few rows
            ww, inv2a, invaT = self._w, self._inv_2a_f, self._inv_aT_f
            for hk, dk, zk, bk, ak, ck, ek in zip(h.tolist(), hd.tolist(), zn.tolist(), rows.b[i].tolist(),
                                                  self._a_f, inv2a, invaT, strict=True):
                vp = dk + T * zk
                vp = vp if vp > 0.0 else 0.0
                upper = hk + T * dk + T * vp + vp * vp * ck
                w = ww * (abs(zk) + abs(bk) + ak) * (2.0 + (abs(dk) + T * abs(zk)) * ek)
                if (upper if upper > hk else hk) + w >= 0.0:
                    return True
            return False
        vp = np.maximum(hd + T * zn, 0.0)
        upper = h + T * hd + T * vp + vp * vp * self._inv_2a
        v = np.abs(hd) + T * np.abs(zn)
        w = self._w * (np.abs(zn) + np.abs(rows.b[i]) + self._a) * (2.0 + v * self._inv_aT)
        return bool((np.maximum(upper, h) + w >= 0.0).any())

    def plain(self, rows) -> None:
        """No prediction on this step: the backend's rows are the rows, the law's rates the rates."""
        self.A[...] = rows.A
        self.b[...] = rows.b
        self.hdot[...] = rows.hdot

    def start(self, state, rows, u_lin: np.ndarray) -> None:
        """Predict ``h1`` and install the model linearized at ``u_lin`` (the last command, or ``u_nom``)."""
        self.plain(rows)
        kin1 = self.predictor.next_pose(state)
        _evaluate(self.constraints, kin1, self.rows1, inputs=False)
        i = self.sel
        self._h0[...] = rows.h[i]
        self._h1[...] = self.rows1.h[i]
        self.hdot[i] = (self._h1 - self._h0) / self.T
        self.evaluate_at(u_lin)
        self.install()

    def evaluate_at(self, u: np.ndarray) -> None:
        """The rows two steps ahead under this step's input ``u``: ``h2(u)`` and the gradient there."""
        self.u_at[...] = u
        kin2 = self.predictor.pose_after(self.u_at)
        _evaluate(self.constraints, kin2, self.rows2, inputs=True)

    def _sampled(self) -> np.ndarray:
        T = self.T
        return (self.rows2.h[self.sel] - 2.0 * self._h1 + self._h0) / (T * T)

    def install(self) -> None:
        """The linear model at the last :meth:`evaluate_at` point into ``A``, ``b``."""
        i = self.sel
        A2 = self.rows2.A[i]
        self.A[i] = A2
        self.b[i] = self._sampled() - A2 @ self.u_at

    def residual(self) -> float:
        """After :meth:`evaluate_at` (u): how far the true ``h2(u)`` exceeds the installed model's, at most
        (m or rad; negative: below it on every row)."""
        i, T = self.sel, self.T
        model = self.A[i] @ self.u_at + self.b[i]
        return float(((self._sampled() - model) * (T * T)).max())

    def labels_missed(self, labels) -> list[str]:
        """The predicted rows whose true ``h2`` exceeds the model by more than ``PREDICTION_TOL``."""
        i, T = self.sel, self.T
        model = self.A[i] @ self.u_at + self.b[i]
        bad = (self._sampled() - model) * (T * T) > PREDICTION_TOL
        return [labels[j] for j in self.idx[bad].tolist()]
