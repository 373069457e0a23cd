"""``train.py agent --tune N``: the search space, two tiny trials end to end on Ray Tune, and the replay."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, fields
from pathlib import Path

import pytest

from training.agent import AgentArgs
from training.tune import SEARCH_SPACES, read_config, register_space

pytestmark = pytest.mark.timeout(900)

TINY = ["--algo", "sac", "--timesteps", "100", "--eval-freq", "50", "--episode-seconds", "1", "--n-envs", "1",
        "--tune-cpus", "1",
        "--scenarios", "paper-3ms", "--eval-scenarios", "paper-3ms", "--buffer-size", "1000",
        "--checkpoint-freq", "1000", "--no-progress-bar"]


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_every_point_of_the_search_space_is_a_valid_run(algo: str) -> None:
    pytest.importorskip("ray")
    from training.tune import tune_space

    names = {f.name for f in fields(AgentArgs)}
    space = SEARCH_SPACES[algo]
    assert set(space) <= names and "learning_rate" in space
    sampled = tune_space(space)
    seen = set()
    for _ in range(30):
        point = {k: dist.sample() for k, dist in sampled.items()}
        lo, hi = space["learning_rate"][1:]
        assert lo <= point["learning_rate"] <= hi
        AgentArgs(**{**asdict(AgentArgs(algo=algo)), **point}).validate()
        seen.add(point["batch_size"])
    assert len(seen) > 1, "the search varies what it searches"


def test_register_space_and_read_config_reject_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="search space: lr"):
        register_space("x", {"lr": ("normal", 0, 1)})
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something-else", "args": {}}))
    with pytest.raises(ValueError, match="is not a lidar-pitch/agent-config file"):
        read_config(bad, AgentArgs)
    bad.write_text(json.dumps({"format": "lidar-pitch/agent-config", "args": {"no_such_option": 1}}))
    with pytest.raises(ValueError, match="unknown options no_such_option"):
        read_config(bad, AgentArgs)


def _curve(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return [{k: x for k, x in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]


def test_two_tiny_trials_end_to_end_and_the_best_replays(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    pytest.importorskip("optuna")
    import train

    runs = tmp_path / "runs"
    train.main(["agent", "--tune", "2", *TINY, "--runs-dir", str(runs), "--run-name", "search"])
    folder = runs / "search"
    trials = json.loads((folder / "trials.json").read_text())["trials"]
    assert len(trials) == 2 and all(t["evaluations"] >= 1 and t["error"] is None for t in trials)
    assert trials[0]["config"] != trials[1]["config"], "Optuna suggested two configurations"
    spans = []
    for t in trials:  # each trial is a normal run folder
        run = folder / t["trial"]
        assert (run / "config.json").is_file() and (run / "learning_curve.csv").is_file()
        assert (run / "best_agent.pt").is_file()
        config = json.loads((run / "config.json").read_text())
        assert config["args"]["learning_rate"] == t["config"]["learning_rate"]
        spans.append((config["started"], config["finished"]))
        for row in _curve(run / "learning_curve.csv"):  # the seeds the evaluation episodes were reset with
            assert 100 <= float(row["eval_seed_min"]) <= float(row["eval_seed_max"]) <= 199, row
    (s0, f0), (s1, f1) = sorted(spans)
    assert s1 >= f0, f"--tune-cpus 1: one trial at a time, got {spans}"
    best = json.loads((folder / "best_config.json").read_text())
    assert best["search"]["best_eval_reward"] == max(t["best_eval_reward"] for t in trials)
    assert set(SEARCH_SPACES["sac"]) <= set(best["args"]) and "run_name" not in best["args"]

    train.main(["agent", "--config", str(folder / "best_config.json"), "--runs-dir", str(runs),
                "--run-name", "replay", "--no-progress-bar"])
    replay = json.loads((runs / "replay" / "config.json").read_text())["args"]
    assert {k: replay[k] for k in best["args"]} == best["args"]
    trial_run = Path(best["search"]["trial_run"])
    assert _curve(runs / "replay" / "learning_curve.csv") == _curve(trial_run / "learning_curve.csv"), \
        "the replay trains the best trial's agent again, evaluation for evaluation"


def test_evaluation_episodes_are_drawn_from_the_tuning_seeds(tmp_path: Path) -> None:
    from training.agent import train

    args = AgentArgs(algo="ppo", timesteps=64, n_steps=32, batch_size=32, n_epochs=1, eval_freq=32, n_envs=1,
                     episode_seconds=0.5, scenarios="paper-3ms", eval_scenarios="paper-1ms,paper-3ms,static",
                     eval_seed=150, checkpoint_freq=1000, net_arch="16", runs_dir=str(tmp_path), progress_bar=False)
    rows = _curve(train(args, argv=[]) / "learning_curve.csv")
    assert len(rows) == 2
    assert all((float(r["eval_seed_min"]), float(r["eval_seed_max"])) == (150, 152) for r in rows), rows
    assert AgentArgs().eval_seeds == [100, 101, 102, 103, 104]
    for bad, match in ((1000, "tuning seeds 100-199, got 1000-1004"), (196, "got 196-200"), (99, "got 99-103")):
        with pytest.raises(ValueError, match=match):
            AgentArgs(eval_seed=bad).validate()


def test_tune_cpus_is_checked() -> None:
    pytest.importorskip("ray")
    import train
    from training.tune import search

    with pytest.raises(ValueError, match=r"tune_cpus: at least --n-envs \(2\) CPUs"):
        search(AgentArgs(n_envs=2), 2, cpus=1)
    with pytest.raises(ValueError, match="tune_cpus: only with a local Ray instance"):
        search(AgentArgs(n_envs=1), 2, cpus=1, address="auto")
    with pytest.raises(SystemExit, match="--tune-cpus: only with --tune"):
        train.main(["agent", "--tune-cpus", "1", "--timesteps", "10"])
