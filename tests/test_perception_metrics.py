"""The perception scores: all-point average precision (training.common.metrics) and the episode bootstrap
of the perception report (experiments.perception)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from training.common.metrics import average_precision


def test_average_precision_perfect_and_partial() -> None:
    gt = [np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float), np.array([[5, 5, 15, 15]], float)]
    perfect = [np.array([[0, 0, 10, 10, 0.9], [20, 20, 30, 30, 0.8]]), np.array([[5, 5, 15, 15, 0.7]])]
    assert average_precision(perfect, gt) == pytest.approx(1.0)
    # two ground truths; ranked TP (0.9), FP (0.8), TP (0.7): precision 1, 1/2, 2/3 at recall ½, ½, 1
    # all-point AP = ½ · 1 + ½ · 2/3 = 5/6
    gt2 = [np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float)]
    dets = [np.array([[0, 0, 10, 10, 0.9], [50, 50, 60, 60, 0.8], [20, 20, 30, 30, 0.7]])]
    assert average_precision(dets, gt2) == pytest.approx(5.0 / 6.0)
    # a duplicate of a found box is a false positive; a miss caps the recall
    dup = [np.array([[0, 0, 10, 10, 0.9], [0, 0, 10, 10, 0.8]])]
    assert average_precision(dup, gt2) == pytest.approx(0.5)
    assert average_precision([np.zeros((0, 5))], gt2) == 0.0
    assert math.isnan(average_precision([np.zeros((0, 5))], [np.zeros((0, 4))]))


def test_episode_bootstrap_resamples_whole_episodes() -> None:
    from experiments.perception import episode_bootstrap

    # ten episodes of 30 windows each: five all right, five all wrong
    episodes = np.repeat(np.arange(10), 30)
    ok = np.repeat(np.arange(10) % 2 == 0, 30)
    lo, hi = episode_bootstrap(episodes, lambda w: float(ok[w].mean()), resamples=400)
    assert lo < 0.5 < hi
    assert hi - lo > 0.4  # ten independent units, not 300: a binomial over windows would give ~0.11
    # every episode alike: no spread at all
    same = np.ones(300, bool)
    assert episode_bootstrap(episodes, lambda w: float(same[w].mean()), resamples=50) == [1.0, 1.0]
    # the draw is seeded
    assert episode_bootstrap(episodes, lambda w: float(ok[w].mean()), resamples=50) == episode_bootstrap(
        episodes, lambda w: float(ok[w].mean()), resamples=50)
