"""Scores v2 (docs/models.md §8): sweep segmentation, hand-built values, the tail, the reward, gaming."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig
from lidar_pitch_env.scores import DEFORMATION_SCALE_M, ScanScorer
from policies import load_policy
from policies.fixed import FixedSweep

# --- sweep segmentation ------------------------------------------------------------------------


def scorer(max_sweep_s: float = 6.0, fast_path: bool = True) -> ScanScorer:
    return ScanScorer([], np.array([0.0, 0.0, 0.6]), (0.5, 20.0), math.radians(135), (-0.8, 1.0),
                      hysteresis_rad=3 * 2 * math.pi / 4096, max_sweep_s=max_sweep_s, fast_path=fast_path)


def segment(pitch: np.ndarray, fast: bool, chunk: int = 50, max_sweep_s: float = 6.0):
    s = scorer(max_sweep_s, fast)
    t = np.arange(1, len(pitch) + 1) * 1e-3
    out = []
    for a in range(0, len(pitch), chunk):
        out += [(r.start_s, r.end_s) for r in s.add_pitch(t[a:a + chunk], pitch[a:a + chunk])]
    return out


def test_a_triangle_wave_gives_one_sweep_per_pass():
    t = np.arange(1, 10001) * 1e-3
    tri = 0.3 * (2 * np.abs(((t / 2.0) % 1.0) - 0.5) * 2 - 1)  # period 2 s: reversals every 1 s
    q = 2 * math.pi / 4096
    sweeps = segment(np.round(tri / q) * q, fast=False)
    ends = [round(e, 2) for _, e in sweeps]
    assert ends[:4] == [1.0, 2.0, 3.0, 4.0]
    assert sweeps[0][0] == 0.0  # the first sweep starts with the episode


def test_whole_step_and_sample_by_sample_segmentation_agree():
    rng = np.random.default_rng(0)
    q = 2 * math.pi / 4096
    for _ in range(5):
        speed = np.repeat(rng.uniform(-1, 1, 40), 500)  # random pieces of constant speed
        pitch = np.clip(np.cumsum(speed) * 1e-3, -0.7, 0.9) + rng.normal(0, 2e-4, len(speed))
        pitch = np.round(pitch / q) * q
        assert segment(pitch, fast=True) == segment(pitch, fast=False)
        assert segment(pitch, fast=True, chunk=37, max_sweep_s=2.0) == segment(pitch, fast=False, chunk=37,
                                                                                max_sweep_s=2.0)


def test_a_head_that_never_reverses_still_ends_sweeps():
    sweeps = segment(np.zeros(15000), fast=True, max_sweep_s=6.0)
    assert len(sweeps) == 2
    assert np.allclose([e for _, e in sweeps], [6.0, 12.0], atol=3e-3)


# --- hand-built cases in the empty scene -------------------------------------------------------


def env_for(person: PersonConfig, seconds: float, **config) -> gym.Env:
    scenario = ScenarioConfig("hand-built", "empty", (person,), randomize_appearance=False)
    return gym.make("LidarPitch-v0", scenario=scenario, config=EnvConfig(episode_s=seconds, **config),
                    disable_env_checker=True)


def run(env: gym.Env, policy, seed: int = 0) -> tuple[dict, float]:
    obs, info = env.reset(seed=seed)
    policy.reset()
    total, done = 0.0, False
    while not done:
        action, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        done = terminated or truncated
    return info, total


def frontal_area_m2(env: gym.Env, step_m: float = 0.01) -> float:
    """The person's true frontal area: a grid of parallel rays along +x through its body."""
    world = env.unwrapped.world
    x, y0 = world.people[0].ground_position(0.0)
    ys, zs = np.meshgrid(np.arange(-0.6, 0.6, step_m), np.arange(0.02, 2.2, step_m))
    ys, zs = ys.ravel() + y0, zs.ravel()
    hits = 0
    for a in range(0, len(ys), 8000):
        starts = [[x - 2.0, y, z] for y, z in zip(ys[a:a + 8000], zs[a:a + 8000])]
        ends = [[x + 2.0, y, z] for y, z in zip(ys[a:a + 8000], zs[a:a + 8000])]
        hits += sum(1 for r in world.client.rayTestBatch(starts, ends) if r[0] >= 0)
    return hits * step_m * step_m


def test_density_of_a_standing_person_matches_the_beam_and_scan_line_spacing():
    d, omega_deg_s = 6.0, 5.0
    env = env_for(PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(d, 0.0), heading_deg=180.0,
                               height_m=1.75), 14.0)
    try:
        info, _ = run(env, FixedSweep(omega_deg_s, range_deg=(-12.0, 16.0)))
        u = env.unwrapped
        spacing_h = d * math.radians(u.device_config.lidar.resolution_deg)  # between beams
        spacing_v = d * math.radians(omega_deg_s) * u.device_config.lidar.scan_period_s  # between scan lines
        expected = frontal_area_m2(env) / (spacing_h * spacing_v)
        person = u.world.people[0]
        complete = [s for s in u.scorer.sweeps if s.complete[0]]
        assert len(complete) >= 2
        for sweep in complete:
            assert sweep.returns[0] == pytest.approx(expected, rel=0.10)
            assert sweep.density[0] == pytest.approx(sweep.returns[0] / person.silhouette_area_m2)
        # a static person is in reach all the time, and a standing target is barely smeared
        assert info["in_reach_s"] == pytest.approx(14.0)
        assert info["deformation"] < 0.05
    finally:
        env.close()


