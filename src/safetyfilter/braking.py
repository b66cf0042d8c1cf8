"""Braking within the actuator's reach: what the input bounds let each row's pseudo input do.

Every row counts on braking at its ``gamma`` (its pseudo input ``z_i = A_i u + b_i`` may be driven down to
``gamma_i``). With input bounds ``u_min <= u <= u_max`` (a QP backend's) the most negative pseudo input a
row can reach is

    z_min_i = min over u_min <= u <= u_max of A_i u + b_i = b_i + sum_j min(A_ij u_min_j, A_ij u_max_j)

(a box: each input independently at the end that lowers ``z_i``; ``A_ij = 0`` contributes 0 whatever the
bound, an infinite bound on the side ``A_ij`` needs gives ``-inf``: unlimited braking). A row whose
``gamma_i < z_min_i`` promises braking the actuator cannot deliver: the laws place the row's activation too
late and the robot leaves the set.

- Rows whose ``A_i``, ``b_i`` do not depend on the state
  (:attr:`~safetyfilter.Constraint.constant_gradient`: half-spaces and boxes on the Cartesian system, joint
  position and velocity limits on a manipulator) are checked once, at construction
  (:func:`check_constant_rows`, called by :class:`~safetyfilter.SafetyFilter` unless ``check_braking=False``).
- **Moving geometry.** A row's pseudo input is the *relative* acceleration: for ``h = S p - d(t)``,
  ``z = S a - d_acceleration``, for a sphere ``z = n . (a - c'') + curvature``; so ``b`` holds the geometry's
  acceleration and ``z_min`` is the strongest relative braking: a geometry accelerating towards the robot
  leaves less of the bounds for ``gamma``. The construction check uses the acceleration given then; an
  ``update()`` of a half-space's or box's motion is checked again on the next step of every filter built on
  it (``moving_rows_short``): while a row is short, every step's ``FilterResult.detail`` says so, whatever
  its status. A sphere's ``z_min`` depends on the state anyway (as below).
- Other rows (spheres, the orientation cone, every task row of a manipulator) have a ``z_min`` that changes
  with the state: :func:`~safetyfilter.braking_capacity` reports it at a state (off the control loop), and a
  filter step whose backend could not meet its rows names, in ``FilterResult.detail``, the rows whose bound
  was out of reach (:func:`unreachable_rows`, evaluated only on such steps).

This is a per-row bound: rows that are each within reach may still conflict (a command cannot lower two rows
at once); the QP reports that as infeasible (``relaxed``/``fallback``) and the detail says no single row
was out of reach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._validation import strict_keywords
from .constraints.set import ConstraintSet
from .errors import ConfigurationError

if TYPE_CHECKING:  # pragma: no cover
    from .filter import SafetyFilter

REACH_TOLERANCE = 1e-9
"""A bound is out of reach when ``z_min_i > zhat_i + REACH_TOLERANCE * (1 + |zhat_i|)``: above round-off."""


def min_pseudo_input(A: np.ndarray, b: np.ndarray, u_min: np.ndarray | None, u_max: np.ndarray | None,
                     out: np.ndarray | None = None) -> np.ndarray:
    """The most negative pseudo input ``z_min_i = min_u A_i u + b_i`` over ``u_min <= u <= u_max``, per row.

    Parameters
    ----------
    A : array
        (m, nu): the rows' input matrix of ``z = A u + b``.
    b : array
        (m,): their offset (drift and curvature terms).
    u_min, u_max : array or None
        (nu,) input bounds (``-inf``/``+inf`` entries: unbounded; ``None``: no bound on that side).
    out : array, optional
        (m,), written in place and returned.

    Returns
    -------
    array
        (m,): ``b_i + sum_j min(A_ij u_min_j, A_ij u_max_j)``; ``-inf`` where an input the row depends on is unbounded
        on the side that lowers it; ``b_i`` on a row with ``A_i = 0`` (no input moves it).

    Raises
    ------
    ValueError
        If the shapes do not match.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim != 2 or b.shape != (A.shape[0],):
        raise ValueError(f"A must be (m, nu) and b (m,), got A {A.shape} and b {b.shape}")
    nu = A.shape[1]
    lo = np.full(nu, -np.inf) if u_min is None else np.asarray(u_min, dtype=float)
    hi = np.full(nu, np.inf) if u_max is None else np.asarray(u_max, dtype=float)
    if lo.shape != (nu,) or hi.shape != (nu,):
        raise ValueError(f"u_min and u_max must have shape ({nu},) (the input size), got {lo.shape} and {hi.shape}")
    # the end of [u_min_j, u_max_j] that lowers z_i: u_min_j where A_ij > 0, u_max_j where A_ij < 0
    end = np.where(A > 0, lo, hi)
    with np.errstate(invalid="ignore"):  # 0 * inf: the row does not depend on that input
        terms = np.where(A != 0, A * end, 0.0)
    out = np.empty(A.shape[0]) if out is None else out
    np.add(b, terms.sum(axis=1), out=out)
    return out


