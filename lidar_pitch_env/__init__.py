"""lidar-pitch: a 2D lidar (SICK LMS111) and camera on a pitching head, simulated in PyBullet.

``import lidar_pitch_env`` registers ``LidarPitch-v0`` and ``LidarPitchTracking-v0`` (the speed
loop alone, for a learned speed controller: :mod:`lidar_pitch_env.speed_tracking`)::

    import gymnasium as gym
    import lidar_pitch_env

    env = gym.make("LidarPitch-v0", scenario="paper-3ms")
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from lidar_pitch_device.config import (
    CameraConfig,
    DeviceConfig,
    EncoderConfig,
    HeadConfig,
    LidarConfig,
    MotorConfig,
    SweepLimits,
)
from lidar_pitch_env import bullet  # noqa: F401  (imports PyBullet without its banner, before any module that uses it)
from lidar_pitch_env.config import EnvConfig, PersonConfig, RewardConfig, ScenarioConfig
from lidar_pitch_env.scenarios import get_scenario, scenario_names

__version__ = "0.1.0"

ENV_IDS = ["LidarPitch-v0", "LidarPitchTracking-v0"]
_ENTRY_POINTS = {
    "LidarPitch-v0": "lidar_pitch_env.env:LidarPitchEnv",
    "LidarPitchTracking-v0": "lidar_pitch_env.speed_tracking:SpeedTrackingEnv",
}

for _env_id in ENV_IDS:
    if _env_id not in registry:
        register(id=_env_id, entry_point=_ENTRY_POINTS[_env_id], max_episode_steps=None)

__all__ = [
    "ENV_IDS",
    "CameraConfig",
    "DeviceConfig",
    "EncoderConfig",
    "EnvConfig",
    "HeadConfig",
    "LidarConfig",
    "MotorConfig",
    "PersonConfig",
    "RewardConfig",
    "ScenarioConfig",
    "SweepLimits",
    "get_scenario",
    "scenario_names",
]
