"""Static scenery: ``outdoor`` (open ground, poles, trees, a building), ``lab`` (a room with
furniture) and ``empty`` (ground only).

The layout and colours are drawn from the episode's generator at reset. The ground's top face is
the plane ``z = 0`` (the ray caster relies on this to resolve rays that meet nothing else).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

GROUND_HALF_EXTENT_M = 60.0


@dataclass
class Scenery:
    """What was built: the ground's id and every other static body's id."""

    ground_id: int
    obstacle_ids: list[int]


def _rgba(rng: np.random.Generator, base: tuple[float, float, float], spread: float) -> list[float]:
    col = np.clip(np.asarray(base) + rng.uniform(-spread, spread, 3), 0.0, 1.0)
    return [float(col[0]), float(col[1]), float(col[2]), 1.0]


def _box(client, half_m, pos_m, rgba, yaw_rad: float = 0.0) -> int:
    col = client.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half_m))
    vis = client.createVisualShape(pb.GEOM_BOX, halfExtents=list(half_m), rgbaColor=rgba)
    orn = client.getQuaternionFromEuler([0.0, 0.0, yaw_rad])
    return client.createMultiBody(0.0, col, vis, basePosition=list(pos_m), baseOrientation=orn)


def _cylinder(client, radius_m, height_m, pos_m, rgba) -> int:
    # Collision as a capsule of the same radius and overall height (a rounded top): Bullet casts
    # rays at a cylinder by a convex sweep, about 7 us a ray, against 1.5 us for a capsule.
    col = client.createCollisionShape(pb.GEOM_CAPSULE, radius=radius_m, height=max(height_m - 2 * radius_m, 1e-3))
    vis = client.createVisualShape(pb.GEOM_CYLINDER, radius=radius_m, length=height_m, rgbaColor=rgba)
    return client.createMultiBody(0.0, col, vis, basePosition=list(pos_m))


def _sphere(client, radius_m, pos_m, rgba) -> int:
    col = client.createCollisionShape(pb.GEOM_SPHERE, radius=radius_m)
    vis = client.createVisualShape(pb.GEOM_SPHERE, radius=radius_m, rgbaColor=rgba)
    return client.createMultiBody(0.0, col, vis, basePosition=list(pos_m))


def _side_position(rng: np.random.Generator, range_m: tuple[float, float], keep_clear_deg: float) -> tuple[float, float]:
    """A point in a distance band, outside the front sector where the scenarios' people walk."""
    r = rng.uniform(*range_m)
    side = rng.choice([-1.0, 1.0])
    az = side * math.radians(rng.uniform(keep_clear_deg, 150.0))
    return r * math.cos(az), r * math.sin(az)


def build_outdoor(client, rng: np.random.Generator) -> Scenery:
    ground = _box(client, (GROUND_HALF_EXTENT_M, GROUND_HALF_EXTENT_M, 0.05), (0, 0, -0.05), _rgba(rng, (0.35, 0.45, 0.3), 0.1))
    ids: list[int] = []
    for _ in range(int(rng.integers(4, 8))):  # poles
        x, y = _side_position(rng, (3.0, 18.0), 40.0)
        h = rng.uniform(2.5, 4.0)
        ids.append(_cylinder(client, rng.uniform(0.04, 0.08), h, (x, y, h / 2), _rgba(rng, (0.5, 0.5, 0.55), 0.15)))
    for _ in range(int(rng.integers(3, 6))):  # trees: trunk and crown
        x, y = _side_position(rng, (5.0, 19.0), 45.0)
        h = rng.uniform(1.8, 3.0)
        ids.append(_cylinder(client, rng.uniform(0.1, 0.2), h, (x, y, h / 2), _rgba(rng, (0.4, 0.28, 0.15), 0.08)))
        ids.append(_sphere(client, rng.uniform(0.8, 1.4), (x, y, h + 0.6), _rgba(rng, (0.2, 0.5, 0.2), 0.12)))
    bx = rng.uniform(24.0, 32.0)  # a building at distance (seen by the camera, beyond the lidar)
    ids.append(
        _box(client, (4.0, rng.uniform(8.0, 14.0), rng.uniform(3.0, 6.0)), (bx, rng.uniform(-8, 8), 3.0),
             _rgba(rng, (0.7, 0.65, 0.6), 0.15), yaw_rad=rng.uniform(-0.3, 0.3))
    )
    return Scenery(ground, ids)


def build_lab(client, rng: np.random.Generator) -> Scenery:
    ground = _box(client, (GROUND_HALF_EXTENT_M, GROUND_HALF_EXTENT_M, 0.05), (0, 0, -0.05), _rgba(rng, (0.55, 0.55, 0.5), 0.1))
    x0, x1 = -2.0, rng.uniform(9.0, 12.0)
    half_y = rng.uniform(4.0, 5.5)
    height = rng.uniform(2.8, 3.5)
    wall = _rgba(rng, (0.85, 0.85, 0.8), 0.1)
    t = 0.1
    cx = 0.5 * (x0 + x1)
    ids = [
        _box(client, (t, half_y, height / 2), (x1 + t, 0, height / 2), wall),
        _box(client, (t, half_y, height / 2), (x0 - t, 0, height / 2), wall),
        _box(client, (0.5 * (x1 - x0), t, height / 2), (cx, half_y + t, height / 2), wall),
        _box(client, (0.5 * (x1 - x0), t, height / 2), (cx, -half_y - t, height / 2), wall),
        _box(client, (0.5 * (x1 - x0), half_y, t), (cx, 0, height + t), _rgba(rng, (0.9, 0.9, 0.9), 0.05)),
    ]
    for _ in range(int(rng.integers(3, 7))):  # tables and cabinets along the side walls
        side = rng.choice([-1.0, 1.0])
        x = rng.uniform(1.5, x1 - 1.0)
        if rng.random() < 0.5:
            half = (rng.uniform(0.5, 0.8), 0.35, 0.375)
        else:
            half = (0.3, rng.uniform(0.4, 0.6), rng.uniform(0.8, 1.0))
        y = side * (half_y - half[1] - 0.05)
        ids.append(_box(client, half, (x, y, half[2]), _rgba(rng, (0.5, 0.4, 0.3), 0.2)))
    return Scenery(ground, ids)


def build_empty(client, rng: np.random.Generator) -> Scenery:
    ground = _box(client, (GROUND_HALF_EXTENT_M, GROUND_HALF_EXTENT_M, 0.05), (0, 0, -0.05), _rgba(rng, (0.4, 0.45, 0.35), 0.1))
    return Scenery(ground, [])


BUILDERS = {"outdoor": build_outdoor, "lab": build_lab, "empty": build_empty}


def build_scene(name: str, client, rng: np.random.Generator) -> Scenery:
    """Build the named scene into ``client`` (names: ``outdoor``, ``lab``, ``empty``)."""
    if name not in BUILDERS:
        raise ValueError(f"scene: unknown scene {name!r}; valid: {sorted(BUILDERS)}")
    return BUILDERS[name](client, rng)
