"""Camera frames rendered in column strips by helper processes (``EnvConfig.render_workers``).

The strips go through another projection matrix, so a pixel on a triangle's edge may come out
on the other side of it: the tests bound how many (measured: one pixel in about one frame of 30,
``docs/performance.md``), check the boxes, the mirror's bookkeeping and the helpers' lifecycle.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.camera_strips import MirroredClient, StripRenderer, render_strip, strip_columns, strip_projection
from lidar_pitch_env.config import EnvConfig


def test_strip_columns_tile_the_image_and_reject_bad_counts() -> None:
    for width, n in ((320, 2), (320, 3), (7, 7), (321, 4)):
        cols = strip_columns(width, n)
        assert cols[0][0] == 0 and cols[-1][1] == width and len(cols) == n
        assert all(a[1] == b[0] for a, b in zip(cols, cols[1:]))
        widths = [c1 - c0 for c0, c1 in cols]
        assert min(widths) >= 1 and max(widths[1:]) - min(widths[1:]) <= 1  # the helpers share alike
        assert widths[0] == max(1, min(width - n + 1, round(width / (n + 0.2))))  # this process: less
    for bad in (0, 321):
        with pytest.raises(ValueError, match="strips"):
            strip_columns(320, bad)
    with pytest.raises(ValueError, match="render_workers"):
        EnvConfig(render_workers=0)
    with pytest.raises(ValueError, match="render_workers"):
        EnvConfig(render_workers=True)


def test_strip_projection_maps_the_strip_onto_the_viewport() -> None:
    proj = [1.2, 0, 0, 0, 0, 1.6, 0, 0, 0.1, -0.05, -1.0, -1.0, 0, 0, -0.2, 0]  # column-major, off-centre
    p = np.array(proj).reshape(4, 4).T
    q = np.array(strip_projection(proj, 320, 80, 240)).reshape(4, 4).T
    for x in (np.array([0.3, -0.2, -2.0, 1.0]), np.array([-1.5, 0.4, -5.0, 1.0])):
        full, strip = p @ x, q @ x
        u_full = (full[0] / full[3] + 1) / 2 * 320  # pixel column in the whole image
        u_strip = (strip[0] / strip[3] + 1) / 2 * 160 + 80  # in the strip, shifted back
        assert u_strip == pytest.approx(u_full, abs=1e-9)
        assert strip[1:] == pytest.approx(full[1:])  # rows and depth untouched


def _frames(workers: int, scenario: str, seed: int, steps: int):
    env = gym.make("LidarPitch-v0", scenario=scenario, camera=True, config=EnvConfig(episode_s=2.0, render_workers=workers),
                   disable_env_checker=True)
    rng = np.random.default_rng(0)
    images, boxes = [], []
    for episode in range(2):  # the second episode rebuilds the mirror from the reset on
        obs, info = env.reset(seed=seed + episode)
        images.append(obs["image"].copy())
        boxes.append(env.unwrapped._last_boxes)
        for _ in range(steps):
            obs, *_ = env.step(rng.uniform(-1, 1, 3))
            images.append(obs["image"].copy())
            boxes.append(env.unwrapped._last_boxes)
    strips = env.unwrapped.world._strips
    alive = strips.helpers_alive if strips is not None else 0
    env.close()
    return images, boxes, alive, strips


@pytest.mark.parametrize("scenario,workers", [("multi-target", 2), ("lab", 3)])
def test_strip_frames_match_one_render(scenario: str, workers: int) -> None:
    one, boxes_one, _, _ = _frames(1, scenario, 5, 12)
    many, boxes_many, alive, strips = _frames(workers, scenario, 5, 12)
    assert alive == workers - 1 and strips.helpers_alive == 0  # running while in use, stopped by close()
    assert len(one) == len(many) == 26
    differ = [int(np.any(a != b, axis=2).sum()) for a, b in zip(one, many)]
    print(differ)
    assert sum(differ) <= 1e-5 * 320 * 240 * len(one) and max(differ) <= 4, differ  # edge pixels only
    assert sum(np.any(a != 0) for a in many) == len(many)  # real pictures, not blank strips
    for a, b in zip(boxes_one, boxes_many):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert (x is None) == (y is None)
            if x is not None:
                assert np.allclose(x, y, atol=1.0)  # a box may move by one edge pixel at most


def test_mirror_records_what_changes_a_frame_and_restarts_at_reset() -> None:
    from lidar_pitch_env.bullet import connect
    from lidar_pitch_env.bullet import pybullet as pb

    client = MirroredClient(connect())
    client.resetSimulation()
    shape = client.createVisualShape(pb.GEOM_BOX, halfExtents=[0.5, 0.5, 0.5], rgbaColor=[1, 0, 0, 1])
    body = client.createMultiBody(0.0, -1, shape, basePosition=[3, 0, 1])
    client.rayTestBatch([[0, 0, 1]], [[5, 0, 1]])  # a query: not recorded
    assert [c[0] for c in client.log] == ["resetSimulation", "createVisualShape", "createMultiBody"]
    assert client.log[2][3] == body and client.generation == 1
    client.resetSimulation()
    assert [c[0] for c in client.log] == ["resetSimulation"] and client.generation == 2
    client.disconnect()


def test_a_helper_that_dies_is_a_clear_error() -> None:
    env = gym.make("LidarPitch-v0", scenario="paper-3ms", camera=True, config=EnvConfig(render_workers=2),
                   disable_env_checker=True)
    env.reset(seed=0)
    strips: StripRenderer = env.unwrapped.world._strips
    strips._procs[0].kill()
    strips._procs[0].wait()
    with pytest.raises(RuntimeError, match="camera strip helper"):
        env.step(np.zeros(3))
    env.close()


def test_render_strip_whole_frame_is_the_cameras_render() -> None:
    env = gym.make("LidarPitch-v0", scenario="lab", camera=True, disable_env_checker=True)
    obs, _ = env.reset(seed=2)
    u = env.unwrapped
    cam = u.world.camera
    ground = u.world._ground(u.device.pitch_rad)  # the default: the ground drawn in closed form
    assert ground is not None
    rgb, seg = render_strip(u.world.client, 320, 240, cam.view_matrix(u.device.pitch_rad), cam.projection,
                            u.world.lighting, 0, 320, ground)
    assert np.array_equal(rgb, obs["image"]) and seg.shape == (240, 320) and seg.dtype == np.int32
    bare, _ = render_strip(u.world.client, 320, 240, cam.view_matrix(u.device.pitch_rad), cam.projection,
                           u.world.lighting, 0, 320)
    assert (bare != rgb).any(axis=-1).mean() > 0.2  # without it the renderer shows no ground
    env.close()
