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