def test_deformation_of_a_walking_person_is_its_smear_over_the_crossing():
    v = 1.0
    env = env_for(PersonConfig(motion="line", speed_m_s=v, start_xy_m=(6.0, -2.5), heading_deg=90.0,
                               height_m=1.75), 5.0)
    try:
        run(env, FixedSweep(10.0, range_deg=(-8.0, 13.0)))
        u = env.unwrapped
        complete = [s for s in u.scorer.sweeps if s.complete[0]]
        assert complete and len(complete) == len(u.scorer.deformation_records)
        for sweep, record in zip(complete, u.scorer.deformation_records):
            crossing_s = float(np.ptp(record["times_s"]))
            # uniformly spread return times over the crossing T: RMS smear v T / sqrt(12)
            assert sweep.deformation_m[0] == pytest.approx(v * crossing_s / math.sqrt(12.0), rel=0.20)
            assert sweep.quality[0] == pytest.approx(
                sweep.density[0] / (1.0 + sweep.deformation_m[0] / DEFORMATION_SCALE_M))
    finally:
        env.close()


def test_a_sweep_during_which_the_person_walks_out_of_reach_is_a_miss():
    # 18 m away walking out at 3 m/s: gone after ~0.7 s, long before the plane, starting at +30 deg
    # and sweeping down at 2 deg/s, reaches its band. Judged at the sweep's mid time (version 1)
    # the person was never in reach and TAP was undefined; weighted by time it is a miss.
    env = env_for(PersonConfig(motion="line", speed_m_s=3.0, start_xy_m=(18.0, 0.0), heading_deg=0.0,
                               height_m=1.75), 6.0, initial_pitch_deg=30.0)
    try:
        info, total = run(env, FixedSweep(2.0))
        assert 0.5 < info["in_reach_s"] < 0.9
        assert info["tap"] == 0.0 and info["integrity"] == 0.0
        assert info["scan_quality"] == 0.0 and total == 0.0
    finally:
        env.close()


def test_the_unfinished_tail_sweep_is_scored_at_truncation():
    # a 2 deg/s pass over the full 50 deg range takes 25 s: in a 5 s episode (within max_sweep_s,
    # 6 s) it never finishes
    env = env_for(PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0), height_m=1.75), 5.0)
    try:
        obs, info = env.reset(seed=0)
        policy = FixedSweep(2.0)
        truncated = False
        while not truncated:
            obs, reward, _, truncated, info = env.step(policy.act(obs))
            if not truncated:
                assert info["sweeps"] == 0.0  # nothing finished before the end...
        sweeps = env.unwrapped.scorer.sweeps
        assert info["sweeps"] == 1.0 and info["sweeps_finished"] == 1  # ...and the tail is scored there
        assert sweeps[0].start_s == 0.0 and sweeps[0].end_s == pytest.approx(5.0)
        assert info["in_reach_s"] == pytest.approx(5.0)
        assert sweeps[0].returns[0] > 0 and info["tap"] == 1.0
    finally:
        env.close()


def test_in_reach_time_is_the_same_for_every_policy_and_the_return_is_q_times_it():
    totals, reach = {}, {}
    for name in ("fixed-5", "fixed-24"):
        env = gym.make("LidarPitch-v0", scenario="paper-3ms", config=EnvConfig(episode_s=8.0),
                       disable_env_checker=True)
        try:
            info, total = run(env, load_policy(name), seed=1001)
        finally:
            env.close()
        reach[name] = info["in_reach_s"]
        q = info["scan_quality"]
        norm = EnvConfig().reward.quality_norm_points_m2
        assert total == pytest.approx(q * info["in_reach_s"] / norm, rel=1e-9, abs=1e-12)
        totals[name] = total
    assert reach["fixed-5"] > 1.0
    assert reach["fixed-5"] == pytest.approx(reach["fixed-24"], abs=1e-9)


def test_the_reward_pays_each_pair_its_in_reach_time_times_its_quality_and_shaping_is_optional():
    from lidar_pitch_env.config import RewardConfig

    reward = RewardConfig(returns_weight=1.0)
    env = gym.make("LidarPitch-v0", scenario="paper-1ms", config=EnvConfig(episode_s=6.0, reward=reward),
                   disable_env_checker=True)
    try:
        info, total = run(env, FixedSweep(40.0), seed=3)
        sweeps = env.unwrapped.scorer.sweeps
        pairs = sum(t * q for s in sweeps for t, q in zip(s.reach_s, s.quality))
        returns = env.unwrapped.scorer.target_returns
        assert len(sweeps) >= 4 and returns > 0 and pairs > 0
        assert total == pytest.approx(pairs / reward.quality_norm_points_m2 + returns / reward.returns_norm_points,
                                      rel=1e-9)
        assert pairs == pytest.approx(info["scan_quality"] * info["in_reach_s"], rel=1e-9)
    finally:
        env.close()
    with pytest.raises(ValueError, match="quality_norm_points_m2"):
        RewardConfig(quality_norm_points_m2=0.0)


# --- the policies that would game the score ------------------------------------------------------


@pytest.mark.slow
def test_the_narrowest_slowest_and_dithering_sweeps_score_below_fixed_12_on_paper_3ms():
    from experiments.episodes import run_episode

    seeds = range(1000, 1008)
    gamers = {
        "narrow 2 deg/s": FixedSweep(2.0, range_deg=(-5.0, 15.0)),  # once TAP x density's winner
        "slowest full range": FixedSweep(2.0),
        "dithering": FixedSweep(60.0, range_deg=(5.0, 5.3)),
    }

    def mean_q(policy) -> float:
        return float(np.mean([run_episode(policy, "paper-3ms", s).scores["scan_quality"] for s in seeds]))

    reference = mean_q(load_policy("fixed-12"))
    assert reference > 0.0
    for name, policy in gamers.items():
        assert mean_q(policy) < reference, name
