"""``python train.py detector``: train YOLOv3-tiny on the simulator's frames, resumably.

    python train.py detector --data data/perception --seed 0 --loss focal   # runs/detector-focal-0
    python train.py detector --data data/perception --seed 0 --loss plain   # the ablation
    python train.py detector ... --resume                                   # continue a stopped run

## The two-stage schedule (paper §5.1.1), from scratch

The paper trains in two stages: first "the last two layers of the network are frozen and the
original loss function is used", then the layers are thawed and trained with the improved
(focal) loss. That is the transfer-learning recipe of keras-yolo3 (a backbone pretrained on
ImageNet/COCO is kept while the new heads settle, then everything is fine-tuned); its wording
"last two layers frozen" most likely describes keras-yolo3's ``freeze_body=2``, which freezes
everything *but* the last two layers (see :meth:`~policies.perception.yolo.YoloV3Tiny.freeze`).

We have no pretrained weights, and neither freezing makes sense from scratch: freezing the
backbone (``--stage1-freeze backbone``) trains two 1×1 convs on random features, and freezing
the two output convs (``--stage1-freeze output``, the literal reading) fixes a random read-out
that the backbone must learn around. So by default (``--stage1-freeze none``) stage 1 trains
every layer with the plain BCE (a warm-up: the objectness prior and a linear learning-rate ramp
over its first epoch keep the loss stable, which is what stage 1 was for), and stage 2 trains
every layer with FBCE (``τ = 2``) on a cosine-decaying learning rate. The ablation
(``--loss plain``) runs the same schedule with ``τ = 0`` in both stages. Both literal readings
stay available as options.

## Data and augmentation

Frames come from ``DATA/train/detector.npz`` (:mod:`training.datasets`), letterboxed
into the ``--input-size`` square exactly as :class:`~policies.perception.detect.Detector` does at
its training input (it may be deployed at another size: :mod:`training.detector_size`);
the anchors are k-means clusters of the training boxes (``--anchors kmeans``, the default) or
the colleague's person anchors (``--anchors default``). Each batch is mirrored left–right at
random (half the images) and, with ``--photometric`` (default on), given a random brightness
(gain 0.35–1.5, log-uniform: dark scenes included), contrast (0.7–1.3) and colour balance
(±10 % per channel); with ``--zoom J`` each image is also zoomed about its centre by a factor
drawn from ``[1 − J, 1 + J]`` and shifted within what keeps the frame over the canvas's centre,
its boxes with it (:func:`~training.common.loops.random_zoom`: people come out at sizes and
places the frames do not have, which the detector's few thousand boxes otherwise fix). Validation AP@0.5 (VOC, difficult boxes ignored) on ``DATA/val`` is logged
each epoch; the final weights are those of the last epoch (no selection on validation).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from lidar_pitch_device import validate as v
from policies.perception.checkpoint import export_checkpoint, load_detector_checkpoint, save_detector
from policies.perception.detect import PAD_VALUE, Detector, Letterbox, input_shape, letterbox
from policies.perception.yolo import FREEZE_PARTS, YoloConfig, YoloV3Tiny, kmeans_anchors, mean_best_iou
from training.common.loops import (
    DetectionDataset,
    StageConfig,
    _as_float_images,
    _batches,
    _cosine,
    _hflip,
    _optimizer,
    random_zoom,
)
from training.common.metrics import average_precision
from training.common.runs import (
    RunFolder,
    ScalarWriter,
    add_run_arguments,
    add_run_control_arguments,
    append_log,
    environment_info,
    epoch_seed,
    load_state,
    options_from_namespace,
    prepare_run,
    save_state,
    set_threads,
    truncate_log,
)
from training.datasets import DetectorSplit, load_detector_split, read_meta, simulator_fingerprint
from training.detector_loss import BOX_LOSSES, YoloLossConfig, yolo_loss

LOSSES: tuple[str, ...] = ("focal", "plain")
ANCHOR_CHOICES: tuple[str, ...] = ("kmeans", "default")

#: Score threshold of the detections AP is computed from (low: the whole precision–recall curve).
AP_SCORE_THRESHOLD = 0.01


@dataclass(frozen=True)
class DetectorOptions:
    """Options of ``python train.py detector`` (each is a ``--flag`` of the same name).

    :param data: dataset folder (``python train.py dataset``).
    :param runs: folder of the run folders.
    :param name: run name (default ``detector-<loss>``); the folder is ``runs/<name>-<seed>``.
    :param seed: seed of the weights' initialisation, the batches, flips and colour jitter.
    :param loss: ``focal`` (stage 2 with FBCE, ``τ = tau``) or ``plain`` (BCE in both stages).
    :param tau: focal coefficient ``τ`` of stage 2 with ``focal``.
    :param box_loss: the box terms, ``mse`` (the paper's) or ``giou``
        (:class:`~training.detector_loss.YoloLossConfig`).
    :param box_weight: weight of the ``giou`` term (``None``: ``λ_coord``).
    :param input_size: side of the square network input (a multiple of 32), or its width with
        ``input_height``.
    :param input_height: train on a ``input_size × input_height`` rectangle (e.g. 384 × 288, the
        deployed input: a 4:3 frame fills it without padding); ``None``: the square. The final
        checkpoint then runs at that rectangle (``meta["inference_size_px"]``).
    :param init: start from this detector checkpoint's weights and architecture (fine-tuning;
        ``width`` and ``anchors`` are then the checkpoint's, its anchors scaled by
        ``input_size`` over its training side, so that the outputs keep their meaning for a frame
        magnified by that factor).
    :param width: filter-count multiplier of the network.
    :param anchors: ``kmeans`` (from the training boxes) or ``default`` (person anchors).
    :param stage1_epochs: epochs of stage 1 (plain BCE).
    :param stage2_epochs: epochs of stage 2 (FBCE, or BCE for ``plain``).
    :param stage1_freeze: what stage 1 freezes: ``none`` (default, from scratch), ``output``
        (the two output convs) or ``backbone`` (all but them); see the module docstring.
    :param stage2_freeze: what stage 2 freezes (default ``none``; ``backbone`` fine-tunes only
        the two output convs of an ``init`` checkpoint, about a third of the cost a step).
    :param learning_rate: AdamW's learning rate of both stages.
    :param final_lr_fraction: stage 2 decays on a cosine to this fraction of it.
    :param batch_size: images per step.
    :param weight_decay: AdamW's decay of conv weights.
    :param max_frames: use only the first this many training frames (tiny runs, tests).
    :param photometric: random brightness, contrast and colour balance per image.
    :param hflip: random left–right mirroring.
    :param zoom: half-range of a random zoom about the centre with a shift, per image
        (:func:`~training.common.loops.random_zoom`; 0: none).
    :param threads: torch threads (the same count is needed for bit-identical weights).
    :param val_every: validation AP every this many epochs (and after the last).
    :param tensorboard: also write TensorBoard scalars.
    :param export: copy the final checkpoint here (e.g. ``models/detector.pt``).
    :param export_dtype: weights' precision in that copy (``float16`` halves the file; the run
        folder's ``model.pt`` keeps ``float32``).
    :param progress: tqdm bars.
    """

    data: str = "data/perception"
    runs: str = "runs"
    name: str | None = None
    seed: int = 0
    loss: str = "focal"
    tau: float = 2.0
    box_loss: str = "mse"
    box_weight: float | None = None
    input_size: int = 320
    input_height: int | None = None
    init: str | None = None
    width: float = 0.5
    anchors: str = "kmeans"
    stage1_epochs: int = 3
    stage2_epochs: int = 8
    stage1_freeze: str = "none"
    stage2_freeze: str = "none"
    learning_rate: float = 1e-3
    final_lr_fraction: float = 0.05
    batch_size: int = 16
    weight_decay: float = 5e-4
    max_frames: int | None = None
    photometric: bool = True
    hflip: bool = True
    zoom: float = 0.25
    threads: int = 2
    val_every: int = 3
    tensorboard: bool = False
    export: str | None = None
    export_dtype: str = "float16"
    progress: bool = True

    def __post_init__(self) -> None:
        v.one_of(self.loss, LOSSES, "loss")
        v.one_of(self.box_loss, BOX_LOSSES, "box_loss")
        if self.box_weight is not None:
            v.non_negative(self.box_weight, "box_weight")
        v.one_of(self.export_dtype, ("float16", "float32"), "export_dtype")
        v.require(isinstance(self.val_every, int) and self.val_every >= 1, "val_every", "must be a positive integer")
        v.one_of(self.anchors, ANCHOR_CHOICES, "anchors")
        v.one_of(self.stage1_freeze, FREEZE_PARTS, "stage1_freeze")
        v.one_of(self.stage2_freeze, FREEZE_PARTS, "stage2_freeze")
        v.non_negative(self.tau, "tau")
        for name in ("stage1_epochs", "stage2_epochs"):
            val = getattr(self, name)
            v.require(isinstance(val, int) and val >= 0, name, f"must be an integer >= 0, got {val!r}")
        v.require(self.stage1_epochs + self.stage2_epochs >= 1, "stage2_epochs", "needs at least one epoch in all")
        v.require(self.max_frames is None or self.max_frames >= 1, "max_frames", "must be >= 1")
        v.require(0.0 <= self.zoom < 1.0, "zoom", f"must lie in [0, 1), got {self.zoom!r}")
        v.require(self.input_height is None or (isinstance(self.input_height, int) and self.input_height >= 32
                                                and self.input_height % 32 == 0),
                  "input_height", f"must be a multiple of 32, got {self.input_height!r}")

    @property
    def input_shape(self) -> int | tuple[int, int]:
        """The training input: ``S`` or ``(W, H)``."""
        return self.input_size if self.input_height is None else (self.input_size, self.input_height)

    @property
    def run_name(self) -> str:
        """``name`` or ``detector-<loss>``."""
        return self.name or f"detector-{self.loss}"

    def stages(self) -> tuple[StageConfig, ...]:
        """The two stages (module docstring); a stage of 0 epochs is dropped."""
        tau2 = self.tau if self.loss == "focal" else 0.0
        s1 = StageConfig(self.stage1_epochs, self.learning_rate, 0.0, self.stage1_freeze)
        s2 = StageConfig(self.stage2_epochs, self.learning_rate, tau2, self.stage2_freeze, self.final_lr_fraction)
        return tuple(s for s in (s1, s2) if s.epochs > 0)

    def training_options(self) -> dict[str, Any]:
        """The options that decide the weights (what a resumed run must share)."""
        skip = {"runs", "tensorboard", "export", "export_dtype", "progress", "name", "val_every"}
        return {k: val for k, val in dataclasses.asdict(self).items() if k not in skip}


# --- data ---------------------------------------------------------------------------------------


def letterbox_batch(images: np.ndarray, size_px: int | tuple[int, int], chunk: int = 64
                    ) -> tuple[torch.Tensor, Letterbox]:
    """:func:`~policies.perception.detect.letterbox` of same-sized frames, in batches, as ``uint8``.

    Bit-identical to letterboxing each frame alone (one bilinear, antialiased resize per batch
    instead of per frame: about eight times faster); returns ``(N, 3, S, S)`` (``(N, 3, H, W)``
    for ``size_px = (W, H)``) and the shared :class:`~policies.perception.detect.Letterbox`.
    """
    v.require(images.ndim == 4 and images.shape[3] == 3 and images.dtype == np.uint8, "images",
              "must be uint8 (N, H, W, 3)")
    _, lb = letterbox(images[0], size_px)
    h, w = images.shape[1:3]
    nw, nh = max(1, round(w * lb.scale)), max(1, round(h * lb.scale))
    px, py = int(lb.pad_x_px), int(lb.pad_y_px)
    out_w, out_h = input_shape(size_px)
    out = torch.empty((len(images), 3, out_h, out_w), dtype=torch.uint8)
    for i in range(0, len(images), chunk):
        x = torch.from_numpy(np.ascontiguousarray(images[i : i + chunk])).permute(0, 3, 1, 2).float().div_(255.0)
        if (nh, nw) != (h, w):
            x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False, antialias=True).clamp_(0.0, 1.0)
        canvas = torch.full((len(x), 3, out_h, out_w), PAD_VALUE)
        canvas[:, :, py : py + nh, px : px + nw] = x
        out[i : i + chunk] = (canvas * 255.0).round().to(torch.uint8)
    return out, lb


def training_data(split: DetectorSplit, input_size: int | tuple[int, int], max_frames: int | None = None
                  ) -> DetectionDataset:
    """Letterboxed frames and their boxes (every box, difficult ones included) as a dataset."""
    n = len(split) if max_frames is None else min(len(split), max_frames)
    if n == 0:
        w, h = input_shape(input_size)
        return DetectionDataset(torch.zeros((0, 3, h, w), dtype=torch.uint8), [])
    images, lb = letterbox_batch(split.images[:n], input_size)
    boxes = [torch.from_numpy(np.concatenate([lb.to_net(b), np.zeros((len(b), 1), np.float32)], axis=1))
             for b in split.boxes[:n]]
    return DetectionDataset(images=images, boxes=boxes)


def data_anchors(data: DetectionDataset, seed: int) -> tuple[tuple[float, float], ...]:
    """Six k-means anchors (input px) of the training boxes (YOLOv2's ``1 − IoU`` distance)."""
    wh = torch.cat([b[:, 2:4] - b[:, 0:2] for b in data.boxes]).numpy()
    v.require(len(wh) >= 6, "data", f"needs at least 6 boxes for k-means anchors, got {len(wh)}")
    return kmeans_anchors(np.maximum(wh, 1.0), 6, seed=seed)


def photometric(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Random brightness (log-uniform 0.35–1.5), contrast (0.7–1.3) and colour gain (±10 %)."""
    b = x.shape[0]
    gain = torch.exp(torch.empty(b).uniform_(math.log(0.35), math.log(1.5), generator=gen))
    contrast = torch.empty(b).uniform_(0.7, 1.3, generator=gen)
    colour = torch.empty(b, 3).uniform_(0.9, 1.1, generator=gen)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * contrast[:, None, None, None] + mean
    return (x * gain[:, None, None, None] * colour[:, :, None, None]).clamp_(0.0, 1.0)


# --- evaluation ---------------------------------------------------------------------------------


def detections(detector: Detector, images: np.ndarray, progress: bool = False, desc: str = "detect") -> list[np.ndarray]:
    """``detector.detect`` on every image."""
    return [detector.detect(img) for img in tqdm(images, desc=desc, disable=not progress, leave=False)]


def split_ap(model: YoloV3Tiny, split: DetectorSplit, iou: float = 0.5,
             input_size_px: int | tuple[int, int] | None = None) -> dict[str, float]:
    """AP@``iou`` on a split (at ``input_size_px``, default the model's square): VOC (difficult
    ignored) and over every box."""
    det = Detector(model, score_threshold=AP_SCORE_THRESHOLD, input_size_px=input_size_px)
    dets = detections(det, split.images)
    return {
        "ap50": average_precision(dets, split.boxes, iou, split.difficult),
        "ap50_all_boxes": average_precision(dets, split.boxes, iou),
    }


# --- training -----------------------------------------------------------------------------------


def _epoch(
    model: YoloV3Tiny,
    opt: torch.optim.Optimizer,
    data: DetectionDataset,
    stage: StageConfig,
    opts: DetectorOptions,
    epoch_in_stage: int,
    seed: int,
    desc: str,
) -> tuple[dict[str, float], float, int]:
    """One epoch; returns the mean loss terms, the last learning rate and the steps taken."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    loss_cfg = YoloLossConfig(tau=stage.tau, box_loss=opts.box_loss, lambda_box=opts.box_weight)
    batches = _batches(len(data), opts.batch_size, gen)
    per_epoch = math.ceil(len(data) / opts.batch_size)
    total = stage.epochs * per_epoch
    model.train()
    sums: dict[str, float] = {}
    lr = stage.learning_rate
    for b, idx in enumerate(tqdm(batches, desc=desc, disable=not opts.progress, leave=False, file=sys.stderr)):
        step = epoch_in_stage * per_epoch + b
        if stage.final_lr_fraction < 1.0:
            lr = _cosine(stage.learning_rate, stage.final_lr_fraction, step, total)
        else:  # stage 1: a linear ramp over its first epoch, then constant
            lr = stage.learning_rate * min(1.0, 0.1 + 0.9 * step / max(per_epoch - 1, 1))
        for g in opt.param_groups:
            g["lr"] = lr
        x = _as_float_images(data.images[idx])
        boxes = [data.boxes[i] for i in idx.tolist()]
        if opts.hflip:
            x, boxes = _hflip(x, boxes, torch.rand(len(idx), generator=gen) < 0.5)
        x, boxes = random_zoom(x, boxes, gen, opts.zoom, PAD_VALUE)
        if opts.photometric:
            x = photometric(x, gen)
        terms = yolo_loss(model(x), boxes, model.config, loss_cfg, anchor_masks=model.anchor_masks,
                          strides=model.strides)
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 10.0)
        opt.step()
        for name, value in terms.as_floats().items():
            sums[name] = sums.get(name, 0.0) + value
    return {n: s / len(batches) for n, s in sums.items()}, lr, len(batches)


def _schedule(stages: tuple[StageConfig, ...]) -> list[tuple[int, int]]:
    return [(k, e) for k, s in enumerate(stages) for e in range(s.epochs)]


def train(opts: DetectorOptions, resume: bool = False, stop_after: int | None = None) -> RunFolder:
    """Train (or resume) a detector run; returns its folder (module docstring).

    :param opts: the options.
    :param resume: continue ``runs/<name>-<seed>`` from its ``state.pt``.
    :param stop_after: stop after this many epochs of this call (``state.pt`` is kept, no
        ``model.pt`` unless the schedule is done): a long run in chunks.
    """
    set_threads(opts.threads)
    meta = read_meta(opts.data)
    t_load = time.perf_counter()
    train_split = load_detector_split(opts.data, "train")
    val_split = load_detector_split(opts.data, "val")
    data = training_data(train_split, opts.input_shape, opts.max_frames)
    print(f"loaded {len(data)} training frames, {len(val_split)} validation frames "
          f"in {time.perf_counter() - t_load:.0f} s", flush=True)
    config = {
        "kind": "detector",
        "options": opts.training_options(),
        "dataset": {"path": str(opts.data), "config": meta["config"], "splits": meta["splits"],
                    "simulator_fingerprint": meta["simulator_fingerprint"]},
        "simulator_fingerprint_now": simulator_fingerprint(),
        "environment": environment_info(),
    }
    run = prepare_run(opts.runs, opts.run_name, opts.seed, config, resume)
    stages = opts.stages()
    schedule = _schedule(stages)
    if resume:
        state = load_state(run)
        model_cfg = YoloConfig.from_dict(state["model_config"])
        start, wall = int(state["next_epoch"]), float(state["seconds"])
        truncate_log(run, start)
    elif opts.init is not None:
        init = load_detector_checkpoint(opts.init)
        base = init.model.config
        factor = opts.input_size / base.input_size_px
        anchors = tuple((round(w * factor, 2), round(h * factor, 2)) for w, h in base.anchors)
        model_cfg = YoloConfig.from_dict({**base.to_dict(), "input_size_px": opts.input_size, "anchors_px": anchors})
        state, start, wall = {"model": {k: t.float() for k, t in init.model.state_dict().items()}}, 0, 0.0
    else:
        anchors = data_anchors(data, opts.seed) if opts.anchors == "kmeans" else None
        model_cfg = YoloConfig(input_size_px=opts.input_size, width=opts.width, anchors_px=anchors)
        state, start, wall = None, 0, 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(opts.seed)
        model = YoloV3Tiny(model_cfg)
    if state is not None:
        model.load_state_dict(state["model"])
        if not resume:
            state = None  # fine-tuning: the weights only, a fresh optimiser
    wh = torch.cat([b[:, 2:4] - b[:, 0:2] for b in data.boxes]).numpy()
    print(f"run {run.path}: {len(schedule)} epochs ({', '.join(str(s.epochs) for s in stages)}), "
          f"anchors {model_cfg.anchors} (mean best IoU {mean_best_iou(np.maximum(wh, 1), model_cfg.anchors):.2f})"
          + (f", resuming at epoch {start}" if resume else ""), flush=True)
    writer = ScalarWriter(run, opts.tensorboard)
    opt: torch.optim.Optimizer | None = None
    val: dict[str, float] = {}
    outer = tqdm(total=len(schedule), initial=start, desc=run.path.name, disable=not opts.progress, unit="epoch",
                 file=sys.stderr)
    v.require(stop_after is None or stop_after >= 1, "stop_after", "must be >= 1")
    end = len(schedule) if stop_after is None else min(len(schedule), start + stop_after)
    for i in range(start, end):
        k, e = schedule[i]
        stage = stages[k]
        if opt is None or e == 0:
            model.freeze(stage.frozen)  # type: ignore[arg-type]
            opt = _optimizer(model, stage.learning_rate, opts.weight_decay)
            if state is not None and i == start and e > 0:
                opt.load_state_dict(state["optimizer"])
        t0 = time.perf_counter()
        with torch.random.fork_rng(devices=[]):
            losses, lr, steps = _epoch(model, opt, data, stage, opts, e, epoch_seed(opts.seed, i),
                                       f"stage {k + 1} epoch {e + 1}/{stage.epochs}")
        train_s = time.perf_counter() - t0
        due = (i + 1) % opts.val_every == 0 or i + 1 == len(schedule)
        val = split_ap(model, val_split, input_size_px=opts.input_shape) if len(val_split) and due else {}
        model.train()
        wall += time.perf_counter() - t0
        record = {"epoch": i, "stage": k + 1, "stage_epoch": e, "tau": stage.tau, "frozen": stage.frozen,
                  "steps": steps, "lr": lr, "losses": losses, "val": val, "train_s": round(train_s, 1),
                  "seconds": round(wall, 1)}
        append_log(run, record)
        writer.add(record, i)
        save_state(run, {"model": model.state_dict(), "optimizer": opt.state_dict(), "next_epoch": i + 1,
                         "seconds": wall, "model_config": model_cfg.to_dict()})
        outer.update(1)
        outer.set_postfix(loss=f"{losses.get('total', float('nan')):.3f}", val_ap=f"{val.get('ap50', float('nan')):.3f}")
    outer.close()
    writer.close()
    if end < len(schedule):
        print(f"stopped after epoch {end} of {len(schedule)}; continue with --resume", flush=True)
        return run
    model.freeze("none")
    model.eval()
    final = val if end > start and val else (split_ap(model, val_split, input_size_px=opts.input_shape)
                                             if len(val_split) else {})
    meta = {
        "kind": "detector", "loss": opts.loss, "seed": opts.seed, "options": opts.training_options(),
        "dataset": config["dataset"], "val": final, "train_seconds": round(wall, 1),
        "train_frames": len(data), "command": environment_info()["command"], "threads": opts.threads,
    }
    if opts.input_height is not None:  # trained at the rectangle: run there
        meta.update(inference_size_px=list(input_shape(opts.input_shape)), inference_flip=False)
    save_detector(run.model_path, model, meta=meta)
    print(f"finished in {wall / 60:.1f} min; validation {final}; wrote {run.model_path}", flush=True)
    if opts.export:
        export_checkpoint(run.model_path, opts.export, opts.export_dtype)
        print(f"exported {opts.export} ({opts.export_dtype} weights)")
    return run


# --- command line -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``python train.py detector`` (:class:`DetectorOptions`)."""
    d = DetectorOptions()
    add_run_arguments(parser, d, "detector", "focal: FBCE in stage 2; plain: BCE throughout", LOSSES)
    parser.add_argument("--tau", type=float, default=d.tau, help="focal coefficient of stage 2")
    parser.add_argument("--box-loss", choices=BOX_LOSSES, default=d.box_loss,
                        help="box terms: mse (the paper's, on offsets) or giou (on the decoded boxes)")
    parser.add_argument("--box-weight", type=float, default=None, help="weight of the giou term (default: lambda_coord)")
    parser.add_argument("--input-size", type=int, default=d.input_size, help="network input side (px, multiple of 32)")
    parser.add_argument("--input-height", type=int, default=None,
                        help="train on an INPUT_SIZE x INPUT_HEIGHT rectangle (e.g. 384 x 288, the deployed input)")
    parser.add_argument("--init", default=None, help="start from this detector checkpoint (fine-tuning)")
    parser.add_argument("--width", type=float, default=d.width, help="filter-count multiplier")
    parser.add_argument("--anchors", choices=ANCHOR_CHOICES, default=d.anchors)
    parser.add_argument("--stage1-epochs", type=int, default=d.stage1_epochs)
    parser.add_argument("--stage2-epochs", type=int, default=d.stage2_epochs)
    parser.add_argument("--stage1-freeze", choices=FREEZE_PARTS, default=d.stage1_freeze,
                        help="what stage 1 freezes (see the module docstring)")
    parser.add_argument("--stage2-freeze", choices=FREEZE_PARTS, default=d.stage2_freeze,
                        help="what stage 2 freezes (backbone: fine-tune the output convs of an --init checkpoint)")
    parser.add_argument("--lr", type=float, default=d.learning_rate, dest="learning_rate")
    parser.add_argument("--final-lr-fraction", type=float, default=d.final_lr_fraction)
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--weight-decay", type=float, default=d.weight_decay)
    parser.add_argument("--max-frames", type=int, default=None, help="use only the first N training frames")
    parser.add_argument("--no-photometric", action="store_false", dest="photometric")
    parser.add_argument("--no-hflip", action="store_false", dest="hflip")
    parser.add_argument("--zoom", type=float, default=d.zoom, help="random zoom half-range (0: none)")
    parser.add_argument("--val-every", type=int, default=d.val_every, help="validation AP every N epochs")
    add_run_control_arguments(parser, d)
    parser.add_argument("--export-dtype", choices=("float16", "float32"), default=d.export_dtype,
                        help="weights' precision of the exported copy")


def options_from_args(args: argparse.Namespace) -> DetectorOptions:
    """The :class:`DetectorOptions` of parsed arguments (a rejected value stops with a one-line error)."""
    return options_from_namespace(DetectorOptions, args, "detector")


def run(args: argparse.Namespace) -> Path:
    """``python train.py detector``."""
    return train(options_from_args(args), resume=args.resume, stop_after=args.stop_after).path


__all__ = ["DetectorOptions", "add_arguments", "data_anchors", "photometric", "run", "split_ap", "train",
           "training_data"]
