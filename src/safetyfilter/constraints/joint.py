"""Joint-space rows on a manipulator: joint position limits (relative degree 2) and velocity limits (degree 1).

Both act on the input ``u = q_dd`` directly (``space = "joint"``): they write ``A`` and ``b`` in input space,
with no Jacobian. Joint acceleration limits are not rows: they are input bounds ``u_min <= u <= u_max`` of a
QP backend (``Manipulator.u_min`` / ``u_max``).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_indices, as_vector, nonnegative_vector, real_array, strict_keywords
from ..errors import ConfigurationError
from .base import Constraint

DEFAULT_GAMMA = -5.0
"""Braking (rad/s^2, or m/s^2 on a prismatic joint) of :func:`joint_limits` rows on a robot without
acceleration limits."""
DEFAULT_GAMMA_FRACTION = 0.5
"""On a robot with acceleration limits, :func:`joint_limits` lets its rows brake at this fraction of them: the
rest is left to the nominal motion and the task-space rows, which share the same joint accelerations."""


class JointBounds(Constraint):
    """Rows ``lower_j <= x_j <= upper_j`` on one joint quantity ``x`` (``q`` or ``v``), one pair per joint.

    ``lower``, ``upper`` (n,): infinite bounds produce no row. ``indices`` (n,): the velocity (input) index of
    each joint, default ``0 .. n-1`` (then ``n`` must equal the system's ``nv``). ``gamma``: a scalar or one
    value per joint (< 0). Rows are ordered as the box's: every finite lower bound (``h = lower - x``), then
    every finite upper bound (``h = x - upper``); labels ``<name>.<x><i>_min`` / ``_max`` with ``i`` the
    0-based index into ``q`` (position rows) or ``v`` (velocity rows), as in ``q[i]``.

    Written as ``h = s * x[idx] - d`` with ``s = -1`` (lower) or ``+1`` (upper) and ``d = s * bound``; the
    pseudo-input row is ``a = s e_idx``, ``b = 0``, constant, so :meth:`prepare` writes it once. Evaluation is
    a few array operations whatever the number of joints (the gather is a product with a constant signed
    selection matrix, built on first use).

    Parameters
    ----------
    lower, upper : array_like
        The bounds (n,) on ``x`` of the selected joints (rad, m, rad/s or m/s), ``lower <= upper``;
        ``-inf`` / ``+inf`` produce no row.
    gamma : float or array_like
        The braking each joint's rows may count on (< 0), scalar or (n,).
    indices : array_like of int or None
        The joints' velocity (input) indices (n,), distinct and >= 0; ``None``: ``0 .. n-1``.
    relative_degree : int
        2 for position rows (``x = q``), 1 for velocity rows (``x = v``).
    name : str
        The prefix of the rows' labels.
    label_indices : array_like of int, optional
        Where each joint's ``x`` sits (n,) and the index in its labels (position rows: the ``q`` index when
        ``nq != nv``); default ``indices``.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        ``lower`` and ``upper`` of different shapes or containing NaN, ``lower > upper`` anywhere, a
        ``lower`` of ``+inf`` or an ``upper`` of ``-inf``, every bound infinite, indices that are not distinct
        non-negative integers (n,), or a ``gamma`` that is not a scalar or (n,) or not finite and < 0.
    TypeError
        Bounds that are not arrays of numbers.
    """

    space = "joint"
    symbol = "x"
    constant_gradient = True
    _parameters = ("lower", "upper", "indices", "label_indices")

    def __init__(self, lower, upper, gamma, indices, relative_degree: int, name: str, label_indices=None,
                 violation_tol=None):
        lower = as_vector(lower, f"{name}: lower", allow_inf=True)
        upper = as_vector(upper, f"{name}: upper", allow_inf=True)
        n = lower.shape[0]
        if upper.shape != (n,):
            raise ConfigurationError(
                f"{name}: lower and upper must have one shape, got {lower.shape} and {upper.shape}")
        if (lower > upper).any():
            bad = np.flatnonzero(lower > upper).tolist()
            raise ConfigurationError(f"{name}: lower > upper at entries {bad} (lower={lower.tolist()}, "
                                     f"upper={upper.tolist()})")
        if (lower == np.inf).any() or (upper == -np.inf).any():
            raise ConfigurationError(f"{name}: lower may not be +inf and upper may not be -inf")
        self._default_indices = indices is None
        idx = as_indices(np.arange(n) if indices is None else indices, f"{name}: indices", n)
        label_idx = idx if label_indices is None else as_indices(label_indices, f"{name}: q_indices", n)
        g = real_array(gamma, f"{name}: gamma", "a number < 0 (or one per joint)")
        if g.ndim == 0:
            g = np.full(n, float(g))
        if g.shape != (n,):
            raise ConfigurationError(f"{name}: gamma must be a scalar or have one value per joint, shape ({n},), "
                                     f"got shape {g.shape}")
        lo, up = np.flatnonzero(np.isfinite(lower)), np.flatnonzero(np.isfinite(upper))
        if lo.size + up.size == 0:
            raise ConfigurationError(f"{name}: every bound is infinite; there are no rows")
        sel = np.concatenate([lo, up])
        self.lower, self.upper, self.indices, self.label_indices = lower, upper, idx, label_idx
        self._sign = np.concatenate([-np.ones(lo.size), np.ones(up.size)])
        self._offset = np.concatenate([-lower[lo], upper[up]])
        self._col = idx[sel]  # the input (velocity) index of each row
        self._gather = label_idx[sel]  # where each row reads x (q index for positions, v index for velocities)
        self._S = self._Sv = None
        labels = [f"{self.symbol}{i}_min" for i in label_idx[lo]] + [f"{self.symbol}{i}_max" for i in label_idx[up]]
        super().__init__(sel.size, g[sel], relative_degree, labels, name, violation_tol)

    def prepare(self, A: np.ndarray, b: np.ndarray) -> None:
        """Write the constant rows once: ``A`` gets ``-1`` / ``+1`` in each row's joint column, ``b`` zeros.

        Parameters
        ----------
        A : numpy.ndarray
            The constraint's view (size, nu) of the input-space gradient buffer; ``nu`` is the system's ``nv``.
        b : numpy.ndarray
            Its view (size,) of the drift buffer.

        Raises
        ------
        ValueError
            ``indices`` defaulted (``0 .. n-1``) and ``n != nu``, or an index ``>= nu``.
        """
        nu = A.shape[1]
        if self._default_indices and self.indices.size != nu:
            raise ConfigurationError(
                f"{self.name}: lower and upper have {self.indices.size} entries but the system has "
                f"nv = {nu} joints: give one bound per joint, or indices=...")
        if self.indices.max() >= nu:
            raise ConfigurationError(f"{self.name}: indices {self.indices.tolist()} out of range for a system with "
                                     f"nv = {nu} joints")
        A[:] = 0.0
        A[np.arange(self.size), self._col] = self._sign
        b[:] = 0.0

    def value(self, position, rotation) -> np.ndarray:
        """Not defined: joint rows are functions of the joint state, not of a frame pose.

        Evaluate them with :meth:`~safetyfilter.ConstraintSet.evaluate_state` at a robot state instead.

        Parameters
        ----------
        position : array_like
            A frame position (3,) (unused).
        rotation : array_like
            A frame rotation matrix (3, 3) (unused).

        Returns
        -------
        numpy.ndarray
            Never returns.

        Raises
        ------
        TypeError
            Always.
        """
        raise TypeError(f"{self.name}: joint rows have no value at a frame pose; evaluate them with a "
                        "ConstraintSet at a robot state (ConstraintSet.evaluate_state(robot, state))")

    def _values_along(self, X: np.ndarray) -> np.ndarray:
        """``h`` (N, size) at every row of ``X`` (N, len(x)): the recorded ``q`` (positions) or ``v`` (velocities)
        of a run, as :meth:`_rows` writes it at one state (``s x[idx] - d``, with ``s = +-1``: the same numbers)."""
        return X[:, self._gather] * self._sign - self._offset

    def _selector(self, x: np.ndarray, columns: np.ndarray) -> np.ndarray:
        """The (rows, len(x)) matrix with ``s`` at each row's entry: one product gathers and signs."""
        S = np.zeros((self.size, x.shape[0]))
        S[np.arange(self.size), columns] = self._sign
        return S

    def _rows(self, x: np.ndarray, h: np.ndarray) -> None:
        # h = s * x[idx] - d as one matrix product (cheaper than a gather and a multiply on short arrays)
        S = self._S
        if S is None or S.shape[1] != x.shape[0]:
            S = self._S = self._selector(x, self._gather)
        S.dot(x, out=h)
        h -= self._offset


