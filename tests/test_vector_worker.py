"""The polling async worker (lidar_pitch_env.vector): same episodes as Gymnasium's worker."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.vector import spin_worker, spin_worker_for

ACTION = np.array([[-1.0, 1.0, 0.0], [-0.5, 0.5, 0.3]], dtype=np.float32)


def _run(worker, steps: int = 12, pause_s: float = 0.0):
    kwargs = {"context": "spawn"} if worker is None else {"context": "spawn", "worker": worker}
    envs = gym.make_vec("LidarPitch-v0", num_envs=2, vectorization_mode="async",
                        vector_kwargs=kwargs, scenario="paper-3ms")
    try:
        obs, _ = envs.reset(seed=[3, 4])
        out = [obs["scan"].copy(), obs["pitch"].copy()]
        for i in range(steps):
            if pause_s and i == steps // 2:
                time.sleep(pause_s)  # longer than the polling budget: the workers block, then wake
            obs, reward, term, trunc, info = envs.step(ACTION)
            out += [obs["scan"].copy(), obs["pitch"].copy(), obs["encoder"].copy(), reward.copy(),
                    np.asarray(info["sweeps"], dtype=float)]
        return out
    finally:
        envs.close()


def test_polling_worker_gives_the_default_workers_episodes_bit_for_bit():
    reference = _run(None)
    for got, want in zip(_run(spin_worker, pause_s=0.05), reference, strict=True):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(_run(spin_worker_for(0.0)), reference, strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("bad", [-0.001, float("nan"), float("inf"), "1"])
def test_spin_worker_for_rejects_a_bad_budget_in_the_caller(bad):
    with pytest.raises(ValueError, match="spin_s"):
        spin_worker_for(bad)
