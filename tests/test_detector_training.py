"""Training the detector (training.common.loops): a tiny fit lowers the YOLO loss, the two-stage schedule
freezes and thaws, the same seed gives the same weights, the dataset letterboxes, the zoom augmentation
moves and drops boxes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.perception import (
    YoloConfig,
    YoloV3Tiny,
)
from training.common.loops import (
    DetectionDataset,
    DetectorTrainConfig,
    StageConfig,
    train_detector,
)

torch.set_num_threads(1)

TINY = YoloConfig(input_size_px=64, width=0.25)

@pytest.mark.slow  # a 40-epoch training
def test_tiny_training_lowers_yolo_loss(rectangles) -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    data = rectangles(4, seed=0)
    stage = StageConfig(epochs=40, learning_rate=3e-3, tau=0.0)
    logs = train_detector(model, data, DetectorTrainConfig(stages=(stage,), batch_size=4, hflip=False), progress=False)
    assert len(logs) == 40
    assert logs[-1].losses["total"] < 0.5 * logs[0].losses["total"]
    assert logs[-1].losses["xy"] + logs[-1].losses["wh"] < logs[0].losses["xy"] + logs[0].losses["wh"]
    assert not model.training


def test_two_stage_schedule_freezes_output_layers(rectangles) -> None:
    torch.manual_seed(0)
    model = YoloV3Tiny(TINY)
    out_before = [model.layers[i].conv.weight.clone() for i in model.output_layer_indices]
    body_before = model.layers[0].conv.weight.clone()
    stages = (StageConfig(epochs=2, learning_rate=1e-3, tau=0.0, frozen="output"),)
    train_detector(model, rectangles(4, seed=0), DetectorTrainConfig(stages=stages, batch_size=2), progress=False)
    for i, w in zip(model.output_layer_indices, out_before, strict=True):
        assert torch.equal(model.layers[i].conv.weight, w)
    assert not torch.equal(model.layers[0].conv.weight, body_before)
    assert all(p.requires_grad for p in model.parameters())  # thawed at the end
    model.freeze("backbone")
    trainable = {n.split(".")[1] for n, p in model.named_parameters() if p.requires_grad}
    assert trainable == {"15", "22"}
    model.train()
    assert not model.layers[0].bn.training  # frozen BN keeps its statistics


def test_same_seed_same_weights(rectangles) -> None:
    def run(seed: int) -> dict[str, torch.Tensor]:
        torch.manual_seed(123)
        model = YoloV3Tiny(TINY)
        stages = (StageConfig(epochs=3, learning_rate=1e-3, tau=2.0),)
        train_detector(
            model, rectangles(4, seed=0), DetectorTrainConfig(stages=stages, batch_size=2, seed=seed), progress=False
        )
        return model.state_dict()

    a, b, c = run(0), run(0), run(1)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_dataset_from_camera_images_letterboxes() -> None:
    image = np.zeros((240, 320, 3), dtype=np.uint8)
    image[40:200, 100:160] = 255
    data = DetectionDataset.from_images([image], [np.array([[100.0, 40.0, 160.0, 200.0]])], 256)
    assert data.images.shape == (1, 3, 256, 256) and data.images.dtype == torch.uint8
    torch.testing.assert_close(data.boxes[0], torch.tensor([[80.0, 64.0, 128.0, 192.0, 0.0]]))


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
