"""Position constraints on the controlled frame: boxes, half-spaces, spheres."""

from __future__ import annotations

import numpy as np

from .._validation import as_matrix, as_poses, as_vector, strict_keywords
from ..errors import ConfigurationError
from .base import Constraint

_MIN_NORMAL = 1e-12
"""A half-space normal shorter than this is refused (a direction computed from nearly equal points)."""


class LinearPositionConstraint(Constraint):
    """Rows linear in the frame position: ``h = S p - d``.

    ``hdot = S v``; the gradient ``G = [S, 0]`` is constant and the curvature ``c = 0``, so the pseudo input is
    ``z = S a`` on the Cartesian system (and ``S (J_lin u + drift_lin)`` on a manipulator).

    The base of :class:`~safetyfilter.CartesianBox` and :class:`~safetyfilter.HalfSpace`, which build ``S`` and
    ``d`` from their bounds; its arguments are not validated beyond the :class:`~safetyfilter.Constraint` ones.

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

    Raises
    ------
    ValueError
        A bad ``gamma`` or a number of labels other than ``k`` (see :class:`~safetyfilter.Constraint`).
    """

    constant_gradient = True
    _parameters = ("S", "d")

    def __init__(self, S: np.ndarray, d: np.ndarray, gamma, labels, name: str, violation_tol=None):
        self.S = np.ascontiguousarray(S, dtype=float)
        self.d = np.ascontiguousarray(d, dtype=float)
        self._G = np.hstack([self.S, np.zeros_like(self.S)])  # hdot = [S, 0] [v; w]
        super().__init__(self.S.shape[0], gamma, 2, labels, name, violation_tol)

    def prepare(self, G: np.ndarray, c: np.ndarray) -> None:
        G[:, :3] = self.S
        G[:, 3:] = 0.0
        c[:] = 0.0

    def evaluate(self, kin, h, hdot, G, c) -> None:
        # h = S p - d and hdot = S v, summed over x, y, z in this order (the compiled core sums as this does: a
        # BLAS product may sum in another order, and a state sliding along a face has h at round-off of 0)
        S, p, v = self.S, kin.position, kin.twist
        np.multiply(S[:, 0], p[0], out=h)
        h += S[:, 1] * p[1]
        h += S[:, 2] * p[2]
        h -= self.d
        np.multiply(S[:, 0], v[0], out=hdot)
        hdot += S[:, 1] * v[1]
        hdot += S[:, 2] * v[2]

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


@strict_keywords
class CartesianBox(LinearPositionConstraint):
    """Axis-aligned box ``lower <= p <= upper`` (the seed paper's equation (17): ``h = [p_min - p; p - p_max]``).

    Infinite bounds are allowed and produce no row. Rows are ordered as (17): the finite lower bounds
    (x, y, z), then the finite upper bounds. ``gamma`` is a scalar or one value per produced row.

    Parameters
    ----------
    lower, upper : array_like
        The box's corners (3,), metres; ``-inf`` / ``+inf`` leave an axis open on that side.
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2): a scalar or one value per produced row.
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        ``lower`` or ``upper`` not (3,) or NaN, ``lower > upper`` on an axis, no finite bound at all, or a bad
        ``gamma``.
    """

    _parameters = ("lower", "upper")

    def __init__(self, lower, upper, gamma, name: str = "box", *, violation_tol=None):
        lower = as_vector(lower, f"{name}: lower", 3, allow_inf=True)
        upper = as_vector(upper, f"{name}: upper", 3, allow_inf=True)
        if (lower > upper).any():
            bad = [ax for ax, lo, up in zip("xyz", lower, upper, strict=True) if lo > up]
            raise ConfigurationError(f"{name}: lower > upper on axis {', '.join(bad)} "
                                     f"(lower={lower.tolist()}, upper={upper.tolist()})")
        if (lower == np.inf).any() or (upper == -np.inf).any():
            raise ConfigurationError(f"{name}: lower may not be +inf and upper may not be -inf")
        rows, offsets, labels = [], [], []
        for i, ax in enumerate("xyz"):
            if np.isfinite(lower[i]):
                rows.append(-np.eye(3)[i])
                offsets.append(-lower[i])
                labels.append(f"{ax}_min")
        for i, ax in enumerate("xyz"):
            if np.isfinite(upper[i]):
                rows.append(np.eye(3)[i])
                offsets.append(upper[i])
                labels.append(f"{ax}_max")
        if not rows:
            raise ConfigurationError(f"{name}: every bound is infinite; the box has no rows")
        self.lower, self.upper = lower, upper
        super().__init__(np.array(rows), np.array(offsets), gamma, labels, name, violation_tol)


@strict_keywords
class HalfSpace(LinearPositionConstraint):
    """Half-spaces ``n_i^T p <= d_i``; ``normal`` is (3,) or (m, 3), ``offset`` scalar or (m,).

    Normals are normalized (and offsets scaled with them) so that ``h`` is a signed distance in metres and
    ``gamma`` an acceleration along the normal. A ``ValueError`` names the rows whose normal cannot be
    normalized: shorter than 1e-12 (zero, or a direction lost to round-off), a norm that overflows (such as
    ``[1e308, 1e308, 0]``), or an ``offset / |normal|`` that overflows. Many planes in one ``HalfSpace`` are
    evaluated as one matrix
    product: prefer that to many one-row objects.

    Parameters
    ----------
    normal : array_like
        The outward normals, (3,) or (m, 3); normalized here.
    offset : float or array_like
        ``d``, a scalar or (m,), metres along the normal before normalization.
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2), scalar or (m,).
    name : str
        The prefix of the rows' labels.
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        Shapes that do not match, NaN or inf, a normal that cannot be normalized (see above), or a bad ``gamma``.
    """

    _parameters = ("normal", "offset")

    def __init__(self, normal, offset, gamma, name: str = "halfspace", *, violation_tol=None):
        N = as_matrix(normal, f"{name}: normal", 3)
        d = as_vector(offset, f"{name}: offset")
        if d.shape[0] not in (1, N.shape[0]):
            raise ConfigurationError(f"{name}: offset must be a scalar or have shape ({N.shape[0]},), got {d.shape}")
        d = np.broadcast_to(d, (N.shape[0],))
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
        labels = [str(i) for i in range(N.shape[0])] if N.shape[0] > 1 else ["plane"]
        super().__init__(unit, off, gamma, labels, name, violation_tol)
        self.normal, self.offset = self.S, self.d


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
    violation_tol : float or array_like, optional
        How far above 0 a row's ``h`` may be and still count as inside the set, in the row's unit, a scalar or
        one per row (:attr:`~safetyfilter.Constraint.violation_tol`); default 1e-9.

    Raises
    ------
    ValueError
        ``keep`` not ``"in"``/``"out"``, shapes that do not match, a radius <= 0, NaN or inf, a bad ``gamma``,
        a ``center_zone`` outside ``(0, r / 2]`` or given with ``keep="out"``.
    """

    _parameters = ("center", "radius", "keep", "center_zone")

    def __init__(self, center, radius, gamma, keep: str = "in", name: str = "sphere", center_zone=None, *,
                 violation_tol=None):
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
        self.center, self.radius, self.keep, self.center_zone = C, r, keep, zone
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

    def evaluate(self, kin, h, hdot, G, c) -> None:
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
