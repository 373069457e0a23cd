"""The same seed gives the same episode bit for bit (observations, rewards, cloud); another seed another."""

from __future__ import annotations

import numpy as np


def test_same_seed_same_episode_bit_for_bit(make_env, rollout):
    e1, e2 = make_env(scenario="multi-target"), make_env(scenario="multi-target")
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(20)]
    r1, c1 = rollout(e1, actions, seed=123)
    r2, c2 = rollout(e2, actions, seed=123)
    for (o1, rew1), (o2, rew2) in zip(r1[1:], r2[1:]):
        assert rew1 == rew2
        for k in o1:
            assert np.array_equal(o1[k], o2[k])
    assert np.array_equal(c1.xyz, c2.xyz) and np.array_equal(c1.time_s, c2.time_s)
    r3, c3 = rollout(e1, actions, seed=124)
    assert not np.array_equal(c1.xyz[:100], c3.xyz[:100]) or len(c1) != len(c3)
    e1.close(), e2.close()


def test_envs_stepped_in_turn_in_one_process_give_their_isolated_episodes(make_env, rollout):
    """Nothing an env does leaks into another env of the same process (module caches, shape
    caches, compiled kernels, PyBullet clients): two envs stepped in turn reproduce, bit for bit,
    the episode each gives alone, on both ray models."""
    from lidar_pitch_env.config import EnvConfig

    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(20)]
    for ray_model in ("bullet", "analytic"):
        config = EnvConfig(episode_s=1.0, ray_model=ray_model)
        alone, _ = rollout(make_env(scenario="paper-1ms", config=config), actions, seed=100)
        a, b = make_env(scenario="paper-1ms", config=config), make_env(scenario="multi-target", config=config)
        a.reset(seed=100)
        b.reset(seed=101)
        for t, action in enumerate(actions):
            obs, reward, *_ = a.step(action)
            b.step(-action)
            o_alone, r_alone = alone[t + 1]
            assert reward == r_alone, (ray_model, t)
            for k in obs:
                assert np.array_equal(obs[k], o_alone[k]), (ray_model, t, k)
