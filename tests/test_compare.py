"""``evaluate.py`` (compare): the files it writes, their schema, paired seeds, atomic writes, statistics."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments import compare
from experiments.stats import mean_ci, paired, verdict

REPO = Path(__file__).resolve().parent.parent


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _check_paired(rows: list[dict[str, str]]) -> None:
    """Every policy ran every scenario on the same seeds, once each."""
    seeds: dict[tuple[str, str], list[str]] = {}
    for r in rows:
        seeds.setdefault((r["scenario"], r["policy"]), []).append(r["seed"])
    for scenario in {s for s, _ in seeds}:
        lists = [sorted(v) for (s, _), v in seeds.items() if s == scenario]
        assert all(lst == lists[0] for lst in lists), scenario
        assert len(set(lists[0])) == len(lists[0])


@pytest.mark.slow  # an evaluate.py --quick subprocess
def test_quick_run_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "evaluate.py", "--quick", "--out", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("report.md", "results.csv", "summary.json", "scores.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    cfg = summary["config"]
    policies, scenarios, seeds = cfg["policies"], cfg["scenarios"], cfg["seeds"]
    assert len(policies) == 2 and len(scenarios) == 2 and len(seeds) == 1
    rows = _rows(out / "results.csv")
    assert tuple(rows[0]) == compare.COLUMNS
    assert len(rows) == len(policies) * len(scenarios) * len(seeds)
    assert {(r["policy"], r["scenario"], int(r["seed"])) for r in rows} == {
        (p, s, k) for p in policies for s in scenarios for k in seeds}
    _check_paired(rows)
    for sc in scenarios:
        for p in policies:
            stat = summary["scores"][sc][p]["tap"]
            assert {"mean", "ci95_low", "ci95_high", "n", "n_undefined"} <= set(stat)
        assert summary["paired"][sc], "a paired comparison per scenario"
    assert summary["findings"]
    report = (out / "report.md").read_text()
    assert "## Findings" in report and "## Paired comparisons" in report and "## Headline: Q" in report
    episode_wall = sum(float(r["wall_s"]) for r in rows)
    assert abs(cfg["episode_wall_s"] - episode_wall) < 1e-6 * max(episode_wall, 1.0) and cfg["resumed"] is False
    assert f"the episodes' own times sum to {episode_wall:.0f} s" in report
    for p in policies:
        assert (out / "clouds" / f"{p}.png").is_file()
    assert not list(tmp_path.glob(".report.*")), "no temporary folder left behind"


def test_seeds_are_paired_and_missing_policies_skipped(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = argparse.Namespace(policies="fixed-12,fixed-24,no-such-policy", scenarios="paper-3ms", seeds="1000-1002",
                              episode_seconds=4.5, workers=1, out=out, quick=False, curve=tmp_path / "none.csv",
                              cloud_scenario=None, no_figures=True, fixed_grid="12,24", skip_missing=True)
    compare.run(args)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["policies"] == ["fixed-12", "fixed-24", compare.FIXED_BEST]
    assert "no-such-policy" in summary["config"]["skipped"]
    rows = _rows(out / "results.csv")  # the episodes run (fixed-best is derived from them, not run)
    assert len(rows) == 6
    _check_paired(rows)
    item = summary["paired"]["paper-3ms"][0]
    assert item["n_seeds"] == 3 and 0.0 <= item["p_a_beats_b"] <= 1.0
    # fixed-best: the grid sweep with the best mean Q, its rows relabelled
    chosen = summary["config"]["fixed_best"]["paper-3ms"]
    means = {p: summary["scores"]["paper-3ms"][p]["scan_quality"]["mean"] for p in ("fixed-12", "fixed-24")}
    assert means[chosen] == max(means.values())
    assert summary["scores"]["paper-3ms"][compare.FIXED_BEST] == summary["scores"]["paper-3ms"][chosen]
    report = (out / "report.md").read_text()
    assert "## Headline: Q" in report and "not in this run" in report


def test_a_policy_that_cannot_be_built_is_an_error_unless_skipped(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "evaluate.py", "--policies", "fixed-12,no-such-policy", "--quick",
                           "--out", str(tmp_path / "r")], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0
    assert "no-such-policy" in proc.stderr and "--skip-missing" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r").exists()


def test_interrupted_run_leaves_no_report(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(compare, "run_tasks", boom)
    out = tmp_path / "cmp"
    args = argparse.Namespace(policies="fixed-12", scenarios="paper-3ms", seeds="1000", episode_seconds=1.0,
                              workers=1, out=out, quick=False, curve=tmp_path / "none.csv", cloud_scenario=None,
                              no_figures=True, fixed_grid="none", skip_missing=False)
    with pytest.raises(KeyboardInterrupt):
        compare.run(args)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_parse_seeds() -> None:
    assert compare.parse_seeds("1000-1002,7") == [1000, 1001, 1002, 7]
    for bad in ("", "5-3", "a", "1,1", "-2"):
        with pytest.raises(ValueError):
            compare.parse_seeds(bad)


def test_statistics_are_nan_aware() -> None:
    s = mean_ci([1.0, 2.0, math.nan, 4.0, 3.0])
    assert s["n"] == 4 and s["n_undefined"] == 1 and s["mean"] == pytest.approx(2.5)
    assert s["ci95_low"] < 2.5 < s["ci95_high"]
    assert math.isnan(mean_ci([1.0])["ci95_low"])
    assert mean_ci([2.0, 2.0])["ci95_low"] == 2.0
    p = paired([3.0, 4.0, 5.0, math.nan, 6.0], [1.0, 1.0, 2.0, 0.0, 7.0])
    assert p["n_pairs"] == 4 and p["wins"] == 3 and p["losses"] == 1 and p["p_a_beats_b"] == 0.75
    big = paired(list(np.arange(10.0) + 5), list(np.arange(10.0)))
    assert verdict(big) == 1 and big["mean_diff"] == 5.0


def test_the_cascade_is_paired_with_every_fixed_sweep_and_agent() -> None:
    from experiments.compare import comparison_pairs

    policies = ["cascade", "cascade-oracle", "sb3", "sb3-mtrs", "sb3-oracle", "fixed-5", "fixed-12",
                "fixed-range-matched", "fixed-range-matched-oracle", "fixed-best"]
    pairs = {(a, b): role for a, b, role in comparison_pairs(policies, {}, ["fixed-5", "fixed-12"])}
    for b in ("fixed-5", "fixed-12", "fixed-range-matched"):
        assert pairs[("cascade", b)] == "cascade vs fixed sweep"
    assert pairs[("cascade", "fixed-best")] == "cascade vs fixed-best"
    assert pairs[("cascade", "cascade-oracle")] == "cascade vs oracle cascade"
    for agent in ("sb3", "sb3-mtrs", "sb3-oracle"):
        assert pairs[("cascade", agent)] == "cascade vs agent"
    assert ("cascade-oracle", "sb3-oracle") in pairs and ("cascade-oracle", "sb3") in pairs
    assert ("cascade-oracle", "sb3-mtrs") not in pairs
    # the range model on the truth: against the cascade, and against the oracle (what the speed model adds)
    assert pairs[("cascade-oracle", "fixed-range-matched-oracle")] == "oracle cascade vs oracle range model"
    assert pairs[("cascade", "fixed-range-matched-oracle")] == "cascade vs oracle range model"
    # without the cascade, the oracle's pairs only
    assert comparison_pairs(["cascade-oracle", "sb3", "fixed-12"], {}, ["fixed-12"]) == [
        ("cascade-oracle", "sb3", "oracle cascade vs agent")]
    assert not any("partial-pass" in role for role in pairs.values())
    # the partial-pass rule: against the cascade, every fixed sweep and fixed-best; its oracle against the oracle
    rule = {(a, b): role for a, b, role in comparison_pairs([*policies, "cascade-pass", "cascade-oracle-pass"], {},
                                                            ["fixed-5", "fixed-12"])}
    assert rule[("cascade-pass", "cascade")] == "partial-pass cascade vs cascade"
    for b in ("fixed-5", "fixed-12", "fixed-range-matched"):
        assert rule[("cascade-pass", b)] == "partial-pass cascade vs fixed sweep"
    assert rule[("cascade-pass", "fixed-best")] == "partial-pass cascade vs fixed-best"
    assert rule[("cascade-oracle-pass", "cascade-oracle")] == "partial-pass oracle vs oracle cascade"
    assert all(pairs[k] == rule[k] for k in pairs)  # the other pairs unchanged


def test_the_episode_key_follows_the_policys_weights(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A learned policy's episodes are keyed on its weights' digest (new weights: new episodes on
    --resume); a fixed sweep's key is the plain one, so old logs of fixed sweeps still resume."""
    import shutil

    from policies import load_policy, registry
    from policies.sb3_agent import DEFAULT_PATH

    assert [p.name for p in load_policy("cascade").weight_files()] == ["detector.pt", "sdsn.pt"]
    assert [p.name for p in load_policy("sb3-mtrs").weight_files()] == ["agent_mtrs.pt", "detector.pt", "sdsn.pt"]
    assert load_policy("fixed-12").weight_files() == [] and load_policy("cascade-oracle").weight_files() == []
    copy = tmp_path / "agent.pt"
    shutil.copy2(DEFAULT_PATH, copy)
    monkeypatch.setitem(registry._USER, "sb3-copy", lambda **kw: load_policy("sb3", path=copy, **kw))  # this test only
    ok, _, _, _, weights = compare.check_policies(["fixed-12", "sb3", "sb3-copy"])
    assert ok == ["fixed-12", "sb3", "sb3-copy"]
    assert weights["fixed-12"] == "" and len(weights["sb3"]) == 12 and weights["sb3-copy"] == weights["sb3"]
    tasks = compare.plan(ok, ["paper-1ms"], [1000], 20.0, {}, None, None, weights)
    assert all(t.ray_model == "analytic" for t in tasks)  # the env's default
    analytic = {t.policy: compare.task_key(t) for t in tasks}
    assert analytic["fixed-12"] == "fixed-12|paper-1ms|1000|20.0|rays=analytic"
    assert analytic["sb3"] == f"sb3|paper-1ms|1000|20.0|rays=analytic|{weights['sb3']}"
    # the other ray model's episodes are other episodes: a log of one is not resumed on the other;
    # Bullet's keep the keys of every log written while it was the default
    keys = {t.policy: compare.task_key(dataclasses.replace(t, ray_model="bullet")) for t in tasks}
    assert keys["fixed-12"] == "fixed-12|paper-1ms|1000|20.0"
    assert keys["sb3"] == f"sb3|paper-1ms|1000|20.0|{weights['sb3']}"
    with copy.open("ab") as fh:  # other weights (the loader is not asked: the digest is of the bytes)
        fh.write(b"\0")
    assert compare.weights_digest(load_policy("sb3", path=DEFAULT_PATH)) == weights["sb3"]
    changed = compare.weights_digest(type("P", (), {"weight_files": lambda self: [copy]})())
    assert changed != weights["sb3"] and len(changed) == 12


