"""Stacking constraint rows into the arrays of the pseudo input ``z = A u + b`` (seed eqs. (8)-(9))."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .._fixed import FixedParameters
from .._validation import as_violation_tol, strict_keywords
from ..errors import ConfigurationError
from ..systems.base import FrameKinematics
from .base import Constraint


@dataclass(eq=False)
class Rows:
    """Preallocated row arrays, overwritten by every :meth:`~safetyfilter.ConstraintSet.evaluate`.

    ``h``, ``hdot`` (m,); ``A`` (m, nu) and ``b`` (m,) of ``z = A u + b``. ``G`` and ``c`` are the frame-space
    gradient and curvature of the task rows (views of ``A`` and ``b`` when the Jacobian is the identity).
    Built by :meth:`~safetyfilter.ConstraintSet.allocate`, not by hand.

    Parameters
    ----------
    h : numpy.ndarray
        (m,): the rows' values.
    hdot : numpy.ndarray
        (m,): the rows' rates.
    A : numpy.ndarray
        (m, nu): the input matrix of ``z = A u + b``.
    b : numpy.ndarray
        (m,): the offset of ``z = A u + b``.
    G : numpy.ndarray
        (m_task, 6): the task rows' frame-space gradient.
    c : numpy.ndarray
        (m_task,): the task rows' curvature term.
    identity_jacobian : bool
        Whether ``G`` and ``c`` are views of ``A`` and ``b`` (a Cartesian system with 6 inputs).
    jobs : list
        Each constraint with its views, in row order (what :meth:`~safetyfilter.ConstraintSet.evaluate`
        iterates over).
    A_task : numpy.ndarray
        View of the task rows of ``A``.
    b_task : numpy.ndarray
        View of the task rows of ``b``.
    """

    h: np.ndarray
    hdot: np.ndarray
    A: np.ndarray
    b: np.ndarray
    G: np.ndarray
    c: np.ndarray
    identity_jacobian: bool
    jobs: list = field(default_factory=list)
    A_task: np.ndarray | None = None
    b_task: np.ndarray | None = None


@strict_keywords
class ConstraintSet(FixedParameters):
    """An ordered collection of constraints, evaluated into stacked arrays in one pass.

    Task-space constraints come first, then joint-space ones (each group in the order given); ``labels``,
    ``gamma`` and ``relative_degree`` follow that row order and :meth:`rows_of` finds a constraint's rows.
    The pass loops over *constraints*, never over rows: each constraint fills its block with array
    operations, and the task rows are mapped to the input space by one product with the Jacobian.

    The attributes are fixed at construction, as a constraint's parameters (:class:`~safetyfilter.Constraint`):
    ``gamma`` and ``relative_degree`` are read-only arrays, the constraint lists are tuples, and rebinding an
    attribute raises a :class:`~safetyfilter.ConfigurationError`.

    Parameters
    ----------
    constraints : iterable of safetyfilter.Constraint
        The constraints, each object at most once.

    Attributes
    ----------
    constraints : tuple of safetyfilter.Constraint
        The constraints in row order (task-space first).
    task : tuple of safetyfilter.Constraint
        The task-space constraints.
    joint : tuple of safetyfilter.Constraint
        The joint-space constraints.
    size : int
        Total number of rows ``m``.
    task_size : int
        Number of task-space rows (the first ``task_size`` rows).
    labels : tuple of str
        (m,): the row labels.
    gamma : numpy.ndarray
        (m,): the rows' braking.
    relative_degree : numpy.ndarray
        (m,) int: the rows' relative degree.
    violation_tol : numpy.ndarray
        (m,): each row's violation tolerance (:attr:`Constraint.violation_tol`, read when the set is built), in
        the row's unit: ``h`` above it is outside the set.

    Raises
    ------
    TypeError
        An element that is not a :class:`~safetyfilter.Constraint`.
    ValueError
        No constraint, two constraints with one name (names label the rows), or a constraint whose
        ``violation_tol`` is not finite and >= 0 (a scalar or one per row).
    """

    _parameters = ("constraints", "task", "joint", "size", "task_size", "labels", "gamma", "relative_degree")

    def __init__(self, constraints: Iterable[Constraint]):
        if isinstance(constraints, Constraint):
            constraints = [constraints]
        constraints = list(constraints)
        if not constraints:
            raise ConfigurationError("ConstraintSet needs at least one constraint")
        for con in constraints:
            if not isinstance(con, Constraint):
                raise TypeError(f"ConstraintSet takes Constraint objects, got {type(con).__name__}")
        names = [con.name for con in constraints]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigurationError(f"constraint names must be unique (they label the rows); repeated: {dup}; "
                                     "pass name=... to tell them apart")
        self.task = tuple(con for con in constraints if con.space == "task")
        self.joint = tuple(con for con in constraints if con.space == "joint")
        self.constraints = self.task + self.joint
        self.size = sum(con.size for con in self.constraints)
        self.task_size = sum(con.size for con in self.task)
        self.labels = tuple(lab for con in self.constraints for lab in con.labels)
        if len(set(self.labels)) != len(self.labels):  # (names with dots can compose one label twice)
            seen: set = set()
            twice = sorted({lab for lab in self.labels if lab in seen or seen.add(lab)})
            raise ConfigurationError(f"row labels must be unique (they name the rows in statuses and results); "
                                     f"given twice: {twice[:5]}{' ...' if len(twice) > 5 else ''}: rename a "
                                     "constraint or an obstacle")
        self.gamma = np.concatenate([con.gamma for con in self.constraints])
        self.relative_degree = np.concatenate([con.relative_degree for con in self.constraints])
        self.violation_tol = np.concatenate([as_violation_tol(con.violation_tol, f"{con.name}: violation_tol",
                                                              con.size) for con in self.constraints])
        self._index_rows()

    def _index_rows(self) -> None:
        # keyed by identity (constraints need not be hashable); ids change in a copy, so __setstate__ re-keys
        object.__setattr__(self, "_slices", {})
        start = 0
        for con in self.constraints:
            self._slices[id(con)] = slice(start, start + con.size)
            start += con.size

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_slices"]
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)  # the parameter arrays read-only again
        self._index_rows()

    def __len__(self) -> int:
        return self.size

    def __iter__(self):
        return iter(self.constraints)

    def __repr__(self) -> str:
        return f"ConstraintSet({self.constraints!r}, rows={self.size})"

    def rows_of(self, constraint: Constraint) -> slice:
        """The slice of the stacked rows that belongs to ``constraint``.

        Parameters
        ----------
        constraint : safetyfilter.Constraint
            A constraint of this set (the object itself).

        Returns
        -------
        slice

        Raises
        ------
        KeyError
            ``constraint`` is not in this set.
        """
        try:
            return self._slices[id(constraint)]
        except KeyError:
            raise KeyError(f"{constraint!r} is not in this set") from None

    def allocate(self, input_dim: int, identity_jacobian: bool = False, h: np.ndarray | None = None,
                 hdot: np.ndarray | None = None, only: Iterable[Constraint] | None = None) -> Rows:
        """Buffers for :meth:`evaluate`, with each constraint's views taken once; ``h`` and ``hdot`` may be
        given (float64 arrays of shape (m,), e.g. views of a caller's block) to be written in place. With
        ``only``, :meth:`evaluate` fills the rows of those constraints (of this set) and leaves the others as
        allocated (zeros).

        Parameters
        ----------
        input_dim : int
            The system's number of inputs.
        identity_jacobian : bool
            Whether the system's Jacobian is the identity (the Cartesian system: ``A = G``).
        h, hdot : numpy.ndarray, optional
            Float64 arrays (m,) to write ``h`` and ``hdot`` into.
        only : iterable of safetyfilter.Constraint, optional
            The constraints to evaluate (default: all).

        Returns
        -------
        safetyfilter.constraints.Rows

        Raises
        ------
        ValueError
            ``h`` or ``hdot`` not float64 arrays of shape (m,); joint rows that do not fit ``input_dim``.
        """
        m, mt = self.size, self.task_size
        A, b = np.zeros((m, input_dim)), np.zeros(m)
        h = np.zeros(m) if h is None else h
        hdot = np.zeros(m) if hdot is None else hdot
        for arr, name in ((h, "h"), (hdot, "hdot")):
            if not isinstance(arr, np.ndarray) or arr.shape != (m,) or arr.dtype != np.float64:
                raise ConfigurationError(f"{name} must be a float64 array of shape ({m},)")
        share = identity_jacobian and input_dim == 6
        G = A[:mt] if share else np.zeros((mt, 6))
        c = b[:mt] if share else np.zeros(mt)
        rows = Rows(h, hdot, A, b, G, c, share, A_task=A[:mt], b_task=b[:mt])
        chosen = None if only is None else {id(con) for con in only}
        # task rows write the frame-space G and c; joint rows write A and b directly
        for group, X, y in ((self.task, G, c), (self.joint, A, b)):
            for con in group:
                if chosen is not None and id(con) not in chosen:
                    continue
                sl = self.rows_of(con)
                job = (con, rows.h[sl], rows.hdot[sl], X[sl], y[sl])
                con.prepare(job[3], job[4])
                rows.jobs.append(job)
        return rows

    def evaluate(self, kin: FrameKinematics, rows: Rows, inputs: bool = True) -> Rows:
        """Fill ``rows`` (from :meth:`allocate`) at the kinematics ``kin``.

        Parameters
        ----------
        kin : safetyfilter.systems.FrameKinematics
            The frame kinematics of this step.
        rows : safetyfilter.constraints.Rows
            The buffers from :meth:`allocate`.
        inputs : bool
            Map the task rows to the input space (``A = G J``, ``b = G drift + c``); ``False``: only each
            constraint's own ``h``, ``hdot``, ``G``, ``c`` (a pose without a Jacobian).

        Returns
        -------
        safetyfilter.constraints.Rows
            ``rows``, filled.
        """
        for con, h, hdot, X, y in rows.jobs:
            con.evaluate(kin, h, hdot, X, y)
        return self._to_inputs(kin, rows) if inputs else rows

    def _to_inputs(self, kin: FrameKinematics, rows: Rows) -> Rows:
        """Map the task rows' ``G``, ``c`` to ``A``, ``b`` (after every constraint has written its rows)."""
        if self.task_size and not rows.identity_jacobian:
            # one product maps every task row to the input space: A = G J, b = G drift + c
            np.matmul(rows.G, kin.jacobian, out=rows.A_task)
            if kin.drift is None:
                rows.b_task[:] = rows.c
            else:
                np.matmul(rows.G, kin.drift, out=rows.b_task)
                rows.b_task += rows.c
        return rows

    def evaluate_state(self, system, state) -> Rows:
        """Allocate and evaluate in one call (convenient; allocates, so not for the control loop).

        Parameters
        ----------
        system : safetyfilter.CartesianSystem or safetyfilter.Manipulator
            The system whose kinematics the rows read.
        state : safetyfilter.CartesianState or safetyfilter.JointState
            The state to evaluate at.

        Returns
        -------
        safetyfilter.constraints.Rows
            New buffers, filled.
        """
        rows = self.allocate(system.input_dim, system.identity_jacobian)
        return self.evaluate(system.kinematics(state), rows)