def unreachable_rows(A: np.ndarray, b: np.ndarray, zhat: np.ndarray, u_min: np.ndarray | None,
                     u_max: np.ndarray | None, tol: float = REACH_TOLERANCE) -> np.ndarray:
    """The rows whose bound ``z_i <= zhat_i`` no command within the bounds can meet (vectorized, no row loop).

    Parameters
    ----------
    A, b : array
        (m, nu) and (m,): this step's ``z = A u + b``.
    zhat : array
        (m,): the law's bounds (``+inf`` on rows without one: never out of reach).
    u_min, u_max : array or None
        (nu,): the input bounds.
    tol : float
        Relative tolerance, ``REACH_TOLERANCE`` (1e-9) by default.

    Returns
    -------
    array
        (m,) bool: ``min_u A_i u + b_i > zhat_i + tol (1 + |zhat_i|)``.
    """
    zmin = min_pseudo_input(A, b, u_min, u_max)
    zhat = np.asarray(zhat, dtype=float)
    with np.errstate(invalid="ignore"):  # inf - inf on rows without a bound compares False
        return zmin > zhat + tol * (1.0 + np.abs(zhat))


def out_of_reach_detail(labels, A, b, zhat, u_min, u_max, *, report_none: bool = True) -> str | None:
    """The sentence a filter step appends to its ``detail`` when its backend could not meet the rows.

    ``None`` without input bounds (then every bound is reachable); otherwise it names the rows out of reach
    with their bound and the strongest braking the bounds allow, or (``report_none``) says that no row alone
    is out of reach (then the rows conflict, or the solver failed), else ``None``.

    Parameters
    ----------
    labels : sequence of str
        The rows' labels (m,).
    A, b : numpy.ndarray
        The rows' ``z = A u + b`` terms, (m, nu) and (m,).
    zhat : numpy.ndarray
        The rows' bounds (m,) (``+inf``: none).
    u_min, u_max : numpy.ndarray or None
        The input bounds (nu,).
    report_none : bool
        Say so when no row alone is out of reach (else ``None``).

    Returns
    -------
    str or None
    """
    if u_min is None and u_max is None:
        return None
    bad = unreachable_rows(A, b, zhat, u_min, u_max)
    idx = bad.nonzero()[0]
    if idx.size == 0:
        return "no row's upper bound is out of the input bounds' reach alone" if report_none else None
    zmin = min_pseudo_input(A[idx], b[idx], u_min, u_max)
    rows = ", ".join(f"{labels[i]} (bound {zhat[i]:.4g}, reachable {z:.4g})"
                     for i, z in zip(idx.tolist(), zmin.tolist(), strict=True))
    return f"cannot brake rows [{rows}] within the input bounds"


def constant_rows(constraints: ConstraintSet, identity_jacobian: bool) -> np.ndarray:
    """Mask (m,) of the rows whose ``A_i``, ``b_i`` are constant in input space: rows of constraints that declare
    :attr:`~safetyfilter.Constraint.constant_gradient`, task rows only on a system with ``J = I`` and no drift
    (the Cartesian system; a manipulator's task rows go through ``J(q)``).

    Parameters
    ----------
    constraints : safetyfilter.ConstraintSet
    identity_jacobian : bool
        Whether the system's Jacobian is the identity without drift.

    Returns
    -------
    numpy.ndarray
        Boolean mask (m,).
    """
    mask = np.zeros(constraints.size, bool)
    for con in constraints:
        if con.constant_gradient and (con.space == "joint" or identity_jacobian):
            mask[constraints.rows_of(con)] = True
    return mask


def check_constant_rows(constraints: ConstraintSet, A: np.ndarray, b: np.ndarray, identity_jacobian: bool,
                        u_min: np.ndarray | None, u_max: np.ndarray | None) -> None:
    """Refuse a constant row whose ``gamma`` is beyond the braking the input bounds deliver.

    Parameters
    ----------
    constraints : ~safetyfilter.ConstraintSet
        The rows (their ``gamma``, labels and declared ``constant_gradient``).
    A, b : array
        (m, nu) and (m,): the rows' ``z = A u + b`` as written by the constraints' ``prepare`` (exact for the
        constant rows).
    identity_jacobian : bool
        Whether the system maps task rows to inputs by ``J = I`` with no drift (then constant task rows are
        constant in input space).
    u_min, u_max : array or None
        (nu,): the backend's input bounds (``None`` for both: nothing to check).

    Raises
    ------
    ValueError
        Naming every constant row with ``gamma_i < min_u A_i u + b_i``, its ``gamma`` and that minimum.
    """
    if u_min is None and u_max is None:
        return
    mask = constant_rows(constraints, identity_jacobian)
    if not mask.any():
        return
    idx = mask.nonzero()[0]
    zmin = min_pseudo_input(A[idx], b[idx], u_min, u_max)
    gamma = constraints.gamma[idx]
    bad = gamma < zmin
    if not bad.any():
        return
    rows = "; ".join(f"{constraints.labels[i]}: gamma = {g:g}, the bounds allow braking down to {z:.6g}"
                     for i, g, z in zip(idx[bad].tolist(), gamma[bad].tolist(), zmin[bad].tolist(), strict=True))
    raise ConfigurationError(
        f"gamma beyond the input bounds' reach on {int(bad.sum())} row(s): {rows}. A row may count only on "
        "braking the bounds can deliver (the most negative A u + b over u_min <= u <= u_max): give those rows a "
        "gamma >= that value or widen the bounds; SafetyFilter(..., check_braking=False) accepts it knowingly "
        "(the robot may then leave the set, with steps reported relaxed or fallback)")


