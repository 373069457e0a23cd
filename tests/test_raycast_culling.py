"""The culled ray caster returns exactly what casting every ray in Bullet returns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidar_pitch_device.config import HeadConfig, LidarConfig
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.lidar import LidarModel
from lidar_pitch_env.raycast import AngularMask, RayCaster, angular_bounds, direction_angles, inside_bounds
from lidar_pitch_env.scene import build_scene


@pytest.mark.parametrize("scene", ["outdoor", "lab"])
def test_culling_is_exact(scene):
    client = connect()
    try:
        scenery = build_scene(scene, client, np.random.default_rng(3))
        lidar = LidarModel(LidarConfig(), HeadConfig())
        mask = AngularMask(lidar.pivot_m)
        for body in scenery.obstacle_ids:
            lo, hi = client.getAABB(body)
            mask.add_box(np.asarray(lo), np.asarray(hi))
        caster = RayCaster(client, 20.0)
        caster.ground_id = scenery.ground_id
        rng = np.random.default_rng(0)
        beams = np.tile(np.arange(541), 8)
        pitch = np.repeat(np.radians(rng.uniform(-40, 50, 8)), 541)
        o, d = lidar.origins(pitch), lidar.directions(beams, pitch)
        az, el = direction_angles(d)
        culled = caster.cast(o, d, mask.contains(az, el))
        full = caster.cast(o, d, np.ones(len(o), dtype=bool))
        assert np.array_equal(culled[1], full[1])
        finite = np.isfinite(full[0])
        assert np.array_equal(np.isfinite(culled[0]), finite)
        assert np.allclose(culled[0][finite], full[0][finite], atol=1e-6)
        if scene == "outdoor":
            assert mask.contains(az, el).mean() < 0.6  # the point: most rays skip Bullet
    finally:
        client.disconnect()


def test_angular_bounds_contain_every_corner_direction():
    rng = np.random.default_rng(1)
    origin = np.array([0.0, 0.0, 0.6])
    for _ in range(200):
        lo = rng.uniform(-10, 10, 3)
        hi = lo + rng.uniform(0.05, 3, 3)
        b = angular_bounds(lo, hi, origin)
        pts = rng.uniform(lo, hi, (200, 3)) - origin
        d = pts / np.linalg.norm(pts, axis=1, keepdims=True)
        az, el = direction_angles(d)
        assert inside_bounds(az, el, b, margin_rad=1e-9).all()


def test_a_box_overhead_covers_every_azimuth():
    assert angular_bounds(np.array([-1.0, -1.0, 2.0]), np.array([1.0, 1.0, 3.0]), np.zeros(3)) is None
    assert math.isfinite(angular_bounds(np.array([2.0, -1.0, 0.0]), np.array([3.0, 1.0, 1.0]), np.zeros(3))[0])


@pytest.mark.parametrize("scenario", ["multi-target", "lab", "paper-5ms", "paper-random"])
def test_world_culling_with_people_is_exact(scenario):
    """The env's culled casting against casting every ray in Bullet with people posed per slot."""
    import gymnasium as gym

    import lidar_pitch_env  # noqa: F401

    env = gym.make("LidarPitch-v0", scenario=scenario, disable_env_checker=True)
    u = env.unwrapped
    world = u.world
    inner = world.cast
    checked = {"rays": 0, "person": 0}

    def both(times, origins, directions, t0, t1, cull=True):
        culled = inner(times, origins, directions, t0, t1)
        full = inner(times, origins, directions, t0, t1, cull=False)
        assert np.array_equal(culled.owner[np.isfinite(full.distance_m)], full.owner[np.isfinite(full.distance_m)])
        assert np.array_equal(np.isfinite(culled.distance_m), np.isfinite(full.distance_m))
        fin = np.isfinite(full.distance_m)
        assert np.allclose(culled.distance_m[fin], full.distance_m[fin], atol=1e-6)
        assert np.array_equal(culled.segment, full.segment)
        checked["rays"] += len(times)
        checked["person"] += int((full.owner >= 0).sum())
        return culled

    world.cast = both
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(80):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    env.close()
    assert checked["rays"] > 80 * 1300
    assert checked["person"] > 0
