"""Running one policy for one episode, the unit every study is made of."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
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
    """Scores of one episode, how the head moved, and the env (left open) when asked to keep it.

    ``motion`` (:func:`motion_summary`) says how the head moved against what the policy planned.
    """

    scores: dict[str, float]
    total_reward: float
    steps: int
    pitch_deg: np.ndarray = field(repr=False)
    env: Any = field(default=None, repr=False)
    motion: dict[str, float] = field(default_factory=dict)


def head_speed_deg_s(encoder_rad: Sequence[float], sample_s: float) -> float:
    """|pitch speed| over one step: the least-squares slope of its encoder samples (deg/s)."""
    y = np.asarray(encoder_rad, dtype=float)
    t = np.arange(len(y)) * sample_s
    t -= t.mean()
    return abs(math.degrees(float(np.dot(t, y - y.mean()) / np.dot(t, t))))


def motion_summary(steps: Sequence[tuple[float, tuple[float, float, float] | None, int]],
                   full_range_deg: tuple[float, float], within: float = 0.10) -> dict[str, float]:
    """How the head moved, from per-step ``(measured speed, command (lo, hi, speed) or None, people in reach)``.

    * ``pitch_speed_in_reach_deg_s``: the mean measured head speed while someone is in reach;
    * ``command_speed_in_reach_deg_s``: the mean commanded speed then (policies that report one);
    * ``at_plan_share``: the share of in-reach steps whose measured speed is within ``within`` of
      the commanded speed (a sweep at its plan; turn-arounds and speed changes are the rest);
    * ``search_share``: the share of in-reach steps commanding the full default range (searching).
    """
    reach = [s for s in steps if s[2] > 0]
    planned = [s for s in reach if s[1] is not None]
    nan = math.nan
    out = {"pitch_speed_in_reach_deg_s": float(np.mean([s[0] for s in reach])) if reach else nan,
           "command_speed_in_reach_deg_s": float(np.mean([s[1][2] for s in planned])) if planned else nan,
           "at_plan_share": nan, "search_share": nan}
    if planned:
        out["at_plan_share"] = float(np.mean([abs(s[0] - s[1][2]) <= within * s[1][2] for s in planned]))
        lo, hi = full_range_deg
        out["search_share"] = float(np.mean([s[1][0] <= lo + 1e-6 and s[1][1] >= hi - 1e-6 for s in planned]))
    return out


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
                keep_env: bool = False, wrapper: Callable[[gym.Env], gym.Env] | None = None,
                on_step: Callable[[gym.Env, Policy], None] | None = None, on_act=None,
                **env_kwargs) -> EpisodeResult:
    """Run ``policy`` on ``scenario`` from ``seed`` to truncation; return its final scores.

    ``wrapper`` wraps the env (e.g. an :class:`~lidar_pitch_env.recorder.EpisodeRecorder`);
    ``on_step(env, policy)`` is called after the reset and after every step; ``on_act(policy,
    observation, info)`` after the policy acted on each observation, with the ``info`` that came
    with it (an evaluator's hook: the policy never sees it).
    """
    camera = camera or policy.requires_camera
    rate = getattr(policy, "camera_frame_rate_hz", None)
    if camera and rate is not None and "device" not in env_kwargs:  # the camera rate the policy is run with
        dev = DeviceConfig()
        env_kwargs["device"] = replace(dev, camera=replace(dev.camera, frame_rate_hz=float(rate)))
    env = make_env(scenario, episode_s, camera=camera, action_type=policy.action_type, **env_kwargs)
    if wrapper is not None:
        env = wrapper(env)
    try:
        obs, info = env.reset(seed=seed)
        policy.reset()
        policy.observe_info(info)
        codec = ObservationCodec(env.unwrapped.device_config)
        sample_s = 1.0 / env.unwrapped.config.physics_hz
        if on_step is not None:
            on_step(env, policy)
        total, steps, pitch, moves = 0.0, 0, [], []
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            command = getattr(policy, "last_command_deg", None)
            if on_act is not None:
                on_act(policy, obs, info)
            obs, reward, terminated, truncated, info = env.step(action)
            policy.observe_info(info)
            if on_step is not None:
                on_step(env, policy)
            total += reward
            steps += 1
            pitch.append(math.degrees(codec.pitch_now_rad(obs)))
            moves.append((head_speed_deg_s(codec.encoder_rad(obs), sample_s), command, info["people_in_reach"]))
            done = terminated or truncated
        scores = {k: _number(info[k]) for k in (*SCORE_KEYS, "density_per_s", "sweeps", "in_reach", "in_reach_s")}
        motion = motion_summary(moves, policy.sweep.pitch_range_deg)
        return EpisodeResult(scores, total, steps, np.asarray(pitch), env if keep_env else None, motion)
    finally:
        if not keep_env:
            env.close()
