"""The ``rgb_array`` frame: the scene from the side (x forward, z up), drawn with numpy.

It shows the ground, the head and its scan plane at the current pitch, each person's upright
extent, and the points gathered so far (people red, static grey-blue, ground brown), a quick
read of where the scanner looks and what it has caught.
"""

from __future__ import annotations

import math

import numpy as np

WIDTH_PX, HEIGHT_PX = 640, 320
X_RANGE_M = (-1.0, 21.0)
Z_RANGE_M = (-0.5, 4.5)
_BACKGROUND = np.array([250, 250, 246], dtype=np.uint8)
_COLOURS = {"person": (210, 40, 40), "static": (90, 110, 150), "ground": (150, 120, 80)}


def _to_px(x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = (x - X_RANGE_M[0]) / (X_RANGE_M[1] - X_RANGE_M[0]) * (WIDTH_PX - 1)
    v = (Z_RANGE_M[1] - z) / (Z_RANGE_M[1] - Z_RANGE_M[0]) * (HEIGHT_PX - 1)
    return np.round(u).astype(np.int64), np.round(v).astype(np.int64)


def _plot(img: np.ndarray, x: np.ndarray, z: np.ndarray, colour) -> None:
    u, v = _to_px(np.asarray(x, dtype=float), np.asarray(z, dtype=float))
    ok = (u >= 0) & (u < WIDTH_PX) & (v >= 0) & (v < HEIGHT_PX)
    img[v[ok], u[ok]] = colour


def _line(img: np.ndarray, x0, z0, x1, z1, colour, samples: int = 400) -> None:
    s = np.linspace(0.0, 1.0, samples)
    _plot(img, x0 + (x1 - x0) * s, z0 + (z1 - z0) * s, colour)


def side_view(points_xyz: np.ndarray, owner: np.ndarray, pivot_height_m: float, pitch_rad: float,
              people: list[tuple[float, float, float]], range_m: float) -> np.ndarray:
    """Draw the side view; ``people`` holds (forward distance, lateral offset, height) each."""
    img = np.empty((HEIGHT_PX, WIDTH_PX, 3), dtype=np.uint8)
    img[:] = _BACKGROUND
    for metre in range(0, 21, 5):  # distance ticks
        _line(img, metre, Z_RANGE_M[0], metre, Z_RANGE_M[0] + 0.15, (160, 160, 160), 20)
    _line(img, X_RANGE_M[0], 0.0, X_RANGE_M[1], 0.0, (120, 100, 70))
    for x, _, height in people:
        for dx in (-0.2, 0.2):
            _line(img, x + dx, 0.0, x + dx, height, (240, 170, 170), 100)
    if len(points_xyz):
        pts = np.asarray(points_xyz)
        for name, sel in (("ground", owner == -2), ("static", owner == -1), ("person", owner >= 0)):
            _plot(img, pts[sel, 0], pts[sel, 2], _COLOURS[name])
    # the head and its scan plane (its trace in the x-z plane)
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    _line(img, 0.0, 0.0, 0.0, pivot_height_m, (40, 40, 40), 50)
    _line(img, 0.0, pivot_height_m, range_m * c, pivot_height_m + range_m * s, (30, 140, 60), 800)
    u, v = _to_px(np.array([0.0]), np.array([pivot_height_m]))
    img[max(0, v[0] - 3): v[0] + 4, max(0, u[0] - 3): u[0] + 4] = (20, 20, 20)
    return img
