"""Tests of the perception models (policies.perception): shapes, losses, NMS, AP, box selection,
tiny trainings, checkpoints and determinism. Fast: one thread, tiny inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from policies.perception import (
    SDSN,
    AccumulationLayer,
    ClassEdges,
    Detector,
    SdsnConfig,
    YoloConfig,
    YoloV3Tiny,
    box_select,
    box_select_mask,
    box_step_features,
    combine_targets,
    encode_step,
    input_shape,
    kmeans_anchors,
    letterbox,
    load_detector_checkpoint,
    load_sdsn_checkpoint,
    nms,
    person_anchors,
    project_scan,
    save_detector,
    save_sdsn,
)
from policies.perception.sdsn import SUMMARY_FEATURES
from training.common.loops import (
    DetectionDataset,
    DetectorTrainConfig,
    SdsnDataset,
    SdsnTrainConfig,
    StageConfig,
    train_detector,
    train_sdsn,
)
from training.common.losses import fce_loss, focal_bce, focal_bce_with_logits
from training.common.metrics import average_precision
from training.detector_loss import YoloLossConfig, build_targets, yolo_loss
from training.detector_size import choose, rect_size

torch.set_num_threads(1)

TINY = YoloConfig(input_size_px=64, width=0.25)


# --- architecture -----------------------------------------------------------------------------


@pytest.mark.parametrize("size", [224, 256, 416])
def test_output_shapes_and_strides(size: int) -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(YoloConfig(input_size_px=size, width=0.25)).eval()
    with torch.no_grad():
        coarse, fine = model(torch.zeros(1, 3, size, size))
    assert model.strides == (32, 16)
    assert coarse.shape == (1, 3 * 6, size // 32, size // 32)
    assert fine.shape == (1, 3 * 6, size // 16, size // 16)


def test_outputs_scale_with_classes() -> None:
    model = YoloV3Tiny(YoloConfig(input_size_px=64, width=0.25, num_classes=3)).eval()
    with torch.no_grad():
        coarse, fine = model(torch.zeros(2, 3, 64, 64))
    assert coarse.shape == (2, 3 * 8, 2, 2)
    assert fine.shape == (2, 3 * 8, 4, 4)


def test_anchor_masks_and_default_anchors() -> None:
    model = YoloV3Tiny(TINY)
    assert model.anchor_masks == ((3, 4, 5), (0, 1, 2))
    anchors = YoloConfig().anchors
    assert anchors == person_anchors(256)
    areas = [w * h for w, h in anchors]
    assert areas == sorted(areas)
    assert all(0.3 < w / h < 0.5 for w, h in anchors)  # people are tall
    assert torch.equal(model.head_anchors(1), torch.tensor(TINY.anchors[:3]))


def test_layer_list_follows_darknet() -> None:
    model = YoloV3Tiny(YoloConfig(width=1.0))
    kinds = [s.kind for s in model.specs]
    assert len(kinds) == 24
    assert kinds.count("conv") == 13
    pools = [s for s in model.specs if s.kind == "maxpool"]
    assert len(pools) == 6
    assert [p.stride for p in pools] == [2, 2, 2, 2, 2, 1]
    assert [s.filters for s in model.specs if s.kind == "conv"][:7] == [16, 32, 64, 128, 256, 512, 1024]
    assert model.specs[20].layers == (19, 8)
    assert model.specs[8].filters == 256
    assert model.output_layer_indices == (15, 22)
    assert not model.specs[15].batch_norm and not model.specs[22].batch_norm
    # the stride-1 pool keeps the size: layer 11's output is still at stride 32
    x = torch.zeros(1, 3, 96, 96)
    for i, layer in enumerate(model.layers[:12]):
        x = layer(x)
        if i == 10:
            before = x.shape[-1]
    assert x.shape[-1] == before == 3


def test_stride1_maxpool_pads_like_darknet() -> None:
    # darknet takes the max over in-image cells only: negative maps must not see a zero pad
    x = torch.tensor([[[[-1.0, -2.0], [-3.0, -4.0]]]])
    pool = YoloV3Tiny(TINY).layers[11]
    torch.testing.assert_close(pool(x), x)
    torch.testing.assert_close(pool(-x), torch.full((1, 1, 2, 2), 4.0))


def test_width_multiplier_scales_filters() -> None:
    half = [s.filters for s in YoloV3Tiny(YoloConfig(width=0.5)).specs if s.kind == "conv" and s.batch_norm]
    assert half == [8, 16, 32, 64, 128, 256, 512, 128, 256, 64, 128]


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="input_size_px"):
        YoloConfig(input_size_px=250)
    with pytest.raises(ValueError, match="width"):
        YoloConfig(width=0.0)
    with pytest.raises(ValueError, match="anchors_px"):
        YoloConfig(anchors_px=((1.0, 2.0),))
    assert YoloConfig.from_dict(YoloConfig(num_classes=2).to_dict()) == YoloConfig(num_classes=2)


def test_kmeans_anchors_recovers_clusters() -> None:
    rng = np.random.default_rng(1)
    centres = np.array([[10, 25], [20, 50], [40, 100]], dtype=float)
    boxes = np.concatenate([c * rng.uniform(0.95, 1.05, (50, 2)) for c in centres])
    anchors = np.array(kmeans_anchors(boxes, k=3, seed=0))
    np.testing.assert_allclose(anchors, centres, rtol=0.06)
    assert kmeans_anchors(boxes, k=3, seed=0) == kmeans_anchors(boxes, k=3, seed=0)


# --- losses -----------------------------------------------------------------------------------


def test_focal_bce_tau0_is_bce() -> None:
    p_hat = torch.tensor([0.1, 0.5, 0.8, 0.99])
    p = torch.tensor([0.0, 1.0, 1.0, 0.3])
    torch.testing.assert_close(focal_bce(p_hat, p, 0.0), F.binary_cross_entropy(p_hat, p))
    z = torch.tensor([-3.0, 0.0, 2.0, 40.0])
    torch.testing.assert_close(
        focal_bce_with_logits(z, p, 0.0, "none"), F.binary_cross_entropy_with_logits(z, p, reduction="none")
    )


def test_focal_bce_tau2_hand_values() -> None:
    # p = 1, p̂ = 0.8: −(1 − 0.8)² log 0.8 = 0.04 · 0.2231436 = 0.00892574
    # p = 0, p̂ = 0.8: −0.8² log 0.2 = 0.64 · 1.6094379 = 1.03004026
    out = focal_bce(torch.tensor([0.8, 0.8]), torch.tensor([1.0, 0.0]), 2.0, "none")
    torch.testing.assert_close(out, torch.tensor([0.00892574, 1.03004026]))
    z = torch.logit(torch.tensor([0.8, 0.8]), eps=0.0)
    torch.testing.assert_close(focal_bce_with_logits(z, torch.tensor([1.0, 0.0]), 2.0, "none"), out)


def test_focal_bce_with_logits_is_stable() -> None:
    z = torch.tensor([-200.0, 200.0], requires_grad=True)
    loss = focal_bce_with_logits(z, torch.tensor([1.0, 0.0]), 2.0, "sum")
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(z.grad).all()


def test_fce_mu0_tau0_is_cross_entropy() -> None:
    logits = torch.tensor([[2.0, -1.0, 0.5], [0.0, 0.0, 3.0]])
    target = torch.tensor([0, 1])
    torch.testing.assert_close(fce_loss(logits, target, 0.0, 0.0), F.cross_entropy(logits, target))


def test_fce_hand_values() -> None:
    # n = 2, logits (ln 3, 0): p̂ = (0.75, 0.25); class 0; μ = 0.2: q = (0.9, 0.1)
    logits = torch.tensor([[math.log(3.0), 0.0]])
    # τ = 1: −[0.9 · 0.25 · ln 0.75 + 0.1 · 0.75 · ln 0.25] = 0.06472842 + 0.10397208
    torch.testing.assert_close(fce_loss(logits, torch.tensor([0]), 0.2, 1.0), torch.tensor(0.16870050))
    # τ = 2: −[0.9 · 0.0625 · ln 0.75 + 0.1 · 0.5625 · ln 0.25] = 0.01618211 + 0.07797906
    torch.testing.assert_close(fce_loss(logits, torch.tensor([0]), 0.2, 2.0), torch.tensor(0.09416117))
    # μ = 1 is the uniform target whatever the label: q = (0.5, 0.5), τ = 0
    torch.testing.assert_close(
        fce_loss(logits, torch.tensor([1]), 1.0, 0.0), torch.tensor(-0.5 * (math.log(0.75) + math.log(0.25)))
    )


def test_fce_stable_and_soft_targets() -> None:
    logits = torch.tensor([[100.0, -100.0, 0.0]], requires_grad=True)
    loss = fce_loss(logits, torch.tensor([0]), 0.1, 2.0)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(logits.grad).all()
    soft = torch.tensor([[1.0, 0.0, 0.0]])
    torch.testing.assert_close(fce_loss(logits, soft, 0.1, 2.0), loss)
    with pytest.raises(ValueError, match="mu"):
        fce_loss(logits, torch.tensor([0]), 1.5, 0.0)


# --- targets and the detector loss -----------------------------------------------------------


def test_build_targets_assigns_best_anchor_and_cell() -> None:
    cfg = YoloConfig(input_size_px=64, width=0.25, anchors_px=((4, 8), (8, 16), (12, 24), (16, 32), (24, 48), (32, 60)))
    model = YoloV3Tiny(cfg)
    heads = model(torch.zeros(1, 3, 64, 64))
    # a 16×32 box centred at (40, 24): anchor 3 (coarse head, slot 0), cell (1, 0) at stride 32
    box = torch.tensor([[32.0, 8.0, 48.0, 40.0, 0.0]])
    coarse, fine = build_targets(heads, [box], cfg, model.anchor_masks, model.strides, 0.5)
    assert coarse.obj.sum() == 1 and fine.obj.sum() == 0
    assert coarse.obj[0, 0, 0, 1]
    torch.testing.assert_close(coarse.txy[0, 0, 0, 1], torch.tensor([0.25, 0.75]))
    torch.testing.assert_close(coarse.twh[0, 0, 0, 1], torch.zeros(2))
    torch.testing.assert_close(coarse.scale[0, 0, 0, 1], torch.tensor(2.0 - (16 / 64) * (32 / 64)))
    assert not coarse.noobj[0, 0, 0, 1]


def test_loss_terms_and_tau_zero_vs_focal() -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    heads = model(torch.rand(2, 3, 64, 64))
    targets = [torch.tensor([[10.0, 10.0, 30.0, 50.0, 0.0]]), torch.zeros((0, 5))]
    plain = yolo_loss(heads, targets, TINY, YoloLossConfig(tau=0.0))
    focal = yolo_loss(heads, targets, TINY, YoloLossConfig(tau=2.0))
    assert plain.num_targets == 1
    parts = plain.xy + plain.wh + plain.obj + plain.noobj + plain.cls
    torch.testing.assert_close(plain.total, parts)
    assert focal.noobj < plain.noobj and focal.obj < plain.obj
    torch.testing.assert_close(focal.xy, plain.xy)


# --- NMS, decoding, the detector wrapper ------------------------------------------------------


def test_nms_hand_boxes() -> None:
    boxes = torch.tensor(
        [
            [0.0, 0.0, 10.0, 10.0],  # 0.9
            [1.0, 1.0, 11.0, 11.0],  # 0.8, IoU 0.68 with box 0: dropped
            [20.0, 20.0, 30.0, 30.0],  # 0.7, apart
            [0.0, 0.0, 10.0, 20.0],  # 0.95, IoU 0.5 with box 0: keeps box 0 at threshold 0.5
            [21.0, 20.0, 31.0, 30.0],  # 0.6, IoU 0.82 with box 2: dropped
        ]
    )
    scores = torch.tensor([0.9, 0.8, 0.7, 0.95, 0.6])
    assert nms(boxes, scores, 0.5).tolist() == [3, 0, 2]
    # at 0.45 box 3 drops box 0; box 1 overlaps box 3 by 90/210 = 0.43 only, and box 0, being
    # dropped, suppresses nothing: greedy NMS keeps box 1
    assert nms(boxes, scores, 0.45).tolist() == [3, 1, 2]
    assert nms(torch.zeros((0, 4)), torch.zeros(0), 0.5).numel() == 0


def test_letterbox_maps_boxes_both_ways() -> None:
    image = np.zeros((240, 320, 3), dtype=np.uint8)
    x, lb = letterbox(image, 256)
    assert x.shape == (3, 256, 256)
    assert (lb.scale, lb.pad_x_px, lb.pad_y_px) == (0.8, 0.0, 32.0)
    assert x[0, 0, 0] == pytest.approx(0.5) and x[0, 128, 128] == 0.0
    boxes = np.array([[10.0, 20.0, 100.0, 200.0]])
    np.testing.assert_allclose(lb.to_net(boxes), [[8.0, 48.0, 80.0, 192.0]])
    np.testing.assert_allclose(lb.to_image(lb.to_net(boxes)), boxes, atol=1e-4)


def test_detector_returns_image_pixel_boxes() -> None:
    torch.manual_seed(0)
    det = Detector(YoloV3Tiny(TINY), score_threshold=0.0, max_detections=7)
    out = det.detect(np.full((240, 320, 3), 100, dtype=np.uint8))
    assert out.dtype == np.float32 and out.shape == (7, 5)
    assert (out[:, [0, 2]] >= 0).all() and (out[:, [0, 2]] <= 320).all()
    assert (out[:, [1, 3]] >= 0).all() and (out[:, [1, 3]] <= 240).all()
    assert (np.diff(out[:, 4]) <= 0).all()
    none = Detector(YoloV3Tiny(TINY), score_threshold=1.0).detect(np.zeros((240, 320, 3), dtype=np.uint8))
    assert none.shape == (0, 5)


def test_letterbox_into_a_rectangle() -> None:
    image = np.zeros((240, 320, 3), dtype=np.uint8)
    x, lb = letterbox(image, (384, 288))
    assert x.shape == (3, 288, 384)
    assert (lb.scale, lb.pad_x_px, lb.pad_y_px) == (1.2, 0.0, 0.0)  # 4:3 into 4:3: no padding
    boxes = np.array([[10.0, 20.0, 100.0, 200.0]])
    np.testing.assert_allclose(lb.to_net(boxes), [[12.0, 24.0, 120.0, 240.0]])
    np.testing.assert_allclose(lb.to_image(lb.to_net(boxes)), boxes, atol=1e-4)
    assert input_shape(256) == (256, 256) and input_shape((416, 320)) == (416, 320)
    for bad in (250, (384, 300), (384,), 0):
        with pytest.raises(ValueError, match="input_size_px"):
            input_shape(bad)


def test_rect_size_keeps_the_frame_aspect() -> None:
    assert rect_size(320, (240, 320)) == (320, 256)  # 240 rounded up to 256
    assert rect_size(384, (240, 320)) == (384, 288)  # exactly 4:3
    assert rect_size(416, (240, 320)) == (416, 320)  # 312 -> 320


def _bright_blob_image() -> np.ndarray:
    img = np.full((240, 320, 3), 90, dtype=np.uint8)
    img[60:200, 40:70] = 230  # an asymmetric scene: mirroring changes it
    return img


def test_detector_at_another_input_size_and_mirrored() -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    img = _bright_blob_image()
    base = Detector(model, score_threshold=0.0, max_detections=50)
    big = Detector(model, score_threshold=0.0, max_detections=50, input_size_px=(128, 96))
    assert base.input_size_px == (64, 64) and big.input_size_px == (128, 96)
    a, b = base.detect(img), big.detect(img)
    assert a.shape[1] == b.shape[1] == 5 and not np.array_equal(a, b)
    assert (b[:, [0, 2]] <= 320).all() and (b[:, [1, 3]] <= 240).all()
    # mirroring pools the candidates of the frame and of its mirror image, boxes mapped back
    flip = Detector(model, score_threshold=0.0, max_detections=50, input_size_px=(128, 96), flip=True)
    mirrored_only = Detector(model, score_threshold=0.0, max_detections=50, input_size_px=(128, 96))
    m = mirrored_only.detect(np.ascontiguousarray(img[:, ::-1]))
    m[:, [0, 2]] = 320 - m[:, [2, 0]]
    both = flip.detect(img)
    pooled = np.concatenate([b, m])
    ranked = pooled[np.argsort(-pooled[:, 4], kind="stable")]
    np.testing.assert_allclose(both[:4], ranked[:4], atol=1e-3)  # no overlap among the best four here
    # and those come from both views: a wrong mapping of the mirrored boxes would show
    from_mirror = [bool(np.isclose(m, row, atol=1e-3).all(axis=1).any()) for row in both[:4]]
    assert any(from_mirror) and not all(from_mirror)


def test_choose_inference_setting_under_the_latency_budget() -> None:
    rows = [
        {"size_px": [320, 256], "flip": False, "ap50": {"a": 0.90, "b": 0.88}, "latency_ms": {"a": 9.0, "b": 9.5}},
        {"size_px": [384, 288], "flip": False, "ap50": {"a": 0.93, "b": 0.92}, "latency_ms": {"a": 12.0, "b": 11.0}},
        {"size_px": [384, 288], "flip": True, "ap50": {"a": 0.94, "b": 0.93}, "latency_ms": {"a": 19.0, "b": 26.0}},
        {"size_px": [448, 352], "flip": False, "ap50": {"a": 0.95, "b": 0.90}, "latency_ms": {"a": 16.0, "b": 16.0}},
    ]
    # the flipped row is the best but one detector runs it over 25 ms; 448 and 384 tie on mean AP
    # (0.925): the faster one wins
    assert choose(rows, 25.0, tolerance=0.0)["size_px"] == [384, 288] and not choose(rows, 25.0, 0.0)["flip"]
    assert choose(rows, 30.0, tolerance=0.0)["flip"]
    # within a tolerance of the best the fastest is taken: 384 (0.925) is within 0.011 of the flip (0.935)
    assert not choose(rows, 30.0, tolerance=0.011)["flip"]
    assert choose(rows, 30.0, tolerance=0.05)["size_px"] == [320, 256]  # 0.89 is within 0.05 of 0.935
    with pytest.raises(ValueError, match="no setting"):
        choose(rows, 5.0)


def test_fused_detector_matches_model() -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    model.train()
    model(torch.rand(4, 3, 64, 64))  # move the BN statistics off their initial values
    model.eval()
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        ref = model(x)
        fused = Detector(model).model(x)
    for a, b in zip(ref, fused, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


# --- average precision ------------------------------------------------------------------------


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


# --- box-selected layer -----------------------------------------------------------------------

# Camera looking along the lidar's x, 0.1 m above the scan plane, f = 100 px, centre (160, 120):
# R: x_c = −y_L, y_c = −z_L, z_c = x_L; t = (0, 0.1, 0). M = K [R | t]:
#   u = (160 x − 100 y) / x = 160 − 100 y / x,   v = (120 x + 10) / x = 120 + 10 / x,   z_c = x
M_HAND = np.array([[160.0, -100.0, 0.0, 0.0], [120.0, 0.0, -100.0, 10.0], [1.0, 0.0, 0.0, 0.0]])


def _scan(points_xy: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    xy = np.array(points_xy, dtype=float)
    return np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])


def test_project_scan_hand_matrix() -> None:
    ranges, angles = _scan([(5.0, 0.0), (5.0, 1.0), (-5.0, 0.0)])
    uv, depth = project_scan(M_HAND, ranges, angles)
    np.testing.assert_allclose(uv[:2], [[160.0, 122.0], [140.0, 122.0]])
    np.testing.assert_allclose(depth, [5.0, 5.0, -5.0])
    assert np.isnan(uv[2]).all()


def test_box_select_hand_points() -> None:
    points = [
        (5.0, 0.0),  # 0: (160, 122) inside
        (5.0, 1.0),  # 1: (140, 122) on the left edge
        (5.0, -1.0),  # 2: (180, 122) on the right edge
        (5.0, 0.5),  # 3: (150, 122) inside, 10 px from the left edge
        (2.0, 0.0),  # 4: (160, 125) inside
        (0.2, 0.0),  # 5: (160, 170) below the box
        (-5.0, 0.0),  # 6: behind the camera; (160, 118) if the depth were not checked
        (5.0, 3.0),  # 7: (100, 122) left of the box
    ]
    ranges, angles = _scan(points)
    box = np.array([[140.0, 100.0, 180.0, 140.0, 0.9]])
    assert box_select(M_HAND, ranges, angles, box)[0].tolist() == [0, 1, 2, 3, 4]
    # u_d = 5 px drops the edge points, keeps the one 10 px inside
    assert box_select(M_HAND, ranges, angles, box, deflation_px=5.0)[0].tolist() == [0, 3, 4]
    assert box_select(M_HAND, ranges, angles, box, deflation_px=15.0)[0].tolist() == [0, 4]
    # vectorised over boxes; a second box around point 7 only
    two = np.array([[140.0, 100.0, 180.0, 140.0], [90.0, 110.0, 110.0, 130.0]])
    mask = box_select_mask(M_HAND, ranges, angles, two, 2.0)
    assert mask.shape == (2, 8)
    assert np.flatnonzero(mask[1]).tolist() == [7]
    # no return (nan or 0 range) is never kept
    assert box_select(M_HAND, np.array([np.nan, 0.0]), np.zeros(2), box)[0].size == 0


def test_box_step_features_one_row_per_box() -> None:
    ranges, angles = _scan([(5.0, 0.0), (5.0, 0.5), (5.0, 3.0)])
    boxes = np.array([[140.0, 100.0, 180.0, 140.0], [0.0, 0.0, 10.0, 10.0]])
    feats = box_step_features(M_HAND, ranges, angles, 0.1, boxes, deflation_px=0.0, num_points=4)
    assert feats.shape == (2, 8 + len(SUMMARY_FEATURES))
    summary = dict(zip(SUMMARY_FEATURES, feats[0, 8:], strict=True))
    assert summary["valid"] == 1.0 and summary["log_count"] == pytest.approx(math.log(3.0))
    assert summary["pitch_rad"] == pytest.approx(0.1)
    assert not feats[1].any()  # the empty box


# --- SDSN -------------------------------------------------------------------------------------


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
    assert acl.ready
    np.testing.assert_array_equal(acl.sequence()[:, 0], [2.0, 3.0, 4.0])
    acl.reset()
    assert not acl.ready and not acl.sequence().any()


def test_combine_targets() -> None:
    assert combine_targets([3, 1, 2], [0, 2, 1]) == (1, 2)
    assert combine_targets([], []) is None


def _sdsn_data(config: SdsnConfig, n: int, seed: int) -> SdsnDataset:
    """Sequences whose range gives the distance class and whose range drift gives the speed class."""
    rng = np.random.default_rng(seed)
    t, k = config.sequence_steps, config.num_points
    d_cls = rng.integers(0, config.distance_classes.num_classes, n)
    s_cls = rng.integers(0, config.speed_classes.num_classes, n)
    seq = np.zeros((n, t, config.feature_dim), dtype=np.float32)
    for i in range(n):
        lo, hi = config.distance_classes.bounds(int(d_cls[i]))
        s_lo, s_hi = config.speed_classes.bounds(int(s_cls[i]))
        d0, speed = rng.uniform(lo, hi), rng.uniform(s_lo, s_hi)
        for j in range(t):
            d = max(0.5, d0 - speed * 0.05 * (t - 1 - j)) + rng.normal(0, 0.02, 5)
            seq[i, j] = encode_step(np.linspace(-0.05, 0.05, 5), d, 0.0, k)
    return SdsnDataset(torch.from_numpy(seq), torch.from_numpy(d_cls), torch.from_numpy(s_cls))


def test_sdsn_training_lowers_loss_and_predicts() -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=5, distance_hidden=(32,), lstm_hidden=16)
    torch.manual_seed(0)
    model = SDSN(cfg)
    data = _sdsn_data(cfg, 64, seed=0)
    train_cfg = SdsnTrainConfig(epochs=30, batch_size=16, learning_rate=1e-2, seed=0)
    logs = train_sdsn(model, data, train_cfg, progress=False)
    assert logs[-1].losses["total"] < 0.6 * logs[0].losses["total"]
    assert logs[-1].losses["distance"] < logs[0].losses["distance"]
    assert logs[-1].losses["speed"] < logs[0].losses["speed"]
    pred = model.predict(data.sequences[0].numpy())
    assert pred.distance_class.shape == (1,) and pred.speed_prob.shape == (1, 4)
    np.testing.assert_allclose(pred.distance_prob.sum(1), 1.0, rtol=1e-5)
    everything = model.predict(data.sequences.numpy())
    assert (everything.distance_class == data.distance_class.numpy()).mean() > 0.8
    assert (everything.speed_class == data.speed_class.numpy()).mean() > 0.8


def test_sdsn_checkpoint_round_trip(tmp_path) -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=5, distance_hidden=(16,), lstm_hidden=8)
    torch.manual_seed(0)
    model = SDSN(cfg)
    data = _sdsn_data(cfg, 16, seed=1)
    model.fit_normalizer(data.sequences)
    path = save_sdsn(tmp_path / "sdsn.pt", model, {"seed": 0, "note": "test"})
    loaded = load_sdsn_checkpoint(path)
    assert loaded.config == cfg and loaded.meta == {"seed": 0, "note": "test"}
    torch.testing.assert_close(loaded.model.feature_std, model.feature_std)
    a, b = model.predict(data.sequences.numpy()), loaded.model.predict(data.sequences.numpy())
    np.testing.assert_array_equal(a.distance_prob, b.distance_prob)
    np.testing.assert_array_equal(a.speed_prob, b.speed_prob)


# --- tiny detector trainings ------------------------------------------------------------------


def _rectangles(n: int, seed: int) -> DetectionDataset:
    """Dark 64×64 images, each with one bright rectangle: the "person"."""
    rng = np.random.default_rng(seed)
    images = np.full((n, 3, 64, 64), 20, dtype=np.uint8)
    boxes = []
    for i in range(n):
        w, h = rng.integers(8, 14), rng.integers(20, 32)
        x1, y1 = rng.integers(0, 64 - w), rng.integers(0, 64 - h)
        images[i, :, y1 : y1 + h, x1 : x1 + w] = 230
        boxes.append(torch.tensor([[x1, y1, x1 + w, y1 + h, 0]], dtype=torch.float32))
    return DetectionDataset(torch.from_numpy(images), boxes)


def test_tiny_training_lowers_yolo_loss() -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    data = _rectangles(4, seed=0)
    stage = StageConfig(epochs=40, learning_rate=3e-3, tau=0.0)
    logs = train_detector(model, data, DetectorTrainConfig(stages=(stage,), batch_size=4, hflip=False), progress=False)
    assert len(logs) == 40
    assert logs[-1].losses["total"] < 0.5 * logs[0].losses["total"]
    assert logs[-1].losses["xy"] + logs[-1].losses["wh"] < logs[0].losses["xy"] + logs[0].losses["wh"]
    assert not model.training


def test_two_stage_schedule_freezes_output_layers() -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    out_before = [model.layers[i].conv.weight.clone() for i in model.output_layer_indices]
    body_before = model.layers[0].conv.weight.clone()
    stages = (StageConfig(epochs=2, learning_rate=1e-3, tau=0.0, frozen="output"),)
    train_detector(model, _rectangles(4, seed=0), DetectorTrainConfig(stages=stages, batch_size=2), progress=False)
    for i, w in zip(model.output_layer_indices, out_before, strict=True):
        assert torch.equal(model.layers[i].conv.weight, w)
    assert not torch.equal(model.layers[0].conv.weight, body_before)
    assert all(p.requires_grad for p in model.parameters())  # thawed at the end
    model.freeze("backbone")
    trainable = {n.split(".")[1] for n, p in model.named_parameters() if p.requires_grad}
    assert trainable == {"15", "22"}
    model.train()
    assert not model.layers[0].bn.training  # frozen BN keeps its statistics


def test_same_seed_same_weights() -> None:
    def run(seed: int) -> dict[str, torch.Tensor]:
        torch.manual_seed(123)
        model = YoloV3Tiny(TINY)
        stages = (StageConfig(epochs=3, learning_rate=1e-3, tau=2.0),)
        train_detector(
            model, _rectangles(4, seed=0), DetectorTrainConfig(stages=stages, batch_size=2, seed=seed), progress=False
        )
        return model.state_dict()

    a, b, c = run(0), run(0), run(1)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_detector_checkpoint_round_trip(tmp_path) -> None:
    torch.manual_seed(0)
    cfg = YoloConfig(input_size_px=64, width=0.25, num_classes=2)
    model = YoloV3Tiny(cfg)
    model.train()
    model(torch.rand(2, 3, 64, 64))
    model.eval()
    path = save_detector(tmp_path / "det" / "yolo.pt", model, cfg, {"epochs": 3, "ap50": 0.5})
    raw = torch.load(path, weights_only=True)
    assert raw["config"]["anchors_px"] == [list(a) for a in cfg.anchors]
    loaded = load_detector_checkpoint(path)
    assert loaded.config == cfg and loaded.meta == {"epochs": 3, "ap50": 0.5}
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        for a, b in zip(model(x), loaded.model(x), strict=True):
            assert torch.equal(a, b)
    image = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    d1 = Detector(model, score_threshold=0.0).detect(image)
    d2 = Detector(loaded.model, score_threshold=0.0).detect(image)
    np.testing.assert_array_equal(d1, d2)
    with pytest.raises(ValueError, match="meta"):
        save_detector(tmp_path / "bad.pt", model, cfg, {"x": object()})
    with pytest.raises(ValueError, match="fused"):
        save_detector(tmp_path / "fused.pt", Detector(model).model)


def test_dataset_from_camera_images_letterboxes() -> None:
    image = np.zeros((240, 320, 3), dtype=np.uint8)
    image[40:200, 100:160] = 255
    data = DetectionDataset.from_images([image], [np.array([[100.0, 40.0, 160.0, 200.0]])], 256)
    assert data.images.shape == (1, 3, 256, 256) and data.images.dtype == torch.uint8
    torch.testing.assert_close(data.boxes[0], torch.tensor([[80.0, 64.0, 128.0, 192.0, 0.0]]))


# --- augmentation, box track, distance context --------------------------------------------------


def test_random_zoom_moves_boxes_with_the_image() -> None:
    from training.common.loops import random_zoom

    size = 64
    x = torch.full((6, 3, size, size), 0.5)
    x[:, :, 10:30, 20:28] = 1.0  # a bright "person" exactly inside the box
    boxes = [torch.tensor([[20.0, 10.0, 28.0, 30.0, 0.0]]) for _ in range(6)]
    out, moved = random_zoom(x, boxes, torch.Generator().manual_seed(1), 0.3, 0.5)
    for img, b in zip(out, moved, strict=True):
        assert len(b) == 1
        rows, cols = np.nonzero(img[0].numpy() > 0.75)
        x1, y1, x2, y2 = b[0, :4].tolist()
        # the bright pixels (centres) lie inside the moved box and fill it to within a pixel
        assert x1 - 1 <= cols.min() and cols.max() + 1 <= x2 + 1
        assert y1 - 1 <= rows.min() and rows.max() + 1 <= y2 + 1
        assert abs((cols.max() + 1 - cols.min()) - (x2 - x1)) <= 1.5
        assert abs((rows.max() + 1 - rows.min()) - (y2 - y1)) <= 1.5
        assert float(img[0, 0, 0]) == pytest.approx(0.5) and float(img[0, -1, -1]) == pytest.approx(0.5)
    same, kept = random_zoom(x, boxes, torch.Generator().manual_seed(1), 0.0, 0.5)
    assert same is x and kept is boxes


def test_random_zoom_drops_boxes_pushed_out_of_the_canvas() -> None:
    from training.common.loops import random_zoom

    size = 64
    x = torch.zeros((64, 3, size, size))
    # a box hugging the corner: a zoom-in pushes most of it out, a zoom-out keeps it whole
    boxes = [torch.tensor([[0.0, 0.0, 6.0, 6.0, 0.0]]) for _ in range(64)]
    _, moved = random_zoom(x, boxes, torch.Generator().manual_seed(0), 0.9, 0.5, min_kept=0.3)
    counts = [len(b) for b in moved]
    assert 0 in counts and 1 in counts
    for b in moved:
        if len(b):
            assert (b[:, :4] >= 0).all() and (b[:, :4] <= size).all()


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
