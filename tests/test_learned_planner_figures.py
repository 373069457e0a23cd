"""experiments.learned_planner: the command traces (what a planner commands against the target) and the curves."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from experiments.learned_planner import curves, trace, traces


def test_trace_decodes_the_command_and_reads_the_target() -> None:
    tr = trace("fixed-12", "paper-3ms", 100, episode_s=0.5)
    assert len(tr["t"]) == 10
    np.testing.assert_allclose(tr["t"], np.arange(10) * 0.05)
    np.testing.assert_allclose(tr["low"], -20.0, atol=1e-9)  # the full default range
    np.testing.assert_allclose(tr["high"], 30.0, atol=1e-9)
    np.testing.assert_allclose(tr["speed"], 12.0, atol=1e-9)
    assert np.all((tr["distance"] > 0.5) & (tr["distance"] < 25.0))
    # paper-3ms: the person walks at about 3 m/s (speed class [2, 4))
    assert 1.5 < float(np.median(tr["target_speed"])) < 4.5
    assert set(tr["final"]) == {"scan_quality", "tap", "integrity", "density"}


def test_traces_draws_both_policies(tmp_path: Path, capsys) -> None:
    out = tmp_path / "traces.png"
    traces(["fixed-12", "fixed-24"], ["paper-1ms"], 100, 0.5, out)
    assert out.is_file() and out.stat().st_size > 10_000
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("scenario=")]
    assert len(lines) == 2
    assert "mean_speed=12" in lines[0] and "mean_speed=24" in lines[1]


def test_curves_summarise_each_run(tmp_path: Path) -> None:
    run = tmp_path / "r1"
    run.mkdir()
    with (run / "learning_curve.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["timesteps", "wall_s", "mean_reward", "scan_quality"])
        w.writeheader()
        for i, r in enumerate([1.0, 2.0, 4.0, 6.0]):
            w.writerow({"timesteps": (i + 1) * 10_000, "wall_s": (i + 1) * 60.0, "mean_reward": r, "scan_quality": 3 * r})
    rows = curves([("a", [run])], tmp_path / "c.png", references=[("start", 1.5, 4.5)])
    assert (tmp_path / "c.png").is_file()
    (row,) = rows
    assert row["timesteps"] == 40_000 and row["last_reward"] == 6.0 and row["best_reward"] == 6.0
    assert row["wall_min"] == pytest.approx(4.0)
    assert row["slope_per_10k"] == pytest.approx(2.0)  # the last three points: 2, 4, 6 at 10k apart


def test_curves_cli_reads_reference_lines(tmp_path: Path) -> None:
    from experiments.learned_planner import main

    run = tmp_path / "r"
    run.mkdir()
    (run / "learning_curve.csv").write_text("timesteps,wall_s,mean_reward,scan_quality\n1000,10,1,2\n2000,20,2,4\n")
    assert main(["curves", "--runs", str(run), "--label", "x", "--ref", "fixed-24=4.8,16.8",
                 "--out", str(tmp_path / "c.png")]) == 0
    with pytest.raises(SystemExit, match="--ref"):
        main(["curves", "--runs", str(run), "--label", "x", "--ref", "fixed-24=4.8", "--out", str(tmp_path / "d.png")])


def test_search_table_ranks_the_trials_and_says_which_asha_stopped(tmp_path: Path) -> None:
    import json

    from experiments.learned_planner import search_table

    trials = [{"trial": "trial_a", "config": {"learning_rate": 1e-4, "n_steps": 512}, "best_eval_reward": 5.0,
               "last_eval_reward": 4.0, "evaluations": 4, "error": None},
              {"trial": "trial_b", "config": {"learning_rate": 3e-4, "n_steps": 256}, "best_eval_reward": 7.5,
               "last_eval_reward": 7.5, "evaluations": 1, "error": None},
              {"trial": "trial_c", "config": {"learning_rate": 1e-3, "n_steps": 256}, "best_eval_reward": None,
               "last_eval_reward": None, "evaluations": 0, "error": "boom"}]
    (tmp_path / "trials.json").write_text(json.dumps({"trials": trials}))
    (tmp_path / "best_config.json").write_text(json.dumps({"args": {"timesteps": 20000, "eval_freq": 5000}}))
    lines = search_table(tmp_path).splitlines()
    assert lines[0].startswith("| rank | trial | learning_rate | n_steps | best eval reward")
    assert lines[2] == "| 1 | trial_b | 0.0003 | 256 | 7.5 | 7.5 | 1 | stopped by ASHA |"
    assert lines[3] == "| 2 | trial_a | 0.0001 | 512 | 5 | 4 | 4 | ran to the end |"
    assert lines[4] == "| 3 | trial_c | 0.001 | 256 | – | – | 0 | error |"


def test_paired_table_pairs_on_the_common_seeds(tmp_path: Path) -> None:
    from experiments.learned_planner import paired_table

    a = tmp_path / "score.csv"  # score --out's format
    a.write_text("label,scenario,seed,reward,scan_quality\n" + "".join(
        f"agent,paper-1ms,{s},0,{10 + s % 3}\n" for s in (1000, 1001, 1002, 1003)))
    b = tmp_path / "results.csv"  # evaluate.py's (one seed the agent lacks)
    b.write_text("policy,scenario,seed,scan_quality\n" + "".join(
        f"cascade-oracle,paper-1ms,{s},10\n" for s in (1000, 1001, 1002, 1003, 1004)))
    lines = paired_table([a, b], "cascade-oracle").splitlines()
    agent = next(ln for ln in lines if ln.startswith("| agent"))
    # Q 11, 12, 10, 11 against 10: mean +1, wins on 3 of 4 pairs
    assert "| 1000-1003 (4) | 11 [" in agent and "| +1 [" in agent and "(3/4) |" in agent
    ref = next(ln for ln in lines if ln.startswith("| cascade-oracle"))
    assert "1000-1004 (5)" in ref and ref.endswith("| – |")
    with pytest.raises(ValueError, match="no rows of 'fixed-12'"):
        paired_table([a, b], "fixed-12")
