"""The cascade as one policy: sweep and voltage modes agree, the oracle plans from ground truth."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.config import EnvConfig
from policies import load_policy
from policies.cascade import CascadeConfig, CascadeOracle


def trajectory(policy, scenario: str, seed: int, steps: int):
    env = gym.make("LidarPitch-v0", scenario=scenario, action_type=policy.action_type,
                   camera=policy.requires_camera, config=EnvConfig(episode_s=steps * 0.05), disable_env_checker=True)
    obs, info = env.reset(seed=seed)
    policy.reset()
    policy.observe_info(info)
    pitch = []
    for _ in range(steps):
        action, _ = policy.predict(obs)
        obs, _, _, _, info = env.step(action)
        policy.observe_info(info)
        pitch.append(env.unwrapped.pitch_history_rad)
    env.close()
    return np.concatenate(pitch)


def test_voltage_mode_runs_the_same_chain_as_the_onboard_mcu():
    sweep = trajectory(CascadeOracle(action_type="sweep"), "paper-1ms", 3, 120)
    volts = trajectory(CascadeOracle(action_type="voltage"), "paper-1ms", 3, 120)
    assert np.ptp(sweep) > math.radians(5)  # it moved
    # the voltage crosses the action as volts / 24 and back as action * 24: one rounding apart
    assert np.max(np.abs(sweep - volts)) < 1e-9


def test_oracle_narrows_the_range_on_a_target_and_searches_without_one():
    policy = CascadeOracle()
    policy.observe_info({"ground_truth": [{"position_m": np.array([5.0, 0.0, 0.9]),
                                            "velocity_m_s": np.array([1.0, 0.0, 0.0]), "height_m": 1.8}]})
    policy.predict({"scan": np.ones(541, np.float32), "pitch": np.zeros(2, np.float32),
                    "encoder": np.zeros(50, np.float32)}, episode_start=np.array([True]))
    lo, hi, speed = policy.last_command_deg
    # distance class [3, 6): d_lo = 3 m -> atan(0.6/3) below, atan(1.3/3) above, 1 deg margins
    assert lo == pytest.approx(-math.degrees(math.atan(0.6 / 3)) - 1)
    assert hi == pytest.approx(math.degrees(math.atan(1.3 / 3)) + 1)
    policy.observe_info({"ground_truth": []})
    for _ in range(30):  # past the 1 s memory
        policy.predict({"scan": np.ones(541, np.float32), "pitch": np.zeros(2, np.float32),
                        "encoder": np.zeros(50, np.float32)})
    assert policy.last_command_deg[:2] == pytest.approx((-20.0, 30.0))
    assert policy.last_command_deg[2] == pytest.approx(CascadeConfig().search_speed_deg_s)


def test_range_matched_oracle_keeps_the_range_model_at_its_fixed_speed():
    """``fixed-range-matched-oracle``: the oracle's range on the true distance, the speed fixed."""
    truth = {"ground_truth": [{"position_m": np.array([5.0, 0.0, 0.9]),
                               "velocity_m_s": np.array([4.5, 0.0, 0.0]), "height_m": 1.8}]}
    obs = {"scan": np.ones(541, np.float32), "pitch": np.zeros(2, np.float32), "encoder": np.zeros(50, np.float32)}
    full = CascadeOracle()
    fixed = load_policy("fixed-range-matched-oracle", view="lidar", speed_deg_s="16")  # options as a CLI gives them
    for policy in (full, fixed):
        policy.observe_info(truth)
        policy.predict(obs, episode_start=np.array([True]))
    assert fixed.last_command_deg[:2] == pytest.approx(full.last_command_deg[:2])
    assert fixed.last_command_deg[2] == pytest.approx(16.0)
    assert full.last_command_deg[2] > 16.0  # a 4.5 m/s runner: the speed model asks for more
    assert fixed.uses_ground_truth and "oracle" in fixed.name


def test_oracle_says_it_reads_ground_truth_and_the_cascade_does_not():
    assert CascadeOracle().uses_ground_truth
    assert "oracle" in CascadeOracle.name
    from policies.cascade import CascadePolicy

    assert not CascadePolicy.uses_ground_truth and CascadePolicy.requires_camera


