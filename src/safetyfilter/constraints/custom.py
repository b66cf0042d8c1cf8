"""A user's own smooth task-space constraint ``h(p, R) <= 0``, with finite-difference derivatives by default."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validation import positive, real_array
from ..errors import ConfigurationError
from ..rotations import rotvec_to_matrix
from .base import Constraint

_UNIT = np.eye(6)


class FunctionConstraint(Constraint):
    """Rows ``h(p, R) <= 0`` from a callable returning a scalar or an (m,) array.

    Derivatives are taken in the frame coordinates ``F(x, theta) = h(p + x, exp([theta]x) R)`` (``theta`` a
    world-frame rotation vector), so that ``hdot = G [v; w]`` with ``G = dF/d(x, theta)`` (m x 6). The
    curvature term is ``c = d^2/ds^2 F(s v, s w)`` at ``s = 0``: to second order the frame moves as
    ``p + t v + t^2 a / 2`` and ``exp([t w + t^2 alpha / 2]x) R`` (the Magnus correction is third order), so
    ``hddot = G [a; alpha] + c``.

    - ``gradient(p, R) -> (m, 6)``: analytic ``G``; default central differences with step ``eps``. Any other
      shape (e.g. the transpose (6, m)) is refused with a ``ValueError``, never reshaped; a one-row
      constraint may return (6,).
    - ``curvature(p, R, v, w) -> (m,)``: analytic ``c`` (another shape is refused; one row: also a scalar);
      default a central second difference of ``F`` along
      the twist (or of ``G`` along it, when ``gradient`` is given), with a step scaled so the pose moves by
      ``curvature_eps``.

    Finite differences cost 12-14 calls of ``h`` per step: give the analytic terms on a fast loop.

    Parameters
    ----------
    function : callable
        ``h(p, R)``: a scalar or an (m,) array for a position (3,) and a rotation matrix (3, 3).
    gamma : float or array_like
        The braking each row may count on (< 0), scalar or (m,).
    size : int, optional
        The number of rows; default: found by calling ``function`` once at ``p = 0``, ``R = I``.
    gradient, curvature : callable, optional
        The analytic ``G`` and ``c`` (see above); default: finite differences.
    eps, curvature_eps : float
        The finite-difference steps (> 0) of ``G`` and of ``c``.
    name : str
        The prefix of the rows' labels.
    labels : sequence of str, optional
        One label per row; default ``0, 1, ...`` (``h`` for one row).

    Raises
    ------
    TypeError
        ``function`` not callable.
    ValueError
        A bad ``gamma``, ``eps``, ``curvature_eps`` or label count; at a step, ``h``, ``G`` or ``c`` of
        another shape than the rows' (never reshaped).
    """

    def __init__(self, function: Callable, gamma, size: int | None = None, *, gradient: Callable | None = None,
                 curvature: Callable | None = None, eps: float = 1e-6, curvature_eps: float = 1e-4,
                 name: str = "function", labels=None):
        if not callable(function):
            raise TypeError(f"{name}: function must be callable h(p, R)")
        self.function, self.gradient, self.curvature = function, gradient, curvature
        self.eps = positive(eps, f"{name}: eps")
        self.curvature_eps = positive(curvature_eps, f"{name}: curvature_eps")
        if size is None:
            size = np.atleast_1d(real_array(function(np.zeros(3), np.eye(3)), f"{name}: function's value",
                                            "a real number or an array of them")).shape[0]
        labels = labels or ([str(i) for i in range(size)] if size > 1 else ["h"])
        super().__init__(size, gamma, 2, labels, name)

    def _h(self, p, R) -> np.ndarray:
        out = np.atleast_1d(real_array(self.function(p, R), f"{self.name}: function's value",
                                       "a real number or an array of them"))
        if out.shape != (self.size,):
            raise ConfigurationError(f"{self.name}: function returned shape {out.shape}, expected ({self.size},)")
        return out

    def _F(self, p, R, x) -> np.ndarray:
        return self._h(p + x[:3], rotvec_to_matrix(x[3:]) @ R)

    def _gradient(self, p, R) -> np.ndarray:
        """The user's ``gradient(p, R)``, of shape (rows, 6) exactly (one row: also (6,))."""
        G = real_array(self.gradient(p, R), f"{self.name}: gradient", f"real numbers of shape ({self.size}, 6)")
        if G.shape != (self.size, 6):
            if self.size == 1 and G.shape == (6,):  # one row, as a scalar function value is one row
                return G[None, :]
            # never reshaped: a transposed (6, rows) gradient reshaped to (rows, 6) scrambles the rows
            raise ConfigurationError(f"{self.name}: gradient returned shape {G.shape}, expected ({self.size}, 6): one "
                                     "row per constraint row, columns d/d[position (3), rotation vector (3)]")
        return G

    def _G(self, p, R) -> np.ndarray:
        if self.gradient is not None:
            return self._gradient(p, R)
        e = self.eps
        cols = [(self._F(p, R, e * _UNIT[j]) - self._F(p, R, -e * _UNIT[j])) / (2 * e) for j in range(6)]
        return np.stack(cols, axis=1)

    def evaluate(self, kin, h, hdot, G, c) -> None:
        """Write this step's ``h`` (from ``function``), ``G`` (``gradient`` or central differences),
        ``hdot = G [v; w]`` and ``c`` (``curvature`` or a second difference along the twist; 0 at rest).

        Parameters
        ----------
        kin : safetyfilter.systems.FrameKinematics
            The frame kinematics of this step (``position``, ``rotation``, ``twist``).
        h, hdot : numpy.ndarray
            Views (size,) to write the rows' values and rates into.
        G : numpy.ndarray
            View (size, 6) for the frame-space gradient.
        c : numpy.ndarray
            View (size,) for the curvature.

        Raises
        ------
        ValueError
            ``function``, ``gradient`` or ``curvature`` returned another shape than (size,), (size, 6) and
            (size,) (a one-row constraint: also a scalar, (6,), a scalar); arrays are never reshaped.
        """
        p, R, xi = kin.position, kin.rotation, kin.twist
        h[:] = self._h(p, R)
        G[:] = self._G(p, R)
        hdot[:] = G @ xi
        if self.curvature is not None:
            curv = np.atleast_1d(real_array(self.curvature(p, R, xi[:3], xi[3:]), f"{self.name}: curvature",
                                            f"real numbers of shape ({self.size},)"))
            if curv.shape != (self.size,):  # a scalar for many rows would be broadcast to all of them
                raise ConfigurationError(f"{self.name}: curvature returned shape {curv.shape}, expected ({self.size},)")
            c[:] = curv
            return
        speed = float(np.linalg.norm(xi))
        if speed == 0.0:
            c[:] = 0.0
            return
        s = self.curvature_eps / speed
        if self.gradient is not None:
            Gp = self._gradient(p + s * xi[:3], rotvec_to_matrix(s * xi[3:]) @ R)
            Gm = self._gradient(p - s * xi[:3], rotvec_to_matrix(-s * xi[3:]) @ R)
            c[:] = (Gp - Gm) @ xi / (2 * s)
        else:
            c[:] = (self._F(p, R, s * xi) - 2 * h + self._F(p, R, -s * xi)) / (s * s)
