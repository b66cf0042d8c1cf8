"""Position constraints on the controlled frame: boxes, half-spaces, spheres."""

from __future__ import annotations

import numpy as np

from .._validation import as_matrix, as_poses, as_vector, check_finite, real_array, strict_keywords
from ..errors import ConfigurationError
from .base import Constraint

_MIN_NORMAL = 1e-12
"""A half-space normal shorter than this is refused (a direction computed from nearly equal points)."""


class LinearPositionConstraint(Constraint):
    """Rows linear in the frame position: ``h = S p - d(t)``, with an offset ``d`` that may move.

    The offset moves with the rate ``d_velocity`` and the rate of that, ``d_acceleration`` (the geometry's
    motion at the step, zero by default): ``hdot = S v - d_velocity`` and the pseudo input
    ``z = S a - d_acceleration``. The gradient ``G = [S, 0]`` is constant; the curvature term is
    ``c = -d_acceleration`` (zero for still geometry), so ``z = S a + c`` on the Cartesian system (and
    ``S (J_lin u + drift_lin) + c`` on a manipulator). At a predicted pose ``t`` seconds after the step
    (``FrameKinematics.ahead``) the offset is ``d + t d_velocity + t^2 / 2 d_acceleration``.

    The base of :class:`~safetyfilter.CartesianBox` and :class:`~safetyfilter.HalfSpace`, which build ``S`` and
    ``d`` (and the rates) from their bounds; its arguments are not validated beyond the
    :class:`~safetyfilter.Constraint` ones.

    Parameters
    ----------
    S : numpy.ndarray
        (k, 3): one row per constraint row, in world coordinates (a unit normal gives ``h`` in metres).
    d : numpy.ndarray
        (k,): the offsets, metres along each row of ``S``.
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2 along the row), scalar or (k,).
    labels : iterable of str
        One label per row (k).
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.
    d_velocity, d_acceleration : numpy.ndarray, optional
        (k,): the offsets' rate (m/s) and its rate (m/s^2); default zero. Giving either (zeros included) makes
        the rows ``moving``.

    Attributes
    ----------
    d : numpy.ndarray
        (k,) read-only: the offsets now. ``update()`` of the subclasses writes them in place (the same arrays),
        so every filter built on the rows reads them on its next step; the same holds for the two rates below.
    d_velocity : numpy.ndarray
        (k,) read-only: the offsets' rate now (m/s).
    d_acceleration : numpy.ndarray
        (k,) read-only: the rate of that (m/s^2).
    moving : bool
        Built with a motion (``velocity=`` or ``acceleration=``, zeros included): the discrete law's exact
        prediction then models these rows too (on the Cartesian system), and ``update(acceleration=...)`` is
        accepted. Rows built still may be moved by ``update`` (offsets and velocity: explicit Euler moves
        them exactly) but not given an acceleration.

    Raises
    ------
    ValueError
        A bad ``gamma`` or a number of labels other than ``k`` (see :class:`~safetyfilter.Constraint`).
    """

    constant_gradient = True
    _parameters = ("S", "d", "d_velocity", "d_acceleration", "moving")

    def __init__(self, S: np.ndarray, d: np.ndarray, gamma, labels, name: str, violation_tol=None,
                 d_velocity=None, d_acceleration=None):
        self.S = np.ascontiguousarray(S, dtype=float)
        self.d = np.ascontiguousarray(d, dtype=float)
        k = self.S.shape[0]
        self.moving = d_velocity is not None or d_acceleration is not None
        self.d_velocity = np.zeros(k) if d_velocity is None else np.ascontiguousarray(d_velocity, dtype=float)
        self.d_acceleration = (np.zeros(k) if d_acceleration is None else
                               np.ascontiguousarray(d_acceleration, dtype=float))
        self._revision = 0  # counts updates: a filter re-checks its braking against the input bounds after one
        self._G = np.hstack([self.S, np.zeros_like(self.S)])  # hdot = [S, 0] [v; w]
        super().__init__(k, gamma, 2, labels, name, violation_tol)

    def prepare(self, G: np.ndarray, c: np.ndarray) -> None:
        G[:, :3] = self.S
        G[:, 3:] = 0.0
        np.subtract(0.0, self.d_acceleration, out=c)  # (0 - 0 = +0: still rows keep c = 0 exactly)

    def evaluate(self, kin, h, hdot, G, c) -> None:
        # h = S p - d and hdot = S v, summed over x, y, z in this order (the compiled core sums as this does: a
        # BLAS product may sum in another order, and a state sliding along a face has h at round-off of 0)
        S, p, v = self.S, kin.position, kin.twist
        np.multiply(S[:, 0], p[0], out=h)
        h += S[:, 1] * p[1]
        h += S[:, 2] * p[2]
        np.multiply(S[:, 0], v[0], out=hdot)
        hdot += S[:, 1] * v[1]
        hdot += S[:, 2] * v[2]
        t = kin.ahead
        if t == 0.0:
            h -= self.d
            hdot -= self.d_velocity
        else:  # the offset t seconds after the step: d + t d_velocity + (t^2 / 2) d_acceleration (as the core)
            h -= self.d + t * self.d_velocity + (0.5 * t * t) * self.d_acceleration
            hdot -= self.d_velocity + t * self.d_acceleration
        if self.moving:  # (still rows: prepare wrote c = 0 once)
            np.subtract(0.0, self.d_acceleration, out=c)

    def values_along(self, positions, quaternions) -> np.ndarray:
        """``h = S p - d`` at every pose, in one product (see :meth:`~safetyfilter.Constraint.values_along`).

        Parameters
        ----------
        positions : numpy.ndarray
            Frame positions (N, 3).
        quaternions : numpy.ndarray
            Frame orientations ``(w, x, y, z)`` (N, 4).

        Returns
        -------
        numpy.ndarray
            ``h`` (N, size).

        Raises
        ------
        ValueError
            Poses of the wrong shape, of different lengths, or not finite.
        """
        P, _ = as_poses(positions, quaternions)
        return P @ self.S.T - self.d


