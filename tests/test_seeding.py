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
