"""The constraint interface: rows ``h_i(x) <= 0``, each with a relative degree and its own ``gamma < 0``."""

from __future__ import annotations

import numpy as np

from .._fixed import FixedParameters
from .._validation import as_gamma, as_poses, as_violation_tol, strict_keywords
from ..errors import ConfigurationError
from ..problem import VIOLATION_TOL
from ..rotations import quat_to_matrix
from ..systems.base import FrameKinematics


@strict_keywords
class Constraint(FixedParameters):
    """A block of constraint rows ``h(x) <= 0`` (the seed paper's equation (3)).

    A *task-space* constraint (``space == "task"``) is a function ``h(p, R)`` of the controlled frame's pose.
    Its :meth:`evaluate` writes, per row, ``h``, ``hdot``, the frame-space gradient ``G`` (``hdot = G [v; w]``)
    and the curvature term ``c = (d/dt G) [v; w]``; the :class:`ConstraintSet` maps ``G`` and ``c`` to the
    pseudo-input terms ``A = G J`` and ``b = G drift + c`` once for all rows. A *joint-space* constraint
    (``space == "joint"``) writes ``A`` and ``b`` in input space directly.

    Every row carries its own ``gamma < 0``: the braking (rate of ``hdot``) it may count on, seed eq. (6); with
    input bounds it must be braking the bounds can deliver (see :mod:`safetyfilter.braking`).
    :meth:`prepare` writes, once at allocation, the parts of ``G`` and ``c`` that never change (all of them for
    linear rows), so that :meth:`evaluate` skips them on every step.

    **Parameters are fixed at construction** (every filter built on a constraint compiled them): each parameter
    array (``gamma``, ``relative_degree`` and a subclass's own, e.g. a box's ``lower``/``upper``) is a read-only
    copy, so an in-place write such as ``box.upper[0] = 0.6`` raises numpy's ``ValueError`` at once, and
    rebinding or deleting a parameter attribute (``box.upper = ...``) raises a
    :class:`~safetyfilter.ConfigurationError`: build a new constraint. Copies and pickles keep them read-only.

    Parameters
    ----------
    size : int
        Number of rows.
    gamma : float or array_like
        The rows' braking ``gamma < 0``: a scalar for every row or one finite value per row (size,).
    relative_degree : int or array_like
        1 or 2, for every row or per row (size,).
    labels : iterable of str
        One label per row; the row's label is ``"<name>.<label>"``.
    name : str
        The constraint's name (unique within a :class:`ConstraintSet`).
    violation_tol : float or array_like, optional
        How far past its boundary a row may be and still count as inside (see the attribute); default the class
        attribute, 1e-9 in the row's unit.

    Attributes
    ----------
    size : int
        Number of rows.
    name : str
        The constraint's name.
    gamma : numpy.ndarray
        (size,): the rows' braking, every entry < 0.
    relative_degree : numpy.ndarray
        (size,) int: 1 or 2 per row.
    labels : tuple of str
        (size,): ``"<name>.<label>"`` per row.
    space : str
        ``"task"`` (rows of the frame pose) or ``"joint"`` (rows of the joint state).
    violation_tol : float or numpy.ndarray
        The rows' violation tolerance, in each row's unit: a scalar for every row or one finite value >= 0 per
        row (size,). A row with ``h`` above it is outside the set (status ``recovering``; the harness's
        ``violation_time`` and overshoot count it); at or below it, ``h`` is round-off of a state on the
        boundary. Default ``safetyfilter.laws.VIOLATION_TOL``, 1e-9: m for position rows, rad for the cone
        and revolute joint position rows, rad/s for joint velocity rows (relative degree 1: ``h`` is a
        velocity). Give it at construction (``CartesianBox(..., violation_tol=1e-6)``; every built-in row takes
        it): like ``gamma`` it is fixed from then on (the filters built on the row read it once).

    Raises
    ------
    ValueError
        ``gamma`` not a scalar or of shape (size,), not finite, or not < 0; a ``relative_degree`` other than
        1 or 2, or of a shape that does not broadcast to (size,); a number of labels other than ``size``; a
        ``violation_tol`` that is not finite and >= 0, or not a scalar or of shape (size,).
    """

    space = "task"
    _parameters = ("size", "name", "gamma", "relative_degree", "labels", "violation_tol")

    violation_tol = VIOLATION_TOL
    """``h`` above this, in the row's unit, is outside the set (a scalar or one value per row; see the class
    docstring). Default 1e-9 (m, rad, or rad/s on joint velocity rows)."""
    constant_gradient = False
    """True if the rows' ``G`` and ``c`` (``A`` and ``b`` for joint rows) never depend on the state and
    :meth:`prepare` writes them: then the filter checks each row's ``gamma`` against the input bounds once, at
    construction (on the Cartesian system, ``A = G``; a manipulator's task rows still vary with ``J(q)``)."""

    def __init__(self, size: int, gamma, relative_degree, labels, name: str, violation_tol=None):
        self.size = int(size)
        self.name = str(name)
        self.gamma = as_gamma(gamma, f"{name}: gamma", self.size)
        rd = np.broadcast_to(np.asarray(relative_degree, dtype=int), (self.size,)).copy()
        if not np.isin(rd, (1, 2)).all():
            raise ConfigurationError(f"{name}: relative_degree must be 1 or 2, got {rd.tolist()}")
        self.relative_degree = rd
        self.labels = tuple(f"{self.name}.{lab}" for lab in labels)
        if len(self.labels) != self.size:
            raise ConfigurationError(f"{name}: {len(self.labels)} labels for {self.size} rows")
        # set here, fixed from now on (a filter reads it when built): the class default or the value given
        self.violation_tol = (type(self).violation_tol if violation_tol is None else
                              as_violation_tol(violation_tol, f"{name}: violation_tol", self.size))

    def evaluate(self, kin: FrameKinematics, h: np.ndarray, hdot: np.ndarray, G: np.ndarray,
                 c: np.ndarray) -> None:
        """Write the rows' ``h``, ``hdot``, gradient ``G`` and curvature ``c`` into the given views.

        Parameters
        ----------
        kin : safetyfilter.systems.FrameKinematics
            The frame kinematics of this step.
        h, hdot : numpy.ndarray
            Views (size,) to write the rows' values and rates into.
        G : numpy.ndarray
            View (size, 6) for the gradient (joint rows: ``A``, (size, nu)).
        c : numpy.ndarray
            View (size,) for the curvature (joint rows: ``b``).

        Raises
        ------
        NotImplementedError
            On the base class: every constraint implements it.
        """
        raise NotImplementedError

    def prepare(self, G: np.ndarray, c: np.ndarray) -> None:
        """Write the constant parts of ``G`` and ``c`` once (buffers start at zero).

        Parameters
        ----------
        G, c : numpy.ndarray
            The constraint's views of the gradient and curvature buffers (joint rows: of ``A`` and ``b``).

        Raises
        ------
        ValueError
            Joint rows whose joint indices do not fit the system's number of inputs (the joint-limit
            constraints check this here, where the input size is first known).
        """

    def value(self, position, rotation) -> np.ndarray:
        """``h`` at a pose (for plotting and tests; not on the hot path).

        Parameters
        ----------
        position : array_like
            The frame position (3,).
        rotation : array_like
            The frame rotation matrix (3, 3).

        Returns
        -------
        numpy.ndarray
            ``h`` (size,).
        """
        kin = FrameKinematics(position=np.asarray(position, dtype=float), rotation=np.asarray(rotation, dtype=float))
        h, hdot = np.empty(self.size), np.empty(self.size)
        G, c = np.zeros((self.size, 6)), np.zeros(self.size)
        self.prepare(G, c)
        self.evaluate(kin, h, hdot, G, c)
        return h

    def values_along(self, positions, quaternions) -> np.ndarray:
        """``h`` at every pose of a trajectory (after a run, e.g. on the tracking robot's recorded poses).

        This default calls :meth:`value` once per pose; the rows the library defines on the Cartesian system
        override it with a few array operations over all poses.

        Parameters
        ----------
        positions : numpy.ndarray
            Frame positions, shape (N, 3).
        quaternions : numpy.ndarray
            Frame orientations as unit quaternions ``(w, x, y, z)``, shape (N, 4).

        Returns
        -------
        numpy.ndarray
            ``h``, shape (N, size): row ``k`` is :meth:`value` at pose ``k``.

        Raises
        ------
        ValueError
            ``positions`` or ``quaternions`` of the wrong shape, of different lengths, or not finite; a
            joint-space constraint (its rows need the joint state, not a frame pose).
        """
        P, Q = as_poses(positions, quaternions)
        if self.space != "task":
            raise ConfigurationError(f"{self.name}: joint-space rows need the joint state; evaluate them with the "
                                     "system's kinematics")
        out = np.empty((P.shape[0], self.size))
        for k in range(P.shape[0]):
            out[k] = self.value(P[k], quat_to_matrix(Q[k]))
        return out

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, rows={self.size})"
