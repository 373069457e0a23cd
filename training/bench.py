"""Timing of the perception models on this machine's CPU.

``python -m training.bench --threads 2`` prints the detector's latency per
320×240 frame (letterbox, network, decoding, NMS), a training step's time at batch 16, and the
SDSN's prediction latency. Weights are random: the timing does not depend on them, except
NMS, which here sees a worst case of many candidates only if ``--score-threshold`` is low.
The detector is timed at its square training input, unmirrored; the shipped detectors run at
the setting in their checkpoints (:mod:`training.detector_size`), whose latency
``python evaluate.py perception`` and ``python train.py detector-size`` measure.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from policies.perception.detect import Detector
from policies.perception.sdsn import SDSN, SdsnConfig
from policies.perception.yolo import YoloConfig, YoloV3Tiny
from training.common.timing import time_calls
from training.detector_loss import YoloLossConfig, yolo_loss


def detector_latency_ms(
    config: YoloConfig, image_hw: tuple[int, int] = (240, 320), repeats: int = 50, score_threshold: float = 0.25
) -> tuple[float, float]:
    """Median and 90th percentile of :meth:`Detector.detect` on a random image (ms)."""
    det = Detector(YoloV3Tiny(config), score_threshold=score_threshold)
    image = np.random.default_rng(0).integers(0, 256, (*image_hw, 3), dtype=np.uint8)
    t = time_calls(lambda _: det.detect(image), repeats)
    return t["median"], t["p90"]


def train_step_s(config: YoloConfig, batch_size: int = 16, repeats: int = 5) -> float:
    """Median time of one training step (forward, loss, backward, AdamW) at ``batch_size`` (s)."""
    model = YoloV3Tiny(config).train()
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    s = config.input_size_px
    x = torch.rand(batch_size, 3, s, s)
    targets = [torch.tensor([[0.4 * s, 0.3 * s, 0.5 * s, 0.7 * s, 0.0]]) for _ in range(batch_size)]

    def step() -> None:
        loss = yolo_loss(model(x), targets, config, YoloLossConfig(tau=2.0)).total
        opt.zero_grad()
        loss.backward()
        opt.step()

    return time_calls(lambda _: step(), repeats, warmup=2)["median"] / 1e3


def sdsn_latency_ms(config: SdsnConfig | None = None, repeats: int = 200) -> tuple[float, float]:
    """Median and 90th percentile of :meth:`SDSN.predict` on one sequence (ms)."""
    model = SDSN(config).eval()
    seq = (
        np.random.default_rng(0).normal(size=(model.config.sequence_steps, model.config.feature_dim)).astype(np.float32)
    )
    t = time_calls(lambda _: model.predict(seq), repeats)
    return t["median"], t["p90"]


def main() -> None:
    """Command line: print the timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--input-size", type=int, nargs="+", default=[256], help="network input sides (px)")
    parser.add_argument("--width", type=float, nargs="+", default=[0.5], help="width multipliers")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--no-train", action="store_true", help="skip the training-step timing")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for size in args.input_size:
        for width in args.width:
            cfg = YoloConfig(input_size_px=size, width=width)
            med, p90 = detector_latency_ms(cfg)
            line = f"input {size} width {width}: detect 320x240 median {med:.1f} ms, p90 {p90:.1f} ms"
            if not args.no_train:
                line += f"; train step (batch {args.batch_size}) {train_step_s(cfg, args.batch_size):.3f} s"
            print(line, flush=True)
    med, p90 = sdsn_latency_ms()
    print(f"SDSN predict: median {med:.3f} ms, p90 {p90:.3f} ms")


if __name__ == "__main__":
    main()
