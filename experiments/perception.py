"""The MTRS perception experiment (paper §5.1.1, §5.1.3): the shipped detectors and SDSNs on held-out data.

    python evaluate.py perception --out reports/perception

Measures, on the test split of the dataset the shipped weights were trained on
(``python train.py dataset``; the split's seed and settings are read from the checkpoints):

- detector AP@0.5 with focal BCE (``models/detector.pt``) and with plain BCE
  (``models/detector_plain_bce.pt``), each run at its checkpoint's chosen inference setting
  (input size and mirroring, :mod:`training.detector_size`; also at its training
  input): VOC all-point AP with "difficult" boxes ignored (beyond the lidar's 20 m, under 12 px
  tall, or under 30 % visible; see :func:`training.datasets.difficult_boxes`), and
  over every box; AP by distance band;
- the detector's latency per 320×240 frame at that setting (letterbox, network, decoding, NMS), the median over
  at least 100 test frames after a warm-up, at one and at ``--threads`` torch threads (the
  faster is reported as ``detector.latency_ms``: on two cores shared with other jobs, two
  threads can be several times slower than one);
- SDSN distance and speed class accuracy with FCE (``models/sdsn.pt``) and plain CE
  (``models/sdsn_plain_ce.pt``), also split into windows near a class edge and away from it;
  confusion matrices (PNG); latency per prediction (one window, both nets, and each net alone);
- 95 % intervals of AP and of the accuracies: percentile bootstrap over the test split's
  episodes (:func:`episode_bootstrap`).

If the test split is not on disk (a fresh clone: ``data/`` is not versioned), it is regenerated
deterministically from its seed into ``--cache`` (every episode of a split depends only on the
seed and its index, so this is the same test set the numbers were first measured on).

Writes ``DIR/results.json`` (nested: ``detector.ap50``, ``detector.ap50_plain_bce``,
``detector.latency_ms``, ``sdsn.distance_accuracy``, ``sdsn.distance_accuracy_plain_ce``,
``sdsn.speed_accuracy``, ``sdsn.speed_accuracy_plain_ce``, ``sdsn.latency_ms``, and more),
``DIR/report.md`` (the paper's figures beside ours) and the confusion-matrix PNGs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from experiments.io import atomic_dir, write_json  # noqa: E402
from experiments.perception_loop import LOOP_SCENARIOS, LOOP_SEEDS, loop_table, run_loop, summarise  # noqa: E402
from policies.perception.checkpoint import load_detector_checkpoint, load_sdsn_checkpoint  # noqa: E402
from policies.perception.detect import Detector  # noqa: E402
from policies.perception.pretrained import MODELS_DIR, detector_from_checkpoint  # noqa: E402
from policies.perception.sdsn import SDSN  # noqa: E402
from training.common.metrics import average_precision  # noqa: E402
from training.common.timing import time_calls  # noqa: E402
from training.datasets import (  # noqa: E402
    DatasetConfig,
    DetectorSplit,
    load_detector_split,
    load_sdsn_split,
    read_meta,
    sdsn_windows,
    simulator_fingerprint,
    truncated_boxes,
    window_sequences,
    window_targets,
    write_dataset,
)
from training.detector import AP_SCORE_THRESHOLD, detections  # noqa: E402
from training.detector_size import latency_ms  # noqa: E402

#: The paper's figures (§5.1.1 Table 3 and text, §5.1.3).
PAPER = {
    "detector_ap50": 0.9017,
    "detector_ap50_plain_bce": 0.7113,
    "detector_latency_ms": 22.0,
    "distance_accuracy": 0.9687,
    "distance_accuracy_plain_ce": 0.807,
    "speed_accuracy": 0.9697,
    "distance_latency_ms": 0.026,
    "speed_latency_ms": 0.134,
}

#: Windows whose true value lies within this of a class edge count as "near an edge".
DISTANCE_MARGIN_M = 0.5
SPEED_MARGIN_M_S = 0.25

#: Episode resamples of the bootstrap intervals.
BOOTSTRAP_RESAMPLES = 500

#: Distance bands (m) of the per-band AP.
AP_BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 6.0), (6.0, 12.0), (12.0, 20.0))

FILES = {
    "detector": "detector.pt",
    "detector_plain": "detector_plain_bce.pt",
    "sdsn": "sdsn.pt",
    "sdsn_plain": "sdsn_plain_ce.pt",
}


# --- data ---------------------------------------------------------------------------------------


def test_data(models_meta: dict[str, Any], data: Path, cache: Path, **runner: Any) -> tuple[Path, DatasetConfig]:
    """A folder holding the test split the models' dataset defines: ``data`` if it matches, else ``cache``.

    The cache is (re)generated when it is missing or was made with other settings; ``runner``
    (``workers``, ``backend``, ``address``) says where its episodes run (:func:`write_dataset`).
    """
    cfg = DatasetConfig.from_dict(models_meta["dataset"]["config"])
    for folder in (data, cache):
        try:
            meta = read_meta(folder)
        except ValueError:
            continue
        if DatasetConfig.from_dict(meta["config"]) == cfg and "test" in meta.get("splits", {}) \
                and (folder / "test" / "detector.npz").exists():
            return folder, cfg
    n = cfg.episodes("test")
    print(f"test split not on disk: regenerating it ({n} episodes, seed {cfg.seed}) into {cache}", flush=True)
    t0 = time.perf_counter()
    write_dataset(cache, cfg, ("test",), command="evaluate.py perception (test split regenerated)", **runner)
    print(f"regenerated in {time.perf_counter() - t0:.0f} s", flush=True)
    return cache, cfg


#: The second test set: fresh seeds (no other dataset uses seed 17), every episode one fixed
#: full-range sweep (-20..30 deg at 5-60 deg/s), a frame every 0.2 s, and visibility against the
#: whole body, so people cut by the frame's edge count unless under 30 % of them is in view.
FRESH_CONFIG = DatasetConfig(seed=17, frames=1800, split_fractions=(0.0, 0.0, 1.0), frame_every=4,
                             sweep_mix=(0.0, 1.0, 0.0), visibility="full_body")


def fresh_data(folder: Path, workers: int = 1) -> Path:
    """``folder`` holding :data:`FRESH_CONFIG`'s test split, generated there if missing or different."""
    return ensure_test_split(folder, FRESH_CONFIG, "fresh test set", "evaluate.py perception (fresh test set)", workers)


