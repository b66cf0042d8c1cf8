"""A user's own smooth task-space constraint ``h(p, R) <= 0``, with finite-difference derivatives by default."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validation import positive, strict_keywords, user_array
from ..errors import ConfigurationError
from ..rotations import rotvec_to_matrix
from ..systems.base import FrameKinematics
from .base import Constraint

_UNIT = np.eye(6)
GRADIENT_RTOL = 1e-3
"""Default relative tolerance of :func:`~safetyfilter.check_gradient`."""
GRADIENT_ATOL = 1e-6
"""Default absolute tolerance of :func:`~safetyfilter.check_gradient` (on the curvature: times ``max(1, |xi|)^2``,
``xi`` the twist)."""


@strict_keywords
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

    What the three functions return must be real numbers: an int or float array (any precision) or a Python or
    numpy number. A string (also one that reads as a number, ``"0.1"``), bytes, ``None``, a masked array, an
    object, bool or complex array is refused with a :class:`~safetyfilter.ConfigurationError` naming the
    function and what it returned, never converted (a masked array would lose its mask).

    The three functions receive read-only views of the pose (``p``, ``R``, and ``v``, ``w``): the caller's state
    is never written. A function that writes into its arguments raises ``ValueError`` (``assignment destination
    is read-only``); in a :class:`~safetyfilter.SafetyFilter` that step is a ``fallback`` naming the constraint.

    ``check_gradient=True`` compares ``gradient`` and ``curvature`` (those given) with central finite
    differences of ``function`` (see :func:`~safetyfilter.check_gradient`): at construction if ``check_state``
    is given, else at the first evaluation, and then again at every evaluation until a check has passed that
    compared a curvature that is not ~0 (more than 10 times its tolerance on some row; with no ``curvature`` to
    check, the first pass ends it): at rest, or moving where the true curvature vanishes, a wrong curvature would
    pass unseen. A mismatch raises a :class:`~safetyfilter.ConfigurationError` naming the row; in a
    :class:`~safetyfilter.SafetyFilter` a row that raises gives the step status ``fallback`` (see there), so a
    wrong gradient, or a wrong curvature where it matters, gives no ``ok`` step.

    Finite differences cost 12-14 calls of ``h`` per step: give the analytic terms on a fast loop. The
    documentation's page "Your own constraint" (``docs/own-constraint.md``) works one example through: a
    keep-in cylinder with its analytic gradient and curvature, checked against finite differences, in a
    filter.

    The parameters are fixed at construction (see :class:`~safetyfilter.Constraint`).

    Parameters
    ----------
    function : callable
        ``h(p, R)``: a scalar or an (m,) array for a position (3,) and a rotation matrix (3, 3).
    gamma : float or array_like
        The braking each row may count on (< 0), scalar or (m,).
    size : int, optional
        The number of rows; default: found by calling ``function`` once at ``p = 0``, ``R = I`` (a function that
        raises there is a :class:`~safetyfilter.ConfigurationError` naming it and the exception: give ``size``).
    gradient : callable, optional
        ``gradient(p, R)``: the analytic ``G``, an (m, 6) array (one row: also (6,)), columns ``d/d`` of the
        position (3) and of the world-frame rotation vector (3); default: central differences of ``h``.
    curvature : callable, optional
        ``curvature(p, R, v, w)``: the analytic ``c``, an (m,) array (one row: also a scalar), the second
        derivative of ``F`` along the twist ``(v, w)``; default: a second difference.
    eps, curvature_eps : float
        The finite-difference steps (> 0) of ``G`` and of ``c``.
    name : str
        The prefix of the rows' labels.
    labels : sequence of str, optional
        One label per row; default ``0, 1, ...`` (``h`` for one row).
    check_gradient : bool
        Compare ``gradient`` and ``curvature`` with finite differences (needs ``gradient``).
    check_state : safetyfilter.CartesianState or safetyfilter.systems.FrameKinematics, optional
        With ``check_gradient``: check at construction, at this state.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the function's unit, a
        scalar or (m,), finite and >= 0 (:attr:`Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    TypeError
        ``function`` not callable.
    ValueError
        A bad ``gamma``, ``eps``, ``curvature_eps``, ``violation_tol`` or label count; without ``size``, a
        ``function`` that raises or returns no real numbers at ``p = 0``, ``R = I``; ``check_gradient`` not a
        bool, or True without ``gradient``; with ``check_state``, a gradient or curvature that fails the check; at
        a step, ``h``, ``G`` or ``c`` of another shape than the rows' (never reshaped) or not real numbers.
    """

    _parameters = ("function", "gradient", "curvature", "eps", "curvature_eps", "check_gradient")

    def __init__(self, function: Callable, gamma, size: int | None = None, *, gradient: Callable | None = None,
                 curvature: Callable | None = None, eps: float = 1e-6, curvature_eps: float = 1e-4,
                 name: str = "function", labels=None, check_gradient: bool = False, check_state=None,
                 violation_tol=None):
        if not callable(function):
            raise TypeError(f"{name}: function must be callable h(p, R)")
        if not isinstance(check_gradient, bool):
            raise ConfigurationError(f"{name}: check_gradient must be True or False, got {check_gradient!r}")
        if check_gradient and gradient is None:
            raise ConfigurationError(f"{name}: check_gradient=True needs an analytic gradient to check (without "
                                     "one the gradient is finite differences already)")
        if check_state is not None and not check_gradient:
            raise ConfigurationError(f"{name}: check_state is the state of check_gradient=True; give both or neither")
        self.function, self.gradient, self.curvature = function, gradient, curvature
        self.eps = positive(eps, f"{name}: eps")
        self.curvature_eps = positive(curvature_eps, f"{name}: curvature_eps")
        self.check_gradient = check_gradient
        if size is None:
            try:
                probe = function(_read_only(np.zeros(3)), _read_only(np.eye(3)))
            except Exception as exc:
                raise ConfigurationError(
                    f"{name}: function {getattr(function, '__qualname__', function)!r} raised "
                    f"{type(exc).__name__}: {exc} when called at p = 0, R = I to find the number of rows; give "
                    "size=") from exc
            size = np.atleast_1d(user_array(probe, f"{name}: function")).shape[0]
        labels = labels or ([str(i) for i in range(size)] if size > 1 else ["h"])
        super().__init__(size, gamma, 2, labels, name, violation_tol)
        self._unchecked = check_gradient
        if check_state is not None:
            self._unchecked = not _informative(check_gradient_of(self, check_state))

    def __setstate__(self, state: dict) -> None:
        state.setdefault("_unchecked", False)
        super().__setstate__(state)

    def _h(self, p, R) -> np.ndarray:
        out = np.atleast_1d(user_array(self.function(_read_only(p), _read_only(R)), f"{self.name}: function"))
        if out.shape != (self.size,):
            raise ConfigurationError(f"{self.name}: function returned shape {out.shape}, expected ({self.size},)")
        return out

    def _F(self, p, R, x) -> np.ndarray:
        return self._h(p + x[:3], rotvec_to_matrix(x[3:]) @ R)

    def _gradient(self, p, R) -> np.ndarray:
        """The user's ``gradient(p, R)``, of shape (rows, 6) exactly (one row: also (6,))."""
        G = user_array(self.gradient(_read_only(p), _read_only(R)), f"{self.name}: gradient")
        if G.shape != (self.size, 6):
            if self.size == 1 and G.shape == (6,):  # one row, as a scalar function value is one row
                return G[None, :]
            # never reshaped: a transposed (6, rows) gradient reshaped to (rows, 6) scrambles the rows
            raise ConfigurationError(f"{self.name}: gradient returned shape {G.shape}, expected ({self.size}, 6): one "
                                     "row per constraint row, columns d/d[position (3), rotation vector (3)]")
        return G

    def _curvature(self, p, R, xi) -> np.ndarray:
        """The user's ``curvature(p, R, v, w)``, of shape (rows,) exactly (one row: also a scalar)."""
        curv = np.atleast_1d(user_array(self.curvature(_read_only(p), _read_only(R), _read_only(xi[:3]),
                                                       _read_only(xi[3:])), f"{self.name}: curvature"))
        if curv.shape != (self.size,):  # a scalar for many rows would be broadcast to all of them
            raise ConfigurationError(f"{self.name}: curvature returned shape {curv.shape}, expected ({self.size},)")
        return curv

    def _numeric_gradient(self, p, R) -> np.ndarray:
        e = self.eps
        cols = [(self._F(p, R, e * _UNIT[j]) - self._F(p, R, -e * _UNIT[j])) / (2 * e) for j in range(6)]
        return np.stack(cols, axis=1)

    def _numeric_curvature(self, p, R, xi, h) -> np.ndarray:
        """``c`` by a central second difference of ``F`` along the twist (0 at rest)."""
        speed = float(np.linalg.norm(xi))
        if speed == 0.0:
            return np.zeros(self.size)
        s = self.curvature_eps / speed
        return (self._F(p, R, s * xi) - 2 * h + self._F(p, R, -s * xi)) / (s * s)

    def _G(self, p, R) -> np.ndarray:
        if self.gradient is not None:
            return self._gradient(p, R)
        return self._numeric_gradient(p, R)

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
            (size,) (a one-row constraint: also a scalar, (6,), a scalar; arrays are never reshaped), or not
            real numbers; with ``check_gradient``, until a check passes: a gradient or curvature that fails it.
        """
        if self._unchecked:
            report = check_gradient_of(self, kin)
            # done once a check has compared a curvature that is not ~0 (at rest, or moving where the true
            # curvature vanishes, a wrong one would pass): until then every evaluation checks again
            self._unchecked = not _informative(report)
        p, R, xi = kin.position, kin.rotation, kin.twist
        h[:] = self._h(p, R)
        G[:] = self._G(p, R)
        hdot[:] = G @ xi
        if self.curvature is not None:
            c[:] = self._curvature(p, R, xi)
            return
        if self.gradient is None:
            c[:] = self._numeric_curvature(p, R, xi, h)
            return
        speed = float(np.linalg.norm(xi))
        if speed == 0.0:
            c[:] = 0.0
            return
        s = self.curvature_eps / speed
        Gp = self._gradient(p + s * xi[:3], rotvec_to_matrix(s * xi[3:]) @ R)
        Gm = self._gradient(p - s * xi[:3], rotvec_to_matrix(-s * xi[3:]) @ R)
        c[:] = (Gp - Gm) @ xi / (2 * s)


def _read_only(a) -> np.ndarray:
    """A read-only view of ``a`` (a float array): what a user's function receives, so that it cannot write into
    the caller's state (a write raises ``ValueError: assignment destination is read-only``)."""
    v = np.asarray(a).view()
    v.flags.writeable = False
    return v

