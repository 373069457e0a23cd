"""Fixtures shared by the test files (one file per feature).

- env: ``make_env`` (``gym.make("LidarPitch-v0")`` with a 1 s episode, every env closed at teardown),
  ``env`` (paper-1ms), ``rollout`` (reset and step through given actions).
- device: ``quantise`` (an angle as the default encoder reads it).
- people: ``pybullet_client`` (a DIRECT client of its own), ``keypoints``, ``sole_z``.
- perception: ``rectangles`` (tiny detection images), ``sdsn_data`` (tiny SDSN sequences),
  ``tiny_dataset_config`` and ``tiny_data`` (a four-frame dataset written once per session).
- agent: ``train_agent`` (``python train.py agent`` in a subprocess, tiny options) and
  ``agent_run_dir`` (one 128-step PPO run per session; ``test_agent_training`` resumes it).

Imports of the heavy packages happen inside the fixtures, so that collecting a test file imports
only what that file needs.
"""

from __future__ import annotations

import math
import subprocess
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


# --- the environment ----------------------------------------------------------------------------


@pytest.fixture
def make_env():
    """``make_env(**kwargs)``: ``gym.make("LidarPitch-v0", disable_env_checker=True, **kwargs)`` with a
    1 s episode unless ``config`` is given; the envs it made are closed at teardown."""
    import gymnasium as gym

    import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
    from lidar_pitch_env.config import EnvConfig

    made = []  # weak references: a test that makes many envs (the leak tests) must not keep them alive

    def make(**kwargs):
        kwargs.setdefault("config", EnvConfig(episode_s=1.0))
        e = gym.make("LidarPitch-v0", disable_env_checker=True, **kwargs)
        made.append(weakref.ref(e))
        return e

    yield make
    for ref in made:
        if (e := ref()) is not None:
            e.close()


@pytest.fixture
def env(make_env):
    """A paper-1ms env with a 1 s episode."""
    return make_env(scenario="paper-1ms")


