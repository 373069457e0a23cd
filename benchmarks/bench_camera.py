"""Where the camera's time goes: TinyRenderer's cost by what fills the picture.

The camera (320 x 240, PyBullet's CPU TinyRenderer) is most of a camera step
(``bench_scaling.py``'s stage shares). This script renders one scene's camera at several head
pitches, each in three versions of the same scene, and prints the milliseconds a frame:

* ``nothing``: every body hidden (alpha 0): the renderer's fixed cost (clearing and copying the
  buffers, the projection);
* ``ground only``: the ground alone;
* ``full scene``: the ground, the scenery and the people, as the env renders it;
* the share of the frame's pixels that the ground alone covers, at each pitch.

The cost follows the pixels that something covers (the ground fills most of a frame that looks
down), not the number of bodies or triangles: TinyRenderer shades pixel by pixel on one core.
Times are CPU seconds of this process (``time.process_time``), the best of ``--rounds`` interleaved
rounds: less disturbed by other jobs on a shared machine than wall time.

    python benchmarks/bench_camera.py [--scenario paper-3ms] [--rounds 4] [--frames 4]
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.bullet import pybullet as pb

PITCHES_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper-3ms")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--frames", type=int, default=4, help="frames per setting and round")
    args = parser.parse_args(argv)

    env = gym.make("LidarPitch-v0", scenario=args.scenario, camera=True, disable_env_checker=True)
    env.reset(seed=0)
    world = env.unwrapped.world
    client, camera, ground = world.client, world.camera, world.caster.ground_id
    bodies = [client.getBodyUniqueId(i) for i in range(client.getNumBodies())]
    colours = {b: [(shape[1], list(shape[7])) for shape in client.getVisualShapeData(b)] for b in bodies}

    def show(visible: set[int]) -> None:
        for b in bodies:
            for link, rgba in colours[b]:
                client.changeVisualShape(b, link, rgbaColor=rgba[:3] + [rgba[3] if b in visible else 0.0])

    settings = {"nothing": set(), "ground only": {ground}, "full scene": set(bodies)}
    views = []
    for pitch in PITCHES_DEG:
        eye, fwd, up = camera.pose(math.radians(pitch))
        views.append(pb.computeViewMatrix(eye.tolist(), (eye + fwd).tolist(), up.tolist()))
    w, h = camera.config.width_px, camera.config.height_px
    best: dict[tuple[str, int], float] = {}
    ground_share: dict[int, float] = {}
    for _ in range(args.rounds):
        for name, visible in settings.items():
            show(visible)
            for k, view in enumerate(views):
                start = time.process_time()
                for _ in range(args.frames):
                    out = client.getCameraImage(w, h, view, camera.projection, renderer=pb.ER_TINY_RENDERER, shadow=0)
                cost = (time.process_time() - start) / args.frames * 1e3
                best[(name, k)] = min(best.get((name, k), math.inf), cost)
                if name == "ground only":
                    ground_share[k] = float(np.mean(np.asarray(out[4]) == ground))
    show(set(bodies))
    env.close()

    print(f"{args.scenario}, {w}x{h} TinyRenderer, CPU ms a frame (best of {args.rounds} rounds of {args.frames})")
    print("pitch (deg)        " + "".join(f"{p:>8.0f}" for p in PITCHES_DEG))
    for name in settings:
        print(f"{name:<19}" + "".join(f"{best[(name, k)]:>8.1f}" for k in range(len(views))))
    print(f"{'ground pixels':<19}" + "".join(f"{ground_share[k]:>8.0%}" for k in range(len(views))))
    per_pixel = [(best[("ground only", k)] - best[("nothing", k)]) / max(ground_share[k] * w * h, 1.0) * 1e6
                 for k in range(len(views)) if ground_share[k] > 0.05]
    if per_pixel:
        print(f"ground: about {np.median(per_pixel):.0f} ns of CPU a covered pixel (median over the pitches)")


if __name__ == "__main__":
    main()
