"""A demo episode: one fixed sweep on one scenario; its scores, its cloud (PLY) and a picture."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.episodes import run_episode
from experiments.io import atomic_dir, write_json
from experiments.plots import cloud_figure
from policies import load_policy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="fixed-12", help="a named policy (default: fixed-12)")
    parser.add_argument("--scenario", default="paper-3ms", help="a named scenario (default: paper-3ms)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episode-seconds", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=Path("reports/demo"))


def run(args: argparse.Namespace) -> Path:
    policy = load_policy(args.policy)
    result = run_episode(policy, args.scenario, args.seed, args.episode_seconds, keep_env=True)
    env = result.env.unwrapped
    try:
        with atomic_dir(args.out) as out:
            write_json(out / "scores.json", {"policy": args.policy, "scenario": args.scenario, "seed": args.seed,
                                             "steps": result.steps, "reward": result.total_reward, **result.scores})
            env.save_cloud(out / "cloud.ply")
            cloud_figure(env.cloud.xyz, env.cloud.owner, out / "cloud.png",
                         f"{args.policy} on {args.scenario}, seed {args.seed}")
    finally:
        result.env.close()
    print(f"wrote {args.out}/scores.json, cloud.ply, cloud.png")
    for key, value in result.scores.items():
        print(f"  {key:14s} {value:.4g}")
    return Path(args.out)