def _box_bounds(name: str, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """A box's ``lower``, ``upper`` (3,), validated (the constructor's and ``update``'s messages)."""
    lower = as_vector(lower, f"{name}: lower", 3, allow_inf=True)
    upper = as_vector(upper, f"{name}: upper", 3, allow_inf=True)
    if (lower > upper).any():
        bad = [ax for ax, lo, up in zip("xyz", lower, upper, strict=True) if lo > up]
        raise ConfigurationError(f"{name}: lower > upper on axis {', '.join(bad)} "
                                 f"(lower={lower.tolist()}, upper={upper.tolist()})")
    if (lower == np.inf).any() or (upper == -np.inf).any():
        raise ConfigurationError(f"{name}: lower may not be +inf and upper may not be -inf")
    return lower, upper


def _box_rates(name: str, value, what: str) -> np.ndarray:
    """A box's bound rates as (2, 3) ``[rate of lower; rate of upper]``: (3,) (the box translates) or (2, 3)."""
    arr = real_array(value, f"{name}: {what}")
    if arr.shape == (3,):
        arr = np.stack([arr, arr])
    if arr.shape != (2, 3):
        raise ConfigurationError(f"{name}: {what} must have shape (3,) (the box translates: lower and upper move "
                                 f"together) or (2, 3) (the rates of lower and of upper), got shape {arr.shape}")
    check_finite(arr, f"{name}: {what}")
    return arr


def _motion_rule(position_given: bool, velocity, acceleration, zero) -> tuple:
    """``update``'s rule: a new position without its motion is still (velocity and acceleration ``zero``); a
    motion keyword not given otherwise keeps its value (``None``)."""
    if position_given:
        return (zero if velocity is None else velocity), (zero if acceleration is None else acceleration)
    return velocity, acceleration


@strict_keywords
class CartesianBox(LinearPositionConstraint):
    """Axis-aligned box ``lower <= p <= upper`` (the seed paper's equation (17): ``h = [p_min - p; p - p_max]``).

    Infinite bounds are allowed and produce no row. Rows are ordered as (17): the finite lower bounds
    (x, y, z), then the finite upper bounds. ``gamma`` is a scalar or one value per produced row.

    **Moving bounds.** ``velocity`` and ``acceleration`` are the rates of the bounds at the step: (3,) (the box
    translates) or (2, 3) (``[rate of lower; rate of upper]``, m/s and m/s^2); default zero. The rows are then
    ``h = p_min(t) - p`` and ``p - p_max(t)`` with ``hdot`` and ``z`` relative to the moving bound
    (:class:`~safetyfilter.constraints.LinearPositionConstraint`), so the laws brake for the bound's known
    motion; :meth:`update` changes bounds and rates between steps. The library does not advance the bounds
    between steps: ``lower``/``upper`` are where the bounds are at the step, until the next :meth:`update`.

    Parameters
    ----------
    lower, upper : array_like
        The box's corners (3,), metres; ``-inf`` / ``+inf`` leave an axis open on that side.
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2): a scalar or one value per produced row. With moving
        bounds and input bounds it must leave room for the bound's acceleration towards the robot (the rows'
        ``z`` is the relative acceleration; see :mod:`safetyfilter.braking`).
    name : str
        The prefix of the rows' labels.
    velocity, acceleration : array_like, optional
        The bounds' rates, (3,) or (2, 3) (see above); giving either makes the rows
        ``moving``.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        ``lower`` or ``upper`` not (3,) or NaN, ``lower > upper`` on an axis, no finite bound at all, a bad
        ``gamma``, or a ``velocity``/``acceleration`` not (3,) or (2, 3) or not finite.
    """

    _parameters = ("lower", "upper")

    def __init__(self, lower, upper, gamma, name: str = "box", *, velocity=None, acceleration=None,
                 violation_tol=None):
        lower, upper = _box_bounds(name, lower, upper)
        rows, labels, axes = [], [], []
        for i, ax in enumerate("xyz"):
            if np.isfinite(lower[i]):
                rows.append(-np.eye(3)[i])
                labels.append(f"{ax}_min")
                axes.append((0, i))
        for i, ax in enumerate("xyz"):
            if np.isfinite(upper[i]):
                rows.append(np.eye(3)[i])
                labels.append(f"{ax}_max")
                axes.append((1, i))
        if not rows:
            raise ConfigurationError(f"{name}: every bound is infinite; the box has no rows")
        self._side = np.array([side for side, _ in axes])
        self._axis = np.array([i for _, i in axes])
        self._row_sign = np.where(self._side == 0, -1.0, 1.0)  # d = -lower on a lower row, upper on an upper one
        rates = [None if x is None else self._row_rates(_box_rates(name, x, what))
                 for x, what in ((velocity, "velocity"), (acceleration, "acceleration"))]
        self.lower, self.upper = lower, upper
        super().__init__(np.array(rows), self._row_offsets(lower, upper), gamma, labels, name, violation_tol,
                         *rates)

    def _row_offsets(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        return self._row_sign * np.where(self._side == 0, lower[self._axis], upper[self._axis])

    def _row_rates(self, rates: np.ndarray) -> np.ndarray:
        r = rates[self._side, self._axis]
        return np.where(self._side == 0, 0.0 - r, r)  # (0 - r: a still bound's rate is +0, not -0)

    @strict_keywords
    def update(self, *, lower=None, upper=None, velocity=None, acceleration=None) -> None:
        """Move the box between steps: new bounds and/or their rates, written in place.

        Every filter built on this box (both engines) reads the new values on its next step; copies and
        pickles of the box are independent and keep theirs. A keyword not given keeps its value, except that
        new bounds (``lower`` or ``upper``) without ``velocity``/``acceleration`` set those to zero: a bound
        given a new place without its motion is taken as still from then on (not extrapolated). Taking a
        moving bound as still costs the law its relative velocity: it brakes for the robot's own velocity
        only, and a bound approaching at ``V`` is met up to about ``V^2 / (2 |gamma|)`` late (see
        ``docs/laws.md``, "Moving geometry").

        Parameters
        ----------
        lower, upper : array_like, optional
            The new corners (3,), validated as in the constructor; the finite bounds must stay on the same axes
            (the rows are fixed at construction).
        velocity, acceleration : array_like, optional
            The bounds' rates, (3,) or (2, 3); a non-zero ``acceleration`` only on a box built
            ``moving``.

        Raises
        ------
        ValueError
            A value the constructor refuses (its messages), finite bounds on other axes than at construction,
            or an acceleration on a box built still.
        """
        name = self.name
        new = lower is not None or upper is not None
        if new:
            lo, up = _box_bounds(name, self.lower if lower is None else lower, self.upper if upper is None else upper)
            if (np.isfinite(lo) != np.isfinite(self.lower)).any() or (np.isfinite(up) != np.isfinite(self.upper)).any():
                raise ConfigurationError(f"{name}: update keeps the rows of the box: the finite bounds must stay on "
                                         f"the same axes (lower={self.lower.tolist()}, upper={self.upper.tolist()}), "
                                         f"got lower={lo.tolist()}, upper={up.tolist()}; build a new CartesianBox")
        velocity, acceleration = _motion_rule(new, velocity, acceleration, np.zeros(3))
        vel = None if velocity is None else self._row_rates(_box_rates(name, velocity, "velocity"))
        acc = None if acceleration is None else self._row_rates(_box_rates(name, acceleration, "acceleration"))
        _refuse_still_acceleration(self, acc)
        if new:
            self._write(lower=lo, upper=up, d=self._row_offsets(lo, up))
        _write_rates(self, vel, acc)


def _refuse_still_acceleration(con, acc) -> None:
    if acc is not None and not con.moving and (acc != 0.0).any():
        zero = "velocity=[0, 0, 0]" if isinstance(con, CartesianBox) else "velocity=0.0"  # what each takes
        raise ConfigurationError(
            f"{con.name}: acceleration: this {type(con).__name__} was built still (without velocity= or "
            "acceleration=), so the filters built on it do not model an accelerating offset (the discrete law's "
            f"exact prediction leaves its rows out): build it with {zero} (or acceleration={zero.split('=')[1]}) "
            "to update its acceleration later")


def _write_rates(con, vel, acc) -> None:
    if vel is not None:
        con._write(d_velocity=vel)
    if acc is not None:
        con._write(d_acceleration=acc)
    con._revision += 1


@strict_keywords
class HalfSpace(LinearPositionConstraint):
    """Half-spaces ``n_i^T p <= d_i``; ``normal`` is (3,) or (m, 3), ``offset`` scalar or (m,).

    Normals are normalized (and offsets scaled with them) so that ``h`` is a signed distance in metres and
    ``gamma`` an acceleration along the normal. A ``ValueError`` names the rows whose normal cannot be
    normalized: shorter than 1e-12 (zero, or a direction lost to round-off), a norm that overflows (such as
    ``[1e308, 1e308, 0]``), or an ``offset / |normal|`` that overflows. Many planes in one ``HalfSpace`` are
    evaluated as one matrix
    product: prefer that to many one-row objects.

    **Moving planes.** ``velocity`` and ``acceleration`` are the rates of the offsets at the step (scalar or
    (m,), in the offset's unit per second and per second squared, scaled with it); default zero. The rows'
    ``hdot = n . v - d_velocity`` and ``z = n . a - d_acceleration`` are relative to the moving plane
    (:class:`~safetyfilter.constraints.LinearPositionConstraint`); :meth:`update` changes offsets and rates
    between steps. The library does not advance the offsets between steps: ``offset`` is where the plane is at the step.

    Parameters
    ----------
    normal : array_like
        The outward normals, (3,) or (m, 3); normalized here.
    offset : float or array_like
        ``d``, a scalar or (m,), metres along the normal before normalization.
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2), scalar or (m,). With a moving plane and input bounds it
        must leave room for the plane's acceleration towards the robot (see :mod:`safetyfilter.braking`).
    name : str
        The prefix of the rows' labels.
    velocity, acceleration : float or array_like, optional
        The offsets' rates, scalar or (m,); giving either makes the rows
        ``moving``.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        Shapes that do not match, NaN or inf, a normal that cannot be normalized (see above), or a bad ``gamma``.
    """

    _parameters = ("normal", "offset")

    def __init__(self, normal, offset, gamma, name: str = "halfspace", *, velocity=None, acceleration=None,
                 violation_tol=None):
        N = as_matrix(normal, f"{name}: normal", 3)
        d = _plane_values(name, offset, "offset", N.shape[0])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            norms = np.linalg.norm(N, axis=1)
            unit, off = N / norms[:, None], d / norms
        overflow = ~np.isfinite(norms)
        small = norms < _MIN_NORMAL
        bad = overflow | small | ~np.isfinite(off)
        if bad.any():
            rows = np.flatnonzero(bad).tolist()
            why = ("its norm overflows" if overflow[bad].all() else
                   f"it is zero or too small (norm below {_MIN_NORMAL:g})" if small[bad].all() else
                   "it is zero, too small or overflows, or offset / norm overflows")
            raise ConfigurationError(
                f"{name}: normal rows {rows} cannot be normalized: {why}: normal={N[bad].tolist()}, "
                f"offset={d[bad].tolist()}; give each normal with a norm between {_MIN_NORMAL:g} and "
                "about 1e154")
        self._norms = norms
        rates = [None if x is None else self._scaled(x, what, name) for x, what in ((velocity, "velocity"),
                                                                                 (acceleration, "acceleration"))]
        labels = [str(i) for i in range(N.shape[0])] if N.shape[0] > 1 else ["plane"]
        super().__init__(unit, off, gamma, labels, name, violation_tol, *rates)
        self.normal, self.offset = self.S, self.d

    def _scaled(self, value, what: str, name: str | None = None) -> np.ndarray:
        """An offset or rate given along the normal as given, scaled to the unit normal (refused if it overflows)."""
        name = self.name if name is None else name
        raw = _plane_values(name, value, what, self._norms.shape[0])
        with np.errstate(over="ignore", invalid="ignore"):
            out = raw / self._norms
        if not np.isfinite(out).all():
            rows = np.flatnonzero(~np.isfinite(out)).tolist()
            raise ConfigurationError(f"{name}: {what} / |normal| overflows on rows {rows}: {what}="
                                     f"{raw[rows].tolist()}")
        return out

    @strict_keywords
    def update(self, *, offset=None, velocity=None, acceleration=None) -> None:
        """Move the planes between steps: new offsets and/or their rates, written in place.

        Every filter built on these planes (both engines) reads the new values on its next step; copies and
        pickles are independent and keep theirs. A keyword not given keeps its value, except that a new
        ``offset`` without ``velocity``/``acceleration`` sets those to zero: a plane given a new place
        without its motion is taken as still from then on (not extrapolated). Taking a moving plane as still
        costs the law its relative velocity: it brakes for the robot's own velocity only, and a plane
        approaching at ``V`` is met up to about ``V^2 / (2 |gamma|)`` late (``docs/laws.md``, "Moving
        geometry").

        Parameters
        ----------
        offset : float or array_like, optional
            The new offsets, scalar or (m,), along the normals as given at construction.
        velocity, acceleration : float or array_like, optional
            Their rates, scalar or (m,); a non-zero ``acceleration`` only on planes built
            ``moving``.

        Raises
        ------
        ValueError
            A value the constructor refuses (its messages: shapes, NaN or inf, an ``offset / |normal|`` that
            overflows), or an acceleration on planes built still.
        """
        new = offset is not None
        off = self._scaled(offset, "offset") if new else None
        velocity, acceleration = _motion_rule(new, velocity, acceleration, 0.0)
        vel = None if velocity is None else self._scaled(velocity, "velocity")
        acc = None if acceleration is None else self._scaled(acceleration, "acceleration")
        _refuse_still_acceleration(self, acc)
        if new:
            self._write(d=off)
            if self.offset is not self.d:  # (one array, except in a copy: a copy's arrays are its own)
                self._write(offset=off)
        _write_rates(self, vel, acc)


def _sphere_motion(name: str, value, what: str, m: int) -> np.ndarray:
    """A sphere's ``velocity`` or ``acceleration``: (m, 3), or (3,) for one centre (as ``center``)."""
    V = as_matrix(value, f"{name}: {what}", 3)
    if V.shape[0] != m:
        raise ConfigurationError(f"{name}: {what} must have shape ({m}, 3) (one row per centre), got shape "
                                 f"{np.shape(value)}")
    return V


def _plane_values(name: str, value, what: str, m: int) -> np.ndarray:
    """A half-space's offsets or rates: a scalar or (m,), broadcast to (m,) (the constructor's rule)."""
    d = as_vector(value, f"{name}: {what}")
    if d.shape[0] not in (1, m):
        raise ConfigurationError(f"{name}: {what} must be a scalar or have shape ({m},), got {d.shape}")
    return np.broadcast_to(d, (m,))


@strict_keywords
class Sphere(Constraint):
    """Distance to centres: keep inside (``|p - c| <= r``) or outside (``|p - c| >= r``); ``h`` in metres.

    With ``delta = p - c``, ``rho = |delta|``, ``n = delta / rho`` and ``s = +1`` (``keep="in"``) or ``-1``
    (``keep="out"``), the row is ``h = s (f(rho) - r)`` with ``f(rho) = rho`` (the signed distance to the
    surface) wherever ``rho >= z``, ``z`` the radius of a zone around the centre:

    - **keep in**: ``z = center_zone`` (default ``r / 2``) and, inside the zone, ``f(rho) = (rho^2 + z^2) / (2 z)``
      (value and slope continuous at ``rho = z``; at the centre ``h = z / 2 - r``). The distance is not
      differentiable at the centre: its curvature ``(|v|^2 - (n . v)^2) / rho`` grows without bound on a path
      that passes near it (a frame 0.1 mm from it at 1 m/s has 1e4 m/s^2), which the laws' one-step model
      turns into corrections of any size far inside the set. In the zone ``f`` is smooth in ``p`` (``rho^2``
      is): gradient ``delta / z``, curvature ``|v|^2 / z``, so the curvature is below ``|v|^2 / z``
      everywhere. Outside the zone (every point within ``r - z`` of the surface) the row is the distance
      exactly and ``gamma`` is the braking along the normal. A straight pass through the zone at a speed
      ``V`` with ``V^2 <= 2 |gamma| (r - z)`` is never corrected inside the zone (``Phi`` only grows along it
      after the closest approach and is at most ``z - r + V^2 / (2 |gamma|) <= 0`` where it leaves it); it
      brakes where the distance would. Faster passes cannot stop inside the sphere after the centre anyway
      (a frame moving towards the centre has ``hdot < 0`` and ``Phi = h``: no row sees the far side), and in
      the zone the small gradient asks for large corrections; give the actuators' bounds to the backend.
    - **keep out**: ``z = 0``, the distance everywhere. Its curvature ``-(|v|^2 - (n . v)^2) / rho`` is
      never positive (passing the centre only lowers ``h``) and the centre is deep in violation. At the centre
      itself (``rho <= 1e-12``) ``n`` is taken along the velocity (the exact one-sided rate ``hdot = -|v|``,
      curvature 0) or, at rest, along world x: the gradient is never zero, so recovery has a direction.

    Rates: ``hdot = s f'(rho) n . v``, gradient ``s f'(rho) [n, 0]`` (``f' = rho / z`` in the zone, 1
    outside), curvature ``s (f'' (n . v)^2 + f' (|v|^2 - (n . v)^2) / rho)`` (in the zone ``s |v|^2 / z``).
    ``center`` is (3,) or (m, 3), ``radius`` scalar or (m,).

    **Moving centres.** With the centres' velocity ``c'`` and acceleration ``c''`` (``velocity=``,
    ``acceleration=``; zero by default), every formula above holds in the relative motion: ``delta = p - c``,
    ``v`` replaced by ``w = v - c'``, and ``c`` (the curvature term) gets ``- G . c''``, so that ``hdot`` and
    ``z = A a + b`` are the rates of ``h`` with both the frame and the centre moving; at a predicted pose ``t``
    seconds after the step (``FrameKinematics.ahead``) the centre is ``c + t c' + t^2 / 2 c''``. The library
    does not advance ``center`` between steps: it is where the centre is at the step, until :meth:`update`.
    With input bounds, ``gamma`` must leave room for the centre's acceleration towards the frame (the pseudo
    input is the relative acceleration; see :mod:`safetyfilter.braking`).

    Parameters
    ----------
    center : array_like
        The centres, (3,) or (m, 3), metres.
    radius : float or array_like
        The radii (> 0), scalar or (m,).
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2 along the normal), scalar or (m,).
    keep : str
        ``"in"`` (stay inside every sphere) or ``"out"`` (stay outside).
    name : str
        The prefix of the rows' labels.
    center_zone : float or array_like, optional
        ``z``, the radius of the zone around each centre where the keep-in row is made smooth, in
        ``(0, r / 2]`` metres, scalar or (m,); default ``r / 2``. Only with ``keep="in"``.
    velocity, acceleration : array_like, optional
        The centres' velocity (m/s) and acceleration (m/s^2) at the step, (m, 3) ((3,) for one centre); default
        zero. The rows are then relative to the moving centres (see **Moving centres** above);
        :meth:`update` changes them between steps.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        ``keep`` not ``"in"``/``"out"``, shapes that do not match (also of ``velocity``/``acceleration``), a
        radius <= 0, NaN or inf, a bad ``gamma``, a ``center_zone`` outside ``(0, r / 2]`` or given with
        ``keep="out"``.
    """

    _parameters = ("center", "radius", "keep", "center_zone", "velocity", "acceleration")

    def __init__(self, center, radius, gamma, keep: str = "in", name: str = "sphere", center_zone=None, *,
                 velocity=None, acceleration=None, violation_tol=None):
        if keep not in ("in", "out"):
            raise ConfigurationError(f"{name}: keep must be 'in' or 'out', got {keep!r}")
        C = as_matrix(center, f"{name}: center", 3)
        r = as_vector(radius, f"{name}: radius")
        if r.shape[0] not in (1, C.shape[0]):
            raise ConfigurationError(f"{name}: radius must be a scalar or have shape ({C.shape[0]},)")
        r = np.broadcast_to(r, (C.shape[0],)).copy()
        if (r <= 0).any():
            raise ConfigurationError(f"{name}: radius must be > 0, got {r.tolist()}")
        if keep == "in":
            if center_zone is None:
                zone = 0.5 * r
            else:
                zone = as_vector(center_zone, f"{name}: center_zone")
                if zone.shape[0] not in (1, C.shape[0]):
                    raise ConfigurationError(f"{name}: center_zone must be a scalar or have shape ({C.shape[0]},), "
                                             f"got {zone.shape}")
                zone = np.broadcast_to(zone, (C.shape[0],)).copy()
                if not ((zone > 0) & (zone <= 0.5 * r)).all():
                    raise ConfigurationError(f"{name}: center_zone must be in (0, radius / 2] = (0, "
                                             f"{(0.5 * r).tolist()}] m, got {zone.tolist()}")
        else:
            if center_zone is not None:
                raise ConfigurationError(f"{name}: center_zone applies to keep='in' only (a keep-out row is the "
                                         f"distance everywhere; its centre is deep in violation), got {center_zone!r}")
            zone = np.zeros(C.shape[0])
        m = C.shape[0]
        V = np.zeros((m, 3)) if velocity is None else _sphere_motion(name, velocity, "velocity", m)
        Acc = np.zeros((m, 3)) if acceleration is None else _sphere_motion(name, acceleration, "acceleration", m)
        self.center, self.radius, self.keep, self.center_zone = C, r, keep, zone
        self.velocity, self.acceleration = V, Acc
        self._still = not (V.any() or Acc.any())  # the still-geometry path of evaluate (the rows as without motion)
        self._sign = 1.0 if keep == "in" else -1.0
        self._zone_div = np.where(zone > 0, zone, 1.0)  # z where there is a zone (no division by 0 for keep-out)
        labels = [keep] if C.shape[0] == 1 else [f"{keep}{i}" for i in range(C.shape[0])]
        super().__init__(C.shape[0], gamma, 2, labels, name, violation_tol)

    def profile(self, rho):
        """``f(rho)`` of the rows, ``h = s (f(rho) - r)``: the distance ``rho`` outside the centre zone,
        ``(rho^2 + z^2) / (2 z)`` inside it (keep-in only; keep-out rows have no zone).

        The one place where ``h`` is computed from the distances (:meth:`evaluate` and :meth:`values_along`
        both call it).

        Parameters
        ----------
        rho : numpy.ndarray
            Distances to the centres (..., m), metres.

        Returns
        -------
        numpy.ndarray
            ``f(rho)``, the shape of ``rho``, metres.
        """
        rho = np.asarray(rho, dtype=float)
        z = self.center_zone
        return np.where(rho < z, (rho * rho + z * z) / (2.0 * self._zone_div), rho)

    @strict_keywords
    def update(self, *, center=None, velocity=None, acceleration=None) -> None:
        """Move the centres between steps: new centres and/or their velocity and acceleration, written in place.

        Every filter built on this sphere (both engines) reads the new values on its next step; copies and
        pickles are independent and keep theirs. A keyword not given keeps its value, except that a new
        ``center`` without ``velocity``/``acceleration`` sets those to zero: a centre given a new place
        without its motion is taken as still from then on (not extrapolated from an old velocity). Taking a
        moving centre as still costs the law the relative velocity: it brakes for the robot's own velocity
        only, so a centre approaching at ``V`` is met up to about ``V^2 / (2 |gamma|)`` late and the frame
        is pushed into the set's boundary (``docs/laws.md``, "Moving geometry").

        Parameters
        ----------
        center : array_like, optional
            The centres, (m, 3) ((3,) for one centre), metres; the number of centres is fixed.
        velocity, acceleration : array_like, optional
            The centres' velocity (m/s) and acceleration (m/s^2), (m, 3) ((3,) for one centre).

        Raises
        ------
        ValueError
            A value the constructor refuses (its messages), or another number of centres.
        """
        name, m = self.name, self.size
        new = center is not None
        if new:
            C = as_matrix(center, f"{name}: center", 3)
            if C.shape[0] != m:
                raise ConfigurationError(f"{name}: center must have shape ({m}, 3) (the number of centres is fixed "
                                         f"at construction), got shape {C.shape}")
        still = np.zeros((m, 3)) if new else None  # a new centre without its motion: still (the rule above)
        V = still if velocity is None else _sphere_motion(name, velocity, "velocity", m)
        Acc = still if acceleration is None else _sphere_motion(name, acceleration, "acceleration", m)
        if new:
            self._write(center=C)
        if V is not None:
            self._write(velocity=V)
        if Acc is not None:
            self._write(acceleration=Acc)
        self._still = not (self.velocity.any() or self.acceleration.any())

    def evaluate(self, kin, h, hdot, G, c) -> None:
        if not self._still:  # (still centres: the same place at every time, the rows as without motion)
            self._evaluate_moving(kin, h, hdot, G, c)
            return
        s = self._sign
        delta = kin.position - self.center
        rho = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        v = kin.twist[:3]
        vv = float(v @ v)
        f = self.profile(rho)
        np.multiply(f - self.radius, s, out=h)
        G[:, 3:] = 0.0
        if self.keep == "in":
            # f' n = delta / max(rho, z): the zone's gradient delta / z, the distance's n outside (rho >= z > 0)
            inv = 1.0 / np.maximum(rho, self.center_zone)
            np.multiply(delta, inv[:, None], out=G[:, :3])
            nv = G[:, :3] @ v  # f' n . v
            hdot[:] = nv
            # zone: f'' (n.v)^2 + f' (|v|^2 - (n.v)^2) / rho = |v|^2 / z; outside: (|v|^2 - (n.v)^2) / rho
            outside = rho >= self.center_zone
            np.multiply(vv - np.where(outside, nv * nv, 0.0), inv, out=c)
            return
        safe = rho > 1e-12
        inv = np.divide(1.0, rho, out=np.zeros_like(rho), where=safe)
        n = delta * inv[:, None]
        if not safe.all():  # at a centre: along the velocity (the one-sided rate), at rest along world x
            speed = np.sqrt(vv)
            n[~safe] = v / speed if speed > 0.0 else np.array([1.0, 0.0, 0.0])
        nv = n @ v
        np.multiply(nv, s, out=hdot)
        np.multiply(n, s, out=G[:, :3])
        np.multiply((vv - nv * nv) * inv, s, out=c)

    def _evaluate_moving(self, kin, h, hdot, G, c) -> None:
        """:meth:`evaluate` relative to moving centres: ``delta = p - c(t)``, ``w = v - c'(t)`` (per centre) and
        ``c`` with ``- G . c''`` (``t = kin.ahead``: ``c(t) = c + t c' + t^2 / 2 c''``), as the compiled core."""
        s, t = self._sign, kin.ahead
        C, V, Acc = self.center, self.velocity, self.acceleration
        if t != 0.0:
            C = C + t * V + (0.5 * t * t) * Acc
            V = V + t * Acc
        delta = kin.position - C
        rho = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        W = kin.twist[:3] - V
        ww = np.einsum("ij,ij->i", W, W)
        np.multiply(self.profile(rho) - self.radius, s, out=h)
        G[:, 3:] = 0.0
        if self.keep == "in":
            inv = 1.0 / np.maximum(rho, self.center_zone)
            np.multiply(delta, inv[:, None], out=G[:, :3])
            nw = np.einsum("ij,ij->i", G[:, :3], W)
            hdot[:] = nw
            outside = rho >= self.center_zone
            np.multiply(ww - np.where(outside, nw * nw, 0.0), inv, out=c)
        else:
            safe = rho > 1e-12
            inv = np.divide(1.0, rho, out=np.zeros_like(rho), where=safe)
            n = delta * inv[:, None]
            if not safe.all():  # at a centre: along the relative velocity, at rest (relative) along world x
                for i in np.flatnonzero(~safe).tolist():
                    speed = np.sqrt(ww[i])
                    n[i] = W[i] / speed if speed > 0.0 else np.array([1.0, 0.0, 0.0])
            nw = np.einsum("ij,ij->i", n, W)
            np.multiply(nw, s, out=hdot)
            np.multiply(n, s, out=G[:, :3])
            np.multiply((ww - nw * nw) * inv, s, out=c)
        c -= np.einsum("ij,ij->i", G[:, :3], Acc)  # the centre's acceleration: z = G (a - c'') + curvature

    def values_along(self, positions, quaternions) -> np.ndarray:
        """``h = s (f(|p - c|) - r)`` at every pose, for every centre at once (see :meth:`profile` and
        :meth:`~safetyfilter.Constraint.values_along`).

        Parameters
        ----------
        positions : numpy.ndarray
            Frame positions (N, 3).
        quaternions : numpy.ndarray
            Frame orientations ``(w, x, y, z)`` (N, 4).

        Returns
        -------
        numpy.ndarray
            ``h`` (N, size).

        Raises
        ------
        ValueError
            Poses of the wrong shape, of different lengths, or not finite.
        """
        P, _ = as_poses(positions, quaternions)
        rho = np.linalg.norm(P[:, None, :] - self.center[None], axis=2)
        return self._sign * (self.profile(rho) - self.radius)
