"""``experiments.runner_visibility``: the AUC, the history matrix, and a classifier that sees a signal
only when its history reaches back to it."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.runner_visibility import auc, fit_and_score, history_matrix, main, parse_history


def test_auc_counts_ties_half_and_is_nan_without_both_classes() -> None:
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0, 0, 1, 1])) == 1.0
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), np.array([0, 0, 1, 1])) == 0.0
    assert auc(np.array([0.5, 0.5, 0.5, 0.5]), np.array([0, 1, 0, 1])) == 0.5
    assert auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == 0.75
    assert np.isnan(auc(np.array([0.1, 0.2]), np.array([1, 1])))


def test_history_lags_stay_inside_their_episode() -> None:
    frames = np.arange(1, 7, dtype=np.float32)[:, None]  # two episodes of three steps
    step = np.array([0, 1, 2, 0, 1, 2])
    h = history_matrix(frames, step, [0, 2])
    np.testing.assert_array_equal(h[:, 0], [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(h[:, 1], [0, 0, 1, 0, 0, 4])  # zeros before each episode's first frame
    assert parse_history("4,40:2") == [[0, 1, 2, 3], list(range(0, 40, 2))]
    with pytest.raises(ValueError, match="STRIDE"):
        parse_history("4:8")


def test_the_classifier_sees_a_past_signal_only_with_a_history_that_reaches_it() -> None:
    rng = np.random.default_rng(0)
    n_ep, n_step, lead = 40, 30, 5
    step = np.tile(np.arange(n_step), n_ep)
    seed = np.repeat(np.arange(100, 100 + n_ep), n_step)
    label = rng.random(n_ep * n_step) < 0.3
    frames = rng.normal(size=(n_ep * n_step, 3)).astype(np.float32)
    ahead = np.flatnonzero(step + lead < n_step)  # the frame 5 steps before a label shows it
    frames[ahead, 0] += 3.0 * label[ahead + lead]
    data = {"frames": frames, "label": label, "seed": seed, "scenario": np.zeros(len(label), int), "step": step}
    blind = fit_and_score(data, [0, 1, 2], test_from=130, fast_scenario=0, epochs=20)
    seen = fit_and_score(data, [0, lead], test_from=130, fast_scenario=0, epochs=20)
    assert blind["auc_test"] < 0.65
    assert seen["auc_test"] > 0.9 and seen["auc_test_within_fast_scenario"] == seen["auc_test"]
    assert seen["fast_steps_flagged_test"] > blind["fast_steps_flagged_test"]
    assert seen["history_s"] == pytest.approx(0.3) and blind["history_s"] == pytest.approx(0.15)


def test_the_cli_refuses_the_reports_seeds() -> None:
    with pytest.raises(SystemExit):
        main(["--seeds", "1000-1019", "--no-progress-bar"])


def test_collect_labels_the_runner_by_the_truth_and_restarts_the_steps_per_episode() -> None:
    from experiments.runner_visibility import collect

    walk = collect("fixed-12", ["paper-1ms"], [100], 5.0, 4.0, progress=False)
    run = collect("fixed-12", ["paper-5ms"], [100, 101], 10.0, 4.0, progress=False)
    assert walk["frames"].shape == (100, 50 + 2 + 541) and not walk["label"].any()  # a 1 m/s walker
    assert 0 < run["label"].mean() < 1  # the 5 m/s runner, in reach part of the time
    assert list(run["step"][198:202]) == [198, 199, 0, 1] and list(run["seed"][198:202]) == [100, 100, 101, 101]
