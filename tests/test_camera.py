"""The head camera: the ground-truth box and the lidar-to-pixel matrix agree; the frame rate holds frames."""

from __future__ import annotations

import numpy as np
import pytest

from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_env.config import PersonConfig, ScenarioConfig


def test_camera_box_and_lidar_to_pixel_matrix_agree(make_env):
    sc = ScenarioConfig("one", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(3.0, 0.0)),))
    e = make_env(scenario=sc, camera=True)
    obs, info = e.reset(seed=0)
    assert obs["image"].shape == (240, 320, 3) and obs["image"].dtype == np.uint8
    box = info["ground_truth"][0]["bbox_px"]
    assert box is not None and box[0] < 160 < box[2]
    # a scan at pitch 0 crosses the person at the lidar's height: those points project into the box
    u = e.unwrapped
    obs, _, _, _, info = e.step(encode_sweep(0.0, 0.0, 5.0, u.config.sweep))
    ranges = obs["scan"] * 20.0
    beams = np.flatnonzero((ranges > 2.0) & (ranges < 4.0))
    alpha = u.lidar.beam_angles_rad[beams]
    pts = np.stack([ranges[beams] * np.cos(alpha), ranges[beams] * np.sin(alpha), np.zeros(len(beams)), np.ones(len(beams))])
    uvw = u.lidar_to_pixel @ pts
    px = uvw[:2] / uvw[2]
    box = info["ground_truth"][0]["bbox_px"]
    assert len(beams) >= 4
    inside = (px[0] >= box[0] - 2) & (px[0] <= box[2] + 2) & (px[1] >= box[1] - 2) & (px[1] <= box[3] + 2)
    assert inside.mean() > 0.9
    e.close()


def test_camera_frame_rate_holds_frames_between_due_steps(make_env):
    """A 10 Hz camera on a 20 Hz env: a new frame every other step, the last one held between,
    its age in the observation; the default takes a frame every step."""
    from lidar_pitch_device.config import CameraConfig, DeviceConfig

    slow = make_env(scenario="paper-1ms", camera=True, device=DeviceConfig(camera=CameraConfig(frame_rate_hz=10.0)))
    every = make_env(scenario="paper-1ms", camera=True)
    sweep = encode_sweep(-20.0, 30.0, 40.0, slow.unwrapped.config.sweep)
    ages, changed, same_as_default = [], [], []
    obs, _ = slow.reset(seed=2)
    ref, _ = every.reset(seed=2)
    for _ in range(8):
        last = obs["image"]
        obs, *_ = slow.step(sweep)
        ref, *_ = every.step(sweep)
        assert slow.observation_space.contains(obs)
        assert float(ref["image_age_s"][0]) == 0.0
        ages.append(round(float(obs["image_age_s"][0]), 3))
        changed.append(not np.array_equal(obs["image"], last))
        same_as_default.append(np.array_equal(obs["image"], ref["image"]))
    assert ages == [0.05, 0.0] * 4
    assert changed == [False, True] * 4  # the head moves 2 deg a step: a new frame differs
    assert same_as_default == [False, True] * 4  # and a due frame is the frame the default takes then
    with pytest.raises(ValueError, match="frame_rate_hz"):
        CameraConfig(frame_rate_hz=0.0)
    slow.close()
    every.close()
