"""The training losses (training.common.losses, training.detector_loss): focal BCE, FCE by hand and
against torch's plain losses, the YOLO targets and loss terms."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from policies.perception import (
    YoloConfig,
    YoloV3Tiny,
)
from policies.perception.yolo import decode_head, head_view
from training.common.losses import fce_loss, focal_bce, focal_bce_with_logits
from training.detector_loss import YoloLossConfig, build_targets, generalized_iou, yolo_loss

torch.set_num_threads(1)

TINY = YoloConfig(input_size_px=64, width=0.25)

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


def test_generalized_iou_hand_values() -> None:
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 2.0, 2.0]])
    b = torch.tensor([[0.0, 0.0, 2.0, 2.0], [2.0, 0.0, 3.0, 1.0], [1.0, 1.0, 3.0, 3.0]])
    torch.testing.assert_close(generalized_iou(a, b), torch.tensor([1.0, -1.0 / 3.0, 1.0 / 7.0 - 2.0 / 9.0]))


def test_giou_box_term_is_one_minus_giou_of_the_decoded_box() -> None:
    """The ``giou`` term equals λ_box (1 − GIoU) (2 − w h) of the box the model decodes at the
    assigned cell (in input pixels), and the MSE terms are gone."""
    torch.manual_seed(1)
    model = YoloV3Tiny(TINY)
    heads = model(torch.rand(1, 3, 64, 64))
    box = torch.tensor([[10.0, 12.0, 30.0, 50.0, 0.0]])
    terms = yolo_loss(heads, [box], TINY, YoloLossConfig(box_loss="giou", lambda_box=3.0),
                      anchor_masks=model.anchor_masks, strides=model.strides)
    assigned = build_targets(heads, [box], TINY, model.anchor_masks, model.strides, 0.5)
    k = next(i for i, t in enumerate(assigned) if t.obj.any())
    t = assigned[k]
    decoded = decode_head(head_view(heads[k], TINY), model.head_anchors(k), model.strides[k])[t.obj]
    expected = 3.0 * (1.0 - generalized_iou(decoded, box[:, :4])) * t.scale[t.obj]
    torch.testing.assert_close(terms.xy, expected.sum())
    assert terms.as_floats()["wh"] == 0.0
    torch.testing.assert_close(terms.total, terms.xy + terms.obj + terms.noobj + terms.cls)
    with pytest.raises(ValueError, match="box_loss"):
        YoloLossConfig(box_loss="iou")
