"""Runtime detection (policies.perception.detect, boxes): NMS, the letterbox both ways, pixel boxes from
the Detector, another input size and mirroring at inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.perception import (
    Detector,
    YoloConfig,
    YoloV3Tiny,
    input_shape,
    letterbox,
    nms,
)

torch.set_num_threads(1)

TINY = YoloConfig(input_size_px=64, width=0.25)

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


def test_edges_near_the_border_snap_onto_it() -> None:
    from policies.perception.boxes import snap_to_edges

    boxes = np.array([[3.0, 9.5, 100.0, 235.0, 0.9],  # left 3 px and bottom 5 px from the border
                      [40.0, 40.0, 309.0, 229.0, 0.8],  # right 11 px, bottom 11 px: beyond 10
                      [0.0, 0.0, 320.0, 240.0, 0.7]], dtype=np.float32)
    out = snap_to_edges(boxes, 320, 240, 10.0)
    np.testing.assert_array_equal(out[0], np.float32([0.0, 0.0, 100.0, 240.0, 0.9]))
    np.testing.assert_array_equal(out[1], boxes[1])
    np.testing.assert_array_equal(out[2], boxes[2])
    np.testing.assert_array_equal(snap_to_edges(boxes, 320, 240, 0.0), boxes)  # 0: off
    assert snap_to_edges(np.zeros((0, 5), np.float32), 320, 240, 10.0).shape == (0, 5)
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    image = np.full((240, 320, 3), 100, dtype=np.uint8)
    plain = Detector(model, score_threshold=0.0, max_detections=20).detect(image)
    snapped = Detector(model, score_threshold=0.0, max_detections=20, edge_snap_px=10.0).detect(image)
    np.testing.assert_array_equal(snapped, snap_to_edges(plain, 320, 240, 10.0))
    with pytest.raises(ValueError, match="edge_snap_px"):
        Detector(model, edge_snap_px=-1.0)


def test_edge_snap_study_refuses_a_bad_grid() -> None:
    from experiments import edge_snap

    for grid in ("ten", "-2,4", ""):
        with pytest.raises(SystemExit, match="--grid"):
            edge_snap.main([f"--grid={grid}"])
