"""Resources: many env create/reset/close cycles and many resets leak no PyBullet client and no memory;
vectorised envs (Gymnasium async, SB3 SubprocVecEnv) in spawned processes."""

from __future__ import annotations

import gc
import resource

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.config import EnvConfig

pytestmark = pytest.mark.slow  # hundreds of env cycles; envs in spawned processes

SHORT = EnvConfig(episode_s=1.0)


def _connected_clients() -> int:
    return sum(pb.isConnected(i) for i in range(64))


def test_many_create_reset_close_cycles_leak_nothing(make_env):
    gc.collect()
    before_clients = _connected_clients()
    rss = []
    for k in range(200):
        e = make_env(scenario="multi-target")
        e.reset(seed=k)
        e.step(e.action_space.sample())
        e.close()
        if k in (20, 199):
            gc.collect()
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert _connected_clients() == before_clients
    assert rss[1] - rss[0] < 60_000  # kB: no growth with the number of cycles


def test_many_resets_of_one_env_leak_nothing(make_env):
    e = make_env(scenario="multi-target")
    rss = []
    for k in range(300):
        e.reset(seed=k)
        if k in (30, 299):
            gc.collect()
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert rss[1] - rss[0] < 40_000
    e.close()


def test_async_vector_env():
    envs = gym.make_vec("LidarPitch-v0", num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"}, scenario="paper-3ms", config=SHORT)
    obs, _ = envs.reset(seed=[1, 2])
    assert obs["scan"].shape == (2, 541)
    for _ in range(3):
        obs, r, term, trunc, info = envs.step(envs.action_space.sample())
    assert r.shape == (2,)
    envs.close()


def test_sb3_subproc_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("LidarPitch-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                        vec_env_kwargs={"start_method": "spawn"},
                        env_kwargs={"scenario": "paper-1ms", "config": SHORT})
    venv.reset()
    for _ in range(3):
        obs, r, done, info = venv.step(np.stack([venv.action_space.sample() for _ in range(2)]))
    assert obs["scan"].shape == (2, 541)
    venv.close()
