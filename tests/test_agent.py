"""``train.py agent`` and the ``sb3`` policy: the run folder, resuming, and the checkpoint round trip."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from policies import load_policy, policy_names
from policies.sb3_agent import Sb3Agent, save_checkpoint
from training.agent import (
    CURVE_COLUMNS,
    AgentArgs,
    agent_config,
    make_model,
    train,
    wrap_chain,
)

REPO = Path(__file__).resolve().parent.parent
TINY = ["--n-envs", "1", "--n-steps", "64", "--batch-size", "32", "--n-epochs", "2", "--eval-freq", "64",
        "--checkpoint-freq", "64", "--episode-seconds", "1", "--eval-scenarios", "paper-3ms,static",
        "--net-arch", "32,32", "--no-progress-bar"]


def _train(runs: Path, timesteps: int, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "train.py", "agent", "--timesteps", str(timesteps), "--runs-dir", str(runs), *TINY, *extra]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    proc = _train(runs, 128)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return runs / "LidarPitch-v0__ppo__1"


def _curve(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_run_folder(run_dir: Path) -> None:
    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["algo"] == "ppo" and config["args"]["seed"] == 1
    assert config["command"].startswith("python train.py agent")
    assert config["timesteps_done"] == 128
    for name in ("agent.pt", "best_agent.pt", "learning_curve.csv", "evaluations.npz"):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "monitor").glob("*.monitor.csv"))
    assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    rows = _curve(run_dir / "learning_curve.csv")
    assert [int(float(r["timesteps"])) for r in rows] == [64, 128]
    assert set(CURVE_COLUMNS) <= set(rows[0])
    payload = torch.load(run_dir / "agent.pt", weights_only=True)  # nothing unpickled
    assert {"policy_state_dict", "config", "obs_rms", "clip_obs", "epsilon"} <= set(payload)
    cfg = payload["config"]
    assert cfg["algo"] == "ppo" and cfg["frame_stack"] == 4 and cfg["seed"] == 1 and cfg["timesteps"] == 128
    assert cfg["observation_space"]["spaces"]["scan"]["shape"] == [541 * 4]
    assert set(payload["obs_rms"]) == {"scan", "pitch", "encoder"}
    json.dumps(cfg)  # plain JSON


def test_resume_goes_on(run_dir: Path) -> None:
    proc = _train(run_dir.parent, 192, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    config = json.loads((run_dir / "config.json").read_text())
    assert config["timesteps_done"] == 192
    assert config["resumes"][-1]["from_timesteps"] == 128
    rows = _curve(run_dir / "learning_curve.csv")
    assert [int(float(r["timesteps"])) for r in rows] == [64, 128, 192]
    assert torch.load(run_dir / "agent.pt", weights_only=True)["config"]["timesteps"] == 192


def test_existing_run_needs_resume(run_dir: Path) -> None:
    with pytest.raises(FileExistsError):
        train(AgentArgs(runs_dir=str(run_dir.parent), seed=1), argv=[])
    with pytest.raises(FileNotFoundError):
        train(AgentArgs(runs_dir=str(run_dir.parent), seed=99, resume=True), argv=[])
    with pytest.raises(ValueError, match="algo"):
        train(AgentArgs(runs_dir=str(run_dir.parent), algo="dqn"), argv=[])


def test_checkpoint_round_trip(run_dir: Path) -> None:
    """The rebuilt agent acts exactly as the SB3 zip behind VecNormalize + VecFrameStack, across resets."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    from experiments.episodes import make_env

    steps = json.loads((run_dir / "config.json").read_text())["timesteps_done"]
    ckpt = run_dir / "checkpoints"
    model = PPO.load(ckpt / f"rl_model_{steps}_steps.zip", device="cpu")  # our own run: the test asks
    norm = VecNormalize.load(str(ckpt / f"rl_model_vecnormalize_{steps}_steps.pkl"),
                             DummyVecEnv([lambda: make_env(["paper-3ms", "static"], 0.5)]))
    norm.training, norm.norm_reward = False, False
    venv = VecFrameStack(norm, 4)
    venv.seed(3)
    obs = venv.reset()
    agent = load_policy("sb3", path=run_dir / "agent.pt")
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


def test_sac_trains_and_ships_an_agent(tmp_path: Path) -> None:
    """A tiny SAC run end to end (replay buffer behind VecNormalize and the frame stack), and the
    shipped checkpoint acts in an episode."""
    proc = _train(tmp_path, 96, "--algo", "sac", "--learning-starts", "32", "--buffer-size", "500",
                  "--train-freq", "8", "--gradient-steps", "1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "LidarPitch-v0__sac__1"
    cfg = torch.load(run / "agent.pt", weights_only=True)["config"]
    assert cfg["algo"] == "sac" and cfg["wrapper_order"] == "stack_then_normalize"
    from experiments.episodes import run_episode

    result = run_episode(load_policy("sb3", path=run / "agent.pt"), "paper-3ms", 0, episode_s=0.5)
    assert result.steps == 10


def test_sb3_is_registered_and_missing_weights_are_reported(tmp_path: Path) -> None:
    assert "sb3" in policy_names()
    with pytest.raises(FileNotFoundError):
        load_policy("sb3", path=tmp_path / "none.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a"):
        load_policy("sb3", path=tmp_path / "other.pt")


def test_reset_restarts_the_history(run_dir: Path) -> None:
    """Same observations after reset() -> same actions (the frame stack starts from zeros again)."""
    from experiments.episodes import make_env

    agent = load_policy("sb3", path=run_dir / "agent.pt")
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
