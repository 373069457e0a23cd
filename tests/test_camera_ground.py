"""The camera's ground drawn in closed form (``EnvConfig.camera_ground = "analytic"``) against
TinyRenderer's own ground (``"render"``, the reference).

The rows the ground covers and their depths are checked against the renderer drawing the ground
alone; whole episodes' frames against the reference frames of the same seed: a pixel may differ
only where an object meets the ground at exactly the ground's depth (measured: 8 pixels in 1,050
frames, none a person's), and the people's ground-truth boxes must not differ at all.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_device.config import CameraConfig, DeviceConfig
from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.camera import HeadCamera, probe_ground_colour
from lidar_pitch_env.config import EnvConfig


def _env(scenario: str, ground: str, **kw):
    return gym.make("LidarPitch-v0", scenario=scenario, camera=True,
                    config=EnvConfig(episode_s=2.0, camera_ground=ground, **kw), disable_env_checker=True)


def _ground_alone(world, pitch_rad: float):
    """TinyRenderer's frame of the ground alone (every other body hidden): rows seen, depth."""
    client, camera, ground = world.client, world.camera, world.caster.ground_id
    for i in range(client.getNumBodies()):
        body = client.getBodyUniqueId(i)
        for shape in client.getVisualShapeData(body):
            client.changeVisualShape(body, shape[1], rgbaColor=list(shape[7][:3]) + [1.0 if body == ground else 0.0])
    w, h = camera.config.width_px, camera.config.height_px
    _, _, rgba, depth, seg = client.getCameraImage(w, h, camera.view_matrix(pitch_rad), camera.projection,
                                                   renderer=pb.ER_TINY_RENDERER, shadow=0, **world.lighting)
    return (np.asarray(seg).reshape(h, w) == ground, np.asarray(depth, dtype=np.float32).reshape(h, w),
            np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3])


def test_ground_rows_depth_and_colour_match_the_renderers_ground() -> None:
    env = _env("paper-3ms", "render")
    env.reset(seed=3)
    world = env.unwrapped.world
    colour = probe_ground_colour(world.client, world.caster.ground_id, world.lighting)
    assert colour is not None
    seen_rows = 0
    for pitch_deg in np.linspace(-25.0, 35.0, 31):
        pitch = math.radians(float(pitch_deg))
        mask, depth, rgb = _ground_alone(world, pitch)
        covered, ground_depth = world.camera.ground_rows(pitch)
        assert np.array_equal(mask.all(axis=1), mask.any(axis=1))  # whole rows or none: no roll
        assert np.array_equal(covered, mask[:, 0]), pitch_deg
        rows = np.flatnonzero(covered)
        seen_rows += len(rows)
        if len(rows):
            ulps = np.abs(depth[rows].view(np.int32).astype(np.int64) - ground_depth[rows, None].view(np.int32))
            assert ulps.max() <= 16, pitch_deg
            assert np.all(rgb[mask] == colour)  # one flat colour, the probe's
    assert seen_rows > 31 * 60  # the pitches looked at the ground, and up past the horizon
    assert world.camera.ground_rows(math.radians(60.0))[0].sum() == 0
    env.close()


def _episode(scenario: str, ground: str, seed: int, steps: int, **kw):
    env = _env(scenario, ground, **kw)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    images, boxes, scans = [obs["image"].copy()], [env.unwrapped._last_boxes], [obs["scan"].copy()]
    for _ in range(steps):
        # full-range sweeps at varying speeds: the frames see the ground, the horizon and the sky
        action = np.array([-1.0, 1.0, rng.uniform(-0.5, 1.0)], dtype=np.float32)
        obs, *_ = env.step(action)
        images.append(obs["image"].copy())
        boxes.append(env.unwrapped._last_boxes)
        scans.append(obs["scan"].copy())
    env.close()
    return images, boxes, scans


@pytest.mark.parametrize("scenario,seed", [("paper-3ms", 1000), ("lab", 1001), ("multi-target", 1002)])
def test_frames_match_the_rendered_ground_but_for_ties(scenario: str, seed: int) -> None:
    ref_images, ref_boxes, ref_scans = _episode(scenario, "render", seed, 40)
    images, boxes, scans = _episode(scenario, "analytic", seed, 40)
    differing = sum(int((a != b).any(axis=-1).sum()) for a, b in zip(ref_images, images))
    assert differing <= 3  # of 41 x 76,800 pixels (measured: about one in 130 frames)
    assert boxes == ref_boxes  # the people's pixels are the renderer's
    assert any(any(b is not None for b in frame) for frame in boxes)  # somebody was in view
    for a, b in zip(ref_scans, scans):
        np.testing.assert_array_equal(a, b)  # the camera never touches the lidar


def test_the_ground_stays_rendered_where_a_row_could_meet_its_edge() -> None:
    far = HeadCamera(CameraConfig(far_m=80.0), DeviceConfig().head)
    assert not far.ground_fits() and HeadCamera(CameraConfig(), DeviceConfig().head).ground_fits()
    env = gym.make("LidarPitch-v0", scenario="paper-3ms", camera=True, device=DeviceConfig(camera=CameraConfig(far_m=80.0)),
                   config=EnvConfig(episode_s=1.0), disable_env_checker=True)
    env.reset(seed=1)
    world = env.unwrapped.world
    assert world._ground(0.0) is None  # the renderer draws it: its colour untouched
    assert world.client.getVisualShapeData(world.caster.ground_id)[0][7][3] == 1.0
    env.close()


def test_camera_ground_is_validated_and_the_reference_keeps_the_ground_visible() -> None:
    with pytest.raises(ValueError, match="camera_ground"):
        EnvConfig(camera_ground="opengl")
    env = _env("paper-3ms", "render")
    env.reset(seed=2)
    world = env.unwrapped.world
    assert world._ground(0.0) is None
    env.close()
    env = _env("paper-3ms", "analytic")
    env.reset(seed=2)
    world = env.unwrapped.world
    ground = world._ground(0.0)
    assert ground is not None and ground[0] == world.caster.ground_id
    assert world.client.getVisualShapeData(world.caster.ground_id)[0][7][3] == 0.0  # hidden from the renderer
    before = world._ground_layer
    env.reset(seed=3)  # a new episode: a new ground, its colour read again at the first frame
    assert world._ground_layer is not None and world._ground_layer is not before
    assert not np.array_equal(world._ground_layer[1], before[1])  # the scene's colours are drawn anew
    assert world.client.getVisualShapeData(world.caster.ground_id)[0][7][3] == 0.0
    env.close()
