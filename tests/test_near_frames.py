"""experiments.near_frames: which complete frames were assembled near the scanner, and Q without them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from experiments.episodes import run_episode
from experiments.near_frames import frame_split, main, near_share
from lidar_pitch_env.config import PersonConfig, ScenarioConfig
from policies import load_policy


def test_near_share_counts_the_return_times_within_the_distance():
    # walking along +x through the pivot's side at 1 m/s, starting 3 m behind: d(t) = hypot(t - 3, 1)
    person = SimpleNamespace(ground_position=lambda t: (t - 3.0, 1.0))
    times = np.linspace(0.0, 6.0, 601)
    expected = np.mean(np.hypot(times - 3.0, 1.0) < 2.0)  # |t - 3| < sqrt(3)
    assert near_share(person, (0.0, 0.0), times, 2.0) == pytest.approx(expected)
    assert expected == pytest.approx(2 * math.sqrt(3) / 6, abs=0.01)
    assert near_share(person, (0.0, 0.0), times, 0.5) == 0.0
    assert near_share(person, (0.0, 0.0), np.array([]), 2.0) == 0.0


def test_a_person_standing_far_gives_no_near_frames():
    scenario = ScenarioConfig("far", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(6.0, 0.0),
                                                            height_m=1.75),), randomize_appearance=False)
    res = run_episode(load_policy("fixed-12"), scenario, 0, episode_s=10.0, keep_env=True)
    try:
        split = frame_split(res.env.unwrapped.scorer)
    finally:
        res.env.close()
    assert split["complete_frames"] >= 2 and split["near_frames"] == 0
    assert split["q_far"] == pytest.approx(res.scores["scan_quality"])
    assert split["scan_quality"] == pytest.approx(res.scores["scan_quality"])


def test_fixed_12s_near_collage_frame_on_paper_random_is_found():
    # seed 1039: the walker comes within 0.5 m of the scanner during one 4.2-s pass of fixed-12;
    # that pass is complete and gives most of the episode's Q (docs/runs/l13-s20-near-frames.csv)
    res = run_episode(load_policy("fixed-12"), "paper-random", 1039, keep_env=True)
    try:
        split = frame_split(res.env.unwrapped.scorer)
    finally:
        res.env.close()
    assert split["scan_quality"] == pytest.approx(res.scores["scan_quality"])
    assert split["near_frames"] >= 1
    assert split["near_q_share"] > 0.5
    assert split["q_far"] < 0.5 * split["scan_quality"]


def test_the_command_refuses_an_unknown_policy_before_running(capsys):
    with pytest.raises(SystemExit, match="unknown policy 'nope'"):
        main(["--policies", "nope", "--seeds", "1000"])
    with pytest.raises(SystemExit, match="near-m"):
        main(["--policies", "fixed-12", "--near-m", "0"])
    with pytest.raises(SystemExit, match="unknown scenario 'nope'"):
        main(["--policies", "fixed-12", "--scenario", "nope"])
    with pytest.raises(SystemExit, match="seeds"):
        main(["--policies", "fixed-12", "--seeds", "abc"])


def test_the_figure_marks_the_near_frame(tmp_path):
    from experiments.near_frames import episode_frames, frames_figure

    ep = episode_frames("fixed-12", "paper-random", 1039)
    near = [f for f in ep["frames"] if f[4]]
    assert len(near) == 1 and near[0][3]  # one complete frame, and it is near
    assert near[0][2] == max(f[2] for f in ep["frames"])  # the episode's best frame
    assert ep["distance_m"].min() < 2.0
    out = frames_figure([ep], tmp_path / "near.png", "seed 1039")
    assert out.stat().st_size > 10_000
