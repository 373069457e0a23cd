"""LidarPitch-v0 against Gymnasium's and SB3's checkers, bad input, determinism and resources."""

from __future__ import annotations

import gc
import math
import resource
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.config import HeadConfig, LidarConfig
from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.cloud import read_ply
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig

SHORT = EnvConfig(episode_s=1.0)


def make(**kwargs):
    kwargs.setdefault("config", SHORT)
    return gym.make("LidarPitch-v0", disable_env_checker=True, **kwargs)


@pytest.fixture
def env():
    e = make(scenario="paper-1ms")
    yield e
    e.close()


def test_registered():
    assert "LidarPitch-v0" in gym.registry
    assert lidar_pitch_env.ENV_IDS == ["LidarPitch-v0", "LidarPitchTracking-v0"]
    assert "LidarPitchTracking-v0" in gym.registry


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    e = make(scenario="paper-3ms")
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_sb3_env_checker():
    from stable_baselines3.common.env_checker import check_env

    e = make(scenario="paper-3ms", action_type="voltage")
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


def test_high_resolution_mode_has_1081_beams():
    from lidar_pitch_device.config import DeviceConfig

    e = make(scenario="static", device=DeviceConfig(lidar=LidarConfig(resolution_deg=0.25)))
    obs, _ = e.reset(seed=0)
    assert obs["scan"].shape == (1081,)
    e.close()


def test_truncation_after_episode_seconds():
    e = make(scenario="static", config=EnvConfig(episode_s=0.5))
    e.reset(seed=0)
    flags = [e.step(e.action_space.sample())[3] for _ in range(10)]
    assert flags == [False] * 9 + [True]
    e.close()


def test_nan_action_raises(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.inf, 0.0, 0.0], dtype=np.float32))


def rollout(env, actions, seed=0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, _, _, info = env.step(a)
        out.append((obs, r))
    return out, env.unwrapped.cloud


def test_out_of_range_actions_are_clipped():
    e1, e2 = make(scenario="paper-1ms"), make(scenario="paper-1ms")
    wild = [np.array([-3.0, 7.0, 0.2], dtype=np.float32)] * 10
    tame = [np.array([-1.0, 1.0, 0.2], dtype=np.float32)] * 10
    _, c1 = rollout(e1, wild)
    _, c2 = rollout(e2, tame)
    assert np.array_equal(c1.xyz, c2.xyz)
    e1.close(), e2.close()


def test_sweep_ends_are_sorted():
    e1, e2 = make(scenario="paper-1ms"), make(scenario="paper-1ms")
    _, c1 = rollout(e1, [np.array([0.5, -0.5, 0.0], dtype=np.float32)] * 10)
    _, c2 = rollout(e2, [np.array([-0.5, 0.5, 0.0], dtype=np.float32)] * 10)
    assert np.array_equal(c1.xyz, c2.xyz)
    e1.close(), e2.close()


def test_same_seed_same_episode_bit_for_bit():
    e1, e2 = make(scenario="multi-target"), make(scenario="multi-target")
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


def test_unknown_scenario_lists_valid_ones():
    with pytest.raises(ValueError, match="paper-3ms"):
        make(scenario="paper-9ms")


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PersonConfig(speed_m_s=-1.0), "speed_m_s"),
        (lambda: HeadConfig(pitch_limits_deg=(30.0, -30.0)), "pitch_limits_deg"),
        (lambda: LidarConfig(resolution_deg=0.33), "resolution_deg"),
        (lambda: EnvConfig(physics_hz=500.0), "physics_hz"),
        (lambda: ScenarioConfig(scene="moon"), "scene"),
        (lambda: replace(EnvConfig(), action_type="torque"), "action_type"),
    ],
)
def test_invalid_configuration_names_the_field(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()


def test_scenario_as_dataclass():
    sc = ScenarioConfig("two", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0)),))
    e = make(scenario=sc)
    _, info = e.reset(seed=0)
    assert np.allclose(info["ground_truth"][0]["position_m"][:2], [5.0, 0.0], atol=0.05)
    e.close()


def test_points_land_on_a_static_person_and_cloud_saves(tmp_path):
    sc = ScenarioConfig("one", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0)),))
    e = make(scenario=sc, config=EnvConfig(episode_s=3.0))
    e.reset(seed=1)
    action = encode_sweep(-10.0, 20.0, 20.0, EnvConfig().sweep)
    info = {}
    for _ in range(60):
        _, _, _, _, info = e.step(action)
    cloud = e.unwrapped.cloud
    on_person = cloud.owner == 0
    assert on_person.sum() > 100
    # assembled points on the person lie near its true surface (noise, encoder, backlash)
    err = np.linalg.norm(cloud.xyz[on_person] - cloud.true_xyz[on_person], axis=1)
    assert np.median(err) < 0.05
    # every finished sweep caught the person; the tail (scored at truncation) may end before the
    # plane reaches it again, so the time-weighted TAP may fall short of 1 by the tail's share
    sweeps = e.unwrapped.scorer.sweeps
    assert len(sweeps) >= 2 and all(s.acquired[0] for s in sweeps[:-1])
    assert info["tap"] >= 1.0 - (sweeps[-1].end_s - sweeps[-1].start_s) / 3.0 - 1e-9
    path = e.unwrapped.save_cloud(tmp_path / "c.ply")
    ply = read_ply(path)
    assert len(ply) == len(cloud)
    assert np.allclose(ply["x"], cloud.xyz[:, 0], atol=1e-5)
    e.close()


