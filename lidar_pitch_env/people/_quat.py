"""Vectorised unit-quaternion helpers, ``(x, y, z, w)`` order (PyBullet's), over leading axes."""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# q * p = L(q) p with L(q)[i, j] = _L_SIGN[i, j] * q[_L_INDEX[i, j]] (see left_matrix)
_L_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_L_SIGN = np.array([[1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]])

# R(q) = sum_kl _R_OF_QQ[kl, ij] q_k q_l for unit q (the homogeneous form, linear in q q^T)
_R_OF_QQ = np.zeros((16, 9))
for _ij, _terms in enumerate(
    (
        ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, 1)),
        ((0, 1, 2), (2, 3, -2)),
        ((0, 2, 2), (1, 3, 2)),
        ((0, 1, 2), (2, 3, 2)),
        ((0, 0, -1), (1, 1, 1), (2, 2, -1), (3, 3, 1)),
        ((1, 2, 2), (0, 3, -2)),
        ((0, 2, 2), (1, 3, -2)),
        ((1, 2, 2), (0, 3, 2)),
        ((0, 0, -1), (1, 1, -1), (2, 2, 1), (3, 3, 1)),
    )
):
    for _k, _l, _c in _terms:
        _R_OF_QQ[4 * _k + _l, _ij] = _c


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (rotate by ``b`` first, then by ``a``), broadcast."""
    a = np.asarray(a, dtype=float)
    return ((a[..., _L_INDEX] * _L_SIGN) @ np.asarray(b, dtype=float)[..., None])[..., 0]


def matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    qq = q[..., :, None] * q[..., None, :]
    return (qq.reshape(*q.shape[:-1], 16) @ _R_OF_QQ).reshape(*q.shape[:-1], 3, 3)


def conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse of a unit quaternion."""
    out = np.array(q, dtype=float, copy=True)
    out[..., :3] *= -1.0
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``, broadcast: ``R(q) v``."""
    return (matrices(q) @ np.asarray(v, dtype=float)[..., None])[..., 0]


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit length."""
    return q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]


def from_axis_angle(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rotation of ``angle_rad`` about the unit ``axis`` (broadcast)."""
    half = 0.5 * np.asarray(angle_rad, dtype=float)[..., None]
    return np.concatenate([np.asarray(axis, dtype=float) * np.sin(half), np.cos(half)], axis=-1)


def yaw(angle_rad: float) -> np.ndarray:
    """Rotation about +z."""
    return np.array([0.0, 0.0, np.sin(0.5 * angle_rad), np.cos(0.5 * angle_rad)])


def left_matrix(q: np.ndarray) -> np.ndarray:
    """The 4x4 matrix ``L`` with ``q * p = L @ p`` (so rows of quaternions map by ``P @ L.T``)."""
    x, y, z, w = q
    return np.array(
        [
            [w, -z, y, x],
            [z, w, -x, y],
            [-y, x, w, z],
            [-x, -y, -z, w],
        ]
    )


def slerp(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``a`` (``s = 0``) to ``b`` (``s = 1``), shortest path, broadcast."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    s = np.asarray(s, dtype=float)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    wb = np.where(near, s, np.sin(s * theta) / safe)
    return normalize(wa * a + wb * b)
