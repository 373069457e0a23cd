"""Latency of one cascade decision on this CPU, split by stage (the camera's render excluded).

The paper's whole strategy took 0.1521 s on average, including the motor's response; here the
decision itself (detect, select, classify, plan, control) is timed per step, and the motor's
response time is the control study's (``python evaluate.py control``).

    python benchmarks/bench_cascade.py [--steps 200] [--threads 2]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from experiments.episodes import run_episode
from policies import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--scenario", default="paper-3ms")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy("cascade")
    policy.camera_frame_rate_hz = None  # a frame every step: every decision runs the detector
    run_episode(policy, args.scenario, 0, args.steps * policy.dt_s)
    print(f"cascade on {args.scenario}, {args.steps} decisions, torch threads {args.threads}")
    print(f"{'stage':10s}{'median ms':>12s}{'mean ms':>10s}{'p90 ms':>9s}")
    totals = np.zeros(len(policy.latency_s["plan"]))
    for stage, values in policy.latency_s.items():
        arr = np.asarray(values) * 1e3
        if len(arr) == len(totals):
            totals += arr
        print(f"{stage:10s}{np.median(arr):12.3f}{arr.mean():10.3f}{np.percentile(arr, 90):9.3f}")
    print(f"{'total':10s}{np.median(totals):12.3f}{totals.mean():10.3f}{np.percentile(totals, 90):9.3f}")


if __name__ == "__main__":
    main()
