"""The perception pipeline end to end: the shipped weights on rendered frames, dataset generation,
and the training commands (run folder, resume, determinism). Tiny sizes; two torch threads."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
import train as train_cli
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.observation import ObservationCodec
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig
from policies.perception import SDSN, YoloConfig, YoloV3Tiny, load_detector, load_sdsn, save_detector
from policies.perception.boxes import box_iou_np
from policies.perception.checkpoint import load_detector_checkpoint, load_sdsn_checkpoint
from policies.perception.pretrained import MODELS_DIR
from training.datasets import (
    DatasetConfig,
    load_detector_split,
    load_sdsn_split,
    read_meta,
    write_dataset,
)
from training.detector_size import choose

torch.set_num_threads(2)

MODEL_FILES = ("detector.pt", "detector_plain_bce.pt", "sdsn.pt", "sdsn_plain_ce.pt")


def _standing_person_env(distance_m: float, seed: int = 0) -> gym.Env:
    person = PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(distance_m, 0.3), height_m=1.75,
                          heading_deg=150.0)
    scenario = ScenarioConfig("one-standing", "outdoor", (person,))
    return gym.make("LidarPitch-v0", scenario=scenario, camera=True, config=EnvConfig(episode_s=2.0),
                    disable_env_checker=True)


# --- the shipped weights ----------------------------------------------------------------------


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


# --- dataset generation -----------------------------------------------------------------------

TINY = DatasetConfig(seed=3, frames=4, split_fractions=(1.0, 1.0, 0.0), episode_steps=14, frame_every=7,
                     sweep_every_steps=7)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("data") / "tiny", TINY, ("train", "val"), progress=False)


def test_dataset_writes_documented_files(tiny_data: Path) -> None:
    meta = read_meta(tiny_data)
    assert json.loads((tiny_data / "meta.json").read_text())["format"] == "lidar-pitch/perception-dataset"
    assert set(meta["splits"]) == {"train", "val"}
    for split in ("train", "val"):
        with np.load(tiny_data / split / "detector.npz", allow_pickle=False) as z:
            assert z["images"].dtype == np.uint8 and z["images"].shape[1:] == (240, 320, 3)
            assert z["boxes"].shape[1] == 4 and len(z["box_frame"]) == len(z["boxes"])
        with np.load(tiny_data / split / "sdsn.npz", allow_pickle=False) as z:
            assert z["features"].shape[1] == 2 * TINY.num_points + 12
            assert len(z["scans"]) == meta["splits"][split]["episodes"] * TINY.episode_steps
    det = load_detector_split(tiny_data, "train")
    assert len(det) == meta["splits"]["train"]["frames"] == TINY.episodes("train") * TINY.frames_per_episode
    assert sum(len(b) for b in det.boxes) == meta["splits"]["train"]["boxes"]


def test_dataset_same_seed_same_arrays(tiny_data: Path, tmp_path: Path) -> None:
    again = write_dataset(tmp_path / "again", TINY, ("train",), progress=False)
    for name in ("detector.npz", "sdsn.npz"):
        with np.load(tiny_data / "train" / name) as a, np.load(again / "train" / name) as b:
            assert a.files == b.files
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    rows = load_sdsn_split(again, "train")
    assert rows["episode"].min() == 0


def test_dataset_workers_give_the_same_arrays() -> None:
    """Episodes simulated in two processes and put together in order: the same arrays as one."""
    from training.datasets import generate_split

    one = generate_split(TINY, "val", 3, progress=False)
    two = generate_split(TINY, "val", 3, progress=False, workers=2)
    for name, a, b in zip(("detector", "sdsn"), one, two, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    assert len(set(one[0]["frame_episode"].tolist())) == 3 and one[1]["scan_row"].max() == 3 * TINY.episode_steps - 1
    with pytest.raises(ValueError, match="workers"):
        generate_split(TINY, "val", 1, progress=False, workers=0)


# --- training commands ------------------------------------------------------------------------

DETECTOR_ARGS = ["--stage1-epochs", "1", "--stage2-epochs", "1", "--input-size", "64", "--width", "0.375",
                 "--batch-size", "2", "--anchors", "default", "--no-progress", "--threads", "2"]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


def test_train_detector_writes_run_folder_and_resumes(tiny_data: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    common = ["detector", "--data", str(tiny_data), "--runs", str(runs), *DETECTOR_ARGS]
    train_cli.main([*common, "--name", "whole"])
    whole = runs / "whole-0"
    for f in ("config.json", "log.jsonl", "state.pt", "model.pt"):
        assert (whole / f).is_file(), f
    assert len((whole / "log.jsonl").read_text().splitlines()) == 2
    assert json.loads((whole / "config.json").read_text())["options"]["loss"] == "focal"
    # the same run in two pieces: stop after one epoch, then resume
    train_cli.main([*common, "--name", "pieces", "--stop-after", "1"])
    pieces = runs / "pieces-0"
    assert (pieces / "state.pt").is_file() and not (pieces / "model.pt").exists()
    train_cli.main([*common, "--name", "pieces", "--resume"])
    a, b = _weights(whole / "model.pt"), _weights(pieces / "model.pt")
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    assert len((pieces / "log.jsonl").read_text().splitlines()) == 2
    with pytest.raises(SystemExit, match="already holds a run"):
        train_cli.main([*common, "--name", "whole"])


def test_train_sdsn_tiny_run_is_deterministic(tiny_data: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    args = ["sdsn", "--data", str(tiny_data), "--runs", str(runs), "--epochs", "2", "--batch-size", "16",
            "--min-valid-steps", "1", "--sequence-steps", "5", "--no-progress", "--loss", "plain"]
    train_cli.main([*args, "--name", "a"])
    train_cli.main([*args, "--name", "b"])
    ckpt = load_sdsn_checkpoint(runs / "a-0" / "model.pt")
    assert isinstance(ckpt.model, SDSN)
    assert ckpt.meta["loss"] == "plain" and ckpt.meta["deflation_px"] == TINY.deflation_px
    assert ckpt.config.sequence_steps == 5
    assert len((runs / "a-0" / "log.jsonl").read_text().splitlines()) == 2
    a, b = _weights(runs / "a-0" / "model.pt"), _weights(runs / "b-0" / "model.pt")
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


@pytest.mark.parametrize("kind", ["detector", "sdsn"])
def test_training_clis_share_the_run_options(kind):
    """Both trainings take the same run-folder, seed, thread, export and resume options."""
    import argparse

    from training import detector as fit_detector
    from training import sdsn as fit_sdsn

    module = fit_detector if kind == "detector" else fit_sdsn
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    args = parser.parse_args(["--data", "d", "--runs", "r", "--seed", "3", "--threads", "1", "--export", "x.pt",
                              "--no-progress", "--resume", "--stop-after", "2", "--loss", "plain"])
    opts = module.options_from_args(args)
    assert (opts.data, opts.runs, opts.seed, opts.threads, opts.export, opts.progress, opts.loss) == (
        "d", "r", 3, 1, "x.pt", False, "plain")
    assert args.resume and args.stop_after == 2 and args.name is None
    with pytest.raises(SystemExit):
        parser.parse_args(["--loss", "nonsense"])


def test_training_clis_reject_bad_options_before_any_work(tmp_path: Path) -> None:
    """A bad option combination stops with a one-line error naming it, and writes no run folder."""
    runs = tmp_path / "runs"
    with pytest.raises(SystemExit, match="box_track: needs box_features"):
        train_cli.main(["sdsn", "--data", str(tmp_path), "--runs", str(runs), "--no-box-features", "--no-progress"])
    with pytest.raises(SystemExit, match="zoom: must lie in"):
        train_cli.main(["detector", "--data", str(tmp_path), "--runs", str(runs), "--zoom", "1.5", "--no-progress"])
    assert not runs.exists()


def test_detector_size_records_the_chosen_setting_and_load_detector_uses_it(tiny_data: Path, tmp_path: Path) -> None:
    """``train.py detector-size`` measures every candidate on a validation split, writes the best
    into the checkpoints' meta (weights untouched), and :func:`load_detector` then runs at it."""
    torch.manual_seed(0)
    paths = []
    for name in ("a.pt", "b.pt"):
        model = YoloV3Tiny(YoloConfig(input_size_px=64, width=0.25))
        paths.append(save_detector(tmp_path / name, model, meta={"kind": "detector"}))
    before = _weights(paths[0])
    paths[0].chmod(0o644)
    assert load_detector(paths[0]).input_size_px == (64, 64) and not load_detector(paths[0]).flip
    args = ["detector-size", *map(str, paths), "--data", str(tiny_data), "--split", "val", "--widths", "64", "128",
            "--latency-frames", "2", "--no-progress", "--max-latency-ms", "1000"]
    train_cli.main(args)
    for p in paths:
        meta = load_detector_checkpoint(p).meta
        rows = meta["inference_size_selection"]["rows"]
        # widths 64 and 128 of a 320×240 frame: 64×64 (48 rounded up) and the rectangle 128×96
        assert [(r["size_px"], r["flip"]) for r in rows] == [([64, 64], False), ([64, 64], True),
                                                            ([128, 96], False), ([128, 96], True)]
        best = choose(rows, 1000.0)
        assert meta["inference_size_px"] == best["size_px"] and meta["inference_flip"] == best["flip"]
        assert meta["kind"] == "detector"
        det = load_detector(p)
        assert det.input_size_px == tuple(meta["inference_size_px"]) and det.flip == meta["inference_flip"]
        assert load_detector(p, input_size_px=128, flip=False).input_size_px == (128, 128)  # the caller decides
    after = _weights(paths[0])
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert paths[0].stat().st_mode & 0o777 == 0o644  # the rewrite keeps the file's permissions
    with pytest.raises(SystemExit, match="does not exist"):
        train_cli.main(["detector-size", str(tmp_path / "missing.pt"), "--data", str(tiny_data)])
    with pytest.raises(SystemExit, match="no setting runs under"):
        train_cli.main([*args[:-2], "--max-latency-ms", "0.001", "--dry-run"])


def test_episode_bootstrap_resamples_whole_episodes() -> None:
    from experiments.perception import episode_bootstrap

    # ten episodes of 30 windows each: five all right, five all wrong
    episodes = np.repeat(np.arange(10), 30)
    ok = np.repeat(np.arange(10) % 2 == 0, 30)
    lo, hi = episode_bootstrap(episodes, lambda w: float(ok[w].mean()), resamples=400)
    assert lo < 0.5 < hi
    assert hi - lo > 0.4  # ten independent units, not 300: a binomial over windows would give ~0.11
    # every episode alike: no spread at all
    same = np.ones(300, bool)
    assert episode_bootstrap(episodes, lambda w: float(same[w].mean()), resamples=50) == [1.0, 1.0]
    # the draw is seeded
    assert episode_bootstrap(episodes, lambda w: float(ok[w].mean()), resamples=50) == episode_bootstrap(
        episodes, lambda w: float(ok[w].mean()), resamples=50)