def test_ray_model_option_reaches_every_episode_and_its_key() -> None:
    parser = argparse.ArgumentParser()
    compare.add_arguments(parser)
    for argv, rays in (([], "analytic"), (["--ray-model", "bullet"], "bullet")):
        meta = compare.resolve(parser.parse_args(["--policies", "fixed-12", "--scenarios", "paper-1ms", "--seeds",
                                                  "1000-1001", "--fixed-grid", "5", *argv]))
        assert meta["ray_model"] == rays
        tasks = compare.job_tasks(meta)
        assert {t.policy for t in tasks} == {"fixed-12", "fixed-5"} and {t.ray_model for t in tasks} == {rays}
        assert all(compare.task_key(t).endswith("|rays=analytic") == (rays == "analytic") for t in tasks)
    with pytest.raises(SystemExit):
        parser.parse_args(["--ray-model", "exact"])


def test_a_changed_setting_changes_the_episode_key_as_new_weights_do() -> None:
    """``--resume`` reruns a policy whose configuration or decoding changed (a changed default
    included), not only one whose weights did; the same settings give the same key."""
    from policies import load_policy
    from policies.cascade import CascadeConfig, CascadePolicy
    from policies.perception import load_detector

    default = compare.weights_digest(load_policy("cascade"))
    assert default == compare.weights_digest(load_policy("cascade")) and len(default) == 12
    snapped = compare.weights_digest(CascadePolicy(config=CascadeConfig(edge_snap_px=10.0)))
    decoded = compare.weights_digest(CascadePolicy(detector=load_detector(nms_iou=0.5)))
    assert len({default, snapped, decoded}) == 3
    oracle = load_policy("cascade-oracle")
    assert oracle.weight_files() == [] and len(compare.weights_digest(oracle)) == 12
    assert compare.weights_digest(load_policy("fixed-12")) == ""  # its name says all


