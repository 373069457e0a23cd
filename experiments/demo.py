"""A demo episode: one policy on one scenario; its scores, its cloud (PLY, LAS) and a picture;
with ``--bag`` a ROS 2 bag and with ``--video`` a video of it."""

from __future__ import annotations

import argparse
import importlib.util
import time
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
    parser.add_argument("--bag", type=Path, default=None,
                        help="also write the episode as a ROS 2 bag: PATH.mcap (one MCAP file), PATH.db3, or a "
                             "rosbag2 directory (docs/formats.md)")
    parser.add_argument("--video", type=Path, default=None, help="also write a video of the episode (.mp4 or .gif)")
    parser.add_argument("--las", action="store_true", help="also write the cloud as LAS 1.4 (cloud.las; needs laspy)")
    parser.add_argument("--camera", action="store_true",
                        help="run the head camera even if the policy does not need it (on with --video)")


def _check(args: argparse.Namespace) -> None:
    """Bad options and missing optional packages, before the episode runs (one line each)."""
    if args.video is not None and args.video.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"--video: must end in .mp4 or .gif, got {str(args.video)!r}")
    if args.bag is not None and args.bag.is_dir() and args.bag.suffix.lower() in (".mcap", ".db3"):
        raise ValueError(f"--bag: {str(args.bag)!r} is a directory; a {args.bag.suffix} path names a file")
    needs = {"--bag": ("rosbags",) if args.bag else (), "--video": ("imageio", "imageio_ffmpeg") if args.video else (),
             "--las": ("laspy",) if args.las else ()}
    for option, modules in needs.items():
        missing = [m for m in modules if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(f"{option} needs {', '.join(missing)}: pip install 'lidar-pitch[formats]'")


def _annotate_detections(env, policy) -> None:
    """The policy's own detections on this step (a policy with a detector, e.g. the cascade)."""
    detections = getattr(policy, "detections", None)
    if detections is not None:
        env.annotate(detections=detections)


def run(args: argparse.Namespace) -> Path:
    _check(args)
    policy = load_policy(args.policy)
    record = args.bag is not None or args.video is not None
    camera = bool(args.camera or args.video is not None)
    wrapper = on_step = None
    if record:
        from lidar_pitch_env.recorder import EpisodeRecorder

        wrapper, on_step = EpisodeRecorder, _annotate_detections
    start = time.perf_counter()
    result = run_episode(policy, args.scenario, args.seed, args.episode_seconds, camera=camera, keep_env=True,
                         wrapper=wrapper, on_step=on_step)
    episode_s = time.perf_counter() - start
    env = result.env.unwrapped
    title = f"{args.policy} on {args.scenario}, seed {args.seed}"
    written = ["scores.json", "cloud.ply", "cloud.png"]
    try:
        with atomic_dir(args.out) as out:
            write_json(out / "scores.json", {"policy": args.policy, "scenario": args.scenario, "seed": args.seed,
                                             "steps": result.steps, "reward": result.total_reward, **result.scores})
            env.save_cloud(out / "cloud.ply")
            if args.las:
                env.cloud.save_las(out / "cloud.las")
                written.append("cloud.las")
            cloud_figure(env.cloud.xyz, env.cloud.owner, out / "cloud.png", title)
        print(f"wrote {args.out}/{', '.join(written)} (episode {episode_s:.1f} s)")
        if args.bag is not None:
            t = time.perf_counter()
            path = result.env.write_bag(args.bag)
            print(f"wrote {path} (ROS 2 bag, {time.perf_counter() - t:.1f} s)")
        if args.video is not None:
            t = time.perf_counter()
            path = result.env.write_video(args.video, title=title)
            print(f"wrote {path} ({result.steps} steps, {time.perf_counter() - t:.1f} s)")
    finally:
        result.env.close()
    for key, value in result.scores.items():
        print(f"  {key:14s} {value:.4g}")
    return Path(args.out)
