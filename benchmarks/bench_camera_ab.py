"""The camera step of this checkout against another one's, processes alternated in one run.

Each round runs, one process after another: the other checkout's default camera step, then
this checkout's with the ground rendered by TinyRenderer (``camera_ground="render"``), drawn in
closed form (the default), and in closed form with a strip helper (``render_workers=2``). Each
process times a fixed 12 deg/s sweep on ``paper-3ms`` with the camera at 20 Hz: ``--steps`` steps
after 20 warm-up steps, wall time. Only the ratios within a round mean anything on a shared
machine. The other checkout needs nothing installed: it is put first on ``sys.path``.

    git worktree add /tmp/base 28d54e1
    python benchmarks/bench_camera_ab.py --base /tmp/base [--rounds 3] [--steps 400]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_TIMER = """
import json, sys, time
sys.path.insert(0, ".")
import gymnasium as gym
import lidar_pitch_env  # noqa: F401
from policies import load_policy
kw, steps = json.loads(sys.argv[1]), int(sys.argv[2])
extra = {}
if kw:
    from lidar_pitch_env.config import EnvConfig
    extra["config"] = EnvConfig(**kw)
env = gym.make("LidarPitch-v0", scenario="paper-3ms", camera=True, disable_env_checker=True, **extra)
policy = load_policy("fixed-12")
obs, _ = env.reset(seed=0)
for _ in range(20):
    obs, *_ = env.step(policy.predict(obs)[0])
start = time.perf_counter()
for _ in range(steps):
    obs, _, _, truncated, _ = env.step(policy.predict(obs)[0])
    if truncated:
        obs, _ = env.reset(seed=1)
print(json.dumps((time.perf_counter() - start) / steps))
env.close()
"""

SETTINGS = (("base", {}), ("ground rendered", {"camera_ground": "render"}),
            ("closed form", {"camera_ground": "analytic"}),
            ("closed form, 2 workers", {"camera_ground": "analytic", "render_workers": 2}))


def time_step(checkout: str, kw: dict, steps: int) -> float:
    env = dict(os.environ, PYTHONPATH=checkout)
    out = subprocess.run([sys.executable, "-c", _TIMER, json.dumps(kw), str(steps)], cwd=checkout, env=env,
                         check=True, capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="the other checkout (a git worktree of the base commit)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args(argv)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"camera step (ms), fixed-12 on paper-3ms, {args.steps} steps; x: the base's time over this one's")
    print(f"{'round':<7}" + "".join(f"{name:>26}" for name, _ in SETTINGS))
    for r in range(args.rounds):
        times = [time_step(args.base if name == "base" else here, kw, args.steps) for name, kw in SETTINGS]
        cells = [f"{times[0] * 1e3:26.1f}"] + [f"{t * 1e3:>17.1f} ({times[0] / t:4.2f}x)" for t in times[1:]]
        print(f"{r + 1:<7}" + "".join(cells), flush=True)


if __name__ == "__main__":
    main()