def _frame(state) -> FrameKinematics:
    if isinstance(state, FrameKinematics):
        return state
    from ..systems.cartesian import CartesianState, CartesianSystem

    if not isinstance(state, CartesianState):
        raise TypeError(f"state must be a CartesianState or a FrameKinematics (on a manipulator: "
                        f"robot.kinematics(joint_state)), got {type(state).__name__}")
    return CartesianSystem().kinematics(state)


@strict_keywords
def check_gradient(constraint: FunctionConstraint, state, *, rtol: float = GRADIENT_RTOL,
                   atol: float = GRADIENT_ATOL) -> dict:
    """Compare a :class:`~safetyfilter.FunctionConstraint`'s analytic gradient and curvature with central finite
    differences of its ``function`` at one state.

    The gradient ``G`` (m, 6) is compared column by column with central differences of ``F(x, theta)`` (the
    frame coordinates of :class:`~safetyfilter.FunctionConstraint`) with step ``constraint.eps``; the curvature
    ``c`` (if ``curvature`` is given) with the central second difference of ``F`` along the state's motion,
    ``d^2/ds^2 F(s v, s w)``, with a step that moves the pose by ``constraint.curvature_eps`` (at rest both are
    0). Row ``i`` passes when ``max_j |G_ij - Gnum_ij| <= atol + rtol * max_j |Gnum_ij|`` and
    ``|c_i - cnum_i| <= atol * max(1, |xi|)^2 + rtol * |cnum_i|`` (``xi = [v; w]``).

    Parameters
    ----------
    constraint : safetyfilter.FunctionConstraint
        A constraint with an analytic ``gradient`` (and optionally ``curvature``).
    state : safetyfilter.CartesianState or safetyfilter.systems.FrameKinematics
        Where to compare: a Cartesian state, or a frame's kinematics (on a manipulator,
        ``robot.kinematics(joint_state)``); its twist is the motion the curvature is taken along.
    rtol, atol : float
        The relative and absolute tolerances (> 0).

    Returns
    -------
    dict
        ``rows`` (the labels), ``gradient`` and ``numeric_gradient`` (m, 6), ``gradient_error`` and
        ``gradient_tolerance`` (m,); ``curvature``, ``numeric_curvature``, ``curvature_error`` and
        ``curvature_tolerance`` (m,), or ``None`` each when no ``curvature`` is given.

    Raises
    ------
    TypeError
        ``constraint`` not a :class:`~safetyfilter.FunctionConstraint`, or ``state`` of another type.
    safetyfilter.ConfigurationError
        No analytic ``gradient`` to check; a bad tolerance; a row whose gradient or curvature misses: the
        message names the row, the analytic and numeric values and the tolerance.
    """
    if not isinstance(constraint, FunctionConstraint):
        raise TypeError(f"check_gradient checks a FunctionConstraint, got {type(constraint).__name__}")
    return check_gradient_of(constraint, state, rtol=rtol, atol=atol)


