"""Argument checks shared by every public constructor.

Each check raises ``ValueError`` (or ``TypeError``) with a message that names the parameter and says what is
wrong, so bad input never turns into a silent wrong answer further down the pipeline.
"""

from __future__ import annotations

import math

import numpy as np

QUATERNION_TOLERANCE = 1e-6
"""A quaternion whose norm differs from 1 by more than this is refused; within it, it is renormalized."""


def as_vector(value, name: str, size: int | None = None, *, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a float64 1-D array, refusing wrong shapes and NaN (and inf unless allowed)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers, got {value!r}") from exc
    if arr.ndim == 0 and size is None:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"shape ({size},)" if size is not None else "a 1-D array"
        raise ValueError(f"{name} must have {want}, got shape {arr.shape}")
    check_finite(arr, name, allow_inf=allow_inf)
    return arr


def as_matrix(value, name: str, cols: int) -> np.ndarray:
    """Return ``value`` as a float64 (m, cols) array; a single row of length ``cols`` becomes (1, cols)."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == cols:
        arr = arr.reshape(1, cols)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ValueError(f"{name} must have shape (m, {cols}), got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str, *, allow_inf: bool = False) -> None:
    if allow_inf:
        if np.isnan(arr).any():
            raise ValueError(f"{name} contains NaN")
    elif not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")


def as_unit_quaternion(value, name: str = "quaternion") -> np.ndarray:
    """A (w, x, y, z) quaternion; renormalized if its norm is within 1e-6 of 1, refused otherwise."""
    q = as_vector(value, name, 4)
    norm = math.sqrt(float(q @ q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise ValueError(
            f"{name} must be a unit quaternion (w, x, y, z); its norm is {norm:.9g} "
            f"(tolerance {QUATERNION_TOLERANCE:g})"
        )
    return q / norm


def as_gamma(value, name: str, rows: int) -> np.ndarray:
    """Per-row braking parameter: a scalar or one value per row, every one finite and < 0."""
    g = np.array(value, dtype=float)
    if g.ndim == 0:
        g = np.full(rows, float(g))
    if g.shape != (rows,):
        raise ValueError(f"{name} must be a scalar or have shape ({rows},), got shape {g.shape}")
    if not np.isfinite(g).all():
        raise ValueError(f"{name} contains NaN or inf")
    if (g >= 0).any():
        raise ValueError(f"{name} must be < 0 (the braking a row may count on), got {g.tolist()}")
    return g


def positive(value, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def unit_vector(value, name: str) -> np.ndarray:
    v = as_vector(value, name, 3)
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / norm


def as_poses(positions, quaternions) -> tuple[np.ndarray, np.ndarray]:
    """Poses along a trajectory: ``positions`` (N, 3) and unit ``quaternions`` (w, x, y, z) (N, 4), one N, finite.

    Quaternions are taken as given (a recorded trajectory is normalized by the system that produced it)."""
    P = np.asarray(positions, dtype=float)
    Q = np.asarray(quaternions, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got shape {P.shape}")
    if Q.ndim != 2 or Q.shape[1] != 4:
        raise ValueError(f"quaternions must have shape (N, 4) (w, x, y, z), got shape {Q.shape}")
    if P.shape[0] != Q.shape[0]:
        raise ValueError(f"positions and quaternions must have one length, got {P.shape[0]} and {Q.shape[0]}")
    check_finite(P, "positions")
    check_finite(Q, "quaternions")
    return P, Q
