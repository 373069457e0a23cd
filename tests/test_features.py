"""Perception features (policies.features): a staged frame, an empty one, one layout for the MTRS and the
oracle, the measured noise, and the sb3-mtrs / sb3-oracle policies in an episode."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from experiments.episodes import make_env, run_episode
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_env.config import PersonConfig, ScenarioConfig
from policies import load_policy
from policies.features import (
    DISTANCE_EDGES,
    HEAD_FIELDS,
    MAX_TARGETS,
    PASS_FIELDS,
    TARGET_FIELDS,
    MtrsNoise,
    PerceptionFeatures,
    feature_space,
    layout,
    make_extractor,
    pass_state_of,
)

REPO = Path(__file__).resolve().parent.parent
F = len(TARGET_FIELDS)
X, Y, HEIGHT = 6.0, 1.0, 1.8  # the staged person: 6 m ahead, 1 m to the left, standing
STAGED = ScenarioConfig("staged", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(X, Y),
                                                         height_m=HEIGHT),), randomize_appearance=False)
STEPS = 24


def _device() -> DeviceConfig:
    dev = DeviceConfig()
    return replace(dev, camera=replace(dev.camera, frame_rate_hz=10.0))


def _run(scenario, steps: int) -> tuple[list[dict], list[dict], list[dict]]:
    """The MTRS's and the oracle's features on the same camera frames, and the infos."""
    env = make_env(scenario, steps * 0.05 + 0.5, camera=True, device=_device())
    mtrs, oracle = make_extractor("mtrs"), make_extractor("oracle")
    out_m, out_o, infos = [], [], []
    try:
        obs, info = env.reset(seed=0)
        action = np.array([-0.4, -0.1, -0.6], np.float32)  # a slow sweep over the person's band
        for _ in range(steps):
            oracle.observe_info(info)
            out_m.append(mtrs.features(obs, action))
            out_o.append(oracle.features(obs, action))
            infos.append(info)
            obs, _, _, _, info = env.step(action)
    finally:
        env.close()
    return out_m, out_o, infos


@pytest.fixture(scope="module")
def staged() -> tuple[list[dict], list[dict], list[dict]]:
    return _run(STAGED, STEPS)


def _field(features: dict, name: str, target: int = 0) -> float:
    return float(features["targets"][target * F + TARGET_FIELDS.index(name)])


def _iou(a, b) -> float:
    x1, y1, x2, y2 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x2 - x1) * max(0.0, y2 - y1)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.mark.parametrize("which", [0, 1], ids=["mtrs", "oracle"])
def test_staged_person(staged, which: int) -> None:
    """One person standing 6 m ahead, 1 m left: one target, its box on the true box, its bearing
    atan2(1, 6), distance class [6, 10) m, speed class [0, 0.5) m/s; the other rows absent."""
    feats, infos = staged[which], staged[2]
    cam = _device().camera
    last = feats[-1]
    np.testing.assert_array_equal(last["mask"], [1.0] + [0.0] * (MAX_TARGETS - 1))
    assert not np.any(last["targets"][F:])  # absent rows are zeros
    half = math.radians(cam.horizontal_fov_deg) / 2
    assert _field(last, "bearing") == pytest.approx(math.atan2(Y, X) / half, abs=0.03)
    box = [_field(last, n) * s for n, s in zip(("box_u1", "box_v1", "box_u2", "box_v2"),
                                               (cam.width_px, cam.height_px) * 2)]
    truth = infos[-1]["ground_truth"][0]["bbox_px"]  # the segmentation mask's box of the same frame
    assert _iou(box, truth) > 0.6, (box, truth)
    nd = DISTANCE_EDGES.num_classes
    d_prob = last["targets"][TARGET_FIELDS.index("distance_p0"):][:nd]
    s_prob = last["targets"][TARGET_FIELDS.index("speed_p0"):][:4]
    assert int(np.argmax(d_prob)) == DISTANCE_EDGES.class_of(math.hypot(X, Y)) == 2
    assert int(np.argmax(s_prob)) == 0
    assert _field(last, "classified") == 1.0
    assert _field(last, "age") == pytest.approx(min((STEPS - 1) * 0.05 / 4.0, 1.0), abs=0.06)
    # some step's box selected scan points, at about the person's range
    ranges = [_field(f, "scan_range_median_m") * 20.0 for f in feats if _field(f, "scan_valid") > 0.5]
    assert ranges and np.median(ranges) == pytest.approx(math.hypot(X, Y), abs=0.6)


def test_empty_frame_is_all_absent() -> None:
    feats_m, feats_o, _ = _run("empty", 6)
    for f in (*feats_m, *feats_o):
        assert not np.any(f["mask"]) and not np.any(f["targets"])


def test_same_layout(staged) -> None:
    """The MTRS's and the oracle's features: the same keys, shapes, dtypes, all in one space."""
    space = feature_space()
    for f_m, f_o in zip(staged[0], staged[1]):
        assert set(f_m) == set(f_o) == set(space.spaces)
        for k in space.spaces:
            assert f_m[k].shape == f_o[k].shape == space[k].shape and f_m[k].dtype == f_o[k].dtype == np.float32
        assert space.contains(f_m) and space.contains(f_o)
    assert make_extractor("mtrs").observation_space == make_extractor("oracle").observation_space


def test_pass_state_follows_the_sweep() -> None:
    """With ``pass_state`` the head ends in the pass's direction and start angle: under a fixed sweep
    over -10..10 deg the direction is the sign of the encoder's motion and, after a turn-around, the
    start is the end the head turned at; the first ``len(HEAD_FIELDS)`` fields are the plain head's."""
    from lidar_pitch_device.actions import encode_sweep
    from lidar_pitch_device.config import SweepLimits

    action = encode_sweep(-10.0, 10.0, 30.0, SweepLimits())
    env = make_env(STAGED, 4.0)
    plain, with_pass = make_extractor("oracle"), make_extractor("oracle", pass_state=True)
    assert with_pass.observation_space["head"].shape == (len(HEAD_FIELDS) + len(PASS_FIELDS),)
    starts, dirs = [], []
    try:
        obs, info = env.reset(seed=1)
        for extractor in (plain, with_pass):
            extractor.reset(1)
        prev = None
        for _ in range(70):
            obs, _, _, _, info = env.step(action)
            h0, h1 = plain.features(obs, action)["head"], with_pass.features(obs, action)["head"]
            np.testing.assert_array_equal(h1[:len(HEAD_FIELDS)], h0)
            enc = math.degrees(float(obs["pitch"][0]) * math.pi / 2)
            if prev is not None and abs(enc - prev) > 0.5:  # moving: the direction is the motion's
                assert h1[len(HEAD_FIELDS)] == np.sign(enc - prev)
                dirs.append(h1[len(HEAD_FIELDS)])
                starts.append(math.degrees(float(h1[len(HEAD_FIELDS) + 1]) * math.pi / 2))
            prev = enc
    finally:
        env.close()
    assert {-1.0, 1.0} <= set(dirs)  # it turned at both ends
    late = [s for s in starts[len(starts) // 2:]]
    assert all(abs(abs(s) - 10.0) < 1.5 for s in late), late  # each pass began at an end of the range
    assert pass_state_of(layout(True)) is True and pass_state_of(layout()) is False
    assert pass_state_of({"head_fields": ["encoder"]}) is None


def _noise() -> MtrsNoise:
    n = 5
    conf = (np.eye(n) * 8 + 1).tolist()
    probs = [[list(np.eye(n)[j] * 0.6 + 0.08) for j in range(n)] for _ in range(n)]
    sconf = (np.eye(4) * 8 + 1).tolist()
    sprobs = [[list(np.eye(4)[j] * 0.6 + 0.1) for j in range(4)] for _ in range(4)]
    return MtrsNoise(0.7, [1.0, -1.0, 0.5, 0.0], [3.0, 3.0, 3.0, 3.0], conf, sconf, probs, sprobs)


def test_noise_is_seeded_and_changes_the_features() -> None:
    def episode(noise, seed):
        env = PerceptionFeatures(make_env("paper-3ms", 2.0), make_extractor("oracle", noise=noise, seed=seed))
        obs, _ = env.reset(seed=5)
        out = [obs["targets"].copy()]
        for _ in range(30):
            obs, *_ = env.step(np.array([-0.6, 0.2, -0.5], np.float32))
            out.append(obs["targets"].copy())
        env.close()
        return np.array(out)

    a, b, clean = episode(_noise(), 1), episode(_noise(), 1), episode(None, 1)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - clean).max() > 0.05


def test_measured_noise_file() -> None:
    """The shipped noise was measured on tuning seeds and is a usable MtrsNoise."""
    path = REPO / "models" / "mtrs_noise.json"
    data = json.loads(path.read_text())
    assert all(100 <= s <= 199 for s in data["seeds"])
    noise = MtrsNoise.load(path)
    conf, probs = noise.rows("distance")
    np.testing.assert_allclose(conf.sum(axis=1), 1.0)
    assert 0.0 < noise.detection_rate <= 1.0 and probs.shape == (5, 5, 5)


@pytest.mark.parametrize("name", ["sb3", "sb3-oracle", "sb3-mtrs"])
def test_shipped_agents_act(name: str) -> None:
    policy = load_policy(name)
    result = run_episode(policy, "paper-3ms", 100, episode_s=0.75)
    assert result.steps == 15
    assert (name == "sb3-oracle") == policy.uses_ground_truth
    assert (name == "sb3-mtrs") == bool(policy.requires_camera)


def test_feature_agent_refuses_a_scan_agent() -> None:
    with pytest.raises(ValueError, match="perception features"):
        load_policy("sb3-oracle", path=REPO / "models" / "agent.pt")


@pytest.mark.parametrize("algo", ["ppo", "sac", "recurrent-ppo"])
def test_training_smoke_on_features(tmp_path: Path, algo: str) -> None:
    """A tiny run per algorithm on the noisy oracle features, and its agent acts on the real ones' policy path."""
    extra = {"sac": ["--learning-starts", "32", "--buffer-size", "500", "--train-freq", "8", "--gradient-steps", "1"],
             "recurrent-ppo": [], "ppo": []}[algo]
    cmd = [sys.executable, "train.py", "agent", "--features", "oracle", "--feature-noise", "measured", "--algo", algo,
           "--timesteps", "64", "--runs-dir", str(tmp_path), "--n-envs", "1", "--n-steps", "32", "--batch-size", "16",
           "--n-epochs", "1", "--eval-freq", "64", "--checkpoint-freq", "64", "--episode-seconds", "1",
           "--eval-scenarios", "paper-3ms", "--net-arch", "16,16", "--no-progress-bar", *extra]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    path = tmp_path / f"LidarPitch-v0__{algo}__1" / "agent.pt"
    policy = load_policy("sb3-oracle", path=path)
    assert policy.agent.config["features"] == "oracle" and policy.agent.config["feature_noise"] == "measured"
    result = run_episode(policy, "multi-target", 101, episode_s=0.5)
    assert result.steps == 10


def test_bad_feature_options() -> None:
    with pytest.raises(ValueError, match="features"):
        make_extractor("lidar")
    with pytest.raises(ValueError, match="feature_noise"):
        make_extractor("mtrs", noise="measured")
    with pytest.raises(ValueError, match="feature_noise"):
        make_extractor("oracle", noise="/nonexistent/noise.json")
