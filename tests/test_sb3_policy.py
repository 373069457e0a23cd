"""The sb3 policy (policies.sb3_agent): agent.pt rebuilds the SB3 model's actions (PPO, SAC, RecurrentPPO)
under its wrapper chain, reset restarts the history, missing or foreign weights are reported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from policies import load_policy, policy_names
from policies.sb3_agent import Sb3Agent, save_checkpoint
from training.agent import (
    AgentArgs,
    agent_config,
    make_model,
    wrap_chain,
)


@pytest.mark.slow  # needs the trained agent_run_dir
def test_checkpoint_round_trip(agent_run_dir: Path) -> None:
    """The rebuilt agent acts exactly as the SB3 zip behind VecNormalize + VecFrameStack, across resets."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    from experiments.episodes import make_env

    steps = json.loads((agent_run_dir / "config.json").read_text())["timesteps_done"]
    ckpt = agent_run_dir / "checkpoints"
    model = PPO.load(ckpt / f"rl_model_{steps}_steps.zip", device="cpu")  # our own run: the test asks
    norm = VecNormalize.load(str(ckpt / f"rl_model_vecnormalize_{steps}_steps.pkl"),
                             DummyVecEnv([lambda: make_env(["paper-3ms", "static"], 0.5)]))
    norm.training, norm.norm_reward = False, False
    venv = VecFrameStack(norm, 4)
    venv.seed(3)
    obs = venv.reset()
    agent = load_policy("sb3", path=agent_run_dir / "agent.pt")
    start, ours, ref = True, [], []
    for _ in range(25):  # 10-step episodes: the stack restarts twice
        action, _ = model.predict(obs, deterministic=True)
        raw = norm.get_original_obs()
        mine, _ = agent.predict({k: x[0] for k, x in raw.items()}, episode_start=start)
        ours.append(mine)
        ref.append(action[0])
        obs, _, done, _ = venv.step(action)
        start = bool(done[0])
    np.testing.assert_allclose(np.array(ours), np.array(ref), atol=1e-6)
    assert np.ptp(np.array(ref), axis=0).max() > 1e-4  # the actions depend on the observations


@pytest.mark.parametrize("algo", ["sac", "recurrent-ppo"])
def test_round_trip_other_algorithms(tmp_path: Path, algo: str) -> None:
    """SAC and RecurrentPPO rebuild from agent.pt too, each from its own wrapper chain (SAC's
    stacks before it normalises); untrained weights: the plumbing is what is tested."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

    from experiments.episodes import make_env

    class Tap(VecEnvWrapper):  # keeps the raw observation the env gave, under every wrapper
        def reset(self):
            self.last = self.venv.reset()
            return self.last

        def step_wait(self):
            self.last, *rest = self.venv.step_wait()
            return (self.last, *rest)

    args = AgentArgs(algo=algo, net_arch="16,16", buffer_size=200, frame_stack=2 if algo == "sac" else 0)
    tap = Tap(DummyVecEnv([lambda: make_env("paper-3ms", 0.5)]))
    venv, norm = wrap_chain(tap, args, training=True)
    if algo == "sac":
        assert norm is venv  # the stack is under the normalisation
    venv.seed(0)
    venv.reset()
    for _ in range(5):  # statistics that are not the identity
        venv.step(np.zeros((1, 3), np.float32))
    norm.training = False
    model = make_model(args, venv, tmp_path / "tb")
    save_checkpoint(tmp_path / "agent.pt", model.policy, agent_config(args, model, tap.observation_space, 0), norm)
    agent = Sb3Agent(tmp_path / "agent.pt")
    venv.seed(1)
    obs = venv.reset()
    state, start = None, np.array([True])
    for _ in range(15):
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        mine, _ = agent.predict({k: x[0] for k, x in tap.last.items()}, episode_start=start[0])
        np.testing.assert_allclose(mine, action[0], atol=1e-5)
        obs, _, start, _ = venv.step(action)


def test_sb3_is_registered_and_missing_weights_are_reported(tmp_path: Path) -> None:
    assert "sb3" in policy_names()
    with pytest.raises(FileNotFoundError):
        load_policy("sb3", path=tmp_path / "none.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a"):
        load_policy("sb3", path=tmp_path / "other.pt")


@pytest.mark.slow  # needs the trained agent_run_dir
def test_reset_restarts_the_history(agent_run_dir: Path) -> None:
    """Same observations after reset() -> same actions (the frame stack starts from zeros again)."""
    from experiments.episodes import make_env

    agent = load_policy("sb3", path=agent_run_dir / "agent.pt")
    env = make_env("paper-5ms", 0.5)
    obs, _ = env.reset(seed=4)
    frames = [obs]
    for _ in range(6):
        obs, *_ = env.step(np.zeros(3, np.float32))
        frames.append(obs)
    env.close()
    runs = []
    for _ in range(2):
        agent.reset()
        runs.append(np.array([agent.predict(f)[0] for f in frames]))
    np.testing.assert_array_equal(runs[0], runs[1])
    batch = agent.predict({k: np.stack([frames[0][k], frames[0][k]]) for k in frames[0]}, episode_start=[True, True])[0]
    assert batch.shape == (2, 3)
