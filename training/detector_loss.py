"""Target assignment and the paper's detector loss (§3.1, docs/models.md §6).

    L = λ_coord Σ I_obj [ MSE(t_xy, t̂_xy) + MSE(t_wh, t̂_wh) ] (2 − w h)
      + Σ I_obj FBCE(C, Ĉ) + λ_noobj Σ I_noobj FBCE(C, Ĉ) + Σ I_obj Σ_c FBCE(p(c), p̂(c))

Assignment (YOLOv3): each ground-truth box goes to the one anchor, of all six, whose shape
best matches it (IoU of centre-aligned boxes), in the cell holding its centre on that
anchor's head. ``I_obj`` marks those (cell, anchor) pairs. ``I_noobj`` marks every other pair
except the ones whose *predicted* box already overlaps some ground truth with IoU above the
ignore threshold (0.5): they are neither pushed up nor down.

Targets: ``t_xy`` is the centre's offset in its cell, compared with ``σ(t̂_xy)``; ``t_wh =
log(w / p_w)`` against the raw ``t̂_wh``; ``C = 1``; ``p(c)`` one-hot. ``w h`` in the scale
``2 − w h`` is the *ground-truth* box's size as a fraction of the input (the paper's text says
the predicted size; weighting by a prediction would let the net lower its loss by growing its
boxes, and every YOLOv3 code base uses the truth). Sums run over the batch and are divided by
the batch size.

``box_loss="giou"`` (an option, not the paper's) replaces the two MSE box terms by one on the
decoded boxes, ``λ_box Σ I_obj (1 − GIoU(b, b̂)) (2 − w h)`` (Rezatofighi et al., 2019): the MSE
of the offsets weighs a pixel of a small person's box like one of a large person's, while AP@0.5
asks for overlap. ``λ_box`` defaults to ``λ_coord``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from lidar_pitch_device import validate as v
from policies.perception.boxes import box_iou
from policies.perception.yolo import ANCHOR_MASKS, HEAD_STRIDES, YoloConfig, decode_head, head_view
from training.common.losses import focal_bce_with_logits


@dataclass(frozen=True)
class YoloLossConfig:
    """Weights of the detector loss (docs/models.md §6).

    The paper's Table 2 (its training parameters) was lost; the loss is written in YOLOv1's
    notation, and the defaults are YOLOv1's weights.

    :param lambda_coord: ``λ_coord``, weight of the box terms.
    :param lambda_noobj: ``λ_noobj``, weight of the background objectness term.
    :param ignore_iou: predictions overlapping a ground truth above this IoU are left out of
        ``I_noobj``.
    :param tau: focal coefficient ``τ`` of every FBCE (0: plain BCE, the first stage).
    :param box_loss: ``mse`` (the paper's: offsets and log sizes) or ``giou`` (one term on the
        decoded boxes, module docstring).
    :param lambda_box: weight of the ``giou`` term (``None``: ``lambda_coord``).
    """

    lambda_coord: float = 5.0
    lambda_noobj: float = 0.5
    ignore_iou: float = 0.5
    tau: float = 0.0
    box_loss: str = "mse"
    lambda_box: float | None = None

    def __post_init__(self) -> None:
        v.non_negative(self.lambda_coord, "lambda_coord")
        v.non_negative(self.lambda_noobj, "lambda_noobj")
        v.require(0.0 < self.ignore_iou <= 1.0, "ignore_iou", f"must lie in (0, 1], got {self.ignore_iou!r}")
        v.non_negative(self.tau, "tau")
        v.one_of(self.box_loss, BOX_LOSSES, "box_loss")
        if self.lambda_box is not None:
            v.non_negative(self.lambda_box, "lambda_box")


#: The box terms :class:`YoloLossConfig` offers.
BOX_LOSSES: tuple[str, ...] = ("mse", "giou")


def generalized_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """GIoU of matching corner boxes ``a, b (N, 4)``: IoU minus the share of their enclosing
    box that neither covers; in ``(-1, 1]``, 1 only for equal boxes."""
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    inter = ((torch.minimum(a[:, 2:], b[:, 2:]) - torch.maximum(a[:, :2], b[:, :2])).clamp(min=0)).prod(1)
    union = (area_a + area_b - inter).clamp(min=1e-9)
    hull = ((torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])).clamp(min=0)).prod(1).clamp(min=1e-9)
    return inter / union - (hull - union) / hull


@dataclass(frozen=True)
class YoloLossTerms:
    """The loss and its parts (each already weighted, summed and divided by the batch size).

    :param total: ``L``, to call ``backward()`` on.
    :param xy: ``λ_coord Σ I_obj MSE(t_xy) (2 − w h)`` (``box_loss="mse"``), or
        ``λ_box Σ I_obj (1 − GIoU) (2 − w h)`` (``"giou"``).
    :param wh: ``λ_coord Σ I_obj MSE(t_wh) (2 − w h)`` (0 with ``"giou"``).
    :param obj: ``Σ I_obj FBCE(C)``.
    :param noobj: ``λ_noobj Σ I_noobj FBCE(C)``.
    :param cls: ``Σ I_obj Σ_c FBCE(p(c))``.
    :param num_targets: ground-truth boxes assigned.
    """

    total: torch.Tensor
    xy: torch.Tensor
    wh: torch.Tensor
    obj: torch.Tensor
    noobj: torch.Tensor
    cls: torch.Tensor
    num_targets: int

    def as_floats(self) -> dict[str, float]:
        """The terms as plain floats (for logs)."""
        return {k: float(getattr(self, k).detach()) for k in ("total", "xy", "wh", "obj", "noobj", "cls")}


@dataclass(frozen=True)
class HeadTargets:
    """Targets of one head, each ``(B, A, G, G, ...)``.

    :param obj: ``I_obj``.
    :param noobj: ``I_noobj`` (after the ignore rule).
    :param txy: centre offsets in the cell.
    :param twh: ``log(w / p_w), log(h / p_h)``.
    :param scale: ``2 − w h``.
    :param cls: one-hot class targets.
    :param box: the ground-truth corner box (input px) at each assigned pair (for ``giou``).
    """

    obj: torch.Tensor
    noobj: torch.Tensor
    txy: torch.Tensor
    twh: torch.Tensor
    scale: torch.Tensor
    cls: torch.Tensor
    box: torch.Tensor


def _stack_targets(targets: list[torch.Tensor]) -> torch.Tensor:
    rows = []
    for b, t in enumerate(targets):
        t = torch.as_tensor(t, dtype=torch.float32).reshape(-1, 5)
        rows.append(torch.cat([torch.full((len(t), 1), float(b)), t], dim=1))
    return torch.cat(rows) if rows else torch.zeros((0, 6))


def build_targets(
    heads: tuple[torch.Tensor, ...],
    targets: list[torch.Tensor],
    config: YoloConfig,
    anchor_masks: tuple[tuple[int, ...], ...],
    strides: tuple[int, ...],
    ignore_iou: float,
) -> list[HeadTargets]:
    """Assign the ground truth to (head, anchor, cell) and build the ignore rule.

    :param heads: the network's raw outputs (used, detached, for the ignore rule).
    :param targets: per image, ``(n_i, 5)`` rows ``[x1, y1, x2, y2, class]`` in input pixels.
    :param config: the detector's architecture.
    :param anchor_masks: anchor indices of each head.
    :param strides: stride of each head.
    :param ignore_iou: the ignore threshold.

    Box sizes are taken as at least 1 px. Two boxes falling on the same (cell, anchor) leave
    the later one as the target.
    """
    batch = heads[0].shape[0]
    v.require(len(targets) == batch, "targets", f"needs one entry per image ({batch}), got {len(targets)}")
    gt = _stack_targets(targets).to(heads[0].device)
    all_anchors = torch.tensor(config.anchors, dtype=torch.float32, device=gt.device)
    img, cls = gt[:, 0].long(), gt[:, 5].long()
    v.require(
        bool(((cls >= 0) & (cls < config.num_classes)).all()),
        "targets",
        f"classes must lie in [0, {config.num_classes})",
    )
    box = gt[:, 1:5]
    wh = (box[:, 2:4] - box[:, 0:2]).clamp(min=1.0)
    cxy = (box[:, 0:2] + box[:, 2:4]) / 2
    # best anchor of all six by the IoU of centre-aligned boxes
    inter = torch.minimum(wh[:, None, 0], all_anchors[None, :, 0]) * torch.minimum(
        wh[:, None, 1], all_anchors[None, :, 1]
    )
    union = wh[:, None].prod(-1) + all_anchors[None].prod(-1) - inter
    best = torch.argmax(inter / union, dim=1)
    gt_boxes, gt_valid = _padded_boxes(img, box, batch)

    out: list[HeadTargets] = []
    for raw, mask, stride in zip(heads, anchor_masks, strides, strict=True):
        p = head_view(raw.detach(), config)
        _, na, gh, gw, _ = p.shape
        anchors = all_anchors[list(mask)]
        shape = (batch, na, gh, gw)
        obj = torch.zeros(shape, dtype=torch.bool, device=gt.device)
        txy = torch.zeros((*shape, 2), device=gt.device)
        twh = torch.zeros((*shape, 2), device=gt.device)
        scale = torch.zeros(shape, device=gt.device)
        tcls = torch.zeros((*shape, config.num_classes), device=gt.device)
        tbox = torch.zeros((*shape, 4), device=gt.device)
        # ignore rule: predictions overlapping any ground truth above the threshold
        ignore = torch.zeros(shape, dtype=torch.bool, device=gt.device)
        if gt_boxes.shape[1] > 0:
            pred = decode_head(p, anchors, stride).reshape(batch, -1, 4)
            iou = box_iou(pred, gt_boxes).masked_fill(~gt_valid[:, None, :], 0.0)
            ignore = (iou.max(dim=2).values > ignore_iou).view(shape)
        slot_of = torch.full((len(config.anchors),), -1, dtype=torch.long, device=gt.device)
        slot_of[list(mask)] = torch.arange(len(mask), device=gt.device)
        sel = torch.nonzero(slot_of[best] >= 0, as_tuple=True)[0]
        if len(sel):
            a = slot_of[best[sel]]
            g = cxy[sel] / stride
            gi = g[:, 0].floor().long().clamp(0, gw - 1)
            gj = g[:, 1].floor().long().clamp(0, gh - 1)
            b = img[sel]
            obj[b, a, gj, gi] = True
            txy[b, a, gj, gi] = (g - torch.stack([gi, gj], dim=1)).clamp(0.0, 1.0)
            twh[b, a, gj, gi] = torch.log(wh[sel] / anchors[a])
            scale[b, a, gj, gi] = 2.0 - (wh[sel, 0] / config.input_size_px) * (wh[sel, 1] / config.input_size_px)
            tcls[b, a, gj, gi] = F.one_hot(cls[sel], config.num_classes).float()
            tbox[b, a, gj, gi] = box[sel]
        out.append(HeadTargets(obj=obj, noobj=~obj & ~ignore, txy=txy, twh=twh, scale=scale, cls=tcls, box=tbox))
    return out


def _padded_boxes(img: torch.Tensor, box: torch.Tensor, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    counts = torch.bincount(img, minlength=batch)
    n_max = int(counts.max()) if len(img) else 0
    padded = torch.zeros((batch, n_max, 4), device=box.device)
    valid = torch.zeros((batch, n_max), dtype=torch.bool, device=box.device)
    if n_max:
        order = torch.argsort(img, stable=True)
        starts = torch.cumsum(counts, 0) - counts
        slot = torch.arange(len(img), device=box.device) - starts[img[order]]
        padded[img[order], slot] = box[order]
        valid[img[order], slot] = True
    return padded, valid


def yolo_loss(
    heads: tuple[torch.Tensor, ...],
    targets: list[torch.Tensor],
    model_config: YoloConfig,
    loss_config: YoloLossConfig | None = None,
    *,
    anchor_masks: tuple[tuple[int, ...], ...] = ANCHOR_MASKS,
    strides: tuple[int, ...] = HEAD_STRIDES,
) -> YoloLossTerms:
    """The paper's detector loss (module docstring) for one batch.

    :param heads: the raw outputs of :class:`~policies.perception.yolo.YoloV3Tiny`.
    :param targets: per image, ``(n_i, 5)`` rows ``[x1, y1, x2, y2, class]`` in input pixels.
    :param model_config: the detector's architecture.
    :param loss_config: weights and ``τ`` (default :class:`YoloLossConfig`).
    :param anchor_masks: anchor indices of each head (the model's ``anchor_masks``).
    :param strides: stride of each head (the model's ``strides``).
    """
    lc = loss_config if loss_config is not None else YoloLossConfig()
    assigned = build_targets(heads, targets, model_config, anchor_masks, strides, lc.ignore_iou)
    zero = heads[0].sum() * 0.0
    xy = wh = obj = noobj = cls = zero
    n_targets = 0
    for raw, t, mask, stride in zip(heads, assigned, anchor_masks, strides, strict=True):
        p = head_view(raw, model_config)
        po, s = p[t.obj], t.scale[t.obj]
        n_targets += int(t.obj.sum())
        if lc.box_loss == "giou":
            # λ_box Σ I_obj (1 − GIoU(b, b̂)) (2 − w h): the boxes as the model decodes them, in input px
            anchors = torch.tensor(model_config.anchors, dtype=p.dtype, device=p.device)[list(mask)]
            pred = decode_head(p, anchors, stride)[t.obj]
            xy = xy + ((1.0 - generalized_iou(pred, t.box[t.obj])) * s).sum()
        else:
            # λ_coord Σ I_obj [MSE(t_xy) + MSE(t_wh)] (2 − w h)
            xy = xy + (((torch.sigmoid(po[:, 0:2]) - t.txy[t.obj]) ** 2).sum(1) * s).sum()
            wh = wh + (((po[:, 2:4] - t.twh[t.obj]) ** 2).sum(1) * s).sum()
        # Σ I_obj FBCE(C) + λ_noobj Σ I_noobj FBCE(C)
        obj = obj + focal_bce_with_logits(po[:, 4], torch.ones_like(po[:, 4]), lc.tau, "sum")
        pn = p[..., 4][t.noobj]
        noobj = noobj + focal_bce_with_logits(pn, torch.zeros_like(pn), lc.tau, "sum")
        # Σ I_obj Σ_c FBCE(p(c))
        cls = cls + focal_bce_with_logits(po[:, 5:], t.cls[t.obj], lc.tau, "sum")
    batch = heads[0].shape[0]
    box_weight = lc.lambda_coord if lc.box_loss == "mse" or lc.lambda_box is None else lc.lambda_box
    xy, wh = box_weight * xy / batch, lc.lambda_coord * wh / batch
    obj, noobj, cls = obj / batch, lc.lambda_noobj * noobj / batch, cls / batch
    return YoloLossTerms(
        total=xy + wh + obj + noobj + cls, xy=xy, wh=wh, obj=obj, noobj=noobj, cls=cls, num_targets=n_targets
    )
