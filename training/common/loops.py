"""Epoch loops over in-memory tensors for the detector (two stages, §5.1.1) and the SDSN.

Both are deterministic for a seed on a fixed thread count: the global torch generator is
forked and seeded (dropout, and nothing leaks to the caller's random state), and batches are
drawn from their own seeded generator.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from lidar_pitch_device import validate as v
from policies.perception.detect import letterbox
from policies.perception.sdsn import SDSN
from policies.perception.yolo import FREEZE_PARTS, YoloV3Tiny
from training.common.losses import fce_loss
from training.detector_loss import YoloLossConfig, yolo_loss

# --- data -------------------------------------------------------------------------------------


@dataclass
class DetectionDataset:
    """Letterboxed images and their boxes, in memory.

    :param images: ``(N, 3, S, S)``, ``uint8`` (0–255) or float in ``[0, 1]``.
    :param boxes: per image, ``(n_i, 5)`` rows ``[x1, y1, x2, y2, class]`` in input pixels.
    """

    images: torch.Tensor
    boxes: list[torch.Tensor]

    def __post_init__(self) -> None:
        v.require(
            self.images.ndim == 4 and self.images.shape[1] == 3,
            "images",
            f"must be (N, 3, S, S), got {tuple(self.images.shape)}",
        )
        v.require(
            len(self.boxes) == len(self.images),
            "boxes",
            f"needs one entry per image ({len(self.images)}), got {len(self.boxes)}",
        )
        self.boxes = [torch.as_tensor(b, dtype=torch.float32).reshape(-1, 5) for b in self.boxes]

    def __len__(self) -> int:
        return len(self.images)

    @classmethod
    def from_images(
        cls, images: Sequence[np.ndarray], boxes_px: Sequence[np.ndarray], input_size_px: int, class_id: int = 0
    ) -> DetectionDataset:
        """Letterbox camera images (:func:`~policies.perception.detect.letterbox`, as the detector does).

        :param images: RGB ``uint8 (H, W, 3)`` images.
        :param boxes_px: per image, ``(n, 4)`` corner boxes in image pixels, or ``(n, 5)`` with a class.
        :param input_size_px: the detector's input side ``S``.
        :param class_id: class of boxes given without one.
        """
        v.require(len(images) == len(boxes_px), "boxes_px", "needs one entry per image")
        tensors, boxes = [], []
        for img, b in zip(images, boxes_px, strict=True):
            x, lb = letterbox(img, input_size_px)
            tensors.append((x * 255.0).round().to(torch.uint8))
            b = np.asarray(b, dtype=np.float32).reshape(len(b), -1) if len(b) else np.zeros((0, 4), np.float32)
            cls_col = b[:, 4:5] if b.shape[1] >= 5 else np.full((len(b), 1), class_id, np.float32)
            boxes.append(torch.from_numpy(np.concatenate([lb.to_net(b[:, :4]), cls_col], axis=1)))
        return cls(images=torch.stack(tensors), boxes=boxes)


def _as_float_images(x: torch.Tensor) -> torch.Tensor:
    return x.float().div_(255.0) if x.dtype == torch.uint8 else x.float()


def _hflip(x: torch.Tensor, boxes: list[torch.Tensor], flip: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Mirror the flagged images left–right and their boxes: ``x1' = S − x2``, ``x2' = S − x1``."""
    size = x.shape[-1]
    x = torch.where(flip[:, None, None, None], x.flip(-1), x)
    out = []
    for b, f in zip(boxes, flip.tolist(), strict=True):
        if f and len(b):
            b = b.clone()
            b[:, [0, 2]] = size - b[:, [2, 0]]
        out.append(b)
    return x, out


