"""Inference for the detector: letterbox, decode, NMS (our own, vectorised) and :class:`Detector`."""

from __future__ import annotations

import copy
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from lidar_pitch_device import validate as v
from policies.perception.boxes import box_iou, snap_to_edges
from policies.perception.yolo import YoloConfig, YoloV3Tiny, decode_head, head_view

#: Grey of the letterbox's padding (darknet's 0.5).
PAD_VALUE = 0.5


@dataclass(frozen=True)
class Letterbox:
    """How an image was fitted into the network input: ``net = image · scale + (pad_x, pad_y)``.

    :param scale: resize factor (the same on both axes).
    :param pad_x_px: left padding in input pixels.
    :param pad_y_px: top padding in input pixels.
    :param image_width_px: the original image's width.
    :param image_height_px: the original image's height.
    """

    scale: float
    pad_x_px: float
    pad_y_px: float
    image_width_px: int
    image_height_px: int

    def to_net(self, boxes: np.ndarray) -> np.ndarray:
        """Corner boxes ``(..., 4+)`` from image pixels to input pixels (extra columns kept)."""
        out = np.array(boxes, dtype=np.float32, copy=True)
        out[..., 0:4:2] = out[..., 0:4:2] * self.scale + self.pad_x_px
        out[..., 1:4:2] = out[..., 1:4:2] * self.scale + self.pad_y_px
        return out

    def to_image(self, boxes: np.ndarray) -> np.ndarray:
        """Corner boxes ``(..., 4+)`` from input pixels back to image pixels, clipped to the image."""
        out = np.array(boxes, dtype=np.float32, copy=True)
        out[..., 0:4:2] = np.clip((out[..., 0:4:2] - self.pad_x_px) / self.scale, 0.0, self.image_width_px)
        out[..., 1:4:2] = np.clip((out[..., 1:4:2] - self.pad_y_px) / self.scale, 0.0, self.image_height_px)
        return out


def input_shape(size_px: int | Sequence[int]) -> tuple[int, int]:
    """``(width, height)`` of a network input given as ``S`` (square) or ``(W, H)``; each a
    multiple of 32 (the coarse head's stride), at least 32."""
    wh = (size_px, size_px) if np.ndim(size_px) == 0 else tuple(size_px)
    v.require(len(wh) == 2 and all(isinstance(s, numbers.Integral) and s >= 32 and s % 32 == 0 for s in wh),
              "input_size_px", f"must be S or (W, H), integer multiples of 32 and >= 32, got {size_px!r}")
    return int(wh[0]), int(wh[1])


def letterbox(image: np.ndarray, size_px: int | Sequence[int]) -> tuple[torch.Tensor, Letterbox]:
    """Fit an RGB ``uint8 (H, W, 3)`` image into a network input, keeping its aspect.

    ``size_px`` is ``S`` (a square ``S × S`` input, as in training) or ``(W', H')`` (a
    rectangle, for inference: a 4:3 camera frame then needs less padding). The image is resized
    (bilinear, antialiased) by ``scale = min(W'/W, H'/H)`` and centred on grey (0.5). The
    training data must go through this same function.

    :returns: ``(3, H', W')`` float32 in ``[0, 1]`` and the :class:`Letterbox` to map boxes.
    """
    v.require(
        isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8,
        "image",
        "must be a uint8 array (H, W, 3)",
    )
    out_w, out_h = input_shape(size_px)
    h, w = image.shape[:2]
    scale = min(out_w / w, out_h / h)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float().div_(255.0)
    if (nh, nw) != (h, w):
        x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False, antialias=True).clamp_(0.0, 1.0)
    px, py = (out_w - nw) // 2, (out_h - nh) // 2
    out = torch.full((3, out_h, out_w), PAD_VALUE)
    out[:, py : py + nh, px : px + nw] = x[0]
    return out, Letterbox(scale=scale, pad_x_px=float(px), pad_y_px=float(py), image_width_px=w, image_height_px=h)


def decode(heads: tuple[torch.Tensor, ...], model: YoloV3Tiny) -> torch.Tensor:
    """All predictions ``(B, N, 4 + 1 + C)``: corner boxes (input px), ``σ(objectness)``, ``σ(classes)``."""
    cfg = model.config
    out = []
    for k, (raw, stride) in enumerate(zip(heads, model.strides, strict=True)):
        p = head_view(raw, cfg)
        boxes = decode_head(p, model.head_anchors(k), stride)
        out.append(
            torch.cat([boxes, torch.sigmoid(p[..., 4:])], dim=-1).reshape(
                p.shape[0], -1, 4 + cfg.outputs_per_anchor - 4
            )
        )
    return torch.cat(out, dim=1)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Greedy non-maximum suppression; the indices kept, best score first.

    The pairwise IoU matrix is computed at once; the greedy pass then walks the boxes by score
    and, for each one still kept, drops in one vector operation every lower-scored box that
    overlaps it by more than ``iou_threshold``.

    :param boxes: ``(K, 4)`` corner boxes.
    :param scores: ``(K,)``.
    :param iou_threshold: boxes overlapping a better one by more than this are dropped.
    """
    v.require(boxes.ndim == 2 and boxes.shape[1] == 4, "boxes", f"must be (K, 4), got {tuple(boxes.shape)}")
    v.require(scores.shape == boxes.shape[:1], "scores", "must be (K,) like boxes")
    order = torch.argsort(scores, descending=True, stable=True)
    if len(order) == 0:
        return order
    over = (box_iou(boxes[order], boxes[order]) > iou_threshold).numpy()
    np.fill_diagonal(over, False)
    keep = np.ones(len(order), dtype=bool)
    for i in range(len(order)):
        if keep[i]:
            keep[i + 1 :] &= ~over[i, i + 1 :]
    return order[torch.from_numpy(keep)]


def batched_nms(boxes: torch.Tensor, scores: torch.Tensor, classes: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Per-class :func:`nms`: boxes of different classes never suppress each other."""
    if len(boxes) == 0:
        return torch.zeros(0, dtype=torch.long)
    offset = classes.to(boxes.dtype)[:, None] * (boxes.max() - boxes.min() + 1.0)
    return nms(boxes + offset, scores, iou_threshold)