def test_relative_q_puts_each_scenarios_best_at_one() -> None:
    """The figure's Q panel divides by each scenario's best mean, so a scenario of a few pts/m²
    is as readable as one of hundreds; a scenario nobody scores in has no scale (NaN)."""
    def stat(m: float) -> dict[str, float]:
        return {"mean": m, "ci95_low": m - 1.0, "ci95_high": m + 1.0}

    summary = {"scores": {"small": {"a": {compare.METRIC: stat(4.0)}, "b": {compare.METRIC: stat(2.0)}},
                          "large": {"a": {compare.METRIC: stat(100.0)}, "b": {compare.METRIC: stat(400.0)}},
                          "none": {"a": {compare.METRIC: stat(0.0)}, "b": {compare.METRIC: stat(0.0)}}}}
    rel = compare.relative_scores(summary, ["a", "b"], ["small", "large", "none"])
    assert rel["small"]["a"] == {"mean": 1.0, "ci95_low": 0.75, "ci95_high": 1.25}
    assert rel["small"]["b"]["mean"] == 0.5 and rel["large"]["b"]["mean"] == 1.0 and rel["large"]["a"]["mean"] == 0.25
    assert all(np.isnan(rel["none"][p]["mean"]) for p in ("a", "b"))


def test_the_committed_comparison_log_holds_every_episode_of_todays_default_job() -> None:
    """docs/reports/compare/episodes.jsonl (the README's comparison) is keyed as today's code keys the
    default job: each key holds the policy's weights and settings, so a changed default or new
    weights without a re-run (``evaluate.py --out docs/reports/compare --resume``) fails here."""
    parser = argparse.ArgumentParser()
    compare.add_arguments(parser)
    meta = compare.resolve(parser.parse_args([]))
    wanted = {compare.task_key(t) for t in compare.job_tasks(meta)}
    lines = (REPO / "docs" / "reports" / "compare" / "episodes.jsonl").read_text().splitlines()
    logged = {}
    for line in lines:
        entry = json.loads(line)
        logged[entry["key"]] = entry["result"]
    missing = sorted(wanted - set(logged))
    assert not missing, f"{len(missing)} episodes of the default job are not in the log, e.g. {missing[:3]}"
    csv_rows = {(r["policy"], r["scenario"], r["seed"]): r for r in _rows(REPO / "docs" / "reports" / "compare" / "results.csv")}
    for key in wanted:
        row = logged[key]
        assert row["q_far"] <= row["scan_quality"] + 1e-12 or math.isnan(row["scan_quality"])
        assert float(csv_rows[(row["policy"], row["scenario"], str(row["seed"]))]["scan_quality"]) == pytest.approx(
            row["scan_quality"], rel=1e-12, nan_ok=True)


