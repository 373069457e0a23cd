"""The detector's input size at inference, chosen on validation data.

    python train.py dataset --out data/perception-val200 --frames 40000 --splits val --workers 2
    python train.py detector-size models/detector.pt models/detector_plain_bce.pt \\
        --data data/perception-val200 --split val --widths 320 352 384 416 448

YOLOv3-tiny is fully convolutional: trained on square ``S × S`` letterboxed frames (320 px,
with a random zoom of ±25 %), it runs just as well on a larger input, which shows it the camera
frame magnified. A person 15–20 m away is about 7 px wide in the 320×240 frame, under half a
cell of the fine (stride 16) head; magnified 1.2× (a 384×288 input) it covers more of one. The
input need not be square either: a rectangle of the frame's aspect (4:3) wastes no compute on
letterbox padding. Test-time
mirroring (:class:`Detector`'s ``flip``: the frame and its mirror image in one batch, their
candidates pooled before NMS) is the other candidate setting.

For each candidate width ``W`` (``--widths``; the height is the frame's aspect rounded up to a
multiple of 32, :func:`rect_size`), with and without ``flip`` (``--flip``), this measures, for
every checkpoint given, AP@0.5 (VOC, difficult boxes ignored) on the split, and the median latency of :meth:`Detector.detect` per
frame at the deployed score threshold. Among the settings whose slowest latency stays under
``--max-latency-ms`` it takes the fastest whose AP, averaged over the checkpoints, is within
``--tolerance`` (half a point by default) of the best (one setting for all, so that a loss
ablation compares detectors run alike), and writes into each checkpoint
``meta["inference_size_px"] = [W, H]``, ``meta["inference_flip"]`` and
``meta["inference_size_selection"]`` (the table, the data and the command); the weights are left
as they are (the file is rewritten atomically). Why the tolerance: the policies run the
detector on every camera frame of every camera-driven episode (10 frames a second), so a
setting that buys a fraction of a point of validation AP, inside the split's noise, for 1.7× the
time (mirroring does) is not worth it.
``--dry-run`` prints the table and writes nothing.

:func:`policies.perception.load_detector` and
:func:`~policies.perception.pretrained.detector_from_checkpoint` run a detector at its
checkpoint's ``inference_size_px`` and ``inference_flip`` (the training square, unmirrored,
when there are none).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from lidar_pitch_device import validate as v
from policies.perception.checkpoint import load_detector_checkpoint, update_meta
from policies.perception.detect import Detector, input_shape
from training.common.metrics import average_precision
from training.common.timing import time_calls
from training.datasets import DetectorSplit, load_detector_split
from training.detector import AP_SCORE_THRESHOLD

#: The issue's latency budget per frame (ms).
DEFAULT_MAX_LATENCY_MS = 25.0
DEFAULT_WIDTHS = (320, 352, 384, 416, 448, 480)
#: Mean validation AP within this of the best counts as equal (the faster setting is taken).
DEFAULT_TOLERANCE = 0.005


def rect_size(width_px: int, image_hw: tuple[int, int]) -> tuple[int, int]:
    """``(W, H)``: ``width_px`` and the image's aspect's height, rounded up to a multiple of 32."""
    w = input_shape(width_px)[0]
    h, iw = image_hw
    v.require(h >= 1 and iw >= 1, "image_hw", f"must be positive, got {image_hw!r}")
    return w, max(32, 32 * math.ceil(w * h / iw / 32 - 1e-9))


def latency_ms(detector: Detector, images: np.ndarray, frames: int = 100, warmup: int = 10) -> dict[str, float]:
    """Wall time of ``detector.detect`` per frame (ms), cycling through ``images`` after
    ``warmup`` frames: ``{"median", "p90", "calls"}``."""
    v.require(len(images) >= 1, "images", "needs at least one image")
    return time_calls(lambda i: detector.detect(images[i % len(images)]), frames, warmup)


def measure(
    checkpoints: Sequence[Path],
    split: DetectorSplit,
    sizes: Sequence[tuple[int, int]],
    flips: Sequence[bool] = (False, True),
    latency_frames: int = 100,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """One row per (size, flip): ``{"size_px": [W, H], "flip": bool, "ap50": {name: AP},
    "latency_ms": {name: ms}}``, checkpoints named by their file names."""
    loaded = {Path(p).name: load_detector_checkpoint(p) for p in checkpoints}
    v.require(len(loaded) == len(checkpoints), "checkpoints", "file names must differ")
    rows = []
    settings = [(size, flip) for size in sizes for flip in flips]
    bar = tqdm(total=len(settings) * len(loaded) * len(split), desc="settings", disable=not progress, unit="frame")
    for size, flip in settings:
        row: dict[str, Any] = {"size_px": list(size), "flip": bool(flip), "ap50": {}, "latency_ms": {}}
        for name, ckpt in loaded.items():
            det = Detector(ckpt.model, score_threshold=AP_SCORE_THRESHOLD, input_size_px=size, flip=flip)
            dets = []
            for img in split.images:
                dets.append(det.detect(img))
                bar.update()
            row["ap50"][name] = average_precision(dets, split.boxes, 0.5, split.difficult)
            deployed = Detector(ckpt.model, input_size_px=size, flip=flip)
            row["latency_ms"][name] = latency_ms(deployed, split.images, latency_frames)["median"]
        bar.set_postfix_str(f"{size[0]}x{size[1]}{' flip' if flip else ''}: AP {_mean_ap(row):.3f}")
        rows.append(row)
    bar.close()
    return rows


def _mean_ap(row: dict[str, Any]) -> float:
    return float(np.mean(list(row["ap50"].values())))


def choose(rows: Sequence[dict[str, Any]], max_latency_ms: float, tolerance: float = DEFAULT_TOLERANCE) -> dict[str, Any]:
    """Among the rows whose slowest latency is under the budget, the fastest whose mean AP is
    within ``tolerance`` of the best of them."""
    v.non_negative(tolerance, "tolerance")
    ok = [r for r in rows if max(r["latency_ms"].values()) < max_latency_ms]
    v.require(bool(ok), "max_latency_ms", f"no setting runs under {max_latency_ms} ms a frame here")
    best = max(_mean_ap(r) for r in ok)
    near = [r for r in ok if _mean_ap(r) >= best - tolerance]
    return min(near, key=lambda r: (max(r["latency_ms"].values()), -_mean_ap(r)))


def table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table of :func:`measure`'s rows."""
    names = list(rows[0]["ap50"]) if rows else []
    head = "size      flip" + "".join(f"{'AP ' + n:>28}" for n in names) + "   mean AP   latency (ms, slowest)"
    lines = [head]
    for r in rows:
        w, h = r["size_px"]
        aps = "".join(f"{r['ap50'][n]:>28.4f}" for n in names)
        lines.append(f"{w:>3}x{h:<4}  {'yes' if r.get('flip') else 'no':<4}{aps}   {_mean_ap(r):.4f}    "
                     f"{max(r['latency_ms'].values()):.1f}")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``python train.py detector-size``."""
    parser.add_argument("checkpoints", type=Path, nargs="+", help="detector checkpoints to measure and update")
    parser.add_argument("--data", type=Path, default=Path("data/perception"), help="dataset folder")
    parser.add_argument("--split", default="val", choices=("train", "val"),
                        help="the split to choose on (never the test split)")
    parser.add_argument("--widths", type=int, nargs="+", default=list(DEFAULT_WIDTHS),
                        help="candidate input widths (px, multiples of 32)")
    parser.add_argument("--flip", choices=("both", "no", "yes"), default="both",
                        help="candidate test-time mirroring settings")
    parser.add_argument("--max-latency-ms", type=float, default=DEFAULT_MAX_LATENCY_MS,
                        help="a size must run faster than this a frame")
    parser.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                        help="mean AP within this of the best counts as equal: the fastest such setting is taken")
    parser.add_argument("--latency-frames", type=int, default=100, help="frames timed per size and checkpoint")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--dry-run", action="store_true", help="print the table, write nothing")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``python train.py detector-size``: measure, choose, and record the setting in the checkpoints."""
    torch.set_num_threads(args.threads)
    for p in args.checkpoints:
        if not p.is_file():
            raise SystemExit(f"detector-size: {p} does not exist")
    try:
        split = load_detector_split(args.data, args.split)
        sizes = [rect_size(w, split.images.shape[1:3]) for w in args.widths]
    except (OSError, ValueError) as err:
        raise SystemExit(f"detector-size: {err}") from err
    flips = {"both": (False, True), "no": (False,), "yes": (True,)}[args.flip]
    rows = measure(args.checkpoints, split, sizes, flips, args.latency_frames, progress=not args.no_progress)
    print(table(rows))
    try:
        best = choose(rows, args.max_latency_ms, args.tolerance)
    except ValueError as err:
        raise SystemExit(f"detector-size: {err}") from err
    size, flip = best["size_px"], best["flip"]
    print(f"chosen: {size[0]}x{size[1]}{', mirrored too' if flip else ''} (the fastest setting under "
          f"{args.max_latency_ms:g} ms a frame within {args.tolerance:g} of the best mean AP@0.5 on "
          f"{args.data}/{args.split})")
    if args.dry_run:
        return best
    data_meta = json.loads((Path(args.data) / "meta.json").read_text())
    selection = {
        "rows": rows,
        "data": str(args.data),
        "split": args.split,
        "frames": len(split),
        "boxes": int(sum(len(b) for b in split.boxes)),
        "dataset_config": data_meta.get("config"),
        "max_latency_ms": args.max_latency_ms,
        "tolerance": args.tolerance,
        "threads": args.threads,
        "command": " ".join(sys.argv),
    }
    for p in args.checkpoints:
        update_meta(p, {"inference_size_px": list(size), "inference_flip": bool(flip),
                        "inference_size_selection": selection})
        print(f"wrote inference_size_px {size[0]}x{size[1]}, inference_flip {bool(flip)} into {p}")
    return best
