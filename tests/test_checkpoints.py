"""Checkpoints of the perception models (policies.perception.checkpoint): save and load give the same
outputs, weights_only loading, bad meta rejected."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.perception import (
    SDSN,
    Detector,
    SdsnConfig,
    YoloConfig,
    YoloV3Tiny,
    load_detector_checkpoint,
    load_sdsn_checkpoint,
    save_detector,
    save_sdsn,
)

torch.set_num_threads(1)

def test_sdsn_checkpoint_round_trip(tmp_path, sdsn_data) -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=5, distance_hidden=(16,), lstm_hidden=8)
    torch.manual_seed(0)
    model = SDSN(cfg)
    data = sdsn_data(cfg, 16, seed=1)
    model.fit_normalizer(data.sequences)
    path = save_sdsn(tmp_path / "sdsn.pt", model, {"seed": 0, "note": "test"})
    loaded = load_sdsn_checkpoint(path)
    assert loaded.config == cfg and loaded.meta == {"seed": 0, "note": "test"}
    torch.testing.assert_close(loaded.model.feature_std, model.feature_std)
    a, b = model.predict(data.sequences.numpy()), loaded.model.predict(data.sequences.numpy())
    np.testing.assert_array_equal(a.distance_prob, b.distance_prob)
    np.testing.assert_array_equal(a.speed_prob, b.speed_prob)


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
