"""``python train.py sdsn``: train the SDSN's distance and speed nets on box-selected scans, resumably.

    python train.py sdsn --data data/perception --seed 0 --loss fce     # runs/sdsn-fce-0
    python train.py sdsn --data data/perception --seed 0 --loss plain   # the ablation (plain CE)

Samples are the ACL windows of :func:`training.datasets.sdsn_windows`: the last ``t``
steps of one person's track (``--sequence-steps``), ending at a step whose box kept scan
points and holding at least ``--min-valid-steps`` such steps. The distance class is the newest
step's true horizontal distance, the speed class the true speed averaged over the window; the
class edges (``--distance-edges``, ``--speed-edges``) are saved in the checkpoint's
:class:`~policies.perception.sdsn.SdsnConfig`, with the box-selected layer's deflation factor
and ``K`` the data were made with (the features depend on them).

The inputs beyond the paper's (its step features are the kept points' angles and ranges and
the pitch; :mod:`policies.perception.sdsn` documents each): the speed net follows the target's
nearest cluster rather than the kept points' medians and reads the window's Theil–Sen velocity
(``--motion-position``, ``--no-velocity-channels``), and each step carries its box's geometry
(``--no-box-features``). Measured while choosing them (one run each, 20 epochs, ``t = 10``
unless said; validation / test split of the shipped dataset): speed accuracy 0.75 / – (medians)
→ 0.84 / 0.79 (nearest cluster) → 0.87 / 0.80 (+ velocity) → 0.91 / 0.83 (``t = 20``) →
0.94 / 0.86 (+ box geometry); distance accuracy 0.95–0.96 / 0.95 throughout. (The test split
was looked at during these choices.) A plain rule, "the class of the smallest kept range +
0.15 m", already reaches 0.95 on distance.

Then (session 3; selected on validation only: the 28 validation episodes of the dataset and a
larger validation set of 168 episodes of 60 steps, ``--frames 16800 --splits val``, written
apart): the box on every step with one, the camera-and-lidar velocity and the distance net's
track channels (``--no-box-track``, ``--no-distance-context`` turn them off), ``t = 40`` steps
(2 s; the default was 20) and the dataset's 120-step episodes (its default was 60: a third of
the windows then held less than half a track). Speed / distance accuracy on the 168 episodes:
0.876 / 0.953 (the weights shipped before) → 0.879 / 0.949 (+ box track) → 0.878 / 0.954
(+ distance context) → 0.889 / 0.955 (``t = 40``) → 0.900 / 0.957 (trained on the 120-step
episodes); on the dataset's own validation split the last reaches 0.952 / 0.974. Trained on
the 120-step episodes without the box track and the distance context: 0.890 / 0.954 and
0.955 / 0.972, so those two add a point or less, within one run's noise (they stay on: the
distance gains on both sets, and the camera's bearing is what a deployed detector gives on
every frame). The gain is the longer tracks' (``t = 40``, 120-step episodes). Tried and
left off: ``--velocity-head`` (0.905 / 0.957; 0.950 / 0.974: the same within noise) and more
dropout with a smaller LSTM (0.910 / 0.941). What bounds the speed: the plain rule "the class of
the window's Theil–Sen ``|v|``" (the lidar's own track, an input of the speed net) scores 0.910
on the 168 episodes and 0.954 on the validation split, as well as the net; the net reaches 0.986
on its training windows, 0.905 for the rule, so it learns the tracks it saw rather than a better
estimate. A window whose scan plane crossed the target on a few adjacent steps only holds too
little of the target's range to tell 3.5 from 4.5 m/s. (These runs had the camera's bearing
with the opposite sign to the lidar's scan angle, found in review and fixed; the weights
retrained with the fix, the defaults above: 0.895 / 0.957 on the 168 episodes, 0.945 / 0.974 on
the validation split.)

Then (session 4) the learning curve, on a 200-episode validation split written apart
(``train.py dataset --frames 40000 --splits val``: 10,811 windows; never the test split; scored
by ``sdsn_metrics`` of ``experiments/perception.py``), FCE, the defaults: speed / distance accuracy 0.892 / 0.958 trained on the first 238 training
episodes, 0.910 / 0.962 on the 476 of ``data/perception``, 0.925 / 0.969 on 952
(``--frames 11200``; plain CE 0.921 / 0.967), against 0.914 for the Theil–Sen rule: about 1.6
points of speed and half a point of distance per doubling, the net passing the rule once it has
seen enough tracks. The shipped SDSNs are the 952-episode ones (``models/README.md``); the next
doubling would cost about 40 min of simulation and 35 of training on two cores.

Both nets train at once on the sum of their losses: FCE (paper §3.2.2, ``μ``, ``τ``) with
``--loss fce``, the plain cross entropy (``μ = τ = 0``) with ``--loss plain``; everything else is
the same. ``--speed-class-weights`` weights each window's speed loss by its true class (a rare
class counts more than its share; default: all 1, the plain mean). AdamW on a cosine-decaying learning rate; the feature normalisation is fitted on the
training windows first (it is part of the weights). With ``--mirror`` (default on) half the
windows of each batch are mirrored left–right (scan angles and ``y`` change sign), which leaves
both targets unchanged and halves what a net can learn from one side of the scene. Validation accuracies are logged each
epoch; the final weights are the last epoch's.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from lidar_pitch_device import validate as v
from policies.perception.checkpoint import load_sdsn_checkpoint, save_sdsn
from policies.perception.sdsn import (
    BOX_FEATURES,
    DEFAULT_DISTANCE_EDGES_M,
    DEFAULT_SPEED_EDGES_M_S,
    SDSN,
    ClassEdges,
    SdsnConfig,
)
from training.common.loops import SdsnDataset, _batches, _cosine, _optimizer
from training.common.losses import fce_loss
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
from training.datasets import load_sdsn_split, read_meta, sdsn_dataset, simulator_fingerprint

LOSSES: tuple[str, ...] = ("fce", "plain")


@dataclass(frozen=True)
class SdsnOptions:
    """Options of ``python train.py sdsn`` (each is a ``--flag`` of the same name).

    :param data: dataset folder (``python train.py dataset``, or ``train.py loop-windows``).
    :param also_data: more dataset folders whose splits join ``data``'s (their ``K``, deflation and
        camera must be ``data``'s): e.g. the windows of a second ``loop-windows`` round beside the
        first (aggregated, as in DAgger).
    :param runs: folder of the run folders.
    :param name: run name (default ``sdsn-<loss>``); the folder is ``runs/<name>-<seed>``.
    :param seed: seed of the initialisation, the batches and the dropout.
    :param loss: ``fce`` (``μ``, ``τ`` below) or ``plain`` (cross entropy).
    :param mu: FCE's uniform-mixing coefficient ``μ``.
    :param tau: FCE's focal coefficient ``τ``.
    :param epochs: passes over the training windows.
    :param batch_size: windows per step.
    :param learning_rate: AdamW's initial learning rate.
    :param final_lr_fraction: the cosine's final fraction of it.
    :param weight_decay: AdamW's decay of the weight matrices.
    :param sequence_steps: ``t``, steps the ACL layer keeps.
    :param min_valid_steps: valid steps a window needs.
    :param distance_edges: distance class edges (m).
    :param speed_edges: speed class edges (m/s).
    :param speed_class_weights: a weight per speed class (``len(speed_edges) - 1`` of them, or
        None: all 1): the speed loss is the windows' mean weighted by their true class, so a rare
        class (the runner's, 4 % of the loop's windows) counts more than its share.
    :param distance_hidden: hidden widths of the distance net.
    :param lstm_hidden: hidden size of each LSTM direction.
    :param dropout: dropout probability.
    :param motion_position: the speed net's trajectory, ``nearest`` or ``median`` (see
        :class:`~policies.perception.sdsn.SdsnConfig`).
    :param cluster_m: range band of the nearest cluster.
    :param velocity_channels: feed the speed net the window's Theil–Sen velocity.
    :param box_features: append each step's box geometry to its features.
    :param box_track: keep the box on every step with one (not only those with scan points)
        and read the camera's lateral velocity (:class:`~policies.perception.sdsn.SdsnConfig`).
    :param velocity_head: the speed net's output layer also reads the velocity channels.
    :param distance_context: the distance net also reads the window's track channels.
    :param mirror: mirror half the windows of each batch left–right (module docstring).
    :param threads: torch threads.
    :param tensorboard: also write TensorBoard scalars.
    :param export: copy the final checkpoint here (e.g. ``models/sdsn.pt``).
    :param progress: tqdm bars.
    """

    data: str = "data/perception"
    also_data: tuple[str, ...] = ()
    runs: str = "runs"
    name: str | None = None
    seed: int = 0
    loss: str = "fce"
    mu: float = 0.1
    tau: float = 2.0
    epochs: int = 40
    batch_size: int = 256
    learning_rate: float = 3e-3
    final_lr_fraction: float = 0.05
    weight_decay: float = 1e-4
    sequence_steps: int = 40
    min_valid_steps: int = 3
    distance_edges: tuple[float, ...] = DEFAULT_DISTANCE_EDGES_M
    speed_edges: tuple[float, ...] = DEFAULT_SPEED_EDGES_M_S
    speed_class_weights: tuple[float, ...] | None = None
    distance_hidden: tuple[int, ...] = (128, 64)
    lstm_hidden: int = 64
    dropout: float = 0.2
    motion_position: str = "nearest"
    cluster_m: float = 0.5
    velocity_channels: bool = True
    box_features: bool = True
    box_track: bool = True
    velocity_head: bool = False
    distance_context: bool = True
    mirror: bool = True
    threads: int = 2
    init: str | None = None
    tensorboard: bool = False
    export: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        v.one_of(self.loss, LOSSES, "loss")
        v.require(0.0 <= self.mu <= 1.0, "mu", f"must lie in [0, 1], got {self.mu!r}")
        v.non_negative(self.tau, "tau")
        for name in ("epochs", "batch_size", "sequence_steps", "min_valid_steps"):
            val = getattr(self, name)
            v.require(isinstance(val, int) and val >= 1, name, f"must be a positive integer, got {val!r}")
        v.require(self.min_valid_steps <= self.sequence_steps, "min_valid_steps", "must not exceed sequence_steps")
        object.__setattr__(self, "also_data", tuple(str(d) for d in self.also_data))
        object.__setattr__(self, "distance_edges", tuple(float(e) for e in self.distance_edges))
        object.__setattr__(self, "speed_edges", tuple(float(e) for e in self.speed_edges))
        if self.speed_class_weights is not None:
            w = tuple(float(x) for x in self.speed_class_weights)
            n = ClassEdges(self.speed_edges).num_classes
            v.require(len(w) == n, "speed_class_weights", f"one weight per speed class ({n}), got {len(w)}")
            v.require(all(math.isfinite(x) and x > 0.0 for x in w), "speed_class_weights",
                      f"must be finite and > 0, got {list(w)}")
            object.__setattr__(self, "speed_class_weights", w)
        object.__setattr__(self, "distance_hidden", tuple(int(w) for w in self.distance_hidden))
        self.model_config(num_points=16)  # the network's own checks, before any data is read

    @property
    def run_name(self) -> str:
        """``name`` or ``sdsn-<loss>``."""
        return self.name or f"sdsn-{self.loss}"

    @property
    def loss_mu_tau(self) -> tuple[float, float]:
        """``(μ, τ)`` of the loss (``(0, 0)``: plain cross entropy)."""
        return (self.mu, self.tau) if self.loss == "fce" else (0.0, 0.0)

    def model_config(
        self, num_points: int, image_size_px: tuple[int, int] = (320, 240), horizontal_fov_deg: float = 70.0
    ) -> SdsnConfig:
        """The network's configuration for data with ``K = num_points`` and that camera's images."""
        return SdsnConfig(
            distance_classes=ClassEdges(self.distance_edges),
            speed_classes=ClassEdges(self.speed_edges),
            num_points=num_points,
            sequence_steps=self.sequence_steps,
            distance_hidden=self.distance_hidden,
            lstm_hidden=self.lstm_hidden,
            dropout=self.dropout,
            motion_position=self.motion_position,
            cluster_m=self.cluster_m,
            velocity_channels=self.velocity_channels,
            box_features=self.box_features,
            box_track=self.box_track,
            velocity_head=self.velocity_head,
            distance_context=self.distance_context,
            image_size_px=image_size_px,
            horizontal_fov_deg=horizontal_fov_deg,
        )

    def training_options(self) -> dict[str, Any]:
        """The options that decide the weights (what a resumed run must share)."""
        skip = {"runs", "tensorboard", "export", "progress", "name"}
        d = {k: val for k, val in dataclasses.asdict(self).items() if k not in skip}
        for k in ("distance_edges", "speed_edges", "distance_hidden"):
            d[k] = list(d[k])
        if d["speed_class_weights"] is None:  # the default leaves older runs' options as they were
            del d["speed_class_weights"]
        else:
            d["speed_class_weights"] = list(d["speed_class_weights"])
        return d


def split_dataset(data: str | Path, split: str, config: SdsnConfig, min_valid_steps: int) -> SdsnDataset:
    """The windows of a split as an :class:`~training.common.loops.SdsnDataset`: built from a
    perception dataset's rows, or read as they are from a ``train.py loop-windows`` folder
    (windows the cascade classified, recorded with ``config``'s ``t``)."""
    if read_meta(data).get("kind") == "loop-windows":
        from training.loop_windows import load_windows

        w = load_windows(data, split)
        v.require(w["sequences"].shape[1:] == (config.sequence_steps, config.feature_dim), "data",
                  f"{data}'s windows are {w['sequences'].shape[1:]} (t, F); these options make "
                  f"({config.sequence_steps}, {config.feature_dim})")
        return SdsnDataset(sequences=torch.from_numpy(w["sequences"]), distance_class=torch.from_numpy(w["distance_class"]),
                           speed_class=torch.from_numpy(w["speed_class"]))
    return sdsn_dataset(load_sdsn_split(data, split), config, min_valid_steps)


def accuracies(model: SDSN, data: SdsnDataset, batch_size: int = 4096) -> dict[str, float]:
    """Distance and speed class accuracy of ``model`` on ``data`` (eval mode)."""
    if len(data) == 0:
        return {}
    was = model.training
    model.eval()
    d_ok = s_ok = 0
    with torch.inference_mode():
        for i in range(0, len(data), batch_size):
            dl, sl = model(data.sequences[i : i + batch_size])
            d_ok += int((dl.argmax(1) == data.distance_class[i : i + batch_size]).sum())
            s_ok += int((sl.argmax(1) == data.speed_class[i : i + batch_size]).sum())
    model.train(was)
    return {"distance_accuracy": d_ok / len(data), "speed_accuracy": s_ok / len(data)}


def mirror_sequences(seq: torch.Tensor, flip: torch.Tensor, config: SdsnConfig) -> torch.Tensor:
    """Mirror flagged windows left–right (``α → −α``, ``y → −y``): distance and speed are unchanged.

    On the step layout of :func:`~policies.perception.sdsn.encode_step`: the ``K`` angles become
    ``−α`` in reverse order (still sorted), the ranges are reversed with them, ``angle_min`` and
    ``angle_max`` swap and change sign, ``angle_median`` and ``y_median`` change sign; with
    ``config.box_features`` ``u₁/W, u₂/W`` become ``1 − u₂/W, 1 − u₁/W`` on the steps that carry
    a box (``valid``, or ``box_seen`` with ``box_track``). Zero rows (no points) stay zero.
    """
    k = config.num_points
    m = seq.clone()
    f = seq[flip]
    g = f.clone()
    g[..., :k] = -f[..., :k].flip(-1)
    g[..., k : 2 * k] = f[..., k : 2 * k].flip(-1)
    base = 2 * k
    g[..., base + 6] = -f[..., base + 7]  # angle_min' = −angle_max
    g[..., base + 7] = -f[..., base + 6]  # angle_max' = −angle_min
    g[..., base + 8] = -f[..., base + 8]  # angle_median
    g[..., base + 10] = -f[..., base + 10]  # y_median
    if config.box_features:
        b = base + 12
        flag = b + len(BOX_FEATURES) if config.box_track else base  # box_seen, or valid
        has_box = (f[..., flag] > 0.5).to(f.dtype)
        g[..., b] = (1.0 - f[..., b + 2]) * has_box  # u1' = W − u2
        g[..., b + 2] = (1.0 - f[..., b]) * has_box  # u2' = W − u1
    m[flip] = g
    return m


def weighted_class_mean(per_window: torch.Tensor, target: torch.Tensor,
                        class_weights: torch.Tensor | None) -> torch.Tensor:
    """The mean of ``per_window`` losses, each weighted by its true class's weight
    (``sum w_i l_i / sum w_i``; ``class_weights`` None: the plain mean)."""
    if class_weights is None:
        return per_window.mean()
    w = class_weights.to(per_window.dtype)[target]
    return (w * per_window).sum() / w.sum()


def _epoch(
    model: SDSN, opt: torch.optim.Optimizer, data: SdsnDataset, opts: SdsnOptions, epoch: int, seed: int
) -> tuple[dict[str, float], float, int]:
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    mu, tau = opts.loss_mu_tau
    per_epoch = math.ceil(len(data) / opts.batch_size)
    total = opts.epochs * per_epoch
    model.train()
    sums = {"total": 0.0, "distance": 0.0, "speed": 0.0}
    class_weights = None if opts.speed_class_weights is None else torch.tensor(opts.speed_class_weights)
    batches = _batches(len(data), opts.batch_size, gen)
    lr = opts.learning_rate
    for b, idx in enumerate(tqdm(batches, desc=f"epoch {epoch + 1}/{opts.epochs}", disable=not opts.progress,
                                 leave=False, file=sys.stderr)):
        lr = _cosine(opts.learning_rate, opts.final_lr_fraction, epoch * per_epoch + b, total)
        for g in opt.param_groups:
            g["lr"] = lr
        x = data.sequences[idx]
        if opts.mirror:
            x = mirror_sequences(x, torch.rand(len(idx), generator=gen) < 0.5, model.config)
        dl, sl = model(x)
        ld = fce_loss(dl, data.distance_class[idx], mu, tau)
        ls = weighted_class_mean(fce_loss(sl, data.speed_class[idx], mu, tau, reduction="none"),
                                 data.speed_class[idx], class_weights)
        loss = ld + ls
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        for name, value in (("total", loss), ("distance", ld), ("speed", ls)):
            sums[name] += float(value.detach())
    return {n: s / len(batches) for n, s in sums.items()}, lr, len(batches)


def train(opts: SdsnOptions, resume: bool = False, stop_after: int | None = None) -> RunFolder:
    """Train (or resume) an SDSN run; returns its folder (module docstring).

    :param opts: the options.
    :param resume: continue ``runs/<name>-<seed>`` from its ``state.pt``.
    :param stop_after: stop after this many epochs of this call (see :mod:`training.detector`).
    """
    set_threads(opts.threads)
    metas = [(folder, read_meta(folder)) for folder in (opts.data, *opts.also_data)]
    for folder, m in metas:
        v.require(m.get("complete", True), "data", f"{folder} is an unfinished `train.py loop-windows` run: "
                  "finish it with the same command")
    meta = metas[0][1]
    feat_cfg = meta["config"]
    cam = meta["camera"]
    for folder, other in metas:  # the features must mean the same in every folder
        same = all(float(other["config"][k]) == float(feat_cfg[k]) for k in ("num_points", "deflation_px")) and all(
            other["camera"][k] == cam[k] for k in ("width_px", "height_px", "horizontal_fov_deg"))
        v.require(same, "also_data", f"{folder}'s K, deflation or camera differ from {opts.data}'s")
    model_cfg = opts.model_config(int(feat_cfg["num_points"]), (int(cam["width_px"]), int(cam["height_px"])),
                                  float(cam["horizontal_fov_deg"]))

    def joined(split: str) -> SdsnDataset:
        parts = [split_dataset(folder, split, model_cfg, opts.min_valid_steps) for folder, _ in metas]
        return SdsnDataset(sequences=torch.cat([p.sequences for p in parts]),
                           distance_class=torch.cat([p.distance_class for p in parts]),
                           speed_class=torch.cat([p.speed_class for p in parts]))

    train_data = joined("train")
    val_data = joined("val")
    v.require(len(train_data) > 0, "data", f"{opts.data} has no training windows")
    print(f"{len(train_data)} training windows, {len(val_data)} validation windows; distance classes "
          f"{np.bincount(train_data.distance_class.numpy(), minlength=model_cfg.distance_classes.num_classes)}, "
          f"speed classes {np.bincount(train_data.speed_class.numpy(), minlength=model_cfg.speed_classes.num_classes)}",
          flush=True)
    config = {
        "kind": "sdsn",
        "options": opts.training_options(),
        "model_config": model_cfg.to_dict(),
        "dataset": {"path": str(opts.data), "config": feat_cfg, "splits": meta["splits"],
                    "simulator_fingerprint": meta["simulator_fingerprint"],
                    "also": [{"path": f, "splits": m["splits"], "simulator_fingerprint": m["simulator_fingerprint"]}
                             for f, m in metas[1:]]},
        "simulator_fingerprint_now": simulator_fingerprint(),
        "environment": environment_info(),
    }
    run = prepare_run(opts.runs, opts.run_name, opts.seed, config, resume)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(opts.seed)
        model = SDSN(model_cfg)
    if opts.init is not None:  # fine-tuning: the checkpoint's weights and input normaliser
        init = load_sdsn_checkpoint(opts.init)
        v.require(init.config.to_dict() == model_cfg.to_dict(), "init",
                  f"{opts.init}'s network differs from these options' (compare its meta['options'])")
        model.load_state_dict(init.model.state_dict())
    else:
        model.fit_normalizer(train_data.sequences)
    opt = _optimizer(model, opts.learning_rate, opts.weight_decay)
    start, wall = 0, 0.0
    if resume:
        state = load_state(run)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start, wall = int(state["next_epoch"]), float(state["seconds"])
        truncate_log(run, start)
        print(f"resuming {run.path} at epoch {start}", flush=True)
    writer = ScalarWriter(run, opts.tensorboard)
    outer = tqdm(total=opts.epochs, initial=start, desc=run.path.name, disable=not opts.progress, unit="epoch",
                 file=sys.stderr)
    v.require(stop_after is None or stop_after >= 1, "stop_after", "must be >= 1")
    end = opts.epochs if stop_after is None else min(opts.epochs, start + stop_after)
    for epoch in range(start, end):
        t0 = time.perf_counter()
        with torch.random.fork_rng(devices=[]):
            losses, lr, steps = _epoch(model, opt, train_data, opts, epoch, epoch_seed(opts.seed, epoch))
        val = accuracies(model, val_data)
        wall += time.perf_counter() - t0
        record = {"epoch": epoch, "steps": steps, "lr": lr, "losses": losses, "val": val, "seconds": round(wall, 1)}
        append_log(run, record)
        writer.add(record, epoch)
        save_state(run, {"model": model.state_dict(), "optimizer": opt.state_dict(), "next_epoch": epoch + 1,
                         "seconds": wall})
        outer.update(1)
        outer.set_postfix(loss=f"{losses['total']:.3f}", **{k[:8]: f"{x:.3f}" for k, x in val.items()})
    outer.close()
    writer.close()
    if end < opts.epochs:
        print(f"stopped after epoch {end} of {opts.epochs}; continue with --resume", flush=True)
        return run
    model.eval()
    final = accuracies(model, val_data)
    save_sdsn(run.model_path, model, meta={
        "kind": "sdsn", "loss": opts.loss, "seed": opts.seed, "options": opts.training_options(),
        "deflation_px": float(feat_cfg["deflation_px"]), "num_points": int(feat_cfg["num_points"]),
        "min_valid_steps": opts.min_valid_steps, "dataset": config["dataset"], "val": final,
        "train_windows": len(train_data), "train_seconds": round(wall, 1),
        "command": environment_info()["command"], "threads": opts.threads,
    })
    print(f"finished in {wall / 60:.1f} min; validation {final}; wrote {run.model_path}", flush=True)
    if opts.export:
        Path(opts.export).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run.model_path, opts.export)
        print(f"exported {opts.export}")
    return run


