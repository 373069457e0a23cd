"""Perception datasets from the simulator (training.datasets): the documented files, the same seed gives
the same arrays, two worker processes give what one does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from training.datasets import (
    load_detector_split,
    load_sdsn_split,
    read_meta,
    write_dataset,
)

pytestmark = pytest.mark.slow  # each test generates a dataset from the simulator

torch.set_num_threads(2)

def test_dataset_writes_documented_files(tiny_data: Path, tiny_dataset_config) -> None:
    meta = read_meta(tiny_data)
    assert json.loads((tiny_data / "meta.json").read_text())["format"] == "lidar-pitch/perception-dataset"
    assert set(meta["splits"]) == {"train", "val"}
    for split in ("train", "val"):
        with np.load(tiny_data / split / "detector.npz", allow_pickle=False) as z:
            assert z["images"].dtype == np.uint8 and z["images"].shape[1:] == (240, 320, 3)
            assert z["boxes"].shape[1] == 4 and len(z["box_frame"]) == len(z["boxes"])
        with np.load(tiny_data / split / "sdsn.npz", allow_pickle=False) as z:
            assert z["features"].shape[1] == 2 * tiny_dataset_config.num_points + 12
            assert len(z["scans"]) == meta["splits"][split]["episodes"] * tiny_dataset_config.episode_steps
    det = load_detector_split(tiny_data, "train")
    assert len(det) == meta["splits"]["train"]["frames"] == tiny_dataset_config.episodes("train") * tiny_dataset_config.frames_per_episode
    assert sum(len(b) for b in det.boxes) == meta["splits"]["train"]["boxes"]


def test_dataset_same_seed_same_arrays(tiny_data: Path, tmp_path: Path, tiny_dataset_config) -> None:
    again = write_dataset(tmp_path / "again", tiny_dataset_config, ("train",), progress=False)
    for name in ("detector.npz", "sdsn.npz"):
        with np.load(tiny_data / "train" / name) as a, np.load(again / "train" / name) as b:
            assert a.files == b.files
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    rows = load_sdsn_split(again, "train")
    assert rows["episode"].min() == 0


def test_dataset_workers_give_the_same_arrays(tiny_dataset_config) -> None:
    """Episodes simulated in two processes and put together in order: the same arrays as one."""
    from training.datasets import generate_split

    one = generate_split(tiny_dataset_config, "val", 3, progress=False)
    two = generate_split(tiny_dataset_config, "val", 3, progress=False, workers=2)
    for name, a, b in zip(("detector", "sdsn"), one, two, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    assert len(set(one[0]["frame_episode"].tolist())) == 3 and one[1]["scan_row"].max() == 3 * tiny_dataset_config.episode_steps - 1
    with pytest.raises(ValueError, match="workers"):
        generate_split(tiny_dataset_config, "val", 1, progress=False, workers=0)
