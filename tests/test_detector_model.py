"""YOLOv3-tiny (policies.perception.yolo): the darknet layer list, output shapes and strides, anchors,
width scaling, configuration checks and the inference-time fusion of batch norm. One thread, tiny inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.perception import (
    Detector,
    YoloConfig,
    YoloV3Tiny,
    kmeans_anchors,
    person_anchors,
)

torch.set_num_threads(1)

TINY = YoloConfig(input_size_px=64, width=0.25)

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
