"""The box-selected layer of the SDSN (paper §3.2.1, Eqs. 5–6; docs/models.md §7).

Camera and lidar ride the same head, so one ``3×4`` matrix ``M = K [R | t]`` takes a scan point
from the lidar frame to pixels (Eq. 5):

    z_c [u, v, 1]ᵀ = M [x_L, y_L, 0, 1]ᵀ,   (x_L, y_L) = (d cos α, d sin α)

Lidar frame: x forward, y left, the scan plane ``z_L = 0``, beam angle ``α`` from x toward y.
A point is kept for a box ``(u₁, v₁, u₂, v₂)`` when (Eq. 6)

    u₁ + u_d ≤ u ≤ u₂ − u_d,   v₁ ≤ v ≤ v₂,   z_c > 0

``u_d``, the pixel deflation factor, drops the points at the box's left and right edges, which
mostly belong to the background; ``z_c > 0`` drops points behind the camera (which the
division by ``z_c`` would otherwise fold into the image). Returns with a non-finite or
non-positive range (no return) are never kept. Pixels ``(u, v)`` are in the same convention as
the detector's boxes (u to the right, v down).
"""

from __future__ import annotations

import numpy as np

from lidar_pitch_device import validate as v


def projection_matrix(intrinsics: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """``M = K [R | t]`` (``3×4``) from the camera intrinsics ``K`` and the lidar-to-camera pose.

    :param intrinsics: ``K``, ``3×3``.
    :param rotation: ``R``, ``3×3``, lidar axes to camera axes (camera: x right, y down, z along
        the optical axis).
    :param translation: ``t``, the lidar origin in the camera frame (m).
    """
    k = np.asarray(intrinsics, dtype=np.float64)
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64).reshape(3, 1)
    v.require(k.shape == (3, 3) and r.shape == (3, 3), "intrinsics/rotation", "must be 3×3")
    return k @ np.hstack([r, t])


def project_scan(matrix: np.ndarray, ranges_m: np.ndarray, angles_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and depths of a scan's points (Eq. 5).

    :param matrix: ``M``, ``3×4``.
    :param ranges_m: ``(N,)`` ranges ``d``.
    :param angles_rad: ``(N,)`` beam angles ``α``.
    :returns: ``uv (N, 2)`` (``nan`` where ``z_c <= 0`` or the range is invalid) and ``z_c (N,)``.
    """
    m = np.asarray(matrix, dtype=np.float64)
    v.require(m.shape == (3, 4), "matrix", f"must be 3×4, got {m.shape}")
    d = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    v.require(d.shape == a.shape, "ranges_m/angles_rad", f"lengths differ: {d.shape} and {a.shape}")
    valid = np.isfinite(d) & (d > 0)
    d0 = np.where(valid, d, 0.0)
    # z_c [u, v, 1]ᵀ = M [d cos α, d sin α, 0, 1]ᵀ
    uvw = np.outer(d0 * np.cos(a), m[:, 0]) + np.outer(d0 * np.sin(a), m[:, 1]) + m[:, 3]
    depth = np.where(valid, uvw[:, 2], np.nan)
    front = valid & (uvw[:, 2] > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.where(front[:, None], uvw[:, :2] / uvw[:, 2:3], np.nan)
    return uv, depth


def box_select_mask(
    matrix: np.ndarray,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    boxes: np.ndarray,
    deflation_px: float = 0.0,
) -> np.ndarray:
    """Which points each box keeps (Eq. 6), vectorised over boxes and points.

    :param matrix: ``M``, ``3×4``.
    :param ranges_m: ``(N,)`` ranges ``d``.
    :param angles_rad: ``(N,)`` beam angles ``α``.
    :param boxes: ``(B, 4+)`` rows ``[u₁, v₁, u₂, v₂, ...]`` in pixels (a detector's output:
        extra columns such as the score are ignored).
    :param deflation_px: ``u_d >= 0``.
    :returns: ``bool (B, N)``.
    """
    v.non_negative(deflation_px, "deflation_px")
    b = np.asarray(boxes, dtype=np.float64)
    b = b.reshape(0, 4) if b.size == 0 else b
    v.require(b.ndim == 2 and b.shape[1] >= 4, "boxes", f"must be (B, 4+), got {b.shape}")
    uv, _ = project_scan(matrix, ranges_m, angles_rad)
    u, vv = uv[None, :, 0], uv[None, :, 1]  # nan compares False: behind-camera points drop out
    u1, v1, u2, v2 = (b[:, k, None] for k in range(4))
    return (u >= u1 + deflation_px) & (u <= u2 - deflation_px) & (vv >= v1) & (vv <= v2)


def box_select(
    matrix: np.ndarray,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    boxes: np.ndarray,
    deflation_px: float = 0.0,
) -> list[np.ndarray]:
    """Per box, the indices of the scan points it keeps (see :func:`box_select_mask`)."""
    mask = box_select_mask(matrix, ranges_m, angles_rad, boxes, deflation_px)
    return [np.flatnonzero(row) for row in mask]
