"""The shipped weights (models/): present and small, the detector finds a standing person on a rendered
frame, the SDSN classifies a person at a known distance."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.observation import ObservationCodec
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig
from policies.perception import load_detector, load_sdsn
from policies.perception.boxes import box_iou_np
from policies.perception.checkpoint import load_detector_checkpoint, load_sdsn_checkpoint
from policies.perception.pretrained import MODELS_DIR

torch.set_num_threads(2)

MODEL_FILES = ("detector.pt", "detector_plain_bce.pt", "sdsn.pt", "sdsn_plain_ce.pt")


def _standing_person_env(distance_m: float, seed: int = 0) -> gym.Env:
    person = PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(distance_m, 0.3), height_m=1.75,
                          heading_deg=150.0)
    scenario = ScenarioConfig("one-standing", "outdoor", (person,))
    return gym.make("LidarPitch-v0", scenario=scenario, camera=True, config=EnvConfig(episode_s=2.0),
                    disable_env_checker=True)


def test_shipped_models_exist_and_are_small() -> None:
    sizes = [(MODELS_DIR / f).stat().st_size for f in MODEL_FILES]
    assert sum(sizes) < 20 * 2**20
    assert (MODELS_DIR / "README.md").is_file()
    for f in MODEL_FILES:
        if f.startswith("detector"):
            assert load_detector_checkpoint(MODELS_DIR / f).meta["kind"] == "detector"
        else:
            assert load_sdsn_checkpoint(MODELS_DIR / f).meta["kind"] == "sdsn"


def test_shipped_detector_finds_a_standing_person() -> None:
    detector = load_detector()
    env = _standing_person_env(5.0)
    try:
        obs, info = env.reset(seed=0)
        action = encode_sweep(0.0, 0.0, 10.0, env.unwrapped.config.sweep)  # hold the head level
        for _ in range(3):
            obs, _, _, _, info = env.step(action)
        truth = info["ground_truth"][0]["bbox_px"]
        assert truth is not None
        dets = detector.detect(obs["image"])
    finally:
        env.close()
    assert dets.dtype == np.float32 and dets.ndim == 2 and dets.shape[1] == 5
    assert len(dets) >= 1
    assert float(box_iou_np(dets[:1, :4], np.asarray([truth])).max()) > 0.5
    assert np.all(dets[:, 4] >= detector.score_threshold)


def test_shipped_detector_output_on_an_empty_frame() -> None:
    dets = load_detector().detect(np.full((240, 320, 3), 120, dtype=np.uint8))
    assert dets.shape[1] == 5 and dets.dtype == np.float32


def test_shipped_sdsn_classifies_a_person_at_a_known_distance() -> None:
    sdsn = load_sdsn()
    env = _standing_person_env(4.5, seed=1)
    try:
        obs, info = env.reset(seed=1)
        u = env.unwrapped
        matrix, angles = u.lidar_to_pixel, u.lidar.beam_angles_rad
        acl = sdsn.accumulator()
        action = encode_sweep(-2.0, 2.0, 8.0, u.config.sweep)  # the scan plane stays on the body
        for _ in range(sdsn.config.sequence_steps + 2):
            obs, _, _, _, info = env.step(action)
            box = info["ground_truth"][0]["bbox_px"]
            assert box is not None
            pitch = float(obs["pitch"][1]) * np.pi / 2
            feats = sdsn.step_features(matrix, ObservationCodec(DeviceConfig()).scan_ranges_m(obs), angles, pitch, np.asarray([box]))
            acl.push(feats[0])
    finally:
        env.close()
    pred = sdsn.predict(acl.sequence())
    true_class = sdsn.config.distance_classes.class_of(4.5)
    assert int(pred.distance_class[0]) == true_class
    lo, hi = sdsn.distance_bounds(int(pred.distance_class[0]))
    assert lo <= 4.5 < hi
    assert int(pred.speed_class[0]) == 0  # standing still
