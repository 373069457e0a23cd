"""The matching-speed model's closed-loop tie-break (``python -m experiments.tune_speed_model``)."""

from __future__ import annotations

import json

import pytest

from experiments import tune_speed_model as tsm


def _study(grid):
    return {"grid": grid, "constants": {"k": 1.0, "delta_max_m": 4.441, "omega_min_deg_s": 2.0}}


def test_tied_candidates_are_the_grids_best_on_the_open_loop_rule() -> None:
    grid = [{"k": k, "delta_max_m": 4.441, "omega_min_deg_s": f, "inside": inside, "log_distance": 0.1 * i}
            for i, (k, f, inside) in enumerate([(1.0, 2.0, 3), (0.5, 2.0, 3), (2.0, 2.0, 2), (1.0, 8.0, 1)])]
    got = tsm.tied_candidates(_study(grid))
    assert [(c["k"], c["omega_min_deg_s"]) for c in got] == [(1.0, 2.0), (0.5, 2.0)]
    with pytest.raises(ValueError, match="grid"):
        tsm.tied_candidates({"grid": []})


def test_choose_weighs_each_scenario_by_its_own_scale() -> None:
    # a: +10 % on the small-Q scenario; b: +2 % on the large one; each scenario counts alike
    table = {"a": {"small": 1.1, "large": 100.0}, "b": {"small": 1.0, "large": 102.0}}
    best, score = tsm.choose(table, ["small", "large"])
    assert best == "a" and score["a"] > score["b"]
    same = {"x": {"s": 2.0}, "y": {"s": 2.0}}
    assert tsm.choose(same, ["s"])[0] == "x"  # a tie keeps the study's order


def test_the_command_runs_the_loop_and_refuses_the_report_seeds(tmp_path, capsys) -> None:
    grid = [{"k": 1.0, "delta_max_m": 4.441, "omega_min_deg_s": 2.0, "inside": 3, "log_distance": 0.2},
            {"k": 0.25, "delta_max_m": 4.441, "omega_min_deg_s": 2.0, "inside": 3, "log_distance": 0.3}]
    study = tmp_path / "results.json"
    study.write_text(json.dumps(_study(grid)))
    with pytest.raises(SystemExit):
        tsm.main(["--study", str(study), "--seeds", "1000", "--out", str(tmp_path / "x")])
    out = tmp_path / "tiebreak"
    code = tsm.main(["--study", str(study), "--seeds", "100", "--scenarios", "paper-random", "--workers", "1", "--no-eval-check",
                     "--out", str(out)])
    assert code == 0
    result = json.loads((out / "results.json").read_text())
    assert [c["k"] for c in result["candidates"]] == [1.0, 0.25]
    assert all(c["mean_q"]["paper-random"] > 0 for c in result["candidates"])  # the loop scanned somebody
    assert result["chosen"]["k"] in (1.0, 0.25)
    assert "(chosen)" in (out / "report.md").read_text()
    assert (out / "episodes.jsonl").is_file()


def test_eval_check_holds_the_chosen_omega_star_to_the_studys_evaluation_bands() -> None:
    bands = {"1": [4.0, 16.0], "3": [50.0, 60.0], "5": [1.0, 90.0]}  # the 3 m/s band put out of reach
    study = {"eval_seeds": [1000], "episode_seconds": 3.0,
             "per_target_speed": {v: {"band_deg_s": b} for v, b in bands.items()}}
    got = tsm.eval_check(study, (1.0, 4.441, 2.0))
    assert sorted(got) == [1.0, 3.0, 5.0]
    for v, row in got.items():
        lo, hi = bands[f"{v:g}"]
        assert 2.0 <= row["omega_star_deg_s"] <= 60.0
        assert row["inside"] == (lo <= row["omega_star_deg_s"] <= hi)
    assert not got[3.0]["inside"] and got[5.0]["inside"]
