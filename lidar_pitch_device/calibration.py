"""The sensors' calibration geometry: the LMS111's beam layout and firing times, the camera's
intrinsics, and the lidar-to-pixel matrix (paper Eqs. 1 and 5, ``docs/models.md`` §1 and §7).

These are facts of the device that a real scanner's owner knows from its datasheet and its
calibration, so policies may use them; the simulator uses the same functions, so the two can
never disagree.
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device.config import CameraConfig, HeadConfig, LidarConfig

#: head axes (x forward, y left, z up) -> OpenCV camera axes (x right, y down, z forward)
HEAD_TO_CV = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def beam_angles_rad(lidar: LidarConfig) -> np.ndarray:
    """In-plane angle ``alpha`` of each beam (N,), 0 straight ahead, +/- half the field at the ends."""
    half = math.radians(lidar.field_of_view_deg) / 2.0
    return np.linspace(-half, half, lidar.num_beams)


def fire_offsets_s(lidar: LidarConfig) -> np.ndarray:
    """Firing time of each beam after its scan's start (N,): ``0.75 T i / (N - 1)`` (``docs/models.md`` §1)."""
    n = lidar.num_beams
    return lidar.sweep_fraction * lidar.scan_period_s * np.arange(n) / (n - 1)


def camera_intrinsics(camera: CameraConfig) -> tuple[np.ndarray, float]:
    """The pinhole matrix ``K`` (3 x 3) and the vertical field of view (deg) of the head camera."""
    w, h = camera.width_px, camera.height_px
    half_h = math.radians(camera.horizontal_fov_deg) / 2.0
    focal_px = (w / 2.0) / math.tan(half_h)
    k = np.array([[focal_px, 0.0, w / 2.0], [0.0, focal_px, h / 2.0], [0.0, 0.0, 1.0]])
    return k, math.degrees(2.0 * math.atan(math.tan(half_h) * h / w))


def lidar_to_pixel(camera: CameraConfig, head: HeadConfig) -> np.ndarray:
    """The 3 x 4 matrix ``M = K [R | t]`` mapping a lidar-frame point ``(x_L, y_L, 0, 1)`` to pixels (Eq. 5).

    Camera and lidar ride the same head, so ``M`` is constant: ``z_c [u, v, 1]^T = M [x_L, y_L, 0, 1]^T``.
    """
    k, _ = camera_intrinsics(camera)
    offset = np.asarray(head.lidar_offset_m) - np.asarray(head.camera_offset_m)
    return k @ np.hstack([HEAD_TO_CV, (HEAD_TO_CV @ offset)[:, None]])