def moving_rows_short(constraints: ConstraintSet, A: np.ndarray, u_min: np.ndarray | None,
                      u_max: np.ndarray | None, watched) -> str | None:
    """After an ``update()`` of moving linear rows (constant ``A``; ``b = -d_acceleration`` changes with the
    geometry's acceleration): the sentence naming the rows whose ``gamma`` the input bounds can no longer
    deliver relative to the geometry, or ``None`` if every one is within reach.

    Parameters
    ----------
    constraints : ~safetyfilter.ConstraintSet
    A : numpy.ndarray
        (m, nu): the rows' constant input matrix (the filter's).
    u_min, u_max : numpy.ndarray or None
        (nu,): the input bounds.
    watched : iterable of safetyfilter.constraints.cartesian.LinearPositionConstraint
        The linear constraints of the set, whose live ``d_acceleration`` is read.

    Returns
    -------
    str or None
    """
    parts = []
    for con in watched:
        sl = constraints.rows_of(con)
        zmin = min_pseudo_input(A[sl], 0.0 - con.d_acceleration, u_min, u_max)
        bad = con.gamma < zmin
        for i in np.flatnonzero(bad).tolist():
            parts.append(f"{con.labels[i]}: gamma = {con.gamma[i]:g}, the bounds brake down to {zmin[i]:.6g} relative "
                         f"to the geometry (which accelerates towards the robot at {-con.d_acceleration[i]:.6g} m/s^2 "
                         "along the row)")
    if not parts:
        return None
    return (f"gamma beyond the input bounds' reach with the geometry's acceleration on {len(parts)} row(s) "
            f"[{'; '.join(parts)}]: the law may activate them too late and the robot leave the set")


@dataclass(eq=False)
class BrakingCapacity:
    """Per row, at one state: the strongest braking the input bounds deliver, against the row's ``gamma``.

    ``capacity`` (m,): ``min_u A_i u + b_i`` over the input bounds (``-inf``: unbounded); ``gamma`` (m,) the
    rows' promise; ``labels`` (m,); ``short`` (m,) bool: ``capacity > gamma``, the bounds cannot brake the
    row at its ``gamma`` at this state; ``constant`` (m,) bool: rows checked once at construction (their
    capacity is the same at every state).

    Attributes
    ----------
    capacity : numpy.ndarray
        (m,): ``min_u A_i u + b_i`` over the input bounds (``-inf``: unbounded braking).
    gamma : numpy.ndarray
        (m,): each row's braking promise.
    labels : tuple of str
        (m,): the row labels.
    short : numpy.ndarray
        (m,) bool: ``capacity > gamma``: the bounds cannot brake the row at its ``gamma`` at this state.
    constant : numpy.ndarray
        (m,) bool: rows whose capacity does not depend on the state (checked once at construction).
    """

    capacity: np.ndarray
    gamma: np.ndarray
    labels: tuple[str, ...]
    short: np.ndarray
    constant: np.ndarray

    def margin(self) -> np.ndarray:
        """``gamma - capacity`` (m,): how much stronger than promised the bounds can brake (< 0: short).

        Returns
        -------
        numpy.ndarray
        """
        return self.gamma - self.capacity


@strict_keywords
def braking_capacity(filt: SafetyFilter, state) -> BrakingCapacity:
    """The braking each row of ``filt`` can get within its backend's input bounds at ``state``.

    Evaluates the rows at ``state`` (allocates: a diagnostic, not for the control loop) and returns, per row,
    ``capacity_i = b_i + sum_j min(A_ij u_min_j, A_ij u_max_j)``, the most negative pseudo input
    ``z_i = A_i u + b_i`` reachable with ``u_min <= u <= u_max``; on a manipulator ``A = G J(q)`` and
    ``b = G Jdot qd + c``, so the capacity of a task row depends on the configuration and the velocity.

    Parameters
    ----------
    filt : ~safetyfilter.SafetyFilter
        The filter (its constraints, system and backend's bounds; a backend without bounds, e.g. the analytic
        one, gives ``-inf`` on every row that an input moves).
    state
        A state of the filter's system.

    Returns
    -------
    ~safetyfilter.BrakingCapacity

    Raises
    ------
    TypeError, ValueError
        If the state does not suit the system.
    """
    system, cons = filt.system, filt.constraints
    system.validate_state(state)
    rows = cons.evaluate_state(system, state)
    u_min, u_max = filt.input_bounds
    cap = min_pseudo_input(rows.A, rows.b, u_min, u_max)
    gamma = cons.gamma.copy()
    return BrakingCapacity(cap, gamma, cons.labels, cap > gamma, constant_rows(cons, rows.identity_jacobian))
