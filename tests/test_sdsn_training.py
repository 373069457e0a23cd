"""Training the SDSN (training.common.loops): a tiny fit lowers the loss and predicts the classes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.perception import (
    SDSN,
    SdsnConfig,
)
from training.common.loops import (
    SdsnTrainConfig,
    train_sdsn,
)

torch.set_num_threads(1)

@pytest.mark.slow  # a 30-epoch training
def test_sdsn_training_lowers_loss_and_predicts(sdsn_data) -> None:
    cfg = SdsnConfig(num_points=4, sequence_steps=5, distance_hidden=(32,), lstm_hidden=16)
    torch.manual_seed(0)
    model = SDSN(cfg)
    data = sdsn_data(cfg, 64, seed=0)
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


def test_speed_class_weights_weight_the_speed_loss_by_the_true_class() -> None:
    from training.sdsn import SdsnOptions, weighted_class_mean

    losses = torch.tensor([1.0, 2.0, 3.0, 4.0])
    target = torch.tensor([0, 1, 3, 3])
    assert float(weighted_class_mean(losses, target, None)) == pytest.approx(2.5)
    assert float(weighted_class_mean(losses, target, torch.ones(4))) == pytest.approx(2.5)
    # class 3 weighted 3x: (1 + 2 + 3 * 3 + 3 * 4) / (1 + 1 + 3 + 3)
    assert float(weighted_class_mean(losses, target, torch.tensor([1.0, 1.0, 1.0, 3.0]))) == pytest.approx(24 / 8)
    opts = SdsnOptions(speed_class_weights=[1, 1, 1, 4])
    assert opts.speed_class_weights == (1.0, 1.0, 1.0, 4.0)
    assert opts.training_options()["speed_class_weights"] == [1.0, 1.0, 1.0, 4.0]
    assert "speed_class_weights" not in SdsnOptions().training_options()  # older runs' options unchanged
    with pytest.raises(ValueError, match="one weight per speed class"):
        SdsnOptions(speed_class_weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="finite and > 0"):
        SdsnOptions(speed_class_weights=(1.0, 0.0, 1.0, 1.0))
