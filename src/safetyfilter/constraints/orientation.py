"""Orientation cone: the angle between a body axis and a world axis stays below a bound (seed (18), (25));
by default with a second row for the far side of the cone, so that spins through its axis brake in time."""

from __future__ import annotations

import math

import numpy as np

from .._validation import as_gamma, as_poses, real_number, strict_keywords, unit_vector
from ..errors import ConfigurationError
from .base import Constraint
from .batch import rotate_batch

_DEGENERATE = 1e-9


@strict_keywords
class OrientationCone(Constraint):
    """The angle ``alpha`` between a body axis ``e`` and a world axis ``r`` stays below ``max_angle``.

    With ``y = R(q) e`` (the body axis in the world), ``c = r x y`` and ``s = |c|``:

    - ``alpha = atan2(s, r . y)`` (seed (25) for ``e = r = y-axis``: ``tan(alpha) = sqrt(y_x^2 + y_z^2) / y_y``);
    - ``alpha_dot = n . w`` with ``n = c / s``: ``d/dt cos(alpha) = r . (w x y) = -(r x y) . w`` and
      ``d/dt cos(alpha) = -sin(alpha) alpha_dot = -s alpha_dot``; the gradient of ``alpha`` is ``[0, n]``
      (angular input only);
    - ``d/dt alpha_dot = n . w_dot + w . n_dot``, ``w . n_dot = (w . c_dot - alpha_dot (n . c_dot)) / s`` with
      ``c_dot = r x (w x y)``; near the axis it is about ``|w_t|^2 / alpha`` (``w_t``: the part of ``w`` that
      moves ``y`` across ``n``).

    **Seed form** (``through_axis=False``): one row ``cone.angle``, ``h = alpha - max_angle`` (seed (18)). It is
    unsafe through the axis: ``alpha`` is unsigned, so on a path through the axis ``alpha_dot`` jumps from
    ``-|w_t|`` to ``+|w_t|``. A state spinning towards the axis has ``hdot < 0`` and ``Phi = h`` whatever its
    speed; it learns about the far side of the cone after the axis, too late to brake at ``gamma``. Paths
    that miss the axis by less than about ``T |w_t|`` have the same jump within one step, and a curvature
    ``|w_t|^2 / alpha`` that the laws' one-step model turns into corrections of any size.

    **Default form** (``through_axis=True``): the angle regularized in a zone of radius ``z = axis_zone``
    around the axis, ``f(alpha) = alpha`` for ``alpha >= z`` and ``(alpha^2 + z^2) / (2 z)`` inside (``C^1``,
    smooth in ``y`` at the axis since ``alpha^2`` is), and two rows:

    - ``cone.angle``: ``h = f(alpha) - max_angle``, the seed's row wherever ``alpha >= z`` (the set is exactly
      the cone, and ``gamma`` is the braking of ``alpha`` at the boundary);
    - ``cone.far``: ``h_far = -f(alpha) - max_angle + 2 z``: going towards the axis the far side of the cone is
      ahead, at ``alpha + max_angle`` along the path; ``Phi_far <= 0`` asks to be able to stop before
      ``alpha + max_angle - 2 z``.

    Rates: ``hdot = f'(alpha) alpha_dot``; gradient ``f'(alpha) [0, n]`` (``f' = alpha / z`` in the zone, a
    smooth multiple of ``c``, zero at the axis); curvature ``f'' alpha_dot^2 + f' w . n_dot`` (``f'' = 1 / z``
    in the zone, 0 outside), bounded by about ``|w|^2 / z`` everywhere (``|w_perp|^2 / z`` at the axis);
    the far row has the negated rate, gradient and curvature.

    *Why this holds through the axis* (``a = |gamma|``, straight paths through the zone): a state entering the
    zone with ``Phi_far <= 0`` has ``alpha_dot^2 <= 2 a (max_angle - z)``. Coasting through the zone keeps its
    speed and leaves it at ``alpha = z`` with ``Phi = z - max_angle + alpha_dot^2 / (2 a) <= 0``: from there
    the seed's row brakes at ``gamma`` and stops inside the cone. Inside the zone neither row's ``Phi``
    exceeds 0 on that coasting path (``f <= z``, ``|hdot| <= |alpha_dot|``, for ``z <= max_angle / 2``), so the
    rows do not fight. The cost is ``2 z`` of stopping room on spins through the axis; the gain is a
    curvature of at most about ``|w|^2 / z`` on near misses instead of ``|w_t|^2 / alpha``.

    *What holds* (tested): from a state with ``Phi <= 0`` on both rows (each law's own ``Phi``), spins
    through the axis or past it at up to about 0.4 times the start's angle, up to 15 rad/s with one step
    sweeping at most half the zone (``T |w| <= z / 2``), stay within the largest Euler penetration bound of the
    two rows (:func:`safetyfilter.harness.metrics.penetration_bound`, whose curvature term takes the recorded ``b``),
    for the laws ``conventional``, ``reduced`` and ``discrete`` with the analytic backend and ``qp:daqp``.

    *What does not.* (i) Faster spins (``T |w|`` near ``z`` or more): the body crosses the zone in a step or
    two and the laws' one-step model of the rows no longer holds. (ii) Motion *across* the axis direction
    (tangential, ``alpha_dot`` about 0): both rows' ``Phi`` ignore the tangential speed, as for any curved
    boundary, so a fast tangential start is in the kernel although braking at ``gamma`` cannot stop it inside
    the cone; the laws then ask for the centripetal acceleration of an orbit along the boundary (far more than
    ``gamma``), and under explicit Euler such an orbit gains speed every step (a relative
    ``(T |w_t| / max_angle)^2``): the rows' gradients are radial and never remove speed around the axis.
    (iii) Starts outside the kernel (a spin towards the axis too fast to stop before the far side): inside the
    zone the gradient ``f'(alpha) = alpha / z`` is small and the curvature about ``|w|^2 / z``, so the laws'
    correction (the curvature over the gradient) is large; they mostly stop the spin within the zone, but with
    ``T |w|`` above about ``z / 5`` the corrections can overshoot, reverse the spin and grow from step to step
    (with unbounded inputs the run diverges). Give the actuators' bounds to the backend. What bounds such a
    start's overshoot (tested at 12 and 15 rad/s for ``conventional`` and ``reduced``, at 12 for ``discrete``):
    the near row's ``Phi`` at the step where the spin leaves the zone after the axis, plus the Euler bound of the
    steps from there; the conventional law (13) brakes at exactly ``gamma`` and keeps that ``Phi`` (2.3 degrees
    on a 9 degree cone from 5 degrees at 12 rad/s), the other laws brake harder and stay far below it.
    (iv) ``alpha = pi`` (deep violation, ``s < 1e-9``): every rotation across ``r`` turns the axis back in, and
    the rows take a fixed one, ``n = r x e_k / |r x e_k|`` with ``e_k`` the world axis least aligned with ``r``
    (one-sided: at ``pi`` the angle is at its maximum), so recovery from ``pi`` has a direction. At the axis
    (inside the zone) gradient and curvature are exact.

    Parameters
    ----------
    axis, reference : array_like
        The body axis ``e`` and the world axis ``r`` (3-vectors, normalized).
    max_angle : float
        The bound on ``alpha``, in (0, pi) rad.
    gamma : float or array_like
        The braking of the rows (< 0, rad/s^2 of ``alpha`` at the boundary): a scalar or one value; both
        rows share it (the far row hands its braking on to the near one).
    name : str
        Prefix of the row labels (``name.angle``, ``name.far``).
    through_axis : bool
        ``True`` (default): the two regularized rows, safe through the axis. ``False``: the seed's single row,
        to reproduce the seed's figures.
    axis_zone : float, optional
        ``z``, the radius of the zone around the axis, in (0, max_angle / 2] rad; default ``max_angle / 2``.
        Only with ``through_axis=True``.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        A zero ``axis`` or ``reference``; ``max_angle`` outside (0, pi); ``gamma`` not finite and < 0 or with
        more than one value; ``through_axis`` not a bool; ``axis_zone`` outside (0, max_angle / 2] or given
        with ``through_axis=False``.
    """

    _parameters = ("axis", "reference", "max_angle", "through_axis", "axis_zone")

    def __init__(self, axis, reference, max_angle: float, gamma: float, name: str = "cone",
                 through_axis: bool = True, axis_zone: float | None = None, *, violation_tol=None):
        self.axis = unit_vector(axis, f"{name}: axis")
        self.reference = unit_vector(reference, f"{name}: reference")
        max_angle = real_number(max_angle, f"{name}: max_angle", "a number in (0, pi) rad")
        if not (0.0 < max_angle < math.pi):
            raise ConfigurationError(f"{name}: max_angle must be in (0, pi) rad, got {max_angle!r}")
        if not isinstance(through_axis, (bool, np.bool_)):
            raise ConfigurationError(f"{name}: through_axis must be True (two rows, safe through the axis) or False "
                                     f"(the seed's single row), got {through_axis!r}")
        self.max_angle = max_angle
        self.through_axis = bool(through_axis)
        if axis_zone is not None and not self.through_axis:
            raise ConfigurationError(
                f"{name}: axis_zone applies to through_axis=True only (the seed's row has no zone)")
        if self.through_axis:
            zone = 0.5 * max_angle if axis_zone is None else real_number(axis_zone, f"{name}: axis_zone",
                                                                         "a number in (0, max_angle / 2] rad")
            if not (0.0 < zone <= 0.5 * max_angle):
                raise ConfigurationError(
                    f"{name}: axis_zone must be in (0, max_angle / 2] = (0, {0.5 * max_angle:g}] rad, "
                    f"got {axis_zone!r}")
            self.axis_zone = zone
        else:
            self.axis_zone = 0.0
        self._axis, self._reference = tuple(self.axis.tolist()), tuple(self.reference.tolist())
        e_k = np.eye(3)[int(np.argmin(np.abs(self.reference)))]
        across = np.cross(self.reference, e_k)
        self._across = tuple((across / np.linalg.norm(across)).tolist())  # a direction at alpha = pi
        g = as_gamma(gamma, f"{name}: gamma", 1)
        if self.through_axis:
            super().__init__(2, np.repeat(g, 2), 2, ["angle", "far"], name, violation_tol)
        else:
            super().__init__(1, g, 2, ["angle"], name, violation_tol)

    def angle(self, rotation: np.ndarray) -> float:
        """``alpha`` for a rotation matrix (not on the hot path).

        Parameters
        ----------
        rotation : numpy.ndarray
            The frame rotation (3, 3).

        Returns
        -------
        float
            The angle (rad) between the rotated axis and the reference.
        """
        y = rotation @ self.axis
        return math.atan2(float(np.linalg.norm(np.cross(self.reference, y))), float(self.reference @ y))

    def regularized(self, alpha):
        """``f(alpha)`` of the rows (``alpha`` itself for the seed form): ``h = f(alpha) - max_angle``.

        Parameters
        ----------
        alpha : float or array_like
            Angles (rad).

        Returns
        -------
        numpy.ndarray
            ``f(alpha)``, the shape of ``alpha``.
        """
        alpha = np.asarray(alpha, dtype=float)
        z = self.axis_zone
        if z == 0.0:
            return alpha
        return np.where(alpha < z, (alpha * alpha + z * z) / (2.0 * z), alpha)

    def values_along(self, positions, quaternions) -> np.ndarray:
        """``h`` of both forms at every pose, vectorized over poses (see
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
        _, Q = as_poses(positions, quaternions)
        y = rotate_batch(Q, self.axis)
        s = np.linalg.norm(np.cross(self.reference, y), axis=1)
        f = self.regularized(np.arctan2(s, y @ self.reference))
        out = np.empty((Q.shape[0], self.size))
        out[:, 0] = f - self.max_angle
        if self.through_axis:  # the far row
            out[:, 1] = -f - self.max_angle + 2.0 * self.axis_zone
        return out

    def evaluate(self, kin, h, hdot, G, c) -> None:
        # Scalar arithmetic: one row of 3-vectors is faster in floats than in numpy calls.
        yx, yy, yz = kin.rotate(self._axis)
        rx, ry, rz = self._reference
        cx, cy, cz = ry * yz - rz * yy, rz * yx - rx * yz, rx * yy - ry * yx
        s = math.sqrt(cx * cx + cy * cy + cz * cz)
        alpha = math.atan2(s, rx * yx + ry * yy + rz * yz)
        z = self.axis_zone
        inside = alpha < z  # never for the seed form (z = 0)
        if inside:  # f = (alpha^2 + z^2) / (2 z), f' = alpha / z, f'' = 1 / z
            f, fp, fpp = (alpha * alpha + z * z) / (2.0 * z), alpha / z, 1.0 / z
        else:
            f, fp, fpp = alpha, 1.0, 0.0
        h[0] = f - self.max_angle
        far = self.through_axis
        if far:
            h[1] = -f - self.max_angle + 2.0 * z
        _, _, _, wx, wy, wz = kin.twist.tolist()
        # w x y, then c_dot = r x (w x y)
        ux, uy, uz = wy * yz - wz * yy, wz * yx - wx * yz, wx * yy - wy * yx
        dx, dy, dz = ry * uz - rz * uy, rz * ux - rx * uz, rx * uy - ry * ux
        wd = wx * dx + wy * dy + wz * dz
        if s < _DEGENERATE and not inside and alpha > 1.0:
            # alpha = pi: every rotation about an axis across r turns y back in; take a fixed one (the law asks
            # for z < 0, i.e. an angular acceleration about -n, which lowers alpha whatever n is): recovery has a
            # direction. (At pi itself alpha is at its maximum: a one-sided choice, not a derivative.)
            cx, cy, cz = self._across
            s = 1.0
        if s < _DEGENERATE:
            hdot[:] = 0.0
            G[:, 3:] = 0.0
            # at the axis (inside the zone) the limit of f'' alpha_dot^2 + f' w . n_dot is w . c_dot / z
            # (= |w x r|^2 / z); at alpha = pi no direction exists
            c[0] = wd / z if inside else 0.0
            if far:
                c[1] = -c[0]
            return
        nx, ny, nz = cx / s, cy / s, cz / s
        nd = nx * dx + ny * dy + nz * dz
        nw = nx * wx + ny * wy + nz * wz  # alpha_dot
        # f'' alpha_dot^2 + f' (w . n_dot), w . n_dot = (w . c_dot - alpha_dot (n . c_dot)) / s
        curv = fpp * nw * nw + fp * (wd - nw * nd) / s
        gx, gy, gz = fp * nx, fp * ny, fp * nz
        hdot[0] = fp * nw
        G[0, 3] = gx
        G[0, 4] = gy
        G[0, 5] = gz
        c[0] = curv
        if far:
            hdot[1] = -hdot[0]
            G[1, 3] = -gx
            G[1, 4] = -gy
            G[1, 5] = -gz
            c[1] = -curv
