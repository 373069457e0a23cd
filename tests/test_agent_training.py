"""train.py agent (training.agent): the run folder, resuming, refusing to overwrite, a tiny SAC run end to end."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from policies import load_policy
from training.agent import (
    CURVE_COLUMNS,
    AgentArgs,
    train,
)

pytestmark = pytest.mark.slow  # each test trains an agent in a subprocess


def _curve(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_run_folder(agent_run_dir: Path) -> None:
    config = json.loads((agent_run_dir / "config.json").read_text())
    assert config["args"]["algo"] == "ppo" and config["args"]["seed"] == 1
    assert config["command"].startswith("python train.py agent")
    assert config["timesteps_done"] == 128
    for name in ("agent.pt", "best_agent.pt", "learning_curve.csv", "evaluations.npz"):
        assert (agent_run_dir / name).is_file(), name
    assert list((agent_run_dir / "monitor").glob("*.monitor.csv"))
    assert list((agent_run_dir / "tb").rglob("events.out.tfevents.*"))
    rows = _curve(agent_run_dir / "learning_curve.csv")
    assert [int(float(r["timesteps"])) for r in rows] == [64, 128]
    assert set(CURVE_COLUMNS) <= set(rows[0])
    payload = torch.load(agent_run_dir / "agent.pt", weights_only=True)  # nothing unpickled
    assert {"policy_state_dict", "config", "obs_rms", "clip_obs", "epsilon"} <= set(payload)
    cfg = payload["config"]
    assert cfg["algo"] == "ppo" and cfg["frame_stack"] == 4 and cfg["seed"] == 1 and cfg["timesteps"] == 128
    assert cfg["observation_space"]["spaces"]["scan"]["shape"] == [541 * 4]
    assert set(payload["obs_rms"]) == {"scan", "pitch", "encoder"}
    json.dumps(cfg)  # plain JSON


def test_resume_goes_on(agent_run_dir: Path, train_agent) -> None:
    proc = train_agent(agent_run_dir.parent, 192, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    config = json.loads((agent_run_dir / "config.json").read_text())
    assert config["timesteps_done"] == 192
    assert config["resumes"][-1]["from_timesteps"] == 128
    rows = _curve(agent_run_dir / "learning_curve.csv")
    assert [int(float(r["timesteps"])) for r in rows] == [64, 128, 192]
    assert torch.load(agent_run_dir / "agent.pt", weights_only=True)["config"]["timesteps"] == 192


def test_existing_run_needs_resume(agent_run_dir: Path) -> None:
    with pytest.raises(FileExistsError):
        train(AgentArgs(runs_dir=str(agent_run_dir.parent), seed=1), argv=[])
    with pytest.raises(FileNotFoundError):
        train(AgentArgs(runs_dir=str(agent_run_dir.parent), seed=99, resume=True), argv=[])
    with pytest.raises(ValueError, match="algo"):
        train(AgentArgs(runs_dir=str(agent_run_dir.parent), algo="dqn"), argv=[])


def test_sac_trains_and_ships_an_agent(tmp_path: Path, train_agent) -> None:
    """A tiny SAC run end to end (replay buffer behind VecNormalize and the frame stack), and the
    shipped checkpoint acts in an episode."""
    proc = train_agent(tmp_path, 96, "--algo", "sac", "--learning-starts", "32", "--buffer-size", "500",
                  "--train-freq", "8", "--gradient-steps", "1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "LidarPitch-v0__sac__1"
    cfg = torch.load(run / "agent.pt", weights_only=True)["config"]
    assert cfg["algo"] == "sac" and cfg["wrapper_order"] == "stack_then_normalize"
    from experiments.episodes import run_episode

    result = run_episode(load_policy("sb3", path=run / "agent.pt"), "paper-3ms", 0, episode_s=0.5)
    assert result.steps == 10
