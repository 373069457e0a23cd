"""Hash seeded episodes, to show that a change to the step leaves them bit for bit the same.

Runs a fixed set of seeded episodes (six scenarios with a fixed sweep, then the empty scene,
voltage actions, the learned speed controller, 1081 beams, a lever arm and the camera), on both
ray models, and hashes (SHA-256) every observation, reward and info score of each step and the
episode's cloud. Run it in the checkout before a change and in the one after, and compare:

    python benchmarks/episode_hashes.py --out before.json            # in the old checkout
    python benchmarks/episode_hashes.py --compare before.json        # in the new one

Hashes hold on one machine (numpy's BLAS kernels and libm may differ between machines); the
same seed gives the same episode bit for bit there (``tests/test_seeding.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import replace

import gymnasium as gym
import numpy as np

import lidar_pitch_env  # noqa: F401
from lidar_pitch_device.config import DeviceConfig, LidarConfig
from lidar_pitch_env.config import EnvConfig
from policies import load_policy

_DEVICE = DeviceConfig()
# name: (scenario, seed, steps, options)
EPISODES = {
    "paper-3ms": ("paper-3ms", 1000, 400, {}),
    "multi-target": ("multi-target", 3, 400, {}),
    "crowd": ("crowd", 5, 150, {}),
    "lab": ("lab", 2, 200, {}),
    "stop-and-go": ("stop-and-go", 7, 200, {}),
    "paper-random": ("paper-random", 1001, 400, {}),
    "empty": ("empty", 1, 100, {"policy": "fixed-24"}),
    "voltage actions": ("paper-1ms", 2, 150, {"action_type": "voltage"}),
    "learned controller": ("multi-target", 3, 100, {"controller": "learned", "policy": "fixed-24"}),
    "1081 beams": ("multi-target", 4, 100, {"device": DeviceConfig(lidar=LidarConfig(resolution_deg=0.25)),
                                           "policy": "fixed-24"}),
    "lever arm": ("crowd", 5, 80, {"device": replace(_DEVICE, head=replace(_DEVICE.head, lidar_offset_m=(0.05, 0.0, 0.08))),
                                   "policy": "fixed-24"}),
    "camera": ("paper-3ms", 6, 40, {"camera": True, "policy": "fixed-24"}),
}


def episode_hash(scenario: str, seed: int, steps: int, ray_model: str, policy: str = "fixed-12",
                 action_type: str = "sweep", controller: str = "eso_is_pid", device: DeviceConfig | None = None,
                 camera: bool = False) -> str:
    """The first 16 hex digits of the SHA-256 of one seeded episode's steps and cloud."""
    kwargs = {} if device is None else {"device": device}
    env = gym.make("LidarPitch-v0", scenario=scenario, config=EnvConfig(ray_model=ray_model, controller=controller),
                   action_type=action_type, camera=camera, disable_env_checker=True, **kwargs)
    agent = load_policy(policy)
    rng = np.random.default_rng(seed)  # voltage actions
    digest = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    try:
        for _ in range(steps):
            action = agent.predict(obs)[0] if action_type == "sweep" else rng.uniform(-1.0, 1.0, 1)
            obs, reward, _, truncated, info = env.step(action)
            for key in sorted(obs):
                digest.update(np.ascontiguousarray(obs[key]).tobytes())
            digest.update(np.float64(reward).tobytes())
            scores = {k: v for k, v in info.items() if k != "ground_truth"}
            digest.update(json.dumps(scores, sort_keys=True, default=str).encode())
            truth = [{k: np.asarray(v).tolist() for k, v in item.items()} for item in info["ground_truth"]]
            digest.update(json.dumps(truth, sort_keys=True).encode())
            if truncated:
                break
        cloud = env.unwrapped.cloud
        for name in ("xyz", "true_xyz", "time_s", "owner"):
            digest.update(np.ascontiguousarray(getattr(cloud, name)).tobytes())
    finally:
        env.close()
    return digest.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="write the hashes as JSON")
    parser.add_argument("--compare", default=None, help="a JSON written by --out: report which episodes differ")
    parser.add_argument("--only", default=None, help="comma-separated episode names (default: all)")
    args = parser.parse_args()
    names = [n.strip() for n in args.only.split(",")] if args.only else list(EPISODES)
    unknown = [n for n in names if n not in EPISODES]
    if unknown:
        parser.error(f"--only: unknown episodes {unknown}; valid: {', '.join(EPISODES)}")
    hashes = {}
    for name in names:
        scenario, seed, steps, options = EPISODES[name]
        for rays in ("bullet", "analytic"):
            key = f"{name} / {rays}"
            hashes[key] = episode_hash(scenario, seed, steps, rays, **options)
            print(f"{key:32s} {hashes[key]}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(hashes, f, indent=1)
    if args.compare:
        with open(args.compare) as f:
            before = json.load(f)
        differ = [k for k in hashes if k in before and before[k] != hashes[k]]
        missing = [k for k in hashes if k not in before]
        print(f"{len(hashes) - len(differ) - len(missing)} of {len(hashes)} episodes identical to {args.compare}"
              + (f"; different: {', '.join(differ)}" if differ else "") + (f"; not in it: {', '.join(missing)}" if missing else ""))
        if differ:
            sys.exit(1)


if __name__ == "__main__":
    main()
