"""Train the project's models on data the simulator makes.

    python train.py dataset ...    # perception datasets from the simulator
    python train.py detector ...   # YOLOv3-tiny
    python train.py detector-size CKPT ...  # its input size at inference, chosen on validation data
    python train.py sdsn ...       # the SDSN distance and speed nets
    python train.py loop-windows ... # SDSN windows from the cascade's own closed loop
    python train.py agent ...      # the Stable-Baselines3 baseline
    python train.py controller ... # the learned speed controller (SAC on LidarPitchTracking-v0)

Each subcommand's module has ``add_arguments(parser)`` and ``run(args)``; ``--help`` on a
subcommand lists its options.
"""

from __future__ import annotations

import sys

from experiments.cli import dispatch

# subcommand -> (module, one-line help); modules are imported only when their command runs
COMMANDS: dict[str, tuple[str, str]] = {
    "agent": ("training.agent", "the Stable-Baselines3 baseline (PPO, SAC, RecurrentPPO) on LidarPitch-v0"),
    "controller": ("training.controller",
                   "the learned speed controller (SAC or PPO on LidarPitchTracking-v0), exported to numpy"),
    "dataset": ("training.datasets", "perception datasets (frames, boxes, box-selected scans) from the simulator"),
    "detector": ("training.detector", "train YOLOv3-tiny (two stages, focal or plain BCE)"),
    "detector-size": ("training.detector_size",
                      "choose the detectors' input size at inference on validation data (AP and latency)"),
    "loop-windows": ("training.loop_windows",
                     "SDSN training windows from the cascade's closed loop on tuning seeds (for train.py sdsn)"),
    "sdsn": ("training.sdsn", "train the SDSN distance and speed nets (FCE or plain CE)"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return dispatch("train.py", __doc__.splitlines()[0], COMMANDS, argv)


if __name__ == "__main__":
    raise SystemExit(main())