class Detector:
    """The trained detector behind a plain-array interface (the first half of the MTRS, §3).

    :param model: a :class:`~policies.perception.yolo.YoloV3Tiny`; it is copied, put in eval
        mode and, with ``fuse``, its BN layers folded into the convs.
    :param score_threshold: keep detections with ``σ(objectness) · σ(class) >=`` this.
    :param nms_iou: IoU above which NMS drops the lower-scored box.
    :param max_candidates: best-scored candidates passed to NMS.
    :param max_detections: at most this many detections returned.
    :param fuse: fold BN into the convs (same outputs to rounding, a little faster).
    :param input_size_px: the network input at inference, ``S`` or ``(W, H)`` (multiples of 32);
        ``None``: the square the model was trained at (``model.config.input_size_px``). The net
        is fully convolutional, so a larger input looks at the frame magnified: small, far
        people get more pixels (the shipped detector's size was chosen on validation data, see
        :mod:`training.detector_size`).
    :param edge_snap_px: a box edge within this many pixels of the image's border is moved onto
        it (:func:`~policies.perception.boxes.snap_to_edges`): a person the frame cuts has a box that ends at the border, and
        the net places that edge a few pixels short (0: off).
    :param flip: test-time augmentation: also run the mirrored frame (one batch of two) and
        pool both views' candidates before NMS (about 1.7× the time).
    """

    def __init__(
        self,
        model: YoloV3Tiny,
        *,
        score_threshold: float = 0.25,
        nms_iou: float = 0.45,
        max_candidates: int = 200,
        max_detections: int = 20,
        fuse: bool = True,
        input_size_px: int | Sequence[int] | None = None,
        flip: bool = False,
        edge_snap_px: float = 0.0,
    ) -> None:
        v.require(0.0 <= score_threshold <= 1.0, "score_threshold", f"must lie in [0, 1], got {score_threshold!r}")
        v.require(0.0 < nms_iou <= 1.0, "nms_iou", f"must lie in (0, 1], got {nms_iou!r}")
        v.require(max_candidates >= 1 and max_detections >= 1, "max_detections", "limits must be >= 1")
        self.score_threshold = score_threshold
        self.nms_iou = nms_iou
        self.max_candidates = max_candidates
        self.max_detections = max_detections
        self.flip = bool(flip)
        v.require(np.isfinite(edge_snap_px) and edge_snap_px >= 0.0, "edge_snap_px",
                  f"must be finite and >= 0, got {edge_snap_px!r}")
        self.edge_snap_px = float(edge_snap_px)
        self.input_size_px = input_shape(model.config.input_size_px if input_size_px is None else input_size_px)
        self.model = copy.deepcopy(model).eval()
        if fuse:
            self.model.fuse_bn()

    @property
    def config(self) -> YoloConfig:
        """The detector's architecture."""
        return self.model.config

    def settings(self) -> dict[str, object]:
        """The decoding options (what changes the detections besides the weights)."""
        return {"score_threshold": self.score_threshold, "nms_iou": self.nms_iou, "max_candidates": self.max_candidates,
                "max_detections": self.max_detections, "input_size_px": list(self.input_size_px), "flip": self.flip,
                "edge_snap_px": self.edge_snap_px}

    def detect(self, image: np.ndarray) -> np.ndarray:
        """Detections in one RGB ``uint8 (H, W, 3)`` image.

        :returns: ``float32 (K, 5)`` rows ``[x1, y1, x2, y2, score]`` in the image's pixels,
            best score first (``K = 0`` gives shape ``(0, 5)``).
        """
        x, lb = letterbox(image, self.input_size_px)
        with torch.inference_mode():
            if self.flip:
                both = decode(self.model(torch.stack([x, x.flip(-1)])), self.model)
                mirrored = both[1].clone()
                mirrored[:, 0], mirrored[:, 2] = x.shape[-1] - both[1][:, 2], x.shape[-1] - both[1][:, 0]
                pred = torch.cat([both[0], mirrored])
            else:
                pred = decode(self.model(x[None]), self.model)[0]
            boxes, scores, classes = self._select(pred)
        dets = np.concatenate([boxes.numpy(), scores[:, None].numpy()], axis=1).astype(np.float32)
        if not len(dets):
            return np.zeros((0, 5), dtype=np.float32)
        return snap_to_edges(lb.to_image(dets), image.shape[1], image.shape[0], self.edge_snap_px)

    def _select(self, pred: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        cls_score, classes = pred[:, 5:].max(dim=1)
        scores = pred[:, 4] * cls_score
        idx = torch.nonzero(scores >= self.score_threshold, as_tuple=True)[0]
        if len(idx) > self.max_candidates:
            idx = idx[torch.topk(scores[idx], self.max_candidates).indices]
        boxes, scores, classes = pred[idx, :4], scores[idx], classes[idx]
        keep = batched_nms(boxes, scores, classes, self.nms_iou)[: self.max_detections]
        return boxes[keep], scores[keep], classes[keep]
