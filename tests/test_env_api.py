"""LidarPitch-v0 as a Gymnasium env: registration, Gymnasium's and SB3's checkers, spaces, dt,
truncation, the pitch observation, rendering, closing."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env
from lidar_pitch_device.config import LidarConfig
from lidar_pitch_env.config import EnvConfig


def test_registered():
    assert "LidarPitch-v0" in gym.registry
    assert lidar_pitch_env.ENV_IDS == ["LidarPitch-v0", "LidarPitchTracking-v0"]
    assert "LidarPitchTracking-v0" in gym.registry


def test_gymnasium_env_checker(make_env):
    from gymnasium.utils.env_checker import check_env

    e = make_env(scenario="paper-3ms")
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_sb3_env_checker(make_env):
    from stable_baselines3.common.env_checker import check_env

    e = make_env(scenario="paper-3ms", action_type="voltage")
    check_env(e.unwrapped, warn=True)
    e.close()


def test_spaces_and_dt(env):
    u = env.unwrapped
    assert u.dt == pytest.approx(0.05)
    assert env.action_space.shape == (3,)
    obs, info = env.reset(seed=0)
    assert obs["scan"].shape == (541,) and obs["scan"].dtype == np.float32
    assert obs["pitch"].shape == (2,)
    assert env.observation_space.contains(obs)
    for key in ("tap", "integrity", "density", "useful_ratio", "deformation", "sweeps_finished", "ground_truth"):
        assert key in info
    gt = info["ground_truth"][0]
    assert set(gt) == {"position_m", "velocity_m_s", "height_m"}
    assert 1.55 <= gt["height_m"] <= 1.95


def test_high_resolution_mode_has_1081_beams(make_env):
    from lidar_pitch_device.config import DeviceConfig

    e = make_env(scenario="static", device=DeviceConfig(lidar=LidarConfig(resolution_deg=0.25)))
    obs, _ = e.reset(seed=0)
    assert obs["scan"].shape == (1081,)
    e.close()


def test_truncation_after_episode_seconds(make_env):
    e = make_env(scenario="static", config=EnvConfig(episode_s=0.5))
    e.reset(seed=0)
    flags = [e.step(e.action_space.sample())[3] for _ in range(10)]
    assert flags == [False] * 9 + [True]
    e.close()


def test_pitch_observation_is_the_encoder(env):
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.array([-1, 1, 1], dtype=np.float32))
    u = env.unwrapped
    assert obs["pitch"][0] * math.pi / 2 == pytest.approx(u.device.encoder_rad, abs=1e-6)
    q = u.device.encoder_quantum_rad
    assert obs["encoder"][-1] == round(u.device.encoder_rad / q - 0.5)


def test_render_rgb_array(make_env):
    e = make_env(scenario="paper-1ms", render_mode="rgb_array")
    e.reset(seed=0)
    for _ in range(5):
        e.step(e.action_space.sample())
    frame = e.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3
    e.close()


def test_close_twice_is_safe(env):
    env.reset(seed=0)
    env.close()
    env.close()