def test_an_episodes_row_splits_off_the_frames_past_the_scanner() -> None:
    task = compare.Task("fixed-12", "paper-random", 1039, 20.0, False, None, "", "analytic")
    row = compare.run_task(task)
    assert row["near_frames"] >= 1 and row["q_far"] < 0.5 * row["scan_quality"]
    row = compare.run_task(compare.Task("fixed-12", "paper-1ms", 1000, 20.0, False, None, "", "analytic"))
    assert row["near_frames"] == 0 and row["q_far"] == row["scan_quality"]


def test_the_findings_name_the_policies_whose_q_owes_to_frames_past_the_scanner() -> None:
    def stat(mean: float) -> dict[str, float]:
        return {"mean": mean}

    summary = {"scores": {"paper-random": {"fixed-12": {compare.METRIC: stat(40.0), compare.NEAR: stat(36.0)},
                                           "cascade": {compare.METRIC: stat(39.0), compare.NEAR: stat(38.9)}},
                          "paper-1ms": {"fixed-12": {compare.METRIC: stat(20.0), compare.NEAR: stat(20.0)},
                                        "cascade": {compare.METRIC: stat(0.0), compare.NEAR: stat(0.0)}}}}
    line = compare.near_line(summary, ["paper-1ms", "paper-random"], ["cascade", "fixed-12"])
    assert line is not None and "paper-random: fixed-12 10 %" in line
    assert "cascade" not in line.split("§8.9): ")[1] and "paper-1ms" not in line
    summary["scores"]["paper-random"]["fixed-12"][compare.NEAR] = stat(39.0)
    assert compare.near_line(summary, ["paper-1ms", "paper-random"], ["cascade", "fixed-12"]) is None
