"""Unit quaternions, scalar first ``(w, x, y, z)`` as in the seed.

Pinocchio stores ``(x, y, z, w)``; convert with :func:`to_xyzw` / :func:`from_xyzw` at that boundary only.
"""

from __future__ import annotations

import math

import numpy as np


def quat_to_matrix(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrix of the unit quaternion ``q = (w, x, y, z)``."""
    w, x, y, z = q
    if out is None:
        out = np.empty((3, 3))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    out[0, 0] = 1 - 2 * (yy + zz)
    out[0, 1] = 2 * (xy - wz)
    out[0, 2] = 2 * (xz + wy)
    out[1, 0] = 2 * (xy + wz)
    out[1, 1] = 1 - 2 * (xx + zz)
    out[1, 2] = 2 * (yz - wx)
    out[2, 0] = 2 * (xz - wy)
    out[2, 1] = 2 * (yz + wx)
    out[2, 2] = 1 - 2 * (xx + yy)
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation by angle ``|v|`` about ``v / |v|`` (the exponential map)."""
    angle = math.sqrt(float(rotation_vector @ rotation_vector))
    half = 0.5 * angle
    # sin(half)/angle -> 1/2 as angle -> 0; the series keeps it accurate below 1e-4 rad
    k = math.sin(half) / angle if angle > 1e-4 else 0.5 - angle * angle / 48.0
    return np.array([math.cos(half), k * rotation_vector[0], k * rotation_vector[1], k * rotation_vector[2]])


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion (the shortest rotation: ``q`` and ``-q`` give the same)."""
    w = q[0] if q[0] >= 0 else -q[0]
    v = q[1:] if q[0] >= 0 else -q[1:]
    s = math.sqrt(float(v @ v))
    if s < 1e-12:
        return 2.0 * v
    return 2.0 * math.atan2(s, w) / s * v


def integrate_world(q: np.ndarray, angular_velocity: np.ndarray, dt: float) -> np.ndarray:
    """One step of ``q_dot = 1/2 [0, w] * q`` (w in the world frame) on the unit sphere, renormalized."""
    q_next = quat_multiply(quat_exp(angular_velocity * dt), q)
    return q_next / math.sqrt(float(q_next @ q_next))


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def to_xyzw(q: np.ndarray) -> np.ndarray:
    """``(w, x, y, z)`` -> Pinocchio's ``(x, y, z, w)``."""
    return np.array([q[1], q[2], q[3], q[0]])


def from_xyzw(q: np.ndarray) -> np.ndarray:
    """Pinocchio's ``(x, y, z, w)`` -> ``(w, x, y, z)``."""
    return np.array([q[3], q[0], q[1], q[2]])


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_to_matrix(rotation_vector: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp([v]x)`` (Rodrigues)."""
    angle = math.sqrt(float(rotation_vector @ rotation_vector))
    K = skew(rotation_vector)
    if angle < 1e-8:
        return np.eye(3) + K + 0.5 * (K @ K)
    return np.eye(3) + (math.sin(angle) / angle) * K + ((1 - math.cos(angle)) / angle**2) * (K @ K)
