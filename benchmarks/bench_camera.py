"""Where the camera's time goes: TinyRenderer's cost by what fills the picture.

The camera (320 x 240, PyBullet's CPU TinyRenderer) is most of a camera step
(``bench_scaling.py``'s stage shares). This script renders one scene's camera at several head
pitches, each in three versions of the same scene, and prints the milliseconds a frame:

* ``nothing``: every body hidden (alpha 0): the renderer's fixed cost (clearing and copying the
  buffers, the projection);
* ``ground only``: the ground alone;
* ``full scene``: the ground, the scenery and the people, as TinyRenderer draws them all
  (``camera_ground="render"``);
* ``closed-form ground``: the default: the scenery and the people rendered, the ground drawn in;
* the share of the frame's pixels that the ground alone covers, at each pitch.

The cost follows the pixels that something covers (the ground fills most of a frame that looks
down), not the number of bodies or triangles: TinyRenderer shades pixel by pixel on one core.
Times are CPU seconds of this process (``time.process_time``), the best of ``--rounds`` interleaved
rounds: less disturbed by other jobs on a shared machine than wall time.

Then the ground drawn in closed form (``EnvConfig.camera_ground="analytic"``, the default) against
TinyRenderer's own ground, frame by frame along seeded full-range sweeps in several scenes: the
CPU time of each and how many pixels differ (and whether any is a person's).

    python benchmarks/bench_camera.py [--scenario paper-3ms] [--rounds 4] [--frames 4] [--agreement-steps 150]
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
    parser.add_argument("--agreement-steps", type=int, default=150,
                        help="steps of each scene's episode in the closed-form ground's comparison (0: skip it)")
    args = parser.parse_args(argv)

    from lidar_pitch_env.config import EnvConfig

    # TinyRenderer drawing everything, the ground too (the reference), for the table by pitch
    env = gym.make("LidarPitch-v0", scenario=args.scenario, camera=True, disable_env_checker=True,
                   config=EnvConfig(camera_ground="render"))
    env.reset(seed=0)
    world = env.unwrapped.world
    client, camera, ground = world.client, world.camera, world.caster.ground_id
    bodies = [client.getBodyUniqueId(i) for i in range(client.getNumBodies())]
    colours = {b: [(shape[1], list(shape[7])) for shape in client.getVisualShapeData(b)] for b in bodies}

    def show(visible: set[int]) -> None:
        for b in bodies:
            for link, rgba in colours[b]:
                client.changeVisualShape(b, link, rgbaColor=rgba[:3] + [rgba[3] if b in visible else 0.0])

    from lidar_pitch_env.camera import probe_ground_colour
    from lidar_pitch_env.camera_strips import render_strip

    layer = (ground, probe_ground_colour(client, ground, world.lighting))
    settings = {"nothing": set(), "ground only": {ground}, "full scene": set(bodies),
                "closed-form ground": set(bodies) - {ground}}  # the default: the rest rendered, the ground drawn in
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
                    if name == "closed-form ground":
                        render_strip(client, w, h, view, camera.projection, {}, 0, w,
                                     camera.ground_frame(math.radians(PITCHES_DEG[k]), layer))
                    else:
                        out = client.getCameraImage(w, h, view, camera.projection, renderer=pb.ER_TINY_RENDERER,
                                                    shadow=0)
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
    if args.agreement_steps > 0:
        ground_agreement(args.agreement_steps)


#: (scenario, seed) of the closed-form ground's comparison
AGREEMENT_EPISODES = (("paper-3ms", 1000), ("lab", 1001), ("multi-target", 1002), ("crowd", 1003),
                      ("paper-5ms", 1004), ("paper-1ms", 1005), ("lab", 1006))


def ground_agreement(steps: int) -> None:
    """Every second frame of a full-range 24 deg/s sweep in each of :data:`AGREEMENT_EPISODES`,
    rendered with the ground in closed form and with TinyRenderer's ground: CPU time and the
    pixels that differ."""
    from lidar_pitch_env.camera_strips import render_strip
    from lidar_pitch_env.config import EnvConfig
    from policies import load_policy

    frames = differing = people = 0
    cpu = {"render": 0.0, "analytic": 0.0}
    for scenario, seed in AGREEMENT_EPISODES:
        env = gym.make("LidarPitch-v0", scenario=scenario, camera=True, disable_env_checker=True,
                       config=EnvConfig(camera_ground="analytic", episode_s=steps * 0.05 + 1.0))
        policy = load_policy("fixed-24")
        obs, _ = env.reset(seed=seed)
        policy.reset()
        world = env.unwrapped.world
        client, camera, ground = world.client, world.camera, world.caster.ground_id
        rgba = list(client.getVisualShapeData(ground)[0][7][:3])
        people_ids = np.flatnonzero(world._owner_of_body >= 0)
        w, h = camera.config.width_px, camera.config.height_px
        for k in range(steps):
            obs, *_ = env.step(policy.act(obs))
            if k % 2:
                continue
            pitch = env.unwrapped.device.pitch_rad
            view = camera.view_matrix(pitch)
            client.changeVisualShape(ground, -1, rgbaColor=rgba + [1.0])
            start = time.process_time()
            ref_rgb, ref_seg = render_strip(client, w, h, view, camera.projection, world.lighting, 0, w)
            cpu["render"] += time.process_time() - start
            client.changeVisualShape(ground, -1, rgbaColor=rgba + [0.0])
            start = time.process_time()
            rgb, seg = render_strip(client, w, h, view, camera.projection, world.lighting, 0, w, world._ground(pitch))
            cpu["analytic"] += time.process_time() - start
            bad = (rgb != ref_rgb).any(axis=-1) | (seg != ref_seg)
            frames += 1
            differing += int(bad.sum())
            people += int((np.isin(seg[bad], people_ids) | np.isin(ref_seg[bad], people_ids)).sum())
        env.close()
    print(f"closed-form ground against TinyRenderer's, {frames} frames of full-range 24 deg/s sweeps in "
          f"{len(AGREEMENT_EPISODES)} episodes: {differing} pixels differ ({people} of them a person's); "
          f"CPU ms a frame {cpu['render'] / frames * 1e3:.1f} (rendered) against {cpu['analytic'] / frames * 1e3:.1f} "
          f"(closed form): {cpu['render'] / cpu['analytic']:.2f}x")


if __name__ == "__main__":
    main()
