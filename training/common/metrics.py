"""Detection metrics: VOC-style all-point average precision."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lidar_pitch_device import validate as v
from policies.perception.boxes import box_iou_np


def average_precision(
    detections_per_image: Sequence[np.ndarray],
    gt_boxes_per_image: Sequence[np.ndarray],
    iou: float = 0.5,
    difficult_per_image: Sequence[np.ndarray] | None = None,
) -> float:
    """VOC all-point AP (the area under the interpolated precision–recall curve, VOC 2010+).

    Detections of all images are ranked by score. Each one is matched, as in the VOC devkit,
    to the ground-truth box it overlaps most in its image: a true positive if that IoU is at
    least ``iou`` and the box is not yet taken, else a false positive (a second detection of
    a taken box is a false positive). Precision is made monotone from the right and integrated
    over recall.

    :param detections_per_image: per image, ``(K_i, 5)`` rows ``[x1, y1, x2, y2, score]``.
    :param gt_boxes_per_image: per image, ``(G_i, 4+)`` corner boxes (extra columns ignored).
    :param iou: the match threshold.
    :param difficult_per_image: per image, ``bool (G_i,)`` VOC "difficult" flags (default: none
        difficult). As in the VOC devkit, difficult boxes do not count in the recall, and a
        detection whose best match is a difficult box is ignored (neither true nor false positive).
    :returns: AP in ``[0, 1]``; ``nan`` when there is no (non-difficult) ground truth at all.
    """
    v.require(
        len(detections_per_image) == len(gt_boxes_per_image),
        "detections_per_image",
        f"{len(detections_per_image)} images of detections but {len(gt_boxes_per_image)} of ground truth",
    )
    v.require(0.0 < iou <= 1.0, "iou", f"must lie in (0, 1], got {iou!r}")
    gts = [_as_boxes(g) for g in gt_boxes_per_image]
    if difficult_per_image is None:
        hard = [np.zeros(len(g), dtype=bool) for g in gts]
    else:
        v.require(len(difficult_per_image) == len(gts), "difficult_per_image", "needs one entry per image")
        hard = [np.asarray(d, dtype=bool).reshape(-1) for d in difficult_per_image]
        v.require(all(len(d) == len(g) for d, g in zip(hard, gts, strict=True)), "difficult_per_image",
                  "needs one flag per ground-truth box")
    n_gt = sum(int((~d).sum()) for d in hard)
    if n_gt == 0:
        return float("nan")
    scores, tp, ignored = _match(detections_per_image, gts, hard, iou)
    return ranked_average_precision(scores[~ignored], tp[~ignored], n_gt)


def ranked_average_precision(scores: np.ndarray, tp: np.ndarray, n_gt: float,
                             weights: np.ndarray | None = None) -> float:
    """All-point AP of matched detections (:func:`average_precision` after the matching).

    :param scores: each detection's score.
    :param tp: whether it is a true positive (ignored ones already left out).
    :param n_gt: the ground-truth boxes that count.
    :param weights: each detection's multiplicity (a bootstrap resample that draws an image
        ``k`` times counts its detections ``k`` times, and its boxes in ``n_gt``); default 1.
    """
    if n_gt <= 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-np.asarray(scores), kind="stable")
    tp = np.asarray(tp, dtype=bool)[order]
    w = np.ones(len(tp)) if weights is None else np.asarray(weights, dtype=np.float64)[order]
    keep = w > 0
    tp, w = tp[keep], w[keep]
    if len(tp) == 0:
        return 0.0
    ctp, cfp = np.cumsum(w * tp), np.cumsum(w * ~tp)
    recall = ctp / n_gt
    precision = ctp / (ctp + cfp)
    # all-point interpolation: p_interp(r) = max_{r' >= r} p(r'), summed over recall steps
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    steps = np.nonzero(r[1:] != r[:-1])[0]
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def _as_boxes(g: np.ndarray) -> np.ndarray:
    a = np.asarray(g, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 4))
    return a.reshape(-1, a.shape[-1])[:, :4]


def _match(
    detections_per_image: Sequence[np.ndarray], gts: list[np.ndarray], hard: list[np.ndarray], iou: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    all_scores, all_tp, all_ignored = [], [], []
    for dets, gt, difficult in zip(detections_per_image, gts, hard, strict=True):
        d = np.asarray(dets, dtype=np.float64).reshape(-1, 5)
        if len(d) == 0:
            continue
        d = d[np.argsort(-d[:, 4], kind="stable")]
        tp = np.zeros(len(d), dtype=bool)
        ignored = np.zeros(len(d), dtype=bool)
        if len(gt):
            overlaps = box_iou_np(d[:, :4], gt)
            best, best_iou = overlaps.argmax(axis=1), overlaps.max(axis=1)
            taken = np.zeros(len(gt), dtype=bool)
            for i in range(len(d)):
                if best_iou[i] < iou:
                    continue
                if difficult[best[i]]:
                    ignored[i] = True
                elif not taken[best[i]]:
                    tp[i] = taken[best[i]] = True
        all_scores.append(d[:, 4])
        all_tp.append(tp)
        all_ignored.append(ignored)
    if not all_scores:
        return np.zeros(0), np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    return np.concatenate(all_scores), np.concatenate(all_tp), np.concatenate(all_ignored)
