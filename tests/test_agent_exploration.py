"""train.py agent's exploration options: ``--init-action`` (the new policy's mean command) and
``--use-sde`` (gSDE, noise held between draws), and that such an agent ships and acts."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lidar_pitch_device.actions import decode_sweep
from lidar_pitch_env.config import EnvConfig
from training.agent import AgentArgs, set_initial_action

REPO = Path(__file__).resolve().parent.parent


def _policy(use_sde: bool = False):
    from gymnasium import spaces
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    obs = spaces.Dict({"a": spaces.Box(-1.0, 1.0, (20,), np.float32), "b": spaces.Box(-1.0, 1.0, (3,), np.float32)})
    act = spaces.Box(-1.0, 1.0, (3,), np.float32)
    torch.manual_seed(0)
    return obs, MultiInputActorCriticPolicy(obs, act, lambda _: 3e-4, net_arch={"pi": [32, 32], "vf": [32, 32]},
                                            use_sde=use_sde, log_std_init=-2.0 if use_sde else 0.0)


@pytest.mark.parametrize("use_sde", [False, True])
def test_initial_action_is_the_new_policys_mean(use_sde: bool) -> None:
    args = AgentArgs(init_action="-15,25,12")
    action = args.initial_action()
    obs_space, policy = _policy(use_sde)
    before = policy.predict({k: s.sample() for k, s in obs_space.spaces.items()}, deterministic=True)[0]
    assert np.abs(before - action).max() > 0.3  # the zero action is far from the asked command
    set_initial_action(policy, action)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = {k: rng.uniform(-1, 1, s.shape).astype(np.float32) for k, s in obs_space.spaces.items()}
        got, _ = policy.predict(obs, deterministic=True)
        lo, hi, speed = decode_sweep(got, EnvConfig().sweep)
        assert math.degrees(lo) == pytest.approx(-15.0, abs=1.0)
        assert math.degrees(hi) == pytest.approx(25.0, abs=1.0)
        assert math.degrees(speed) == pytest.approx(12.0, abs=1.0)


def test_no_initial_action_leaves_the_policy_alone() -> None:
    _, policy = _policy()
    bias = policy.action_net.bias.detach().clone()
    set_initial_action(policy, AgentArgs().initial_action())
    assert torch.equal(policy.action_net.bias, bias)


@pytest.mark.parametrize("kwargs, match", [
    ({"init_action": "-20,30"}, "init_action"),
    ({"init_action": "10,5,12"}, "init_action"),        # LOW above HIGH
    ({"init_action": "-20,40,12"}, "init_action"),      # past the pitch range
    ({"init_action": "-20,30,90"}, "init_action"),      # past the speed band
    ({"init_action": "-20,30,12", "algo": "sac"}, "init_action"),
    ({"use_sde": True, "algo": "sac"}, "use_sde"),
    ({"sde_sample_freq": -2}, "sde_sample_freq"),
])
def test_bad_exploration_options(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AgentArgs(**kwargs).validate()


@pytest.mark.slow
def test_sde_agent_trains_ships_and_acts(tmp_path: Path) -> None:
    """A tiny gSDE run from an initial full sweep: the checkpoint records use_sde, the policy
    rebuilds it (a (latent, 3) log std) and acts; the agent still commands about the initial sweep."""
    from experiments.episodes import run_episode
    from policies import load_policy

    cmd = [sys.executable, "train.py", "agent", "--features", "oracle", "--timesteps", "64", "--runs-dir",
           str(tmp_path), "--n-envs", "1", "--n-steps", "32", "--batch-size", "16", "--n-epochs", "1",
           "--eval-freq", "64", "--checkpoint-freq", "64", "--episode-seconds", "1", "--eval-scenarios", "paper-3ms",
           "--net-arch", "16,16", "--no-progress-bar", "--use-sde", "--sde-sample-freq", "8", "--log-std-init", "-2",
           "--init-action=-20,30,12"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    path = tmp_path / "LidarPitch-v0__ppo__1" / "agent.pt"
    cfg = torch.load(path, weights_only=True)["config"]
    assert cfg["policy_kwargs"]["use_sde"] is True
    policy = load_policy("sb3-oracle", path=path)
    assert policy.agent.net.use_sde and tuple(policy.agent.net.log_std.shape) == (16, 3)
    result = run_episode(policy, "paper-1ms", 101, episode_s=0.5)
    assert result.steps == 10
    policy.reset()
    from experiments.episodes import make_env

    env = make_env("paper-1ms", 0.5)
    obs, info = env.reset(seed=101)
    policy.observe_info(info)
    lo, hi, speed = decode_sweep(np.clip(policy.act(obs), -1, 1), EnvConfig().sweep)
    env.close()
    assert math.degrees(hi) - math.degrees(lo) > 30.0  # two tiny updates do not undo the full sweep
