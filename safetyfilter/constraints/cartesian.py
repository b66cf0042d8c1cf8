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

    Raises
    ------
    ValueError
        A bad ``gamma`` or a number of labels other than ``k`` (see :class:`~safetyfilter.Constraint`).
    """

    constant_gradient = True

    def __init__(self, S: np.ndarray, d: np.ndarray, gamma, labels, name: str):
        self.S = np.ascontiguousarray(S, dtype=float)
        self.d = np.ascontiguousarray(d, dtype=float)
        self._G = np.hstack([self.S, np.zeros_like(self.S)])  # hdot = [S, 0] [v; w]
        super().__init__(self.S.shape[0], gamma, 2, labels, name)

    def prepare(self, G: np.ndarray, c: np.ndarray) -> None:
        G[:, :3] = self.S
        G[:, 3:] = 0.0
        c[:] = 0.0

    def evaluate(self, kin, h, hdot, G, c) -> None:
        self.S.dot(kin.position, out=h)
        h -= self.d
        self._G.dot(kin.twist, out=hdot)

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

    Raises
    ------
    ValueError
        ``lower`` or ``upper`` not (3,) or NaN, ``lower > upper`` on an axis, no finite bound at all, or a bad
        ``gamma``.
    """

    def __init__(self, lower, upper, gamma, name: str = "box"):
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
        super().__init__(np.array(rows), np.array(offsets), gamma, labels, name)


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

    Raises
    ------
    ValueError
        Shapes that do not match, NaN or inf, a normal that cannot be normalized (see above), or a bad ``gamma``.
    """

    def __init__(self, normal, offset, gamma, name: str = "halfspace"):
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
        super().__init__(unit, off, gamma, labels, name)


@strict_keywords
class Sphere(Constraint):
    """Distance to centres: keep inside (``|p - c| <= r``) or outside (``|p - c| >= r``).

    With ``delta = p - c``, ``rho = |delta|``, ``n = delta / rho`` and ``s = +1`` (``keep="in"``) or ``-1``
    (``keep="out"``): ``h = s (rho - r)``, ``hdot = s n . v``, gradient ``s [n, 0]`` and curvature
    ``c = s (|v|^2 - (n . v)^2) / rho``. At the centre (``rho -> 0``) the gradient is undefined; the row is then
    far inside (keep-in) or deep in violation (keep-out) and its gradient and curvature are set to zero.
    ``center`` is (3,) or (m, 3), ``radius`` scalar or (m,).

    Parameters
    ----------
    center : array_like
        The centres, (3,) or (m, 3), metres.
    radius : float or array_like
        The radii (> 0), scalar or (m,).
    gamma : float or array_like
        The braking each row may count on (< 0, m/s^2), scalar or (m,).
    keep : str
        ``"in"`` (stay inside every sphere) or ``"out"`` (stay outside).
    name : str
        The prefix of the rows' labels.

    Raises
    ------
    ValueError
        ``keep`` not ``"in"``/``"out"``, shapes that do not match, a radius <= 0, NaN or inf, or a bad ``gamma``.
    """

    def __init__(self, center, radius, gamma, keep: str = "in", name: str = "sphere"):
        if keep not in ("in", "out"):
            raise ConfigurationError(f"{name}: keep must be 'in' or 'out', got {keep!r}")
        C = as_matrix(center, f"{name}: center", 3)
        r = as_vector(radius, f"{name}: radius")
        if r.shape[0] not in (1, C.shape[0]):
            raise ConfigurationError(f"{name}: radius must be a scalar or have shape ({C.shape[0]},)")
        r = np.broadcast_to(r, (C.shape[0],)).copy()
        if (r <= 0).any():
            raise ConfigurationError(f"{name}: radius must be > 0, got {r.tolist()}")
        self.center, self.radius, self.keep = C, r, keep
        self._sign = 1.0 if keep == "in" else -1.0
        labels = [keep] if C.shape[0] == 1 else [f"{keep}{i}" for i in range(C.shape[0])]
        super().__init__(C.shape[0], gamma, 2, labels, name)

    def evaluate(self, kin, h, hdot, G, c) -> None:
        s = self._sign
        delta = kin.position - self.center
        rho = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        safe = rho > 1e-12
        inv = np.divide(1.0, rho, out=np.zeros_like(rho), where=safe)
        n = delta * inv[:, None]
        v = kin.twist[:3]
        nv = n @ v
        np.multiply(rho - self.radius, s, out=h)
        np.multiply(nv, s, out=hdot)
        np.multiply(n, s, out=G[:, :3])
        G[:, 3:] = 0.0
        np.multiply((v @ v - nv * nv) * inv, s, out=c)

    def values_along(self, positions, quaternions) -> np.ndarray:
        """``h = s (|p - c| - r)`` at every pose, for every centre at once (see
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
        return self._sign * (rho - self.radius)
