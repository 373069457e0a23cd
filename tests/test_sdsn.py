"""The SDSN at run time (policies.perception.sdsn): class edges, step encoding, the accumulation layer,
target combination, the box track, the camera and lidar velocities, the distance context and the
velocity head (and the box track's mirror symmetry used in training)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from policies.perception import (
    SDSN,
    AccumulationLayer,
    ClassEdges,
    SdsnConfig,
    combine_targets,
    encode_step,
    load_sdsn_checkpoint,
    save_sdsn,
)
from policies.perception.sdsn import SUMMARY_FEATURES

torch.set_num_threads(1)

def test_class_edges() -> None:
    dist = SdsnConfig().distance_classes
    assert dist.edges == (0.5, 3.0, 6.0, 10.0, 15.0, 20.0) and dist.num_classes == 5
    assert [dist.class_of(d) for d in (0.2, 0.5, 2.9, 3.0, 7.0, 19.9, 20.0, 25.0)] == [0, 0, 0, 1, 2, 4, 4, 4]
    assert dist.bounds(2) == (6.0, 10.0)
    speed = SdsnConfig().speed_classes
    assert [speed.class_of(s) for s in (0.0, 1.0, 3.0, 5.0)] == [0, 1, 2, 3]
    np.testing.assert_array_equal(speed.classes_of([0.0, 1.0, 3.0, 5.0, 9.0]), [0, 1, 2, 3, 3])
    with pytest.raises(ValueError, match="edges"):
        ClassEdges((1.0, 1.0, 2.0))
    with pytest.raises(ValueError, match="k"):
        dist.bounds(5)


def test_encode_step_fixed_length() -> None:
    k = 8
    size = 2 * k + len(SUMMARY_FEATURES)
    empty = encode_step(np.zeros(0), np.zeros(0), 0.1, k)
    assert empty.shape == (size,) and not empty.any()
    one = encode_step(np.array([0.2]), np.array([4.0]), 0.1, k)
    np.testing.assert_allclose(one[:k], 0.2)
    np.testing.assert_allclose(one[k : 2 * k], 4.0)
    many = encode_step(np.array([0.3, 0.1, 0.2]), np.array([6.0, 4.0, 5.0]), 0.0, k)
    np.testing.assert_allclose(many[[0, k - 1]], [0.1, 0.3], rtol=1e-6)  # sorted by angle
    summary = dict(zip(SUMMARY_FEATURES, many[2 * k :], strict=True))
    assert summary["valid"] == 1.0 and summary["range_median_m"] == 5.0
    assert summary["x_median_m"] == pytest.approx(5.0 * math.cos(0.2), rel=1e-6)


def test_accumulation_layer() -> None:
    acl = AccumulationLayer(3, 2)
    acl.push(np.array([1.0, 1.0]))
    assert not acl.ready
    np.testing.assert_array_equal(acl.sequence(), [[0, 0], [0, 0], [1, 1]])
    for i in (2.0, 3.0, 4.0):
        acl.push(np.array([i, i]))
    assert acl.ready and acl.steps_pushed == 4
    np.testing.assert_array_equal(acl.sequence()[:, 0], [2.0, 3.0, 4.0])
    acl.reset()
    assert not acl.ready and not acl.sequence().any() and acl.steps_pushed == 0


def test_combine_targets() -> None:
    assert combine_targets([3, 1, 2], [0, 2, 1]) == (1, 2)
    assert combine_targets([], []) is None


def _track_sequence(config: SdsnConfig, path, valid_steps: list[int]) -> np.ndarray:
    """One window of a target on ``path(t) -> (x, y)`` (m, ``t`` in s, 0 at the newest step):
    its box on every step, scan points (at its range and bearing) only on ``valid_steps``."""
    from policies.perception.sdsn import with_box_features

    t, k, f = config.sequence_steps, config.num_points, config.focal_px
    w, h = config.image_size_px
    feats = np.zeros((t, 2 * k + len(SUMMARY_FEATURES)), dtype=np.float32)
    boxes = np.zeros((t, 4))
    for j in range(t):
        x, y = path((j - (t - 1)) * config.step_s)
        u = w / 2 - f * y / x  # pinhole, u to the right and y to the left: c_x − u = f tan(bearing)
        boxes[j] = (u - 10, h / 2 - 40, u + 10, h / 2 + 40)
        if j in valid_steps:
            bearing = math.atan2(y, x)
            feats[j] = encode_step(bearing + np.array([-0.01, 0.0, 0.01]), np.full(3, math.hypot(x, y)), 0.0, k)
    return with_box_features(feats, boxes, config)


def _sideways(speed_m_s: float, distance_m: float = 8.0):
    """Across the line of sight, reaching it at the newest step."""
    return lambda t: (distance_m, speed_m_s * t)


def _away(speed_m_s: float, distance_m: float = 8.0, bearing_rad: float = 0.2):
    """Straight away from the scanner along a bearing (all radial)."""
    return lambda t: ((distance_m + speed_m_s * t) * math.cos(bearing_rad), (distance_m + speed_m_s * t) * math.sin(bearing_rad))


def test_box_track_keeps_the_box_on_steps_without_points() -> None:
    from policies.perception.sdsn import BOX_FEATURES, with_box_features

    base = SdsnConfig(num_points=4, box_features=True)
    track = SdsnConfig(num_points=4, box_features=True, box_track=True)
    assert track.feature_dim == base.feature_dim + 1
    feats = np.zeros((2, base.feature_dim - len(BOX_FEATURES)), dtype=np.float32)
    feats[0] = encode_step(np.array([0.0, 0.1]), np.array([5.0, 5.1]), 0.0, 4)  # step 0 kept points
    boxes = np.array([[10.0, 20.0, 50.0, 120.0], [12.0, 20.0, 52.0, 120.0]])
    b0 = 2 * 4 + len(SUMMARY_FEATURES)
    old = with_box_features(feats, boxes, base)
    assert old[0, b0:].any() and not old[1, b0:].any()  # box_features alone: only with points
    new = with_box_features(feats, boxes, track)
    np.testing.assert_allclose(new[1, b0 : b0 + 6], [12 / 320, 20 / 240, 52 / 320, 120 / 240, 40 / 320, 100 / 240],
                               rtol=1e-6)
    np.testing.assert_array_equal(new[:, -1], [1.0, 1.0])  # box_seen
    none = with_box_features(feats, np.full((2, 4), np.nan), track)
    assert not none[:, b0:].any()  # no box: zeros and box_seen = 0
    with pytest.raises(ValueError, match="box_track"):
        SdsnConfig(box_track=True)


def test_camera_velocity_recovers_lateral_and_radial_speed() -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=20, box_features=True, box_track=True)
    model = SDSN(cfg)
    valid = [2, 3, 4, 17, 18, 19]  # the scan plane crossed the target twice
    seq = np.stack([_track_sequence(cfg, _sideways(1.5), valid), _track_sequence(cfg, _away(2.0), valid),
                    _track_sequence(cfg, _sideways(-3.0), [17, 18, 19])])
    v = model.camera_velocity(torch.from_numpy(seq)).numpy()
    # sideways: the box's bearing on all 20 steps; away: the valid steps' distances
    np.testing.assert_allclose(v[0], [0.0, 1.5, 1.5], atol=0.03)
    np.testing.assert_allclose(v[1], [2.0 * math.cos(0.2), 2.0 * math.sin(0.2), 2.0], atol=0.01)
    # three valid steps at the end: the range is taken as constant before them (it grew to
    # 8.5 m), so the speed comes out a few per cent low but the sign and size hold
    assert v[2, 1] < -2.7 and v[2, 2] == pytest.approx(3.0, rel=0.05)
    # the same frame as the lidar's own track (x ahead, y to the left)
    lidar = model.window_velocity(torch.from_numpy(seq)).numpy()
    assert np.sign(lidar[0, 1]) == np.sign(v[0, 1]) == 1.0 and np.sign(lidar[1, 0]) == np.sign(v[1, 0]) == 1.0
    # the three channels reach the speed net, after the box_seen column
    plain = SDSN(SdsnConfig(num_points=4, sequence_steps=20, box_features=True))
    assert model.speed_net.lstm.input_size == plain.speed_net.lstm.input_size + 1 + 3


def test_mirror_with_box_track_flips_boxes_on_every_seen_step() -> None:
    from training.sdsn import mirror_sequences

    cfg = SdsnConfig(num_points=4, sequence_steps=20, box_features=True, box_track=True)
    seq = torch.from_numpy(_track_sequence(cfg, _sideways(1.5), valid_steps=[18, 19])[None])
    flipped = mirror_sequences(seq, torch.tensor([True]), cfg)
    b0 = 2 * 4 + len(SUMMARY_FEATURES)
    torch.testing.assert_close(flipped[0, :, b0], 1.0 - seq[0, :, b0 + 2])
    torch.testing.assert_close(flipped[0, :, b0 + 2], 1.0 - seq[0, :, b0])
    lat = SDSN(cfg).camera_velocity(torch.cat([seq, flipped]))[:, 1]
    assert float(lat[0]) == pytest.approx(-float(lat[1]), rel=1e-3)  # the mirror moves the other way
    torch.testing.assert_close(mirror_sequences(flipped, torch.tensor([True]), cfg), seq)


def test_distance_context_carries_the_track_to_the_newest_step() -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=20, box_features=True, box_track=True, distance_context=True)
    model = SDSN(cfg)
    seq = _track_sequence(cfg, _away(2.0, bearing_rad=0.0), valid_steps=[0, 1, 2, 3, 19])
    x = model.distance_inputs(torch.from_numpy(seq[None]))
    assert x.shape == (1, cfg.feature_dim + 4)
    track, newest_minus_track, radial, valid_fraction = x[0, -4:].tolist()
    assert track * 10.0 == pytest.approx(8.0, abs=0.01)  # every valid step carried forward to t = 0
    assert newest_minus_track == pytest.approx(0.0, abs=0.01)
    assert radial * 5.0 == pytest.approx(2.0, abs=0.01)
    assert valid_fraction == pytest.approx(5 / 20)
    dl, sl = model(torch.from_numpy(seq[None]))
    assert dl.shape == (1, cfg.distance_classes.num_classes) and sl.shape == (1, cfg.speed_classes.num_classes)


def test_velocity_head_feeds_the_velocity_channels_to_the_output_layer(tmp_path) -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=20, box_features=True, box_track=True, velocity_head=True,
                     distance_context=True, lstm_hidden=8, distance_hidden=(16,))
    torch.manual_seed(0)
    model = SDSN(cfg)
    assert model.speed_net.fc.in_features == 2 * 8 + 6  # lidar v_x, v_y, |v| and the camera's three
    seqs = np.stack([_track_sequence(cfg, _sideways(v), [2, 3, 4, 17, 18, 19]) for v in (0.0, 1.0, 3.0, 5.0)])
    x = torch.from_numpy(seqs)
    head = model.speed_inputs(x)[:, -1, -6:]
    torch.testing.assert_close(head[:, :3] * 5.0, model.window_velocity(x))
    torch.testing.assert_close(head[:, 3:] * 5.0, model.camera_velocity(x))
    # the head's weights on |v| alone order the classes: logits linear in |v| cut it into intervals
    with torch.no_grad():
        model.speed_net.fc.weight.zero_()
        model.speed_net.fc.bias.copy_(torch.tensor([0.0, -0.5, -2.5, -6.5]))  # edges 0.5, 2, 4 m/s
        model.speed_net.fc.weight[:, -1] = torch.tensor([0.0, 1.0, 2.0, 3.0]) * 5.0  # per m/s of camera |v|
    np.testing.assert_array_equal(model.predict(seqs).speed_class, [0, 1, 2, 3])
    with pytest.raises(ValueError, match="velocity_head"):
        SdsnConfig(velocity_channels=False, velocity_head=True)
    # the options survive a checkpoint
    model.fit_normalizer(x)
    save_sdsn(tmp_path / "s.pt", model, meta={"kind": "sdsn"})
    again = load_sdsn_checkpoint(tmp_path / "s.pt")
    assert again.config == cfg
    torch.testing.assert_close(again.model(x)[1], model(x)[1])