def test_camera_box_and_lidar_to_pixel_matrix_agree():
    sc = ScenarioConfig("one", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(3.0, 0.0)),))
    e = make(scenario=sc, camera=True)
    obs, info = e.reset(seed=0)
    assert obs["image"].shape == (240, 320, 3) and obs["image"].dtype == np.uint8
    box = info["ground_truth"][0]["bbox_px"]
    assert box is not None and box[0] < 160 < box[2]
    # a scan at pitch 0 crosses the person at the lidar's height: those points project into the box
    u = e.unwrapped
    obs, _, _, _, info = e.step(encode_sweep(0.0, 0.0, 5.0, u.config.sweep))
    ranges = obs["scan"] * 20.0
    beams = np.flatnonzero((ranges > 2.0) & (ranges < 4.0))
    alpha = u.lidar.beam_angles_rad[beams]
    pts = np.stack([ranges[beams] * np.cos(alpha), ranges[beams] * np.sin(alpha), np.zeros(len(beams)), np.ones(len(beams))])
    uvw = u.lidar_to_pixel @ pts
    px = uvw[:2] / uvw[2]
    box = info["ground_truth"][0]["bbox_px"]
    assert len(beams) >= 4
    inside = (px[0] >= box[0] - 2) & (px[0] <= box[2] + 2) & (px[1] >= box[1] - 2) & (px[1] <= box[3] + 2)
    assert inside.mean() > 0.9
    e.close()


def test_camera_frame_rate_holds_frames_between_due_steps():
    """A 10 Hz camera on a 20 Hz env: a new frame every other step, the last one held between,
    its age in the observation; the default takes a frame every step."""
    from lidar_pitch_device.config import CameraConfig, DeviceConfig

    slow = make(scenario="paper-1ms", camera=True, device=DeviceConfig(camera=CameraConfig(frame_rate_hz=10.0)))
    every = make(scenario="paper-1ms", camera=True)
    sweep = encode_sweep(-20.0, 30.0, 40.0, slow.unwrapped.config.sweep)
    ages, changed, same_as_default = [], [], []
    obs, _ = slow.reset(seed=2)
    ref, _ = every.reset(seed=2)
    for _ in range(8):
        last = obs["image"]
        obs, *_ = slow.step(sweep)
        ref, *_ = every.step(sweep)
        assert slow.observation_space.contains(obs)
        assert float(ref["image_age_s"][0]) == 0.0
        ages.append(round(float(obs["image_age_s"][0]), 3))
        changed.append(not np.array_equal(obs["image"], last))
        same_as_default.append(np.array_equal(obs["image"], ref["image"]))
    assert ages == [0.05, 0.0] * 4
    assert changed == [False, True] * 4  # the head moves 2 deg a step: a new frame differs
    assert same_as_default == [False, True] * 4  # and a due frame is the frame the default takes then
    with pytest.raises(ValueError, match="frame_rate_hz"):
        CameraConfig(frame_rate_hz=0.0)
    slow.close()
    every.close()


def test_render_rgb_array():
    e = make(scenario="paper-1ms", render_mode="rgb_array")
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


def _connected_clients() -> int:
    return sum(pb.isConnected(i) for i in range(64))


def test_many_create_reset_close_cycles_leak_nothing():
    gc.collect()
    before_clients = _connected_clients()
    rss = []
    for k in range(200):
        e = make(scenario="multi-target")
        e.reset(seed=k)
        e.step(e.action_space.sample())
        e.close()
        if k in (20, 199):
            gc.collect()
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    assert _connected_clients() == before_clients
    assert rss[1] - rss[0] < 60_000  # kB: no growth with the number of cycles


def test_many_resets_of_one_env_leak_nothing():
    e = make(scenario="multi-target")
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


def test_pitch_observation_is_the_encoder(env):
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.array([-1, 1, 1], dtype=np.float32))
    u = env.unwrapped
    assert obs["pitch"][0] * math.pi / 2 == pytest.approx(u.device.encoder_rad, abs=1e-6)
    q = u.device.encoder_quantum_rad
    assert obs["encoder"][-1] == round(u.device.encoder_rad / q - 0.5)