@strict_keywords
class JointPositionLimits(JointBounds):
    """Joint position limits ``lower <= q[idx] <= upper``: relative degree 2, ``z = q_dd``.

    ``h = q_i - upper_i`` and ``lower_i - q_i``; ``hdot = +-v_i``; ``A = +-e_i``, ``b = 0`` (no curvature: the
    row is linear in ``q``). ``gamma`` is the joint deceleration the row may count on when braking (rad/s^2).
    ``q_indices``: where each joint's position sits in ``q`` when ``nq != nv`` (default: ``indices``); only
    1-DoF joints (revolute, prismatic) have a position row.

    Parameters
    ----------
    lower, upper : array_like
        The limits (k,) of the selected joints (rad or m), ``lower <= upper``.
    gamma : float or array_like
        The deceleration each joint's rows may count on (< 0, rad/s^2), scalar or (k,).
    indices : array_like of int, optional
        The joints' velocity indices (k,); default ``0 .. k-1``.
    q_indices : array_like of int, optional
        Their position indices in ``q`` (default ``indices``).
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        Shapes that do not match, NaN, ``lower > upper``, every bound infinite, indices that are not
        distinct non-negative integers, or a bad ``gamma``; when bound to a system, indices out of its range.
    """

    symbol = "q"

    def __init__(self, lower, upper, gamma, indices=None, q_indices=None, name: str = "joints", *,
                 violation_tol=None):
        super().__init__(lower, upper, gamma, indices, 2, name,
                         label_indices=q_indices if q_indices is not None else indices, violation_tol=violation_tol)

    def evaluate(self, kin, h, hdot, A, b) -> None:
        """Write ``h = s q[idx] - d`` and ``hdot = s v[idx]`` of this step (``A``, ``b`` are constant).

        Parameters
        ----------
        kin
            The robot's kinematics of this step (a ``safetyfilter.systems.ManipulatorKinematics``; reads
            ``kin.q`` (nq,) and ``kin.qd`` (nv,)).
        h, hdot : numpy.ndarray
            Views (size,) to write the rows' values (rad or m) and rates (rad/s or m/s) into.
        A : numpy.ndarray
            View (size, nv) of the input-space gradient, written once by ``prepare``; not touched.
        b : numpy.ndarray
            View (size,) of the drift, zero (written by ``prepare``); not touched.
        """
        self._rows(kin.q, h)
        Sv = self._Sv
        if Sv is None or Sv.shape[1] != kin.qd.shape[0]:
            Sv = self._Sv = self._selector(kin.qd, self._col)
        Sv.dot(kin.qd, out=hdot)


