"""Running one policy for one episode, the unit every study is made of."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.observation import ObservationCodec
from lidar_pitch_env.config import EnvConfig
from policies.base import Policy

#: the scores an episode reports (version 2, docs/models.md §8), the headline first
SCORE_KEYS = ("scan_quality", "tap", "integrity", "usable_frames_per_s", "density", "deformation", "useful_ratio")


@dataclass
class EpisodeResult:
    """Scores of one episode, and the env (left open) when asked to keep it."""

    scores: dict[str, float]
    total_reward: float
    steps: int
    pitch_deg: np.ndarray = field(repr=False)
    env: Any = field(default=None, repr=False)


def _number(value) -> float:
    """An info score as a float; undefined (None) becomes NaN."""
    return float("nan") if value is None else float(value)


def make_env(scenario, episode_s: float | None = None, camera: bool = False, action_type: str = "sweep",
             config: EnvConfig | None = None, **kwargs) -> gym.Env:
    cfg = config or EnvConfig()
    if episode_s is not None:
        cfg = replace(cfg, episode_s=float(episode_s))
    return gym.make("LidarPitch-v0", scenario=scenario, camera=camera, action_type=action_type, config=cfg,
                    disable_env_checker=True, **kwargs)


def run_episode(policy: Policy, scenario, seed: int, episode_s: float | None = None, camera: bool = False,
                keep_env: bool = False, **env_kwargs) -> EpisodeResult:
    """Run ``policy`` on ``scenario`` from ``seed`` to truncation; return its final scores."""
    camera = camera or policy.requires_camera
    rate = getattr(policy, "camera_frame_rate_hz", None)
    if camera and rate is not None and "device" not in env_kwargs:  # the camera rate the policy is run with
        dev = DeviceConfig()
        env_kwargs["device"] = replace(dev, camera=replace(dev.camera, frame_rate_hz=float(rate)))
    env = make_env(scenario, episode_s, camera=camera, action_type=policy.action_type, **env_kwargs)
    try:
        obs, info = env.reset(seed=seed)
        policy.reset()
        policy.observe_info(info)
        codec = ObservationCodec(env.unwrapped.device_config)
        total, steps, pitch = 0.0, 0, []
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            policy.observe_info(info)
            total += reward
            steps += 1
            pitch.append(math.degrees(codec.pitch_now_rad(obs)))
            done = terminated or truncated
        scores = {k: _number(info[k]) for k in (*SCORE_KEYS, "density_per_s", "sweeps", "in_reach", "in_reach_s")}
        return EpisodeResult(scores, total, steps, np.asarray(pitch), env if keep_env else None)
    finally:
        if not keep_env:
            env.close()