def _rollout(env, actions, seed=0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, _, _, info = env.step(a)
        out.append((obs, r))
    return out, env.unwrapped.cloud


@pytest.fixture
def rollout():
    """``rollout(env, actions, seed=0) -> ([obs0, (obs, reward), ...], cloud)``."""
    return _rollout


# --- the device -----------------------------------------------------------------------------------


@pytest.fixture
def quantise():
    """``quantise(angle_rad)``: the angle as the default 4096-count encoder reads it (floor to a count)."""
    from lidar_pitch_device.observation import encoder_quantum_rad

    q = encoder_quantum_rad(4096)
    return lambda angle_rad: math.floor(angle_rad / q) * q


# --- people ---------------------------------------------------------------------------------------


@pytest.fixture
def pybullet_client():
    """A PyBullet DIRECT client of its own, disconnected at teardown."""
    from lidar_pitch_env.bullet import connect

    c = connect()
    yield c
    c.disconnect()


def _keypoints(pose) -> dict[str, np.ndarray]:
    from lidar_pitch_env.people import KEYPOINT_NAMES

    return dict(zip(KEYPOINT_NAMES, pose.keypoints, strict=True))


def _sole_z(person, pose) -> tuple[float, float]:
    """Lowest sole corner of the right and of the left foot (m)."""
    from lidar_pitch_env.people import SEGMENT
    from lidar_pitch_env.people.body import SKELETON_HEIGHT_M, build_shapes, person_skeleton

    foot = build_shapes(person_skeleton())[SEGMENT["right_foot"]]
    c, e = foot.frame_position, foot.half_extents
    corners = np.array([[c[0] + sx * e[0], c[1] + sy * e[1], c[2] - e[2]] for sx in (-1, 1) for sy in (-1, 1)])
    corners *= person.height_m / SKELETON_HEIGHT_M
    out = []
    for side in ("right_foot", "left_foot"):
        world = person.to_world(pose, np.full(4, SEGMENT[side]), corners)
        out.append(float(world[:, 2].min()))
    return out[0], out[1]


@pytest.fixture
def keypoints():
    """``keypoints(pose) -> {name: (3,) position}``."""
    return _keypoints


@pytest.fixture
def sole_z():
    """``sole_z(person, pose) -> (right, left)``: the lowest sole corner of each foot (m)."""
    return _sole_z


# --- perception -----------------------------------------------------------------------------------


def _rectangles(n: int, seed: int):
    """Dark 64×64 images, each with one bright rectangle: the "person"."""
    import torch

    from training.common.loops import DetectionDataset

    rng = np.random.default_rng(seed)
    images = np.full((n, 3, 64, 64), 20, dtype=np.uint8)
    boxes = []
    for i in range(n):
        w, h = rng.integers(8, 14), rng.integers(20, 32)
        x1, y1 = rng.integers(0, 64 - w), rng.integers(0, 64 - h)
        images[i, :, y1 : y1 + h, x1 : x1 + w] = 230
        boxes.append(torch.tensor([[x1, y1, x1 + w, y1 + h, 0]], dtype=torch.float32))
    return DetectionDataset(torch.from_numpy(images), boxes)


@pytest.fixture
def rectangles():
    """``rectangles(n, seed) -> DetectionDataset``: one bright rectangle on each dark 64×64 image."""
    return _rectangles


def _sdsn_data(config, n: int, seed: int):
    """Sequences whose range gives the distance class and whose range drift gives the speed class."""
    import torch

    from policies.perception import encode_step
    from training.common.loops import SdsnDataset

    rng = np.random.default_rng(seed)
    t, k = config.sequence_steps, config.num_points
    d_cls = rng.integers(0, config.distance_classes.num_classes, n)
    s_cls = rng.integers(0, config.speed_classes.num_classes, n)
    seq = np.zeros((n, t, config.feature_dim), dtype=np.float32)
    for i in range(n):
        lo, hi = config.distance_classes.bounds(int(d_cls[i]))
        s_lo, s_hi = config.speed_classes.bounds(int(s_cls[i]))
        d0, speed = rng.uniform(lo, hi), rng.uniform(s_lo, s_hi)
        for j in range(t):
            d = max(0.5, d0 - speed * 0.05 * (t - 1 - j)) + rng.normal(0, 0.02, 5)
            seq[i, j] = encode_step(np.linspace(-0.05, 0.05, 5), d, 0.0, k)
    return SdsnDataset(torch.from_numpy(seq), torch.from_numpy(d_cls), torch.from_numpy(s_cls))


@pytest.fixture
def sdsn_data():
    """``sdsn_data(config, n, seed) -> SdsnDataset`` whose classes follow from the ranges."""
    return _sdsn_data


@pytest.fixture(scope="session")
def tiny_dataset_config():
    """A dataset of four frames and 14-step episodes (train and val splits)."""
    from training.datasets import DatasetConfig

    return DatasetConfig(seed=3, frames=4, split_fractions=(1.0, 1.0, 0.0), episode_steps=14, frame_every=7,
                         sweep_every_steps=7)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory: pytest.TempPathFactory, tiny_dataset_config) -> Path:
    """``tiny_dataset_config`` written once per session (train and val)."""
    from training.datasets import write_dataset

    return write_dataset(tmp_path_factory.mktemp("data") / "tiny", tiny_dataset_config, ("train", "val"),
                         progress=False)


# --- the agent --------------------------------------------------------------------------------------

AGENT_TINY = ["--n-envs", "1", "--n-steps", "64", "--batch-size", "32", "--n-epochs", "2", "--eval-freq", "64",
              "--checkpoint-freq", "64", "--episode-seconds", "1", "--eval-scenarios", "paper-3ms,static",
              "--net-arch", "32,32", "--no-progress-bar"]


def _train_agent(runs: Path, timesteps: int, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "train.py", "agent", "--timesteps", str(timesteps), "--runs-dir", str(runs), *AGENT_TINY,
           *extra]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)


@pytest.fixture
def train_agent():
    """``train_agent(runs, timesteps, *extra) -> CompletedProcess``: ``python train.py agent`` with tiny options."""
    return _train_agent


@pytest.fixture(scope="session")
def agent_run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 128-step PPO run (seed 1); its folder."""
    runs = tmp_path_factory.mktemp("runs")
    proc = _train_agent(runs, 128)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return runs / "LidarPitch-v0__ppo__1"