def ensure_test_split(folder: Path, config: DatasetConfig, what: str, command: str, workers: int = 1) -> Path:
    """``folder`` holding ``config``'s test split, generated there (recorded as made by
    ``command``) if missing or made with another config."""
    try:
        meta = read_meta(folder)
        if DatasetConfig.from_dict(meta["config"]) == config and (folder / "test" / "detector.npz").exists():
            return folder
    except ValueError:
        pass
    print(f"{what} not on disk: generating it ({config.episodes('test')} episodes) into {folder}", flush=True)
    write_dataset(folder, config, ("test",), command=command, workers=workers)
    return folder


# --- detector -----------------------------------------------------------------------------------


def ignore_boxes(split: DetectorSplit, ignored: np.ndarray) -> list[np.ndarray]:
    """Per frame, the usual difficult flags plus ``ignored`` (one flag per box of ``split.arrays``):
    the AP of the boxes left, detections on the ignored ones neither hits nor false positives."""
    return [split.difficult[i] | ignored[rows] for i, rows in enumerate(frame_rows(split))]


def frame_rows(split: DetectorSplit) -> list[np.ndarray]:
    """Per frame, the indices of its boxes in ``split.arrays`` (in the order of ``split.boxes[i]``)."""
    order = np.argsort(split.arrays["box_frame"], kind="stable")
    cuts = np.searchsorted(split.arrays["box_frame"][order], np.arange(len(split) + 1))
    return [order[cuts[i] : cuts[i + 1]] for i in range(len(split))]


def band_difficult(split: DetectorSplit, lo_m: float, hi_m: float) -> list[np.ndarray]:
    """Difficult flags for a distance band: the usual ones plus every box outside ``[lo, hi)``."""
    dist = split.arrays["box_distance_m"]
    return ignore_boxes(split, (dist < lo_m) | (dist >= hi_m))


def split_truncated(split: DetectorSplit) -> np.ndarray:
    """Per box of ``split.arrays``: does it touch the image's edge (the dataset's ``box_truncated``,
    or computed from the boxes for a dataset written before it had one)?"""
    if "box_truncated" in split.arrays:
        return split.arrays["box_truncated"].astype(bool)
    h, w = split.images.shape[1:3]
    return truncated_boxes(split.arrays["boxes"], w, h)


