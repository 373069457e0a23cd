"""Perception outside its test split: episodes swept as deployed (fixed full-range sweeps, the
cascade), people cut by the frame (truncated, full-body visibility), AP split by truncation, the
SDSN scored per step in the cascade's own episodes, rectangular and fine-tuned training."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import train as train_cli
from lidar_pitch_device.actions import decode_sweep
from lidar_pitch_device.config import SweepLimits
from policies.perception.checkpoint import load_detector_checkpoint, load_sdsn_checkpoint
from policies.perception.pretrained import MODELS_DIR
from training.datasets import (
    FIXED_SWEEP_SPEEDS_DEG_S,
    SWEEP_MODES,
    DatasetConfig,
    DetectorSplit,
    _SweepDriver,
    _visible,
    generate_split,
    load_detector_split,
    truncated_boxes,
    write_dataset,
)

torch.set_num_threads(2)


# --- sweep modes --------------------------------------------------------------------------------


def _mode_of(cfg: DatasetConfig, split: int, episode: int) -> int:
    rng = np.random.default_rng(0)
    return _SweepDriver(cfg, split, episode, rng, SweepLimits()).mode if cfg.sweep_mix[2] == 0 else -1


def test_old_dataset_configs_read_as_random_sweeps_with_clipped_visibility() -> None:
    old = {"seed": 0, "frames": 5600, "split_fractions": [0.85, 0.05, 0.1], "episode_steps": 120, "frame_every": 12,
           "sweep_every_steps": 40, "deflation_px": 2.0, "num_points": 16, "box_jitter": 0.05}
    cfg = DatasetConfig.from_dict(old)
    assert cfg == DatasetConfig() and cfg.sweep_mix == (1.0, 0.0, 0.0) and cfg.visibility == "clipped"
    assert DatasetConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="sweep_mix"):
        DatasetConfig(sweep_mix=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="visibility"):
        DatasetConfig(visibility="mask")


def test_grouped_episodes_put_every_person_in_one_sector_and_the_defaults_draw_as_before() -> None:
    from training.datasets import random_scenario

    for i in range(20):
        seq = np.random.SeedSequence([0, 0, i])
        before = random_scenario(np.random.default_rng(seq))
        assert random_scenario(np.random.default_rng(seq), grouped_share=0.4, min_people=0) == before
        crowd = random_scenario(np.random.default_rng(seq), grouped_share=1.0, min_people=2)
        assert len(crowd.people) >= 2
        sectors = {p.start_azimuth_deg for p in crowd.people}
        assert len(sectors) == 1 and np.ptp(next(iter(sectors))) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="grouped_share"):
        DatasetConfig(grouped_share=1.5)
    with pytest.raises(ValueError, match="min_people"):
        DatasetConfig(min_people=4)


def test_fixed_sweep_episodes_sweep_the_whole_range_at_an_episode_speed() -> None:
    limits = SweepLimits()
    cfg = DatasetConfig(sweep_mix=(0.0, 1.0, 0.0))
    speeds = []
    for episode in range(12):
        driver = _SweepDriver(cfg, 2, episode, np.random.default_rng(episode), limits)
        assert SWEEP_MODES[driver.mode] == "fixed"
        first = driver.action(0, {})
        lo, hi, speed = (math.degrees(x) for x in decode_sweep(first, limits))
        assert (lo, hi) == pytest.approx(limits.pitch_range_deg, abs=1e-4)
        assert FIXED_SWEEP_SPEEDS_DEG_S[0] - 1e-4 <= speed <= FIXED_SWEEP_SPEEDS_DEG_S[1] + 1e-4
        assert np.array_equal(driver.action(80, {}), first)  # one sweep the whole episode
        speeds.append(speed)
    assert max(speeds) - min(speeds) > 20.0  # drawn per episode, not one speed


def test_an_episodes_sweep_mode_comes_from_its_own_seed_not_from_the_episode_stream() -> None:
    limits = SweepLimits()
    mixed = DatasetConfig(sweep_mix=(1.0, 1.0, 0.0))
    modes = [_mode_of(mixed, 0, i) for i in range(20)]
    assert set(modes) == {0, 1}
    # a random-sweep episode of the mixed set draws from the episode's stream exactly what the
    # random-only set draws (same actions, same state of the stream after them)
    i = modes.index(0)
    a, b = np.random.default_rng(99), np.random.default_rng(99)
    d_mixed = _SweepDriver(mixed, 0, i, a, limits)
    d_plain = _SweepDriver(DatasetConfig(), 0, i, b, limits)
    for step in range(0, 200, 20):
        assert np.array_equal(d_mixed.action(step, {}), d_plain.action(step, {}))
    assert a.random() == b.random()


# --- truncation and visibility ---------------------------------------------------------------------


def test_truncated_boxes_are_those_touching_the_image_edge() -> None:
    boxes = np.array([[0.0, 50, 20, 120], [100, 0.5, 140, 90], [150, 60, 320, 200], [40, 100, 80, 240],
                      [40, 40, 80, 200], [2.0, 2.0, 318.0, 238.0]])
    assert truncated_boxes(boxes, 320, 240).tolist() == [True, True, True, True, False, False]


def _fake_env(uv: np.ndarray) -> SimpleNamespace:
    """An env whose one person projects to the keypoints ``uv`` (px), all in front of the camera."""
    person = SimpleNamespace(pose=lambda t: SimpleNamespace(keypoints=np.zeros((len(uv), 3))))
    camera = SimpleNamespace(project_world=lambda pts, pitch: (uv, np.full(len(uv), 5.0)))
    world = SimpleNamespace(people=[person], camera=camera)
    return SimpleNamespace(unwrapped=SimpleNamespace(world=world, time_s=0.0, device=SimpleNamespace(pitch_rad=0.0)))


def test_full_body_visibility_counts_what_the_frame_cuts_off() -> None:
    # a body 100 px wide and 200 px tall whose upper half lies above the image
    env = _fake_env(np.array([[100.0, -100.0], [200.0, 100.0]]))
    box = np.array([100.0, 0.0, 200.0, 100.0])  # what the mask shows: the lower half
    assert _visible(env, 0, box, 320, 240, "clipped") == pytest.approx(1.0)
    assert _visible(env, 0, box, 320, 240, "full_body") == pytest.approx(0.5)
    # a sliver (a fifth of the body) is under 30 % visible: "difficult" only with full_body
    sliver = np.array([100.0, 0.0, 200.0, 40.0])
    env2 = _fake_env(np.array([[100.0, -160.0], [200.0, 40.0]]))
    assert _visible(env2, 0, sliver, 320, 240, "full_body") == pytest.approx(0.2)
    assert _visible(env2, 0, sliver, 320, 240, "clipped") == pytest.approx(1.0)


# --- a tiny dataset under fixed and cascade sweeps ---------------------------------------------------

TINY = DatasetConfig(seed=5, frames=6, split_fractions=(1.0, 1.0, 0.0), episode_steps=16, frame_every=4,
                     sweep_mix=(0.0, 1.0, 1.0), visibility="full_body")


@pytest.fixture(scope="module")
def deployed_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("data") / "deployed", TINY, ("train", "val"), progress=False)


def test_dataset_records_sweep_modes_and_truncation(deployed_data: Path) -> None:
    meta = json.loads((deployed_data / "meta.json").read_text())
    assert meta["sweep_modes"] == list(SWEEP_MODES) and meta["config"]["visibility"] == "full_body"
    split = load_detector_split(deployed_data, "train")
    a = split.arrays
    assert set(np.unique(a["frame_sweep_mode"]).tolist()) <= {1, 2}
    assert np.array_equal(a["box_truncated"], truncated_boxes(a["boxes"], 320, 240))
    counts = meta["splits"]["train"]
    assert counts["truncated_boxes"] == int(a["box_truncated"].sum())
    assert sum(counts["frames_by_sweep_mode"].values()) == len(split)
    with np.load(deployed_data / "train" / "sdsn.npz") as z:
        assert set(np.unique(z["sweep_mode"]).tolist()) <= {1, 2}


def test_cascade_episodes_are_deterministic() -> None:
    cfg = DatasetConfig(seed=5, frames=2, split_fractions=(0.0, 0.0, 1.0), episode_steps=10, frame_every=5,
                        sweep_mix=(0.0, 0.0, 1.0))
    a_det, a_sd = generate_split(cfg, "test", 1, progress=False)
    b_det, b_sd = generate_split(cfg, "test", 1, progress=False)
    assert (a_det["frame_sweep_mode"] == 2).all()
    for x, y in ((a_det, b_det), (a_sd, b_sd)):
        for key in x:
            assert np.array_equal(x[key], y[key], equal_nan=True), key


def test_rectangular_fine_tuning_starts_from_the_checkpoint_and_runs_at_its_rectangle(deployed_data: Path,
                                                                                        tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    train_cli.main(["detector", "--data", str(deployed_data), "--runs", str(runs), "--name", "ft", "--init",
                    str(MODELS_DIR / "detector.pt"), "--input-size", "96", "--input-height", "64",
                    "--stage1-epochs", "0", "--stage2-epochs", "1", "--batch-size", "2", "--lr", "1e-9",
                    "--no-progress", "--threads", "2"])
    base = load_detector_checkpoint(MODELS_DIR / "detector.pt")
    tuned = load_detector_checkpoint(runs / "ft-0" / "model.pt")
    assert tuned.meta["inference_size_px"] == [96, 64]
    factor = 96 / base.model.config.input_size_px
    assert np.allclose(np.asarray(tuned.model.config.anchors), np.asarray(base.model.config.anchors) * factor,
                       atol=0.01)
    # a learning rate of 1e-9: the weights are the checkpoint's (to float16 precision), BN statistics apart
    for (name, a), b in zip(base.model.state_dict().items(), tuned.model.state_dict().values(), strict=True):
        if "running" not in name and "num_batches" not in name:
            assert torch.allclose(a.float(), b.float(), atol=1e-3), name


def test_sdsn_fine_tuning_keeps_the_checkpoints_normaliser(deployed_data: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    train_cli.main(["sdsn", "--data", str(deployed_data), "--runs", str(runs), "--name", "ft", "--init",
                    str(MODELS_DIR / "sdsn.pt"), "--epochs", "1", "--lr", "1e-9", "--no-progress", "--threads", "2"])
    base = load_sdsn_checkpoint(MODELS_DIR / "sdsn.pt").model.state_dict()
    tuned = load_sdsn_checkpoint(runs / "ft-0" / "model.pt").model.state_dict()
    for name, a in base.items():
        assert torch.allclose(a.float(), tuned[name].float(), atol=1e-4), name
    with pytest.raises(SystemExit):  # the CLI's one-line error
        train_cli.main(["sdsn", "--data", str(deployed_data), "--runs", str(runs), "--name", "bad", "--init",
                        str(MODELS_DIR / "sdsn.pt"), "--lstm-hidden", "8", "--epochs", "1", "--no-progress"])


def test_random_zoom_on_a_rectangle_moves_boxes_with_the_image() -> None:
    from training.common.loops import random_zoom

    h, w = 48, 96
    x = torch.full((8, 3, h, w), 0.5)
    x[:, :, 10:30, 60:70] = 1.0
    boxes = [torch.tensor([[60.0, 10.0, 70.0, 30.0, 0.0]]) for _ in range(8)]
    out, moved = random_zoom(x, boxes, torch.Generator().manual_seed(3), 0.3, 0.5)
    for img, b in zip(out, moved, strict=True):
        assert len(b) == 1
        rows, cols = np.nonzero(img[0].numpy() > 0.75)
        x1, y1, x2, y2 = b[0, :4].tolist()
        assert abs(cols.min() - x1) <= 1.5 and abs(cols.max() + 1 - x2) <= 1.5
        assert abs(rows.min() - y1) <= 1.5 and abs(rows.max() + 1 - y2) <= 1.5


# --- metrics --------------------------------------------------------------------------------------


def _split(boxes: list[list[list[float]]], episodes: list[int]) -> DetectorSplit:
    flat = np.array([b for frame in boxes for b in frame], dtype=np.float32).reshape(-1, 4)
    frame = np.array([i for i, f in enumerate(boxes) for _ in f], dtype=np.int32)
    arrays = {"boxes": flat, "box_frame": frame, "box_difficult": np.zeros(len(flat), bool),
              "box_distance_m": np.full(len(flat), 5.0, np.float32), "frame_episode": np.asarray(episodes)}
    return DetectorSplit(images=np.zeros((len(boxes), 240, 320, 3), np.uint8),
                         boxes=[np.asarray(f, np.float32).reshape(-1, 4) for f in boxes],
                         difficult=[np.zeros(len(f), bool) for f in boxes], arrays=arrays)


def test_ap_by_truncation_scores_each_subset_alone() -> None:
    from experiments.perception import truncation_metrics

    inner, edge = [100.0, 50.0, 140.0, 150.0], [0.0, 60.0, 30.0, 160.0]
    split = _split([[inner, edge], [inner], [edge]], [0, 1, 2])
    # the detector finds every person not touching the edge and none of the others
    dets = [np.array([[*inner, 0.9]]), np.array([[*inner, 0.8]]), np.zeros((0, 5))]
    r = truncation_metrics(dets, split)
    assert r["not_truncated"]["ap50"] == pytest.approx(1.0) and r["not_truncated"]["boxes"] == 2
    assert r["truncated"]["ap50"] == pytest.approx(0.0) and r["truncated"]["boxes"] == 2
    assert 0.0 < r["all"]["ap50"] < 1.0 and r["all"]["boxes"] == 4
    lo, hi = r["all"]["ap50_ci95"]
    assert lo <= r["all"]["ap50"] <= hi


def test_ap_of_people_another_persons_box_overlaps_is_scored_alone() -> None:
    from experiments.perception import split_overlapped, truncation_metrics

    front, behind, apart = [100.0, 50.0, 140.0, 150.0], [125.0, 60.0, 160.0, 140.0], [200.0, 50.0, 230.0, 120.0]
    split = _split([[front, behind, apart], [apart]], [0, 1])
    np.testing.assert_array_equal(split_overlapped(split), [True, True, False, False])
    # the one behind is missed, the others found
    dets = [np.array([[*front, 0.9], [*apart, 0.8]]), np.array([[*apart, 0.7]])]
    r = truncation_metrics(dets, split)
    assert r["overlapped"]["boxes"] == 2 and r["overlapped"]["ap50"] == pytest.approx(0.5)
    assert r["not_overlapped"]["boxes"] == 2 and r["not_overlapped"]["ap50"] == pytest.approx(1.0)


def test_bootstrap_ap_equals_the_ap_of_the_repeated_frames() -> None:
    from experiments.perception import bootstrap_ap
    from training.common.metrics import average_precision

    rng = np.random.default_rng(0)
    boxes, dets, hard = [], [], []
    for _ in range(12):
        g = rng.uniform(0, 200, (int(rng.integers(0, 4)), 2))
        g = np.concatenate([g, g + rng.uniform(10, 60, g.shape)], axis=1)
        d = np.concatenate([g + rng.normal(0, 6, g.shape), rng.uniform(0, 1, (len(g), 1))], axis=1)
        fp = np.concatenate([rng.uniform(0, 200, (2, 2)), rng.uniform(210, 260, (2, 2)), rng.uniform(0, 1, (2, 1))],
                            axis=1)
        boxes.append(g)
        dets.append(np.concatenate([d, fp]))
        hard.append(rng.random(len(g)) < 0.2)
    ap_of = bootstrap_ap(dets, boxes, hard)
    for frames in (np.arange(12), np.array([0, 0, 3, 5, 5, 5, 11]), rng.integers(0, 12, 12)):
        direct = average_precision([dets[i] for i in frames], [boxes[i] for i in frames], 0.5,
                                   [hard[i] for i in frames])
        assert ap_of(frames) == pytest.approx(direct, abs=1e-9)


class _FakeCascade:
    def __init__(self) -> None:
        self.last_classified: list = []


def test_step_scorer_matches_targets_to_people_and_scores_their_classes() -> None:
    from experiments.perception_loop import StepScorer
    from policies.perception.sdsn import DEFAULT_DISTANCE_EDGES_M, DEFAULT_SPEED_EDGES_M_S, ClassEdges

    d_edges, s_edges = ClassEdges(DEFAULT_DISTANCE_EDGES_M), ClassEdges(DEFAULT_SPEED_EDGES_M_S)
    scorer = StepScorer(d_edges, s_edges, window_steps=2)
    policy = _FakeCascade()
    near = {"bbox_px": [100.0, 40.0, 140.0, 200.0], "position_m": [4.0, 0.0, 0.0], "velocity_m_s": [1.0, 0.0, 0.0]}
    far = {"bbox_px": [200.0, 80.0, 210.0, 110.0], "position_m": [0.0, 16.0, 0.0], "velocity_m_s": [0.0, 5.0, 0.0]}
    gone = {"bbox_px": None, "position_m": [2.0, 0.0, 0.0], "velocity_m_s": [0.0, 0.0, 0.0]}
    d_near, s_near = d_edges.class_of(4.0), s_edges.class_of(1.0)
    # step 0: the near person classified right, a box on nobody
    policy.last_classified = [(np.array([101.0, 41.0, 141.0, 199.0]), d_near, s_near),
                              (np.array([0.0, 0.0, 10.0, 10.0]), 0, 0)]
    scorer(policy, {}, {"ground_truth": [near, far, gone]})
    # step 1: the near person has stopped (window mean 0.5 m/s), the far one classified one class too near
    stopped = {**near, "velocity_m_s": [0.0, 0.0, 0.0]}
    policy.last_classified = [(np.array([100.0, 40.0, 140.0, 200.0]), d_near, s_near),
                              (np.array([200.0, 80.0, 210.0, 110.0]), d_edges.class_of(16.0) - 1,
                               s_edges.class_of(5.0))]
    scorer(policy, {}, {"ground_truth": [stopped, far, gone]})
    rows = np.asarray(scorer.rows)
    rows = rows[np.lexsort((rows[:, 1], rows[:, 0]))]  # by step, then person
    assert rows.shape == (3, 7) and scorer.unmatched == 1
    d_ok, s_mean_ok, s_now_ok = rows[:, 3] == rows[:, 2], rows[:, 6] == rows[:, 4], rows[:, 6] == rows[:, 5]
    assert d_ok.tolist() == [True, True, False]
    assert s_mean_ok.tolist() == [True, s_edges.class_of(0.5) == s_near, True]
    assert s_now_ok.tolist() == [True, s_edges.class_of(0.0) == s_near, True]
    # coverage: near (twice) and far (once of twice) are findable; the one without a box is not
    assert scorer.expected == 4 and scorer.covered == 3
    # the true values behind each row's classes, in the rows' order; the matches name the classified target
    values = np.asarray(scorer.values)
    assert values.shape == (3, 3)
    assert sorted(values[:, 1].tolist()) == pytest.approx([0.5, 1.0, 5.0])  # window means: stopped, walking, far
    assert sorted(scorer.last_matches) == [(0, 0), (1, 1)]  # step 1: each target to its person


def test_speed_accuracy_is_binned_by_the_true_speeds_distance_to_a_class_edge() -> None:
    from experiments.perception_loop import speed_by_edge_distance

    # classes [0, 0.5), [0.5, 2), [2, 4), [4, inf): the inner edges 0.5, 2, 4 (6 is clamped, not a boundary)
    rows = np.zeros((5, 7), np.int64)
    rows[:, 4] = [1, 2, 2, 2, 3]  # true class
    rows[:, 6] = [2, 2, 1, 2, 3]  # predicted
    values = np.zeros((5, 3))
    values[:, 1] = [1.95, 2.2, 2.4, 3.0, 6.0]  # 0.05, 0.2, 0.4, 1.0 and 2.0 m/s from the nearest edge
    ep = {"rows": rows, "values": values, "speed_edges": [0.0, 0.5, 2.0, 4.0, 6.0]}
    bins = speed_by_edge_distance([ep])
    assert [b["steps"] for b in bins] == [1, 1, 1, 2]
    assert [b["speed_accuracy"] for b in bins] == [0.0, 1.0, 0.0, 1.0]
    assert bins[-1]["to_m_s"] is None
    assert speed_by_edge_distance([{"rows": rows}]) is None  # a log written before the values were recorded


def test_q_tid_is_the_product_and_zero_when_nobody_was_caught() -> None:
    from experiments.perception_loop import q_tid

    assert q_tid({"tap": 0.5, "integrity": 0.4, "density": 100.0}) == pytest.approx(20.0)
    assert q_tid({"tap": 0.0, "integrity": math.nan, "density": math.nan}) == 0.0
    assert math.isnan(q_tid({"tap": math.nan, "integrity": math.nan, "density": math.nan}))


def test_loop_summary_pairs_the_headline_q_beside_q_tid() -> None:
    """The in-loop comparison reports scores v2's Q (``info["scan_quality"]``) per scenario and pairs it per
    seed between weights, with Q_tid and TAP × density beside it (each from its own field, not one another)."""
    from experiments.perception_loop import summarise

    def episode(weights: str, seed: int, q: float, tap: float) -> dict:
        scores = {"scan_quality": q, "tap": tap, "integrity": 0.5, "density": 10.0}
        return {"weights": weights, "scenario": "paper-3ms", "seed": seed, "scores": scores, "q": q,
                "q_tid": tap * 0.5 * 10.0, "tap_density": tap * 10.0, "rows": np.zeros((0, 7), np.int64),
                "unmatched": 0, "expected": 0, "covered": 0}

    eps = [episode("models", 1, 30.0, 0.4), episode("compare", 1, 20.0, 0.4),
           episode("models", 2, 50.0, 0.2), episode("compare", 2, 60.0, 0.6)]
    s = summarise(eps, reference="compare")
    per = s["weights"]["models"]["per_scenario"]["paper-3ms"]
    assert per["q"]["mean"] == pytest.approx(40.0) and per["q_tid"]["mean"] == pytest.approx(1.5)
    d = s["paired"]["models"]["paper-3ms"]
    assert d["q"]["mean_diff"] == pytest.approx(0.0) and (d["q"]["wins"], d["q"]["losses"]) == (1, 1)
    assert d["q_tid"]["mean_diff"] == pytest.approx(-1.0) and d["tap_density"]["losses"] == 1
