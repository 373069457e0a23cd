"""The RGB camera on the head: pinhole model, PyBullet CPU rendering, and the lidar-to-pixel matrix.

Camera frame (OpenCV): x right, y down, z forward. Head frame: x forward, y left, z up. The
camera and the lidar ride the same head, so the 3x4 matrix ``M = K [R | t]`` that maps a scan
point ``(x_L, y_L, 0)`` of the lidar frame to pixels (paper Eq. 5, docs/models.md §7) is constant:
``z_c [u, v, 1]^T = M [x_L, y_L, 0, 1]^T``. Pixel ``(u, v)`` is continuous: pixel column ``j``
covers ``j <= u < j + 1``.

The ground in closed form (``EnvConfig.camera_ground = "analytic"``, the default). TinyRenderer
costs a few hundred nanoseconds for every pixel a surface covers, and the ground's top face covers
half a frame or more. Its picture is simple: one flat colour (the renderer's lighting has no view
dependence on a flat face), and since the camera never rolls, every row of the image sees the
plane ``z = 0`` at one depth. So the ground is hidden from the renderer (alpha 0, which it skips)
and drawn back afterwards: a row is ground where the renderer's sample (row ``i`` is viewport
``y = H - 1 - i``) meets the plane within the far plane, and a pixel of such a row takes the
ground's colour and id where the renderer drew nothing or something deeper than the ground
(below it). The colour is read once an episode from a 2 x 2 render of the ground alone.
Against the renderer's own ground (``"render"``, the reference; ``tests/test_camera_ground.py``):
the rows covered are the same and the depths within 16 float32 ulps; a pixel differs only where
an object meets the ground at exactly the ground's depth (a tie in float32 that TinyRenderer's
internal arithmetic breaks either way): measured, 8 pixels in 1,050 frames, never a person's,
so the ground-truth boxes are unchanged (``docs/performance.md``).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from lidar_pitch_device.calibration import camera_intrinsics, lidar_to_pixel
from lidar_pitch_device.config import CameraConfig, HeadConfig
from lidar_pitch_env.camera_strips import render_strip
from lidar_pitch_env.scene import GROUND_HALF_EXTENT_M


class HeadCamera:
    """Pinhole camera rigidly on the head.

    :param config: image size, field of view and clipping planes.
    :param head: the head (pivot height, camera and lidar mounting).
    """

    def __init__(self, config: CameraConfig, head: HeadConfig) -> None:
        self.config = config
        self.head = head
        w, h = config.width_px, config.height_px
        self.intrinsics, self.vertical_fov_deg = camera_intrinsics(config)
        self.focal_px = float(self.intrinsics[0, 0])
        self.projection = pb.computeProjectionMatrixFOV(self.vertical_fov_deg, w / h, config.near_m, config.far_m)
        self.lidar_to_pixel = lidar_to_pixel(config, head)  # M (3 x 4)

    def pose(self, pitch_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eye position, forward and up vectors in the world at a pitch."""
        c, s = math.cos(pitch_rad), math.sin(pitch_rad)
        fwd = np.array([c, 0.0, s])
        up = np.array([-s, 0.0, c])
        ox, oy, oz = self.head.camera_offset_m
        eye = np.array([0.0, oy, self.head.pivot_height_m]) + ox * fwd + oz * up
        return eye, fwd, up

    def project_world(self, points: np.ndarray, pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (K, 2) and depths (K,) of world points seen at a pitch."""
        eye, fwd, up = self.pose(pitch_rad)
        left = np.cross(up, fwd)
        rel = points - eye
        cam = np.stack([-(rel @ left), -(rel @ up), rel @ fwd], axis=1)
        uvw = cam @ self.intrinsics.T
        return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]

    def view_matrix(self, pitch_rad: float) -> list[float]:
        """PyBullet's view matrix of the camera at a pitch."""
        eye, fwd, up = self.pose(pitch_rad)
        return pb.computeViewMatrix(eye.tolist(), (eye + fwd).tolist(), up.tolist())

    def render(self, client, pitch_rad: float, lighting: dict, ground: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
        """RGB image (H, W, 3) uint8 and segmentation mask (H, W) of body ids at a pitch; with
        ``ground`` (:meth:`ground_frame`) the ground, hidden from the renderer, is drawn back."""
        w, h = self.config.width_px, self.config.height_px
        return render_strip(client, w, h, self.view_matrix(pitch_rad), self.projection, lighting, 0, w, ground)

    def ground_fits(self) -> bool:
        """Whether every row of every frame meets the ground's top face whole or not at all: true
        when the farthest point the camera can see on ``z = 0`` (the far plane, at the frame's
        corner) lies inside the ground's square from wherever the eye is."""
        c = self.config
        half_w = math.radians(c.horizontal_fov_deg) / 2.0
        half_h = math.radians(self.vertical_fov_deg) / 2.0
        reach = c.far_m / (math.cos(half_w) * math.cos(half_h))
        eye = sum(abs(x) for x in self.head.camera_offset_m)  # the eye's farthest from the pivot's foot
        return reach + eye < GROUND_HALF_EXTENT_M

    def ground_rows(self, pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Which rows of the frame at a pitch the ground's top face covers, and its depth-buffer
        value in each (float32, PyBullet's ``[0, 1]`` depth), for rows whose sample ray (viewport
        ``y = H - 1 - i``) meets ``z = 0`` ahead of the camera between the near and far planes."""
        c = self.config
        h = c.height_px
        eye, fwd, up = self.pose(pitch_rad)
        # the sample ray of row i in the camera's (fwd, up) plane: fwd + s_i * up, s = tan of the angle
        ndc_y = 1.0 - 2.0 * (np.arange(h) + 1.0) / h
        s = ndc_y * math.tan(math.radians(self.vertical_fov_deg) / 2.0)
        down = -(fwd[2] + s * up[2])  # the ray's fall per unit of depth
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(down > 0.0, eye[2] / down, np.inf)  # view depth where it meets z = 0
        near, far = c.near_m, c.far_m
        covered = (depth >= near) & (depth <= far)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = far * (depth - near) / (depth * (far - near))
        return covered, np.where(covered, d, 1.0).astype(np.float32)

    def ground_frame(self, pitch_rad: float, layer: tuple[int, np.ndarray]) -> tuple:
        """The ``ground`` argument of :meth:`render` and :func:`render_strip` for a frame:
        ``(body id, colour, rows covered, depth per row)``."""
        covered, depth = self.ground_rows(pitch_rad)
        return layer[0], layer[1], covered, depth

    def boxes_from_mask(self, seg: np.ndarray, owner_of_body: np.ndarray, count: int) -> list[list[float] | None]:
        """Ground-truth box ``[x1, y1, x2, y2]`` of each of ``count`` owners, ``None`` when unseen.

        ``owner_of_body[body_id]`` gives the owner (person index) of each body id, -1 for none.
        One pass over the mask, then per owner over its own pixels only.
        """
        n_bodies = len(owner_of_body)
        # body id -> owner, with -1 (background) and out-of-range ids mapped to -1
        lut = np.concatenate([[-1], np.where(owner_of_body < count, owner_of_body, -1)]).astype(np.int64)
        ids = seg.ravel().astype(np.int64) + 1
        ids[(ids < 0) | (ids > n_bodies)] = 0
        owner = lut[ids]
        idx = np.flatnonzero(owner >= 0)
        boxes: list[list[float] | None] = [None] * count
        if not len(idx):
            return boxes
        own = owner[idx]
        order = np.argsort(own, kind="stable")
        own, idx = own[order], idx[order]
        starts = np.flatnonzero(np.r_[True, own[1:] != own[:-1]])
        ends = np.r_[starts[1:], len(own)]
        width = seg.shape[1]
        rows, cols = idx // width, idx % width
        for a, b in zip(starts.tolist(), ends.tolist()):
            if b - a >= self.config.min_box_pixels:
                r, c = rows[a:b], cols[a:b]
                boxes[int(own[a])] = [float(c.min()), float(r.min()), float(c.max() + 1), float(r.max() + 1)]
        return boxes


def probe_ground_colour(client, ground_id: int, lighting: dict) -> np.ndarray | None:
    """The ground's colour (3 uint8) as TinyRenderer shades it under ``lighting``: a 2 x 2 frame
    looking straight down at a corner of the ground, where no scenery or person stands; ``None``
    if anything else shows there."""
    corner = GROUND_HALF_EXTENT_M - 1.0
    view = pb.computeViewMatrix([corner, corner, 0.5], [corner, corner, 0.0], [1.0, 0.0, 0.0])
    projection = pb.computeProjectionMatrixFOV(10.0, 1.0, 0.01, 2.0)
    _, _, rgba, _, seg = client.getCameraImage(2, 2, view, projection, renderer=pb.ER_TINY_RENDERER, shadow=0,
                                               **lighting)
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(-1, 4)
    if not np.all(np.asarray(seg).ravel() == ground_id) or not np.all(rgba == rgba[0]):
        return None
    return rgba[0, :3].copy()


def random_lighting(rng: np.random.Generator) -> dict:
    """Randomised light for TinyRenderer (direction, colour, ambient/diffuse/specular)."""
    az = rng.uniform(0.0, 2.0 * math.pi)
    el = rng.uniform(math.radians(20.0), math.radians(80.0))
    direction = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    colour = np.clip(1.0 - rng.uniform(0.0, 0.25, 3), 0.0, 1.0)
    return {
        "lightDirection": direction,
        "lightColor": colour.tolist(),
        "lightAmbientCoeff": float(rng.uniform(0.3, 0.7)),
        "lightDiffuseCoeff": float(rng.uniform(0.3, 0.8)),
        "lightSpecularCoeff": float(rng.uniform(0.0, 0.2)),
    }


DEFAULT_LIGHTING = {
    "lightDirection": [0.5, 0.3, 0.8],
    "lightColor": [1.0, 1.0, 1.0],
    "lightAmbientCoeff": 0.5,
    "lightDiffuseCoeff": 0.6,
    "lightSpecularCoeff": 0.05,
}