def test_cascade_detects_on_new_frames_only():
    """At its 10 Hz camera the cascade runs the detector on every other step (each new frame) and
    selects each step's scan with the last frame's boxes."""
    from experiments.episodes import run_episode

    class CountingDetector:
        def __init__(self):
            self.calls = 0

        def detect(self, image):
            self.calls += 1
            return np.array([[140.0, 60.0, 180.0, 200.0, 0.9]], dtype=np.float32)

    detector = CountingDetector()
    policy = load_policy("cascade", detector=detector)
    assert policy.camera_frame_rate_hz == 10.0
    result = run_episode(policy, "paper-1ms", 0, episode_s=1.0)
    assert result.steps == 20
    assert detector.calls == 10  # steps 0, 2, ..., 18 see a new frame
    assert len(policy.latency_s["select"]) == 20  # every step selects its scan


def test_an_unseen_live_track_gets_the_training_windows_zero_rows():
    """The SDSN learned on windows with a zero row for each step without a box: a track that the
    detector loses keeps one ACL row a step (zeros) while it is remembered, then is dropped."""
    from experiments.episodes import run_episode

    class OnceDetector:
        calls = 0

        def detect(self, image):
            self.calls += 1
            if self.calls == 1:
                return np.array([[140.0, 60.0, 180.0, 200.0, 0.9]], dtype=np.float32)
            return np.zeros((0, 5), dtype=np.float32)

    policy = load_policy("cascade", detector=OnceDetector())
    run_episode(policy, "paper-1ms", 0, episode_s=0.5)  # 10 decisions, within the 1 s memory
    (track,) = policy.tracks
    assert track.acl.steps_pushed == 10  # 2 steps with the (held) box, 8 zero rows
    assert not track.acl.sequence()[-8:].any()
    run_episode(policy, "paper-1ms", 0, episode_s=2.0)  # 40 decisions: forgotten after memory_s
    assert policy.tracks == ()


def _partial_reach_s(policy, scenario: str, seed: int) -> tuple[float, float]:
    """In-reach time in frames that are not complete (the tail left out), and all of it."""
    from experiments.episodes import run_episode

    res = run_episode(policy, scenario, seed, episode_s=10.0, keep_env=True)
    sweeps = res.env.unwrapped.scorer.sweeps
    res.env.close()
    partial = sum(t for s in sweeps[:-1] for t, c in zip(s.reach_s, s.complete, strict=True) if t > 0 and not c)
    return partial, sum(t for s in sweeps for t in s.reach_s)


def test_partial_pass_rule_is_off_by_default_and_shortens_the_frames_that_cannot_complete():
    assert not CascadeConfig().finish_partial_passes
    rule = load_policy("cascade-oracle-pass")
    assert rule.name == "cascade-oracle-pass" and rule.config.finish_partial_passes and rule.uses_ground_truth
    assert load_policy("cascade-pass").name == "cascade-pass"
    with pytest.raises(ValueError, match="partial_pass_tol_deg"):
        CascadeConfig(partial_pass_tol_deg=-1.0)
    before = after = 0.0
    for seed in (100, 101, 102):
        p0, reach0 = _partial_reach_s(CascadeOracle(), "paper-1ms", seed)
        p1, reach1 = _partial_reach_s(load_policy("cascade-oracle-pass"), "paper-1ms", seed)
        assert reach0 == pytest.approx(reach1)  # the same people in reach: the scores' own check
        before, after = before + p0, after + p1
    assert after < 0.7 * before, (before, after)


def test_partial_pass_rule_runs_a_pass_begun_inside_the_range_at_the_top_speed():
    truth = {"ground_truth": [{"position_m": np.array([5.0, 0.0, 0.9]),
                               "velocity_m_s": np.array([1.0, 0.0, 0.0]), "height_m": 1.8}]}
    from lidar_pitch_device.observation import ObservationCodec, encode_counts

    codec_obs = []
    policy = load_policy("cascade-oracle-pass")
    codec = ObservationCodec(policy.device)
    for start_deg in (0.0, 2.5):  # the head rising from 0 deg, inside the range [-12.3, 24.4]
        angles = np.radians(np.linspace(start_deg, start_deg + 2.5, 50))
        codec_obs.append({"scan": np.ones(541, np.float32), "pitch": np.zeros(2, np.float32),
                          "encoder": encode_counts(angles, codec.quantum_rad)})
    policy.observe_info(truth)
    policy.predict(codec_obs[0], episode_start=np.array([True]))
    policy.predict(codec_obs[1])
    plain = CascadeOracle()
    plain.observe_info(truth)
    plain.predict(codec_obs[0], episode_start=np.array([True]))
    assert policy.last_command_deg[:2] == pytest.approx(plain.last_command_deg[:2])
    assert plain.last_command_deg[2] < 20.0
    assert policy.last_command_deg[2] == pytest.approx(60.0)  # the speed model's top speed