def random_zoom(
    x: torch.Tensor,
    boxes: list[torch.Tensor],
    gen: torch.Generator,
    jitter: float,
    pad_value: float,
    min_kept: float = 0.3,
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Zoom each image about its centre by ``s ~ U(1 − jitter, 1 + jitter)`` and shift it, boxes with it.

    The shift is uniform within what keeps the zoomed frame over the canvas's centre
    (``|t| ≤ |1 − s| / 2`` of the side, so a zoomed-out frame stays inside the canvas and a
    zoomed-in one still covers it); uncovered pixels get ``pad_value`` (the letterbox's grey).
    A box maps to ``x' = s (x − S/2) + S/2 + t_x S`` (same for ``y``), is clipped to the canvas and
    dropped when less than ``min_kept`` of its area (or under 2 px of width or height) is left.

    On a rectangular canvas (``W × H``) the same holds per axis: ``x`` with ``W``, ``y`` with ``H``.

    :param x: ``float (B, 3, H, W)`` images in ``[0, 1]`` (``H = W = S`` in the square case).
    :param boxes: per image, ``(n, 5)`` rows ``[x1, y1, x2, y2, class]`` in input pixels.
    :param gen: the random generator (the draws are ``3 B`` uniforms, in a fixed order).
    :param jitter: the zoom's half-range (0 returns the inputs unchanged).
    :param pad_value: value of uncovered pixels.
    :param min_kept: smallest kept fraction of a clipped box's area.
    """
    if jitter <= 0.0:
        return x, boxes
    b, height, width = x.shape[0], x.shape[-2], x.shape[-1]
    u = torch.rand(b, 3, generator=gen, dtype=torch.float64)
    scale = 1.0 - jitter + 2.0 * jitter * u[:, 0]
    room = (scale - 1.0).abs() / 2.0
    shift = (2.0 * u[:, 1:] - 1.0) * room[:, None]  # fractions of the side
    # affine_grid maps output to input coordinates (normalised to [-1, 1]): in = (out − 2 t) / s
    theta = torch.zeros(b, 2, 3, dtype=x.dtype)
    theta[:, 0, 0] = theta[:, 1, 1] = (1.0 / scale).to(x.dtype)
    theta[:, :, 2] = (-2.0 * shift / scale[:, None]).to(x.dtype)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    out = F.grid_sample(x - pad_value, grid, mode="bilinear", padding_mode="zeros", align_corners=False) + pad_value
    moved = []
    for i, bx in enumerate(boxes):
        if len(bx) == 0:
            moved.append(bx)
            continue
        s, tx, ty = float(scale[i]), float(shift[i, 0]) * width, float(shift[i, 1]) * height
        nb = bx.clone()
        nb[:, [0, 2]] = s * (bx[:, [0, 2]] - width / 2) + width / 2 + tx
        nb[:, [1, 3]] = s * (bx[:, [1, 3]] - height / 2) + height / 2 + ty
        area = (nb[:, 2] - nb[:, 0]) * (nb[:, 3] - nb[:, 1])
        nb[:, [0, 2]] = nb[:, [0, 2]].clamp(0.0, float(width))
        nb[:, [1, 3]] = nb[:, [1, 3]].clamp(0.0, float(height))
        w, h = nb[:, 2] - nb[:, 0], nb[:, 3] - nb[:, 1]
        keep = (w >= 2.0) & (h >= 2.0) & (w * h >= min_kept * area)
        moved.append(nb[keep])
    return out, moved


# --- configuration ----------------------------------------------------------------------------


@dataclass(frozen=True)
class StageConfig:
    """One training stage.

    :param epochs: passes over the data set.
    :param learning_rate: AdamW's initial learning rate.
    :param tau: focal coefficient ``τ`` of the loss (0: plain BCE).
    :param frozen: ``output`` (the two output convs, the paper's wording of stage 1),
        ``backbone`` (all but them) or ``none``; see :meth:`YoloV3Tiny.freeze`.
    :param final_lr_fraction: the learning rate decays on a cosine to this fraction of the
        initial one by the stage's end (1: constant).
    """

    epochs: int
    learning_rate: float
    tau: float
    frozen: str = "none"
    final_lr_fraction: float = 1.0

    def __post_init__(self) -> None:
        v.require(
            isinstance(self.epochs, int) and self.epochs >= 0, "epochs", f"must be an integer >= 0, got {self.epochs!r}"
        )
        v.positive(self.learning_rate, "learning_rate")
        v.non_negative(self.tau, "tau")
        v.one_of(self.frozen, FREEZE_PARTS, "frozen")
        v.require(0.0 < self.final_lr_fraction <= 1.0, "final_lr_fraction", "must lie in (0, 1]")


def paper_stages(stage1_epochs: int = 10, stage2_epochs: int = 30, tau: float = 2.0) -> tuple[StageConfig, ...]:
    """The two stages of §5.1.1: plain BCE with the last two layers frozen, then all layers with FBCE."""
    return (
        StageConfig(epochs=stage1_epochs, learning_rate=1e-3, tau=0.0, frozen="output"),
        StageConfig(epochs=stage2_epochs, learning_rate=1e-3, tau=tau, frozen="none", final_lr_fraction=0.05),
    )


@dataclass(frozen=True)
class DetectorTrainConfig:
    """Training of the detector.

    :param stages: the schedule (default :func:`paper_stages`; the ablation: the same with
        ``tau=0`` in both stages).
    :param batch_size: images per step.
    :param weight_decay: AdamW decay of the conv weights (not of BN or biases).
    :param grad_clip_norm: gradients are clipped to this global norm.
    :param hflip: mirror half the images of each batch (and their boxes).
    :param seed: seed of the batches, the flips and the dropout.
    :param loss: loss weights; each stage's ``tau`` replaces ``loss.tau``.
    """

    stages: tuple[StageConfig, ...] = field(default_factory=paper_stages)
    batch_size: int = 16
    weight_decay: float = 5e-4
    grad_clip_norm: float = 10.0
    hflip: bool = True
    seed: int = 0
    loss: YoloLossConfig = field(default_factory=YoloLossConfig)

    def __post_init__(self) -> None:
        v.require(len(self.stages) >= 1, "stages", "needs at least one stage")
        v.require(isinstance(self.batch_size, int) and self.batch_size >= 1, "batch_size", "must be a positive integer")
        v.non_negative(self.weight_decay, "weight_decay")
        v.positive(self.grad_clip_norm, "grad_clip_norm")


@dataclass(frozen=True)
class EpochLog:
    """One epoch's record.

    :param stage: index of the stage (0 for the SDSN).
    :param epoch: index of the epoch within its stage.
    :param steps: optimiser steps taken.
    :param losses: mean of each loss term over the epoch's steps.
    :param learning_rate: at the epoch's last step.
    :param seconds: wall time of the epoch.
    """

    stage: int
    epoch: int
    steps: int
    losses: dict[str, float]
    learning_rate: float
    seconds: float


# --- loops ------------------------------------------------------------------------------------


def _optimizer(model: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.Optimizer:
    decay = [p for p in model.parameters() if p.requires_grad and p.ndim >= 2]
    rest = [p for p in model.parameters() if p.requires_grad and p.ndim < 2]
    return torch.optim.AdamW(
        [{"params": decay, "weight_decay": weight_decay}, {"params": rest, "weight_decay": 0.0}], lr=lr
    )


def _cosine(lr: float, final_fraction: float, step: int, total: int) -> float:
    # lr_k = lr [f + (1 − f) (1 + cos(π k / K)) / 2]
    if total <= 1 or final_fraction >= 1.0:
        return lr
    return lr * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * step / (total - 1))))


def _batches(n: int, batch_size: int, gen: torch.Generator) -> list[torch.Tensor]:
    return list(torch.randperm(n, generator=gen).split(batch_size))


def train_detector(
    model: YoloV3Tiny,
    dataset: DetectionDataset,
    config: DetectorTrainConfig | None = None,
    *,
    progress: bool = True,
    on_epoch: Callable[[EpochLog], None] | None = None,
) -> list[EpochLog]:
    """Train the detector in place through the configured stages; the model ends in eval mode.

    :param model: the detector (its ``config.input_size_px`` must match the images).
    :param dataset: letterboxed images and boxes.
    :param config: the schedule (default :class:`DetectorTrainConfig`).
    :param progress: show a tqdm bar per epoch.
    :param on_epoch: called with each epoch's :class:`EpochLog` (logging, checkpoints).
    :returns: the epochs' logs.
    """
    cfg = config if config is not None else DetectorTrainConfig()
    size = model.config.input_size_px
    v.require(
        tuple(dataset.images.shape[2:]) == (size, size),
        "dataset",
        f"images must be {size}×{size}, got {tuple(dataset.images.shape[2:])}",
    )
    logs: list[EpochLog] = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        for k, stage in enumerate(cfg.stages):
            model.freeze(stage.frozen)  # type: ignore[arg-type]
            opt = _optimizer(model, stage.learning_rate, cfg.weight_decay)
            loss_cfg = replace(cfg.loss, tau=stage.tau)
            total = stage.epochs * math.ceil(len(dataset) / cfg.batch_size)
            step = 0
            for epoch in range(stage.epochs):
                t0 = time.perf_counter()
                model.train()
                sums: dict[str, float] = {}
                batches = _batches(len(dataset), cfg.batch_size, gen)
                lr = stage.learning_rate
                for idx in tqdm(batches, desc=f"stage {k} epoch {epoch}", disable=not progress, leave=False):
                    lr = _cosine(stage.learning_rate, stage.final_lr_fraction, step, total)
                    for g in opt.param_groups:
                        g["lr"] = lr
                    x = _as_float_images(dataset.images[idx])
                    boxes = [dataset.boxes[i] for i in idx.tolist()]
                    if cfg.hflip:
                        x, boxes = _hflip(x, boxes, torch.rand(len(idx), generator=gen) < 0.5)
                    terms = yolo_loss(
                        model(x), boxes, model.config, loss_cfg, anchor_masks=model.anchor_masks, strides=model.strides
                    )
                    opt.zero_grad(set_to_none=True)
                    terms.total.backward()
                    torch.nn.utils.clip_grad_norm_(
                        [p for p in model.parameters() if p.requires_grad], cfg.grad_clip_norm
                    )
                    opt.step()
                    step += 1
                    for name, value in terms.as_floats().items():
                        sums[name] = sums.get(name, 0.0) + value
                log = EpochLog(
                    k, epoch, len(batches), {n: s / len(batches) for n, s in sums.items()}, lr, time.perf_counter() - t0
                )
                logs.append(log)
                if on_epoch is not None:
                    on_epoch(log)
    model.freeze("none")
    model.eval()
    return logs


@dataclass
class SdsnDataset:
    """Feature sequences and their classes, in memory.

    :param sequences: ``float32 (N, t, F)`` raw step features, oldest first (the ACL's order).
    :param distance_class: ``int64 (N,)`` distance class at the newest step.
    :param speed_class: ``int64 (N,)`` speed class over the window.
    """

    sequences: torch.Tensor
    distance_class: torch.Tensor
    speed_class: torch.Tensor

    def __post_init__(self) -> None:
        self.sequences = torch.as_tensor(self.sequences, dtype=torch.float32)
        self.distance_class = torch.as_tensor(self.distance_class, dtype=torch.long)
        self.speed_class = torch.as_tensor(self.speed_class, dtype=torch.long)
        n = len(self.sequences)
        v.require(self.sequences.ndim == 3, "sequences", f"must be (N, t, F), got {tuple(self.sequences.shape)}")
        v.require(
            self.distance_class.shape == (n,) and self.speed_class.shape == (n,),
            "distance_class/speed_class",
            f"must be ({n},)",
        )

    def __len__(self) -> int:
        return len(self.sequences)


@dataclass(frozen=True)
class SdsnTrainConfig:
    """Training of the SDSN (both nets at once, the sum of their FCE losses).

    :param epochs: passes over the data set.
    :param batch_size: sequences per step.
    :param learning_rate: AdamW's learning rate (cosine-decayed to ``final_lr_fraction`` of it).
    :param final_lr_fraction: see :class:`StageConfig`.
    :param weight_decay: AdamW decay of the weight matrices.
    :param grad_clip_norm: gradients are clipped to this global norm.
    :param mu: ``μ``, FCE's uniform-mixing coefficient (0: one-hot targets).
    :param tau: ``τ``, FCE's focal coefficient (0 with ``mu=0``: the plain cross entropy).
    :param fit_normalizer: fit the feature normalisation on the data set before training.
    :param seed: seed of the batches and the dropout.
    """

    epochs: int = 40
    batch_size: int = 64
    learning_rate: float = 2e-3
    final_lr_fraction: float = 0.05
    weight_decay: float = 1e-4
    grad_clip_norm: float = 5.0
    mu: float = 0.1
    tau: float = 2.0
    fit_normalizer: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        v.require(isinstance(self.epochs, int) and self.epochs >= 0, "epochs", "must be an integer >= 0")
        v.require(isinstance(self.batch_size, int) and self.batch_size >= 1, "batch_size", "must be a positive integer")
        v.positive(self.learning_rate, "learning_rate")
        v.require(0.0 < self.final_lr_fraction <= 1.0, "final_lr_fraction", "must lie in (0, 1]")
        v.non_negative(self.weight_decay, "weight_decay")
        v.positive(self.grad_clip_norm, "grad_clip_norm")
        v.require(0.0 <= self.mu <= 1.0, "mu", "must lie in [0, 1]")
        v.non_negative(self.tau, "tau")


def train_sdsn(
    model: SDSN,
    dataset: SdsnDataset,
    config: SdsnTrainConfig | None = None,
    *,
    progress: bool = True,
    on_epoch: Callable[[EpochLog], None] | None = None,
) -> list[EpochLog]:
    """Train both SDSN nets in place with FCE; the model ends in eval mode.

    :param model: the SDSN.
    :param dataset: raw feature sequences and classes.
    :param config: see :class:`SdsnTrainConfig`.
    :param progress: show a tqdm bar per epoch.
    :param on_epoch: called with each epoch's :class:`EpochLog`.
    """
    cfg = config if config is not None else SdsnTrainConfig()
    c = model.config
    v.require(
        tuple(dataset.sequences.shape[1:]) == (c.sequence_steps, c.feature_dim),
        "dataset",
        f"sequences must be (N, {c.sequence_steps}, {c.feature_dim}), got {tuple(dataset.sequences.shape)}",
    )
    if cfg.fit_normalizer:
        model.fit_normalizer(dataset.sequences)
    logs: list[EpochLog] = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        opt = _optimizer(model, cfg.learning_rate, cfg.weight_decay)
        total = cfg.epochs * math.ceil(len(dataset) / cfg.batch_size)
        step = 0
        for epoch in range(cfg.epochs):
            t0 = time.perf_counter()
            model.train()
            sums = {"total": 0.0, "distance": 0.0, "speed": 0.0}
            batches = _batches(len(dataset), cfg.batch_size, gen)
            lr = cfg.learning_rate
            for idx in tqdm(batches, desc=f"sdsn epoch {epoch}", disable=not progress, leave=False):
                lr = _cosine(cfg.learning_rate, cfg.final_lr_fraction, step, total)
                for g in opt.param_groups:
                    g["lr"] = lr
                dl, sl = model(dataset.sequences[idx])
                ld = fce_loss(dl, dataset.distance_class[idx], cfg.mu, cfg.tau)
                ls = fce_loss(sl, dataset.speed_class[idx], cfg.mu, cfg.tau)
                loss = ld + ls
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
                opt.step()
                step += 1
                for name, value in (("total", loss), ("distance", ld), ("speed", ls)):
                    sums[name] += float(value.detach())
            log = EpochLog(
                0, epoch, len(batches), {n: s / len(batches) for n, s in sums.items()}, lr, time.perf_counter() - t0
            )
            logs.append(log)
            if on_epoch is not None:
                on_epoch(log)
    model.eval()
    return logs
