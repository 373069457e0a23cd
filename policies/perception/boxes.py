"""Box helpers shared by the detector's loss, its NMS and the metrics (corners ``x1, y1, x2, y2``)."""

from __future__ import annotations

import numpy as np
import torch


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise IoU ``(..., N, M)`` of corner boxes ``a (..., N, 4)`` and ``b (..., M, 4)``."""
    area_a = (a[..., 2] - a[..., 0]).clamp(min=0) * (a[..., 3] - a[..., 1]).clamp(min=0)
    area_b = (b[..., 2] - b[..., 0]).clamp(min=0) * (b[..., 3] - b[..., 1]).clamp(min=0)
    lt = torch.maximum(a[..., :, None, :2], b[..., None, :, :2])
    rb = torch.minimum(a[..., :, None, 2:4], b[..., None, :, 2:4])
    wh = (rb - lt).clamp(min=0)
    inter = wh[..., 0] * wh[..., 1]
    union = area_a[..., :, None] + area_b[..., None, :] - inter
    return inter / union.clamp(min=1e-9)


def box_iou_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """NumPy :func:`box_iou` for ``(N, 4)`` and ``(M, 4)``: ``(N, M)``."""
    return box_iou(torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)).numpy()


def cxcywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    """Centre and size to corners."""
    half = boxes[..., 2:4] / 2
    return torch.cat([boxes[..., :2] - half, boxes[..., :2] + half], dim=-1)


def snap_to_edges(boxes: np.ndarray, width: int, height: int, within_px: float) -> np.ndarray:
    """Corner boxes ``(K, 4+)`` (image pixels) with every edge that lies within ``within_px`` of
    the image's border moved onto it (a copy; extra columns kept). ``within_px`` 0 changes
    nothing."""
    out = np.array(boxes, dtype=np.float32, copy=True)
    if within_px > 0.0 and len(out):
        out[out[:, 0] <= within_px, 0] = 0.0
        out[out[:, 1] <= within_px, 1] = 0.0
        out[out[:, 2] >= width - within_px, 2] = width
        out[out[:, 3] >= height - within_px, 3] = height
    return out