@strict_keywords
class JointVelocityLimits(JointBounds):
    """Joint velocity limits ``lower <= v[idx] <= upper``: relative degree 1, ``z = hdot = +-q_dd_i``.

    ``h = v_i - upper_i`` and ``lower_i - v_i``; ``A = +-e_i``, ``b = 0``. For a relative-degree-1 row the
    pseudo input *is* the rate of ``h``, so ``hdot`` carries nothing the law needs and is reported as 0 (the
    laws read ``h`` and ``z_nom = A u_nom + b``; Phi = h). ``gamma`` (< 0, rad/s^2) is the deceleration the
    conventional law applies on an active row; the reduced and discrete laws use the exact one-step bound
    ``zhat = -h / T`` instead.

    Parameters
    ----------
    lower, upper : array_like
        The velocity limits (k,) of the selected joints (rad/s or m/s), ``lower <= upper``.
    gamma : float or array_like
        The deceleration each joint's rows may count on (< 0, rad/s^2), scalar or (k,).
    indices : array_like of int, optional
        The joints' velocity indices (k,); default ``0 .. k-1``.
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        Shapes that do not match, NaN, ``lower > upper``, every bound infinite, indices that are not
        distinct non-negative integers, or a bad ``gamma``; when bound to a system, indices out of its range.
    """

    symbol = "v"

    def __init__(self, lower, upper, gamma, indices=None, name: str = "joint_velocity", *, violation_tol=None):
        super().__init__(lower, upper, gamma, indices, 1, name, violation_tol=violation_tol)

    def evaluate(self, kin, h, hdot, A, b) -> None:
        """Write ``h = s v[idx] - d`` of this step and ``hdot = 0`` (relative degree 1: the rate is ``z``).

        Parameters
        ----------
        kin
            The robot's kinematics of this step (a ``safetyfilter.systems.ManipulatorKinematics``; reads
            ``kin.qd`` (nv,)).
        h, hdot : numpy.ndarray
            Views (size,): the rows' values (rad/s or m/s) are written into ``h``, zeros into ``hdot``.
        A : numpy.ndarray
            View (size, nv) of the input-space gradient, written once by ``prepare``; not touched.
        b : numpy.ndarray
            View (size,) of the drift, zero (written by ``prepare``); not touched.
        """
        self._rows(kin.qd, h)
        hdot.fill(0.0)