# --- command line -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``python train.py sdsn`` (:class:`SdsnOptions`)."""
    d = SdsnOptions()
    add_run_arguments(parser, d, "sdsn", "fce: the paper's FCE; plain: cross entropy", LOSSES)
    parser.add_argument("--mu", type=float, default=d.mu, help="FCE's uniform-mixing coefficient")
    parser.add_argument("--tau", type=float, default=d.tau, help="FCE's focal coefficient")
    parser.add_argument("--epochs", type=int, default=d.epochs)
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--lr", type=float, default=d.learning_rate, dest="learning_rate")
    parser.add_argument("--final-lr-fraction", type=float, default=d.final_lr_fraction)
    parser.add_argument("--weight-decay", type=float, default=d.weight_decay)
    parser.add_argument("--sequence-steps", type=int, default=d.sequence_steps, help="t, steps the ACL layer keeps")
    parser.add_argument("--min-valid-steps", type=int, default=d.min_valid_steps)
    parser.add_argument("--distance-edges", type=float, nargs="+", default=list(d.distance_edges), help="m")
    parser.add_argument("--speed-edges", type=float, nargs="+", default=list(d.speed_edges), help="m/s")
    parser.add_argument("--speed-class-weights", type=float, nargs="+", default=None, metavar="W",
                        help="a weight per speed class in the speed loss (default: all 1)")
    parser.add_argument("--distance-hidden", type=int, nargs="+", default=list(d.distance_hidden))
    parser.add_argument("--lstm-hidden", type=int, default=d.lstm_hidden)
    parser.add_argument("--dropout", type=float, default=d.dropout)
    parser.add_argument("--motion-position", choices=("nearest", "median"), default=d.motion_position)
    parser.add_argument("--cluster-m", type=float, default=d.cluster_m)
    parser.add_argument("--no-velocity-channels", action="store_false", dest="velocity_channels")
    parser.add_argument("--no-box-features", action="store_false", dest="box_features")
    parser.add_argument("--no-box-track", action="store_false", dest="box_track",
                        help="the box only on steps with scan points, no camera velocity")
    parser.add_argument("--no-distance-context", action="store_false", dest="distance_context",
                        help="the distance net reads the newest step only (the paper's)")
    parser.add_argument("--velocity-head", action="store_true",
                        help="the speed net's output layer also reads the window's velocity channels")
    parser.add_argument("--no-mirror", action="store_false", dest="mirror")
    parser.add_argument("--also-data", nargs="+", default=[], metavar="DIR",
                        help="more dataset folders whose splits join --data's (e.g. a second loop-windows round)")
    parser.add_argument("--init", default=None,
                        help="start from this SDSN checkpoint's weights and normaliser (fine-tuning)")
    add_run_control_arguments(parser, d)


def options_from_args(args: argparse.Namespace) -> SdsnOptions:
    """The :class:`SdsnOptions` of parsed arguments (a rejected value stops with a one-line error)."""
    return options_from_namespace(SdsnOptions, args, "sdsn")


def run(args: argparse.Namespace) -> Path:
    """``python train.py sdsn``."""
    return train(options_from_args(args), resume=args.resume, stop_after=args.stop_after).path


__all__ = ["SdsnOptions", "accuracies", "add_arguments", "run", "split_dataset", "train", "weighted_class_mean"]
