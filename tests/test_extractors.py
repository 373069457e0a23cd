"""The scan-conv features extractor (policies.extractors): it reads the frame stack as channels
in VecFrameStack's order, refuses a scan that is not a stack of frames, and a cloned agent with it
saves, loads and acts as its teacher."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from policies.extractors import ScanConvExtractor
from training import imitation
from training.agent import AgentArgs

REPO = Path(__file__).resolve().parent.parent


def _space(beams: int, stack: int) -> gym.spaces.Dict:
    return gym.spaces.Dict({"scan": gym.spaces.Box(0.0, 1.0, (beams * stack,), np.float32),
                            "pitch": gym.spaces.Box(-1.0, 1.0, (2 * stack,), np.float32),
                            "encoder": gym.spaces.Box(-2048.0, 2048.0, (5 * stack,), np.float32)})


def test_the_stack_becomes_the_channels_newest_last() -> None:
    beams, stack, n = 541, 4, 6
    rng = np.random.default_rng(0)
    frames = {"scan": rng.uniform(0, 1, (n, beams)).astype(np.float32),
              "pitch": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
              "encoder": rng.uniform(-5, 5, (n, 5)).astype(np.float32)}
    starts = np.r_[True, np.zeros(n - 1, bool)]
    stacked = imitation.stack_frames(frames, starts, stack)  # VecFrameStack's layout (tested against it)
    extractor = ScanConvExtractor(_space(beams, stack), beams=beams)
    obs = {k: torch.as_tensor(x) for k, x in stacked.items()}
    seen = extractor.frames(obs).numpy()
    np.testing.assert_array_equal(seen[5, -1], frames["scan"][5])  # the newest frame is the last channel
    np.testing.assert_array_equal(seen[5, 0], frames["scan"][2])
    np.testing.assert_array_equal(seen[1, :2], 0.0)  # before the episode's first frame: zeros
    out = extractor(obs)
    assert out.shape == (n, extractor.features_dim) and extractor.features_dim == 128 + 2 * stack + 5 * stack
    # the other keys pass through unchanged beside the scan's features
    np.testing.assert_array_equal(out[:, 128:128 + 5 * stack].detach().numpy(), stacked["encoder"])


def test_a_scan_that_is_not_a_stack_of_frames_is_refused() -> None:
    with pytest.raises(ValueError, match="not a stack of 541-beam frames"):
        ScanConvExtractor(_space(540, 4), beams=541)
    with pytest.raises(ValueError, match="scan-conv needs a 'scan'"):
        ScanConvExtractor(gym.spaces.Dict({"head": gym.spaces.Box(-1, 1, (5,), np.float32)}))
    with pytest.raises(ValueError, match="extractor"):
        AgentArgs(extractor="scan-conv", features="oracle").validate()
    with pytest.raises(ValueError, match="extractor"):
        AgentArgs(extractor="cnn").validate()


@pytest.mark.slow
def test_a_scan_conv_clone_saves_loads_and_acts_as_its_teacher(tmp_path: Path) -> None:
    from experiments.episodes import make_env
    from lidar_pitch_device.actions import decode_sweep
    from lidar_pitch_env.config import EnvConfig
    from policies import load_policy

    cmd = [sys.executable, "train.py", "agent", "--extractor", "scan-conv", "--bc-teacher", "fixed-24",
           "--bc-episodes", "3", "--bc-epochs", "40", "--timesteps", "64", "--runs-dir", str(tmp_path),
           "--run-name", "conv", "--n-envs", "1", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1",
           "--eval-freq", "64", "--checkpoint-freq", "64", "--episode-seconds", "2", "--scenarios", "paper-1ms",
           "--eval-scenarios", "paper-3ms", "--no-progress-bar", "--log-std-init", "-2"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    agent = load_policy("sb3", path=tmp_path / "conv" / "bc_agent.pt")
    assert isinstance(agent.net.features_extractor, ScanConvExtractor)
    env = make_env("paper-1ms", 1.0)
    obs, _ = env.reset(seed=150)
    agent.reset()
    commands = []
    for _ in range(20):
        action = agent.act(obs)
        commands.append(decode_sweep(np.clip(action, -1, 1), EnvConfig().sweep))
        obs, *_ = env.step(action)
    env.close()
    lo, hi, speed = np.degrees(np.median(np.array(commands), axis=0))
    assert (lo, hi, speed) == pytest.approx((-20.0, 30.0, 24.0), abs=2.5)