@strict_keywords
def joint_limits(robot, position: bool = True, velocity: bool = True, *, gamma_position=None,
                 gamma_velocity=None, margin=0.0, velocity_margin=0.0, indices=None) -> list[JointBounds]:
    """Joint position and velocity limit rows of ``robot`` from its URDF limits.

    - ``position``: a :class:`JointPositionLimits` named ``joints`` over the 1-DoF joints (revolute,
      prismatic) with finite limits, shrunk by ``margin`` (rad or m, scalar or per joint, >= 0);
    - ``velocity``: a :class:`JointVelocityLimits` named ``joint_velocity``, ``-/+ velocity_limit`` shrunk
      by ``velocity_margin``;
    - ``gamma_position``, ``gamma_velocity``: scalar or per joint (< 0); default
      ``-DEFAULT_GAMMA_FRACTION * robot.acceleration_limit`` (half the acceleration limits) when the robot has
      them, else ``DEFAULT_GAMMA`` (-5 rad/s^2);
    - ``indices``: restrict to these joints, by velocity index or by joint name.

    Returns a list of constraints, to add to a :class:`ConstraintSet` with the task-space ones.

    Parameters
    ----------
    robot : safetyfilter.Manipulator
        The robot whose URDF limits are read.
    position, velocity : bool
        Whether to build the position rows and the velocity rows.
    gamma_position, gamma_velocity : float or array_like, optional
        Per-joint braking (< 0); defaults above.
    margin, velocity_margin : float or array_like
        Shrink the limits by this much (>= 0), scalar or per joint.
    indices : sequence of int or str, optional
        The joints to limit (velocity indices or joint names); default all.

    Returns
    -------
    list of safetyfilter.Constraint
        Zero, one or two constraints (no row for a joint without finite limits).

    Raises
    ------
    TypeError
        ``robot`` not a :class:`~safetyfilter.Manipulator` (e.g. a ``CartesianSystem``, which has no joints).
    ValueError
        Unknown joint names, indices that are not 1-DoF joints, negative or non-finite margins, a margin
        larger than half a joint's range (or than its velocity limit), or a bad ``gamma``.
    """
    if not callable(getattr(robot, "joint_dofs", None)):
        raise TypeError(f"robot must be a safetyfilter.Manipulator (joint_limits reads its joints' limits), got "
                        f"{type(robot).__name__}; a CartesianSystem has no joints")
    dofs = [(name, iq, iv) for name, iq, iv, nq, nv in robot.joint_dofs() if nq == 1 and nv == 1]
    by_name = {name: iv for name, _, iv in dofs}
    if indices is None:
        sel = [iv for _, _, iv in dofs]
    else:
        sel = []
        for i in np.atleast_1d(np.asarray(indices, dtype=object)):
            if isinstance(i, str):
                if i not in by_name:
                    raise ConfigurationError(
                        f"indices: {i!r} is not a 1-DoF joint of the robot; joints: {sorted(by_name)}")
                sel.append(by_name[i])
            else:
                sel.append(int(i))
        bad = [i for i in sel if i not in by_name.values()]
        if bad:
            raise ConfigurationError(f"indices: {bad} are not velocity indices of 1-DoF joints (valid: "
                                     f"{sorted(by_name.values())})")
    sel = np.array(sel, dtype=int)
    q_of_v = {iv: iq for _, iq, iv in dofs}
    qsel = np.array([q_of_v[i] for i in sel], dtype=int)
    out: list[JointBounds] = []
    if position:
        m = nonnegative_vector(margin, "margin", sel.size)
        lower, upper = robot.position_lower[qsel] + m, robot.position_upper[qsel] - m
        if (lower > upper).any():
            raise ConfigurationError(f"margin {margin!r} is larger than half the position range of joints "
                                     f"{sel[lower > upper].tolist()}")
        keep = np.isfinite(lower) | np.isfinite(upper)
        if keep.any():
            g = _gamma(robot, gamma_position, sel, "gamma_position")
            out.append(JointPositionLimits(lower[keep], upper[keep], g[keep], indices=sel[keep],
                                           q_indices=qsel[keep]))
    if velocity:
        m = nonnegative_vector(velocity_margin, "velocity_margin", sel.size)
        vmax = robot.velocity_limit[sel] - m
        if (vmax < 0).any():
            raise ConfigurationError(f"velocity_margin {velocity_margin!r} is larger than the velocity limit of joints "
                                     f"{sel[vmax < 0].tolist()}")
        keep = np.isfinite(vmax)
        if keep.any():
            g = _gamma(robot, gamma_velocity, sel, "gamma_velocity")
            out.append(JointVelocityLimits(-vmax[keep], vmax[keep], g[keep], indices=sel[keep]))
    return out


def _gamma(robot, gamma, sel: np.ndarray, name: str) -> np.ndarray:
    if gamma is None:
        acc = getattr(robot, "acceleration_limit", None)
        if acc is None or not np.isfinite(acc[sel]).all():
            return np.full(sel.size, DEFAULT_GAMMA)
        return -DEFAULT_GAMMA_FRACTION * acc[sel]
    g = real_array(gamma, name, "a number < 0 (or one per selected joint)")
    if g.ndim == 0:
        return np.full(sel.size, float(g))
    if g.shape != (sel.size,):
        raise ConfigurationError(f"{name} must be a scalar or have one value per selected joint ({sel.size}), "
                                 f"got shape {g.shape}")
    return g