def check_gradient_of(con: FunctionConstraint, state, *, rtol: float = GRADIENT_RTOL,
                      atol: float = GRADIENT_ATOL) -> dict:
    rtol, atol = positive(rtol, "rtol"), positive(atol, "atol")
    if con.gradient is None:
        raise ConfigurationError(f"{con.name}: no analytic gradient to check (its gradient is finite differences)")
    kin = _frame(state)
    p, R, xi = (np.array(kin.position, dtype=float), np.array(kin.rotation, dtype=float),
                np.array(kin.twist, dtype=float))
    G, Gn = con._gradient(p, R), con._numeric_gradient(p, R)
    g_err = np.abs(G - Gn).max(axis=1)
    g_tol = atol + rtol * np.abs(Gn).max(axis=1)
    report = {"rows": con.labels, "gradient": G, "numeric_gradient": Gn, "gradient_error": g_err,
              "gradient_tolerance": g_tol, "curvature": None, "numeric_curvature": None, "curvature_error": None,
              "curvature_tolerance": None}
    bad = np.flatnonzero(~(g_err <= g_tol))
    if bad.size:
        i = int(bad[0])
        raise ConfigurationError(
            f"{con.labels[i]}: the gradient misses its finite differences: analytic {_fmt(G[i])}, numeric "
            f"{_fmt(Gn[i])} (largest difference {g_err[i]:.3g} > tolerance {g_tol[i]:.3g} = atol {atol:g} + rtol "
            f"{rtol:g} * {np.abs(Gn[i]).max():.3g}); rows {[con.labels[j] for j in bad.tolist()]} fail at position "
            f"{_fmt(p)}")
    if con.curvature is None:
        return report
    h = con._h(p, R)
    c, cn = con._curvature(p, R, xi), con._numeric_curvature(p, R, xi, h)
    c_err = np.abs(c - cn)
    scale = max(1.0, float(np.linalg.norm(xi))) ** 2
    c_tol = atol * scale + rtol * np.abs(cn)
    report.update(curvature=c, numeric_curvature=cn, curvature_error=c_err, curvature_tolerance=c_tol)
    bad = np.flatnonzero(~(c_err <= c_tol))
    if bad.size:
        i = int(bad[0])
        raise ConfigurationError(
            f"{con.labels[i]}: the curvature misses its finite difference along the motion: analytic {c[i]:.6g}, "
            f"numeric {cn[i]:.6g} (difference {c_err[i]:.3g} > tolerance {c_tol[i]:.3g} = atol {atol:g} * "
            f"{scale:.3g} + rtol {rtol:g} * {abs(cn[i]):.3g}); rows {[con.labels[j] for j in bad.tolist()]} fail "
            f"at position {_fmt(p)}, twist {_fmt(xi)}")
    return report


def _informative(report: dict) -> bool:
    """Whether a passed check of ``check_gradient`` tested the curvature where it is not ~0 (or there is none to
    test): a curvature compared only where both are ~0 proves nothing."""
    cn = report["numeric_curvature"]
    if cn is None:
        return True
    return bool((np.abs(cn) > 10.0 * report["curvature_tolerance"]).any())


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in np.asarray(x).tolist()) + "]"