def episode_bootstrap(episodes: np.ndarray, statistic: Any, resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = 0) -> list[float]:
    """95 % percentile interval of ``statistic(rows)`` over resamples of whole episodes.

    Frames and windows of one episode share its scene, people and sweeps, so the test split's
    sampling unit is the episode: each resample draws the split's episodes with replacement
    and passes the indices of their rows (repeated as drawn) to ``statistic``.
    """
    episodes = np.asarray(episodes)
    ids, inverse = np.unique(episodes, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    members = np.split(order, np.cumsum(np.bincount(inverse, minlength=len(ids)))[:-1])
    rng = np.random.default_rng(seed)
    values = np.asarray([statistic(np.concatenate([members[k] for k in rng.integers(0, len(ids), len(ids))]))
                         for _ in range(resamples)], dtype=np.float64)
    values = values[np.isfinite(values)]  # a resample with nothing to score (no box) says nothing
    if not len(values):
        return [float("nan"), float("nan")]
    return [float(np.quantile(values, 0.025)), float(np.quantile(values, 0.975))]


def _cached_detections(det: Detector, split: DetectorSplit, path: Path, cache: Path | None) -> list[np.ndarray]:
    import hashlib

    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    if cache is not None and cache.exists():
        with np.load(cache, allow_pickle=False) as z:
            if str(z["sha256"]) == digest and len(z["counts"]) == len(split):
                return np.split(z["dets"], np.cumsum(z["counts"])[:-1])
    dets = detections(det, split.images, progress=True, desc=Path(path).name)
    if cache is not None:
        flat = np.concatenate([d.reshape(-1, 5) for d in dets]) if dets else np.zeros((0, 5))
        np.savez(cache, dets=flat.astype(np.float32), counts=np.asarray([len(d) for d in dets]), sha256=digest)
    return dets


def split_overlapped(split: DetectorSplit) -> np.ndarray:
    """Per box of ``split.arrays``: does another person's true box in its frame overlap it (any
    shared area)? People who occlude each other, or stand close behind one another."""
    from policies.perception.boxes import box_iou_np

    boxes = split.arrays["boxes"][:, :4]
    out = np.zeros(len(boxes), dtype=bool)
    for rows in frame_rows(split):
        if len(rows) > 1:
            iou = box_iou_np(boxes[rows], boxes[rows])
            np.fill_diagonal(iou, 0.0)
            out[rows] = iou.max(axis=1) > 0.0
    return out


def truncation_metrics(dets: list[np.ndarray], split: DetectorSplit) -> dict[str, Any]:
    """AP@0.5 over every positive box, over the truncated ones alone (touching the image's edge)
    and over those not touching it, and over the people another person's box overlaps
    (:func:`split_overlapped`) and the others, with episode-bootstrap 95 % intervals and the box
    counts (each subset ignores the boxes outside it)."""
    trunc = split_truncated(split)
    over = split_overlapped(split)
    positive = ~split.arrays["box_difficult"].astype(bool)
    subsets = {"all": np.zeros(len(trunc), dtype=bool), "truncated": ~trunc, "not_truncated": trunc,
               "overlapped": ~over, "not_overlapped": over}
    out: dict[str, Any] = {}
    for name, ignored in subsets.items():
        hard = ignore_boxes(split, ignored)
        ap_of = bootstrap_ap(dets, split.boxes, hard)
        out[name] = {"ap50": average_precision(dets, split.boxes, 0.5, hard),
                     "ap50_ci95": episode_bootstrap(split.arrays["frame_episode"], ap_of),
                     "boxes": int((positive & ~ignored).sum())}
    return out


def bootstrap_ap(dets: list[np.ndarray], boxes: list[np.ndarray], hard: list[np.ndarray],
                 iou: float = 0.5) -> Any:
    """``frames -> AP@iou`` of those frames (repeated as drawn), for :func:`episode_bootstrap`.

    VOC matching is within a frame, so each frame is matched once and a resample only reweighs
    its detections and boxes (:func:`~training.common.metrics.ranked_average_precision`):
    the same AP as :func:`~training.common.metrics.average_precision` of the repeated frames,
    without matching them again for each of the resamples.
    """
    from training.common.metrics import _match, ranked_average_precision

    scores, tp, frame = [], [], []
    for i, (d, g, h) in enumerate(zip(dets, boxes, hard, strict=True)):
        s, t, ign = _match([d], [np.asarray(g, dtype=np.float64).reshape(-1, 4)], [np.asarray(h, bool)], iou)
        scores.append(s[~ign])
        tp.append(t[~ign])
        frame.append(np.full(int((~ign).sum()), i))
    scores_a, tp_a, frame_a = np.concatenate(scores), np.concatenate(tp), np.concatenate(frame).astype(np.int64)
    n_gt = np.asarray([int((~np.asarray(h, bool)).sum()) for h in hard], dtype=np.float64)

    def ap_of(frames: np.ndarray) -> float:
        counts = np.bincount(frames, minlength=len(dets)).astype(np.float64)
        return ranked_average_precision(scores_a, tp_a, float(counts @ n_gt), counts[frame_a])

    return ap_of


def detector_metrics(path: Path, split: DetectorSplit, training_input: bool = True,
                     cache: Path | None = None) -> dict[str, Any]:
    """AP@0.5 (VOC, difficult ignored; every box; by band; truncated or not) of one checkpoint on a
    split, run at the checkpoint's chosen inference setting, and (``training_input``) AP@0.5 at its
    training input for comparison. ``cache``: an ``.npz`` of the detections to reuse (written if
    missing; it holds the checkpoint's SHA-256 and is ignored when that differs)."""
    ckpt = load_detector_checkpoint(path)
    det = detector_from_checkpoint(ckpt, score_threshold=AP_SCORE_THRESHOLD)
    dets = _cached_detections(det, split, path, cache)
    plain_input = Detector(ckpt.model, score_threshold=AP_SCORE_THRESHOLD)
    dets_training_input = detections(plain_input, split.images, progress=True,
                                     desc=f"{path.name} (training input)") if training_input else None
    by_truncation = truncation_metrics(dets, split)
    out: dict[str, Any] = {
        "ap50": by_truncation["all"]["ap50"],
        "ap50_ci95": by_truncation["all"]["ap50_ci95"],
        "by_truncation": by_truncation,
        "inference": {"size_px": list(det.input_size_px), "flip": det.flip,
                      "training_size_px": list(plain_input.input_size_px)},
        "ap50_training_input": average_precision(dets_training_input, split.boxes, 0.5, split.difficult)
        if training_input else None,
        "ap50_all_boxes": average_precision(dets, split.boxes, 0.5),
        "ap75": average_precision(dets, split.boxes, 0.75, split.difficult),
        "ap50_by_distance_m": {
            f"{lo:g}-{hi:g}": average_precision(dets, split.boxes, 0.5, band_difficult(split, lo, hi))
            for lo, hi in AP_BANDS_M
        },
    }
    # recall at the deployed threshold (0.25) and false positives per frame
    deployed = [d[d[:, 4] >= 0.25] for d in dets]
    out["deployed_threshold"] = 0.25
    out["false_positives_per_frame"], out["recall"] = _recall_fp(deployed, split)
    return out


def _recall_fp(dets: list[np.ndarray], split: DetectorSplit) -> tuple[float, float]:
    from policies.perception.boxes import box_iou_np

    fp, found, total = 0, 0, 0
    for d, g, hard in zip(dets, split.boxes, split.difficult, strict=True):
        total += int((~hard).sum())
        if len(d) == 0:
            continue
        if len(g) == 0:
            fp += len(d)
            continue
        iou = box_iou_np(d[:, :4], g)
        best = iou.argmax(axis=1)
        hit = iou.max(axis=1) >= 0.5
        fp += int((~hit).sum())
        found += len(set(best[hit & ~hard[best]].tolist()))
    return fp / max(len(dets), 1), found / max(total, 1)


def detector_latency_ms(path: Path, images: np.ndarray, frames: int) -> dict[str, float]:
    """Median and 90th percentile of ``Detector.detect`` (deployed threshold 0.25, the checkpoint's
    inference setting) per frame (ms)."""
    return latency_ms(detector_from_checkpoint(load_detector_checkpoint(path)), images, frames)


# --- SDSN ---------------------------------------------------------------------------------------


def confusion(pred: np.ndarray, true: np.ndarray, n: int) -> np.ndarray:
    """``C[i, j]``: windows of true class ``i`` predicted as ``j``."""
    c = np.zeros((n, n), dtype=np.int64)
    np.add.at(c, (true, pred), 1)
    return c


def _near_edge(values: np.ndarray, edges: tuple[float, ...], margin: float) -> np.ndarray:
    inner = np.asarray(edges[1:-1])
    return np.abs(values[:, None] - inner[None, :]).min(axis=1) < margin if len(inner) else np.zeros(len(values), bool)


def sdsn_metrics(path: Path, rows: dict[str, np.ndarray]) -> dict[str, Any]:
    """Accuracies, confusion matrices and near-edge breakdowns of one SDSN checkpoint."""
    ckpt = load_sdsn_checkpoint(path)
    model, cfg = ckpt.model, ckpt.config
    idx = sdsn_windows(rows, cfg.sequence_steps, int(ckpt.meta.get("min_valid_steps", 3)))
    seq = window_sequences(rows, idx, cfg)
    dist, speed = window_targets(rows, idx)
    d_true = cfg.distance_classes.classes_of(dist)
    s_true = cfg.speed_classes.classes_of(speed)
    pred = model.predict(seq)
    d_ok, s_ok = pred.distance_class == d_true, pred.speed_class == s_true
    d_near = _near_edge(dist, cfg.distance_classes.edges, DISTANCE_MARGIN_M)
    s_near = _near_edge(speed, cfg.speed_classes.edges, SPEED_MARGIN_M_S)

    def acc(ok: np.ndarray, sel: np.ndarray) -> float:
        return float(ok[sel].mean()) if sel.any() else float("nan")

    # the rules the speed net is fed: the class of the window's Theil–Sen |v| (lidar alone; and
    # the camera-and-lidar track with box_track), as a yardstick of what the LSTM adds
    with torch.inference_mode():
        x = torch.from_numpy(np.asarray(seq, dtype=np.float32))
        rules = {"lidar_velocity": model.window_velocity(x)[:, 2].numpy()}
        if cfg.box_track:
            rules["camera_lidar_velocity"] = model.camera_velocity(x)[:, 2].numpy()
    rule_acc = {name: float((cfg.speed_classes.classes_of(est) == s_true).mean()) for name, est in rules.items()}
    episodes = rows["episode"][idx[:, -1]]  # a window's newest step is always a real row
    return {
        "windows": len(idx),
        "speed_rule_accuracy": rule_acc,
        "distance_accuracy": float(d_ok.mean()),
        "speed_accuracy": float(s_ok.mean()),
        "distance_accuracy_ci95": episode_bootstrap(episodes, lambda w: float(d_ok[w].mean())),
        "speed_accuracy_ci95": episode_bootstrap(episodes, lambda w: float(s_ok[w].mean())),
        "distance_accuracy_away_from_edges": acc(d_ok, ~d_near),
        "distance_accuracy_near_edges": acc(d_ok, d_near),
        "distance_windows_near_edges": int(d_near.sum()),
        "speed_accuracy_away_from_edges": acc(s_ok, ~s_near),
        "speed_accuracy_near_edges": acc(s_ok, s_near),
        "speed_windows_near_edges": int(s_near.sum()),
        "distance_within_one_class": float((np.abs(pred.distance_class - d_true) <= 1).mean()),
        "speed_within_one_class": float((np.abs(pred.speed_class - s_true) <= 1).mean()),
        "distance_underestimated": float((pred.distance_class < d_true).mean()),
        "speed_underestimated": float((pred.speed_class < s_true).mean()),
        "distance_confusion": confusion(pred.distance_class, d_true, cfg.distance_classes.num_classes),
        "speed_confusion": confusion(pred.speed_class, s_true, cfg.speed_classes.num_classes),
        "distance_edges_m": list(cfg.distance_classes.edges),
        "speed_edges_m_s": list(cfg.speed_classes.edges),
    }


def sdsn_latency_ms(path: Path, rows: dict[str, np.ndarray], repeats: int = 1000) -> dict[str, float]:
    """Median time (ms) of one prediction: ``SDSN.predict`` on one window, and each net alone."""
    model: SDSN = load_sdsn_checkpoint(path).model.eval()
    cfg = model.config
    idx = sdsn_windows(rows, cfg.sequence_steps, 3)[:1]
    seq = window_sequences(rows, idx, cfg)[0] if len(idx) else np.zeros((cfg.sequence_steps, cfg.feature_dim),
                                                                          dtype=np.float32)
    x = torch.from_numpy(seq)[None]

    def timed(fn: Any) -> float:
        return time_calls(lambda _: fn(), repeats, warmup=50)["median"]

    with torch.inference_mode():
        distance_ms = timed(lambda: model.distance_logits(x))
        speed_ms = timed(lambda: model.speed_logits(x))
    return {"predict": timed(lambda: model.predict(seq)), "distance_net": distance_ms, "speed_net": speed_ms}


def confusion_figure(matrix: np.ndarray, edges: list[float], unit: str, title: str, path: Path) -> Path:
    """A confusion matrix (row-normalised colours, counts written in) as PNG."""
    n = len(edges) - 1
    labels = [f"{edges[k]:g}–{edges[k + 1]:g}" for k in range(n)]
    labels[-1] += "+"  # values from the last edge up share the last class
    norm = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            ax.text(j, i, str(matrix[i, j]), ha="center", va="center", color="white" if norm[i, j] > 0.5 else "black",
                    fontsize=8)
    ax.set_xticks(range(n), labels, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(n), labels, fontsize=8)
    ax.set(xlabel=f"predicted ({unit})", ylabel=f"true ({unit})", title=title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- report -------------------------------------------------------------------------------------


def _fmt(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.3f}"


def _ci(interval: list[float]) -> str:
    if not all(np.isfinite(interval)):
        return "no CI"
    return f"95 % CI {100 * interval[0]:.1f}–{100 * interval[1]:.1f} %"


def _setting(inference: dict[str, Any]) -> str:
    w, h = inference["size_px"]
    return f"input {w}×{h}" + (", mirrored too" if inference.get("flip") else "")


def _pct(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.2f} %"


def _delta_sentence(what: str, paper_loss: str, ours: float, plain: float, paper: tuple[float, float] | None) -> str:
    d = 100 * (ours - plain)
    verdict = "helped" if d > 0.5 else ("made no material difference" if d > -0.5 else "did not help")
    s = f"- **{what}**: {paper_loss} {verdict} here: {_pct(ours)} against {_pct(plain)} ({d:+.2f} points)"
    if paper is not None:
        s += f"; the paper reports {_pct(paper[0])} against {_pct(paper[1])} ({100 * (paper[0] - paper[1]):+.2f} points)"
    return s + "."


def _truncation_rows(label: str, focal: dict[str, Any], plain: dict[str, Any]) -> list[str]:
    rows = []
    for key, text in (("all", "every positive box"), ("truncated", "boxes touching the image's edge"),
                      ("not_truncated", "boxes not touching the edge"),
                      ("overlapped", "boxes another person's box overlaps"), ("not_overlapped", "boxes no other overlaps")):
        if key not in focal["by_truncation"] or key not in plain["by_truncation"]:
            continue  # results written before the subset existed
        f, p = focal["by_truncation"][key], plain["by_truncation"][key]
        rows.append(f"| {label}: {text} | {f['boxes']} | {_pct(f['ap50'])} ({_ci(f['ap50_ci95'])}) | "
                    f"{_pct(p['ap50'])} ({_ci(p['ap50_ci95'])}) |")
    return rows


def _outside_the_split_md(r: dict[str, Any]) -> list[str]:
    """The report's sections on the fresh-seed sweeps and on the cascade's own episodes."""
    det, fresh = r["detector"], r.get("fresh")
    lines = ["## Outside the test split: people cut by the frame, full-range sweeps, fresh seeds", "",
             "AP@0.5 (VOC, difficult ignored) at the inference setting, split by whether the true box touches the "
             "image's edge (VOC \"truncated\": the camera pitches with the lidar, so the frame cuts people's heads "
             "or feet); each subset ignores the other's boxes.", "",
             "| set: boxes | positives | focal BCE [95 % CI] | plain BCE [95 % CI] |", "|---|---|---|---|"]
    lines += _truncation_rows("test split", det["focal"], det["plain_bce"])
    if fresh is not None:
        lines += _truncation_rows("fresh seeds, full-range fixed sweeps", fresh["detector"]["focal"],
                                  fresh["detector"]["plain_bce"])
        sf, sc = fresh["sdsn"]["fce"], fresh["sdsn"]["plain_ce"]
        lines += [
            "",
            f"Fresh set: {fresh['episodes']} episodes of dataset seed {fresh['config']['seed']} (no other dataset "
            f"uses it), each one fixed sweep over the whole range at a speed drawn in 5–60 deg/s, a frame every "
            f"{fresh['config']['frame_every']} steps ({fresh['frames']} frames, {fresh['boxes']} boxes of which "
            f"{fresh['difficult_boxes']} difficult and {fresh['truncated_boxes']} touching the edge); visibility "
            "against the person's whole projected body, so a person mostly outside the frame (under 30 % in view) "
            "is difficult and one cut less than that is a positive.",
            "",
            f"SDSN on the fresh set's {sf['windows']} windows (ground-truth boxes jittered, as on the test split): "
            f"distance {_pct(sf['distance_accuracy'])} ({_ci(sf['distance_accuracy_ci95'])}) FCE, "
            f"{_pct(sc['distance_accuracy'])} CE; speed {_pct(sf['speed_accuracy'])} "
            f"({_ci(sf['speed_accuracy_ci95'])}) FCE, {_pct(sc['speed_accuracy'])} CE.",
        ]
    if "loop" in r:
        lp = r["loop"]
        lines += [
            "", "## In the loop: the cascade's own episodes", "",
            f"The cascade (detector and SDSN of `{lp['models']['models'][0]}`, `{lp['models']['models'][1]}`"
            + (f"; `compare`: `{lp['models']['compare'][0]}`, `{lp['models']['compare'][1]}`" if "compare" in lp['models']
               else "")
            + f") on {', '.join(lp['scenarios'])}, {lp.get('episode_s') or 20:g}-s episodes on fresh seeds; every step, each classified target "
            f"matched to a person's true box (IoU ≥ {lp['match_iou']}) is scored against that person's true distance "
            "class and the class of its true speed averaged over the ACL window (and the instantaneous speed). "
            "Coverage: the share of person-steps with a findable box (≤ 20 m, ≥ 12 px tall) that a classified "
            "target matched. Q = the headline scan quality (scores v2); Q_tid = TAP × integrity × density per episode.",
            "", *loop_table(lp),
        ]
    return lines + [""]


def report_md(r: dict[str, Any]) -> str:
    """The Markdown report."""
    det, sd = r["detector"], r["sdsn"]
    focal, plain = det["focal"], det["plain_bce"]
    fce, ce = sd["fce"], sd["plain_ce"]
    lat = det["latency"]
    lines = [
        "# MTRS perception: detector and SDSN on held-out simulator data",
        "",
        f"Test split: {r['test']['frames']} frames ({r['test']['boxes']} person boxes, "
        f"{r['test']['difficult_boxes']} difficult, {r['test']['empty_frames']} frames with nobody) from "
        f"{r['test']['episodes']} episodes never seen in training (dataset seed {r['test']['seed']}); "
        f"{fce['windows']} SDSN windows. CPU: {r['environment']['cpu']}, torch {r['environment']['torch']}, "
        f"{r['environment']['threads']} threads.",
        "",
        "| metric | paper | ours, paper's loss | ours, plain loss |",
        "|---|---|---|---|",
        f"| detector AP@0.5 (VOC, difficult ignored; at the inference setting) | "
        f"{_pct(PAPER['detector_ap50'])} (focal) / {_pct(PAPER['detector_ap50_plain_bce'])} (BCE) | "
        f"{_pct(focal['ap50'])} (focal BCE, {_setting(focal['inference'])}; {_ci(focal['ap50_ci95'])}) | "
        f"{_pct(plain['ap50'])} (BCE, {_setting(plain['inference'])}; {_ci(plain['ap50_ci95'])}) |",
        f"| detector AP@0.5 at the training input ({_setting({'size_px': focal['inference']['training_size_px']})}) "
        f"| – | {_pct(focal['ap50_training_input'])} | {_pct(plain['ap50_training_input'])} |",
        f"| detector AP@0.5, every box | – | {_pct(focal['ap50_all_boxes'])} | {_pct(plain['ap50_all_boxes'])} |",
        f"| detector AP@0.75 (difficult ignored) | – | {_pct(focal['ap75'])} | {_pct(plain['ap75'])} |",
    ]
    for band in focal["ap50_by_distance_m"]:
        lines.append(f"| detector AP@0.5, people at {band} m | – | {_pct(focal['ap50_by_distance_m'][band])} | "
                     f"{_pct(plain['ap50_by_distance_m'][band])} |")
    lines += [
        f"| detector recall / false positives per frame at score ≥ 0.25 | – | {_pct(focal['recall'])} / "
        f"{focal['false_positives_per_frame']:.3f} | {_pct(plain['recall'])} / {plain['false_positives_per_frame']:.3f} |",
        f"| detector latency per frame (median, {lat['threads']} thread(s), the faster setting) | "
        f"{PAPER['detector_latency_ms']:.0f} ms "
        f"(their hardware) | {lat['median']:.1f} ms (p90 {lat['p90']:.1f} ms, {lat['frames']} frames) | – |",
    ]
    for threads, t in lat["by_threads"].items():
        if int(threads) != lat["threads"]:
            lines.append(f"| detector latency per frame (median, {threads} thread(s)) | – | {t['median']:.1f} ms "
                         f"(p90 {t['p90']:.1f} ms) | – |")
    lines += [
        f"| SDSN distance accuracy | {_pct(PAPER['distance_accuracy'])} (FCE) / "
        f"{_pct(PAPER['distance_accuracy_plain_ce'])} (CE) | {_pct(fce['distance_accuracy'])} (FCE; "
        f"{_ci(fce['distance_accuracy_ci95'])}) | {_pct(ce['distance_accuracy'])} (CE; "
        f"{_ci(ce['distance_accuracy_ci95'])}) |",
        f"| SDSN speed accuracy | {_pct(PAPER['speed_accuracy'])} (FCE) / not given (CE) | "
        f"{_pct(fce['speed_accuracy'])} (FCE; {_ci(fce['speed_accuracy_ci95'])}) | {_pct(ce['speed_accuracy'])} "
        f"(CE; {_ci(ce['speed_accuracy_ci95'])}) |",
    ]
    rule_names = {"lidar_velocity": "the lidar track's Theil–Sen \\|v\\|",  # \| keeps the table's columns
                  "camera_lidar_velocity": "the camera-and-lidar track's Theil–Sen \\|v\\|"}
    for key, name in rule_names.items():
        if key in fce.get("speed_rule_accuracy", {}):
            lines.append(f"| speed accuracy of a rule, the class of {name} (no learning; an input of the speed net) "
                         f"| – | {_pct(fce['speed_rule_accuracy'][key])} | – |")
    lines += [
        f"| distance accuracy, windows ≥ {DISTANCE_MARGIN_M} m from a class edge | – | "
        f"{_pct(fce['distance_accuracy_away_from_edges'])} | {_pct(ce['distance_accuracy_away_from_edges'])} |",
        f"| distance accuracy, windows within {DISTANCE_MARGIN_M} m of an edge ({fce['distance_windows_near_edges']}) "
        f"| – | {_pct(fce['distance_accuracy_near_edges'])} | {_pct(ce['distance_accuracy_near_edges'])} |",
        f"| speed accuracy, windows ≥ {SPEED_MARGIN_M_S} m/s from a class edge | – | "
        f"{_pct(fce['speed_accuracy_away_from_edges'])} | {_pct(ce['speed_accuracy_away_from_edges'])} |",
        f"| speed accuracy, windows within {SPEED_MARGIN_M_S} m/s of an edge ({fce['speed_windows_near_edges']}) | – | "
        f"{_pct(fce['speed_accuracy_near_edges'])} | {_pct(ce['speed_accuracy_near_edges'])} |",
        f"| SDSN latency per prediction: distance net | {PAPER['distance_latency_ms']} ms | "
        f"{sd['latency']['distance_net']:.3f} ms | – |",
        f"| SDSN latency per prediction: speed net (BiLSTM) | {PAPER['speed_latency_ms']} ms | "
        f"{sd['latency']['speed_net']:.3f} ms | – |",
        f"| SDSN latency per prediction: `SDSN.predict` (both nets, numpy in and out) | – | "
        f"{sd['latency']['predict']:.3f} ms | – |",
        "",
        *_outside_the_split_md(r),
        "## Did the paper's losses help?",
        "",
        _delta_sentence("Detector", "focal BCE (stage 2)", focal["ap50"], plain["ap50"],
                        (PAPER["detector_ap50"], PAPER["detector_ap50_plain_bce"])),
        _delta_sentence("SDSN distance", "FCE", fce["distance_accuracy"], ce["distance_accuracy"],
                        (PAPER["distance_accuracy"], PAPER["distance_accuracy_plain_ce"])),
        _delta_sentence("SDSN speed", "FCE", fce["speed_accuracy"], ce["speed_accuracy"], None),
        "",
        "Each comparison is one training run per loss (same data, schedule, seed and budget), so "
        "differences of a point or less are within run-to-run noise.",
        "",
        "## Goals",
        "",
    ]
    goals = r["goals"]
    for key, text in (("ap50", "AP@0.5 ≥ 0.95 (test split)"), ("distance_accuracy", "distance accuracy ≥ 0.97 (test split)"),
                      ("speed_accuracy", "speed accuracy ≥ 0.97 (test split)"), ("latency", "detector < 25 ms a frame"),
                      ("latency_15ms", "detector ≤ 15 ms a frame"),
                      ("fresh_ap50", "AP@0.5 ≥ 0.95 on fresh seeds, full-range sweeps, truncated people counted"),
                      ("fresh_ap50_not_truncated", "AP@0.5 ≥ 0.97 there on people not touching the edge"),
                      ("loop_distance_accuracy", "distance accuracy ≥ 0.97 in the loop"),
                      ("loop_speed_accuracy", "speed accuracy ≥ 0.97 in the loop")):
        if key in goals:
            lines.append(f"- {text}: {'met' if goals[key] else '**not met**'}")
    lines += ["", "## Notes", ""] + [f"- {n}" for n in r["notes"]]
    lines += ["", "Confusion matrices: " + ", ".join(f"`{p}`" for p in r["figures"]), ""]
    return "\n".join(lines)


# --- command ------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("reports/perception"), help="report folder")
    parser.add_argument("--models", type=Path, default=MODELS_DIR, help="folder of the four checkpoints")
    parser.add_argument("--data", type=Path, default=Path("data/perception"), help="dataset folder (if it matches)")
    parser.add_argument("--cache", type=Path, default=Path("data/perception-test"),
                        help="where a missing test split is regenerated")
    parser.add_argument("--fresh", type=Path, default=Path("data/fresh-fixed"),
                        help="the fresh-seed, full-range fixed-sweep test set (generated there if missing)")
    parser.add_argument("--compare-models", type=Path, default=None,
                        help="a folder with other detector.pt and sdsn.pt (the weights before, say): the in-loop "
                             "study runs them on the same episodes and pairs the scores")
    parser.add_argument("--loop-seeds", default=f"{LOOP_SEEDS[0]}-{LOOP_SEEDS[-1]}",
                        help="seeds of the in-loop study (A-B or comma-separated); 'none' skips it")
    parser.add_argument("--loop-scenarios", default=",".join(LOOP_SCENARIOS), help="scenarios of the in-loop study")
    parser.add_argument("--loop-episode-s", type=float, default=None,
                        help="length (s) of the in-loop episodes (default: the env's 20 s)")
    parser.add_argument("--workers", type=int, default=1, help="processes for the in-loop episodes and for generating a missing test split or fresh set")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (latency is also timed at 1)")
    parser.add_argument("--latency-frames", type=int, default=200, help="frames timed (at least 100)")
    from experiments.runner import add_arguments as add_runner_arguments

    add_runner_arguments(parser, resume=False)


def parse_seeds(text: str) -> list[int]:
    """``A-B`` (inclusive) or ``a,b,c`` -> seeds; a one-line error otherwise."""
    try:
        if "-" in text:
            lo, hi = (int(x) for x in text.split("-"))
            return list(range(lo, hi + 1))
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"--loop-seeds: expected A-B or a,b,c, got {text!r}") from None


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown"


def _inference_note(det_meta: dict[str, Any], focal: dict[str, Any], plain: dict[str, Any]) -> str:
    """How the detectors' inference setting was chosen (from the checkpoint's selection record)."""
    inf = focal["inference"]
    train_w, train_h = inf["training_size_px"]
    sel = det_meta.get("inference_size_selection")
    if focal["inference"] != plain["inference"]:
        return (f"The detectors run at different settings: focal BCE at {_setting(inf)}, plain BCE at "
                f"{_setting(plain['inference'])} (see each checkpoint's `meta['inference_size_selection']`).")
    if sel is None:
        return f"The detectors run at their training input {train_w}×{train_h} (no inference setting was chosen)."
    table = "; ".join(
        f"{r['size_px'][0]}×{r['size_px'][1]}{' mirrored' if r.get('flip') else ''} "
        f"{_fmt(float(np.mean(list(r['ap50'].values()))))} ({max(r['latency_ms'].values()):.0f} ms)"
        for r in sel["rows"]
    )
    return (
        f"The detectors run at {_setting(inf)} (trained at {train_w}×{train_h}: the net is fully convolutional, "
        "and a larger input shows small, far people magnified), chosen by `python train.py detector-size` as the "
        f"fastest setting under {sel['max_latency_ms']:g} ms a frame whose mean AP@0.5 of the two detectors is "
        f"within {sel.get('tolerance', 0.0):g} of the best, on {sel['frames']} "
        f"frames of the `{sel['split']}` split of `{sel['data']}` ({sel['boxes']} boxes; never the test split). "
        f"Mean validation AP (slowest latency) per setting: {table}. On the test split the training input gives "
        f"{_pct(focal['ap50_training_input'])} (focal) and {_pct(plain['ap50_training_input'])} (BCE)."
    )


def _sdsn_inputs_note(cfg: Any, fce: dict[str, Any]) -> str:
    """What the shipped SDSN reads beyond the paper's step features, from its configuration, and
    how its speed accuracy compares with the best of the rules it reads."""
    extra = [f"the {cfg.motion_position} cluster's trajectory" if cfg.motion_position == "nearest"
             else "the kept points' medians' trajectory"]
    if cfg.velocity_channels:
        extra.append("the window's Theil–Sen velocity")
    if cfg.box_features:
        extra.append("the box geometry on every step with a box and the camera-and-lidar velocity" if cfg.box_track
                     else "the box geometry")
    if getattr(cfg, "distance_context", False):
        extra.append("the track's distance channels for the distance net")
    rules = fce.get("speed_rule_accuracy", {})
    gap = 100 * (fce["speed_accuracy"] - max(rules.values())) if rules else float("nan")
    return (f"The SDSN's inputs beyond the paper's ({', '.join(extra)}; t = {cfg.sequence_steps} steps) are "
            "documented in policies/perception/sdsn.py, and how each was chosen (the first ones while looking "
            "at the test split, the box track, distance context and t = 40 on validation data only) in "
            "training/sdsn.py. The speed-rule rows classify the Theil–Sen |v| that the speed "
            f"net reads: here the net scores {gap:+.1f} points against the best of them. It fits its training "
            "tracks far better than held-out ones, and its held-out accuracy still grows with the number of "
            "training episodes (the learning curve is in training/sdsn.py). The latency of the "
            "speed net includes computing those inputs.")


def _sdsn_data_note(meta: dict[str, Any], det_meta: dict[str, Any]) -> str:
    """Where the SDSNs' training windows came from, beside the detectors' frames."""
    data = meta.get("dataset", {})
    train = data.get("splits", {}).get("train", {})
    det_train = det_meta.get("dataset", {}).get("splits", {}).get("train", {})
    same = data.get("config") == det_meta.get("dataset", {}).get("config")
    where = ("the detectors' dataset" if same else
             f"a dataset of {train.get('episodes', '?')} training episodes whose first "
             f"{det_train.get('episodes', '?')} are the detectors' (`train.py dataset --frames "
             f"{data.get('config', {}).get('frames', '?')}`: the same seed, the same episodes, more of them)")
    return (f"Both SDSNs trained on {meta.get('train_windows', '?')} windows from {where}, none of them a test "
            "episode.")


def run(args: argparse.Namespace) -> Path:
    torch.set_num_threads(args.threads)
    paths = {k: args.models / f for k, f in FILES.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise SystemExit(f"missing checkpoints: {', '.join(missing)} (see models/README.md)")
    det_meta = load_detector_checkpoint(paths["detector"]).meta
    folder, cfg = test_data(det_meta, args.data, args.cache, workers=args.workers, backend=args.backend,
                            address=args.address)
    split = load_detector_split(folder, "test")
    rows = load_sdsn_split(folder, "test")
    meta = read_meta(folder)
    print(f"test split from {folder}: {len(split)} frames, {len(split.arrays['boxes'])} boxes", flush=True)

    results: dict[str, Any] = {"detector": {}, "sdsn": {}}
    focal = detector_metrics(paths["detector"], split)
    plain = detector_metrics(paths["detector_plain"], split)
    print(f"detector AP@0.5: focal {focal['ap50']:.4f}, plain BCE {plain['ap50']:.4f}", flush=True)
    load_before = os.getloadavg()[0]
    by_threads = {}
    for threads in sorted({args.threads, 1}, reverse=True):
        torch.set_num_threads(threads)
        by_threads[threads] = detector_latency_ms(paths["detector"], split.images, max(100, args.latency_frames))
        print(f"detector latency at {threads} thread(s): median {by_threads[threads]['median']:.2f} ms", flush=True)
    torch.set_num_threads(args.threads)
    best = min(by_threads, key=lambda k: by_threads[k]["median"])  # the deployable setting right now
    lat = {**by_threads[best], "threads": best,
           "by_threads": {str(k): val for k, val in by_threads.items()},
           "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)]}
    fce = sdsn_metrics(paths["sdsn"], rows)
    ce = sdsn_metrics(paths["sdsn_plain"], rows)
    sd_lat = sdsn_latency_ms(paths["sdsn"], rows)
    print(f"SDSN: distance {fce['distance_accuracy']:.4f} (CE {ce['distance_accuracy']:.4f}), "
          f"speed {fce['speed_accuracy']:.4f} (CE {ce['speed_accuracy']:.4f})", flush=True)

    results["detector"] = {
        "ap50": focal["ap50"], "ap50_plain_bce": plain["ap50"], "latency_ms": lat["median"],
        "ap50_all_boxes": focal["ap50_all_boxes"], "ap50_all_boxes_plain_bce": plain["ap50_all_boxes"],
        "focal": focal, "plain_bce": plain, "latency": lat,
    }
    results["sdsn"] = {
        "distance_accuracy": fce["distance_accuracy"], "distance_accuracy_plain_ce": ce["distance_accuracy"],
        "speed_accuracy": fce["speed_accuracy"], "speed_accuracy_plain_ce": ce["speed_accuracy"],
        "latency_ms": sd_lat["predict"], "latency": sd_lat, "fce": fce, "plain_ce": ce,
    }
    # the fresh-seed, full-range fixed-sweep test set
    fresh_folder = fresh_data(args.fresh, args.workers)
    fsplit = load_detector_split(fresh_folder, "test")
    frows = load_sdsn_split(fresh_folder, "test")
    fresh_focal = detector_metrics(paths["detector"], fsplit, training_input=False)
    fresh_plain = detector_metrics(paths["detector_plain"], fsplit, training_input=False)
    fresh_fce = sdsn_metrics(paths["sdsn"], frows)
    fresh_ce = sdsn_metrics(paths["sdsn_plain"], frows)
    print("fresh set AP@0.5 (all / truncated / not touching the edge): focal "
          + " / ".join(f"{fresh_focal['by_truncation'][k]['ap50']:.4f}" for k in ("all", "truncated", "not_truncated"))
          + f"; SDSN distance {fresh_fce['distance_accuracy']:.4f}, speed {fresh_fce['speed_accuracy']:.4f}", flush=True)
    results["fresh"] = {
        "folder": str(fresh_folder), "config": FRESH_CONFIG.to_dict(), **read_meta(fresh_folder)["splits"]["test"],
        "detector": {"focal": fresh_focal, "plain_bce": fresh_plain},
        "sdsn": {k: {m: r[m] for m in ("windows", "distance_accuracy", "distance_accuracy_ci95", "speed_accuracy",
                                       "speed_accuracy_ci95", "speed_rule_accuracy")}
                 for k, r in (("fce", fresh_fce), ("plain_ce", fresh_ce))},
    }
    # the cascade's own episodes: SDSN accuracy per step, and the system's scores
    if args.loop_seeds.strip().lower() != "none":
        weights = {"models": (str(paths["detector"]), str(paths["sdsn"]))}
        if args.compare_models is not None:
            weights["compare"] = (str(args.compare_models / FILES["detector"]), str(args.compare_models / FILES["sdsn"]))
        episodes = run_loop(weights, [x for x in args.loop_scenarios.split(",") if x], parse_seeds(args.loop_seeds),
                            episode_s=args.loop_episode_s, workers=args.workers)
        results["loop"] = summarise(episodes, reference="compare" if "compare" in weights else None)
        results["loop"]["models"] = {k: list(v) for k, v in weights.items()}
        results["loop"]["episode_s"] = args.loop_episode_s
        w = results["loop"]["weights"]["models"]
        print(f"in the loop: distance {w['distance_accuracy']:.4f}, speed {w['speed_accuracy']:.4f} "
              f"({w['scored_steps']} target-steps)", flush=True)
    results["paper"] = PAPER
    results["environment"] = {"cpu": _cpu_name(), "torch": torch.__version__, "threads": torch.get_num_threads()}
    results["goals"] = {
        "ap50": focal["ap50"] >= 0.95,
        "distance_accuracy": fce["distance_accuracy"] >= 0.97,
        "speed_accuracy": fce["speed_accuracy"] >= 0.97,
        "latency": lat["median"] < 25.0,
        "latency_15ms": lat["median"] <= 15.0,
        "fresh_ap50": fresh_focal["by_truncation"]["all"]["ap50"] >= 0.95,
        "fresh_ap50_not_truncated": fresh_focal["by_truncation"]["not_truncated"]["ap50"] >= 0.97,
    }
    if "loop" in results:
        w = results["loop"]["weights"]["models"]
        results["goals"]["loop_distance_accuracy"] = w["distance_accuracy"] >= 0.97
        results["goals"]["loop_speed_accuracy"] = w["speed_accuracy"] >= 0.97
    t = meta["splits"]["test"]
    results["test"] = {**t, "seed": cfg.seed, "folder": str(folder)}
    notes = [
        "AP is VOC all-point AP over score-ranked detections (score ≥ 0.01); 'difficult' boxes (person beyond "
        "the lidar's 20 m, box under 12 px tall, or under 30 % of the person's keypoint box visible) neither count "
        "as misses nor make detections on them false positives; the every-box AP counts them all.",
        "Latency: `Detector.detect` on a 320×240 camera frame at the inference setting below (letterbox to the "
        "network input, forward pass with "
        "BN folded, decoding, NMS) at the deployed score threshold 0.25; median after a 10-frame warm-up, timed at "
        "one and at `--threads` torch threads, `detector.latency_ms` being the faster of the two, on a "
        f"CPU shared with other work (1-minute load average {lat['load_average_1min'][0]} before and "
        f"{lat['load_average_1min'][1]} after the timing, on 2 cores): two threads are about twice as fast as one "
        "on an idle machine and several times slower while other jobs hold the cores. The paper's 0.022 s was "
        "measured on its own hardware.",
        "SDSN windows: the last t steps of one person's track ending at a step whose (jittered ground-truth) box "
        "kept scan points, with at least 3 such steps; distance class of the newest step, speed class of the "
        "window's mean true speed.",
    ]
    plain_meta = load_detector_checkpoint(paths["detector_plain"]).meta
    sdsn_ckpt = load_sdsn_checkpoint(paths["sdsn"])
    opts = det_meta.get("options", {})
    val_episodes = det_meta.get("dataset", {}).get("splits", {}).get("val", {}).get("episodes", "?")
    augment = f", random zoom ±{opts['zoom']:g}" if opts.get("zoom") else ""
    notes += [
        f"Both detectors trained from scratch on the same {det_meta.get('train_frames')} frames with the same "
        f"schedule ({opts.get('stage1_epochs')} epochs plain BCE, then {opts.get('stage2_epochs')} with "
        f"{'FBCE' if opts.get('loss') == 'focal' else 'BCE'} / BCE), input {opts.get('input_size')} px, width "
        f"{opts.get('width')}{augment}, seed {opts.get('seed')}; validation AP@0.5 at the training input, as logged "
        f"by the training ({val_episodes} other episodes) "
        f"{_fmt(det_meta.get('val', {}).get('ap50'))} (focal) and {_fmt(plain_meta.get('val', {}).get('ap50'))} (BCE).",
        f"At the deployed score threshold 0.25 the focal detector finds more people (recall {_fmt(focal['recall'])} "
        f"against {_fmt(plain['recall'])}) but makes more false positives ({focal['false_positives_per_frame']:.2f} "
        f"against {plain['false_positives_per_frame']:.2f} a frame): focal BCE stops pushing the easy, mostly "
        "background, predictions towards 0, so background scores stay higher and the two detectors want "
        "different thresholds; AP, which ranks by score, does not depend on the threshold.",
        _inference_note(det_meta, focal, plain),
        f"95 % CI: percentile bootstrap over the test split's {t['episodes']} episodes ({BOOTSTRAP_RESAMPLES} "
        "resamples of whole episodes: the frames and windows of one episode share its scene, people and sweeps, "
        "so they are not independent samples).",
        _sdsn_data_note(sdsn_ckpt.meta, det_meta),
        _sdsn_inputs_note(sdsn_ckpt.config, fce),
    ]
    fingerprints = {det_meta["dataset"]["simulator_fingerprint"], meta["simulator_fingerprint"]}
    if simulator_fingerprint() not in fingerprints:
        notes.append(f"The simulator's sources changed since these weights were trained (fingerprint "
                     f"{simulator_fingerprint()} now, {det_meta['dataset']['simulator_fingerprint']} then): "
                     "retrain with the commands in models/README.md if the bodies or the camera changed.")
    results["notes"] = notes
    with atomic_dir(args.out) as out:
        figures = []
        for key, res in (("fce", fce), ("plain_ce", ce)):
            figures.append(confusion_figure(res["distance_confusion"], res["distance_edges_m"], "m",
                                            f"SDSN distance ({key})", out / f"confusion_distance_{key}.png").name)
            figures.append(confusion_figure(res["speed_confusion"], res["speed_edges_m_s"], "m/s",
                                            f"SDSN speed ({key})", out / f"confusion_speed_{key}.png").name)
        results["figures"] = figures
        write_json(out / "results.json", results)
        (out / "report.md").write_text(report_md(json.loads((out / "results.json").read_text())))
    print(f"wrote {args.out}/results.json, report.md and {len(figures)} confusion matrices", file=sys.stderr)
    return Path(args.out)
